//! Checks shared by the eigen-solver tests.

use faer::Mat;
use faer::sparse::SparseColMatRef;

/// Asserts XᵀMX = I to `tol` (absolute, entry by entry): mode shapes are M-orthonormal.
pub fn assert_m_orthonormal(m: SparseColMatRef<'_, usize, f64>, x: &Mat<f64>, tol: f64) {
    let mut mx = Mat::<f64>::zeros(x.nrows(), x.ncols());
    faer::sparse::linalg::matmul::sparse_dense_matmul(
        mx.as_mut(),
        faer::Accum::Replace,
        m,
        x.as_ref(),
        1.0,
        faer::Par::Seq,
    );
    let g = x.transpose() * &mx;
    for i in 0..g.nrows() {
        for j in 0..g.ncols() {
            let want = if i == j { 1.0 } else { 0.0 };
            assert!(
                (g[(i, j)] - want).abs() < tol,
                "XtMX[{i},{j}] = {:e}",
                g[(i, j)]
            );
        }
    }
}
