//! Sparse symmetric matrix times a dense block, A·X, for the eigen solution's M·W and K·X.
//!
//! faer's CSC kernel streams the whole matrix once per right-hand side and scatters into one
//! output column at a time. Here A is symmetric (the solver's contract), so row i of A·X is
//! the gather Σ_j A_ji X_j,: over column i of A; with X copied to row-major panels of
//! [`PANEL`] columns, each stored entry costs one index load for `PANEL` multiply-adds and
//! the rows are independent (parallel without write conflicts). On the 6k-DOF tube this made
//! the products about four times faster than `sparse_dense_matmul` (measured, `perf` profile
//! of 2026-12-16).

use faer::sparse::SparseColMatRef;
use faer::{MatMut, MatRef, Par};
use rayon::prelude::*;

/// Columns of X handled per pass over A.
const PANEL: usize = 16;

/// Rows per parallel task.
const ROWS_PER_TASK: usize = 512;

/// out = A·X for a symmetric sparse A (both triangles stored) and a dense X.
pub(crate) fn sym_times(
    a: SparseColMatRef<'_, usize, f64>,
    x: MatRef<'_, f64>,
    mut out: MatMut<'_, f64>,
    par: Par,
) {
    let n = a.nrows();
    let k = x.ncols();
    debug_assert_eq!(a.ncols(), n);
    debug_assert_eq!(x.nrows(), n);
    debug_assert_eq!((out.nrows(), out.ncols()), (n, k));
    let col_ptr = a.symbolic().col_ptr();
    let row_idx = a.symbolic().row_idx();
    let col_nnz = a.symbolic().col_nnz();
    let val = a.val();
    let parallel = !matches!(par, Par::Seq) && n >= 2 * ROWS_PER_TASK;
    let mut xt = vec![0.0f64; n * PANEL];
    let mut ot = vec![0.0f64; n * PANEL];
    for c0 in (0..k).step_by(PANEL) {
        let w = PANEL.min(k - c0);
        // Row-major panel of X (padded with zeros to PANEL columns).
        for c in 0..PANEL {
            if c < w {
                let col = x.col(c0 + c);
                for i in 0..n {
                    xt[i * PANEL + c] = col[i];
                }
            } else {
                for i in 0..n {
                    xt[i * PANEL + c] = 0.0;
                }
            }
        }
        let rows = |(chunk, o): (usize, &mut [f64])| {
            let first = chunk * ROWS_PER_TASK;
            for (r, orow) in o.chunks_exact_mut(PANEL).enumerate() {
                let i = first + r;
                let start = col_ptr[i];
                let len = col_nnz.map_or(col_ptr[i + 1] - start, |nz| nz[i]);
                let mut acc = [0.0f64; PANEL];
                for (&j, &v) in row_idx[start..start + len]
                    .iter()
                    .zip(&val[start..start + len])
                {
                    let xr: &[f64; PANEL] = xt[j * PANEL..j * PANEL + PANEL]
                        .try_into()
                        .expect("panel rows have PANEL entries");
                    for c in 0..PANEL {
                        acc[c] += v * xr[c];
                    }
                }
                orow.copy_from_slice(&acc);
            }
        };
        if parallel {
            ot.par_chunks_mut(ROWS_PER_TASK * PANEL)
                .enumerate()
                .for_each(rows);
        } else {
            ot.chunks_mut(ROWS_PER_TASK * PANEL)
                .enumerate()
                .for_each(rows);
        }
        for c in 0..w {
            for i in 0..n {
                out[(i, c0 + c)] = ot[i * PANEL + c];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::sparse::linalg::matmul::sparse_dense_matmul;
    use faer::sparse::{SparseColMat, Triplet};
    use faer::{Accum, Mat};

    #[test]
    fn symmetric_product_equals_faer_csc_product() {
        // A random symmetric pattern with 2000 rows, 37 right-hand sides (three panels, the
        // last one partial), parallel and serial.
        let n = 2000;
        let mut trips = Vec::new();
        let mut seed = 12345u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 33) as f64 / (1u64 << 31) as f64
        };
        for i in 0..n {
            trips.push(Triplet::new(i, i, 4.0 + rnd()));
            for _ in 0..5 {
                let j = (rnd() * n as f64) as usize % n;
                let v = rnd() - 0.5;
                trips.push(Triplet::new(i, j, v));
                trips.push(Triplet::new(j, i, v));
            }
        }
        let a = SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &trips).unwrap();
        let x = Mat::<f64>::from_fn(n, 37, |_, _| rnd() - 0.5);
        let mut want = Mat::<f64>::zeros(n, 37);
        sparse_dense_matmul(
            want.as_mut(),
            Accum::Replace,
            a.as_ref(),
            x.as_ref(),
            1.0,
            Par::Seq,
        );
        for par in [Par::Seq, Par::rayon(2)] {
            let mut got = Mat::<f64>::zeros(n, 37);
            sym_times(a.as_ref(), x.as_ref(), got.as_mut(), par);
            let err = (&got - &want).norm_max();
            assert!(err < 1e-13 * want.norm_max(), "{par:?}: {err:e}");
        }
    }
}
