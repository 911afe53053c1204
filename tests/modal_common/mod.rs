//! Checks and dense references shared by the eigen-solver tests (each test crate uses some).
#![allow(dead_code)]

use faer::sparse::{SparseColMat, SparseColMatRef};
use faer::{Mat, Side};

/// Cholesky reduction of K φ = λ M φ to the standard problem C q = λ q with
/// C = L⁻¹ K L⁻ᵀ (symmetrised) and M = L Lᵀ; returns (C, L). Dense: small meshes only.
pub fn cholesky_reduced(
    k: &SparseColMat<usize, f64>,
    m: &SparseColMat<usize, f64>,
) -> (Mat<f64>, Mat<f64>) {
    let kd: Mat<f64> = k.as_ref().to_dense();
    let md: Mat<f64> = m.as_ref().to_dense();
    let llt = md.llt(Side::Lower).unwrap();
    let l = llt.L().to_owned();
    let mut c = kd;
    l.solve_lower_triangular_in_place(c.as_mut());
    let mut c = c.transpose().to_owned();
    l.solve_lower_triangular_in_place(c.as_mut());
    let c = Mat::<f64>::from_fn(c.nrows(), c.ncols(), |i, j| 0.5 * (c[(i, j)] + c[(j, i)]));
    (c, l)
}

/// All eigenvalues (ascending) of K φ = λ M φ by faer's dense EVD.
pub fn dense_eigenvalues(k: &SparseColMat<usize, f64>, m: &SparseColMat<usize, f64>) -> Vec<f64> {
    cholesky_reduced(k, m)
        .0
        .self_adjoint_eigenvalues(Side::Lower)
        .unwrap()
}

/// All eigenpairs of K φ = λ M φ, ascending, M-orthonormal shapes (dense EVD).
pub fn dense_modes(
    k: &SparseColMat<usize, f64>,
    m: &SparseColMat<usize, f64>,
) -> (Vec<f64>, Mat<f64>) {
    let (c, l) = cholesky_reduced(k, m);
    let evd = c.self_adjoint_eigen(Side::Lower).unwrap();
    let lambda: Vec<f64> = (0..c.nrows()).map(|i| evd.S()[i]).collect();
    // C = Q Λ Qᵀ, so Φ = L⁻ᵀ Q is M-orthonormal.
    let mut phi = evd.U().to_owned();
    l.transpose().solve_upper_triangular_in_place(phi.as_mut());
    (lambda, phi)
}

/// XᵀMX, the Gram matrix of the columns of X in the M-inner product.
fn m_gram(m: SparseColMatRef<'_, usize, f64>, x: &Mat<f64>) -> Mat<f64> {
    let mut mx = Mat::<f64>::zeros(x.nrows(), x.ncols());
    faer::sparse::linalg::matmul::sparse_dense_matmul(
        mx.as_mut(),
        faer::Accum::Replace,
        m,
        x.as_ref(),
        1.0,
        faer::Par::rayon(0),
    );
    x.transpose() * &mx
}

/// max |XᵀMX − I| over all entries (the loss of M-orthonormality of the columns of X).
pub fn m_orthonormality_loss(m: SparseColMatRef<'_, usize, f64>, x: &Mat<f64>) -> f64 {
    let g = m_gram(m, x);
    let mut loss = 0.0f64;
    for j in 0..g.ncols() {
        for i in 0..g.nrows() {
            let want = if i == j { 1.0 } else { 0.0 };
            loss = loss.max((g[(i, j)] - want).abs());
        }
    }
    loss
}

/// Asserts XᵀMX = I to `tol` (absolute, entry by entry): mode shapes are M-orthonormal.
pub fn assert_m_orthonormal(m: SparseColMatRef<'_, usize, f64>, x: &Mat<f64>, tol: f64) {
    let g = m_gram(m, x);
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
