//! Small dense kernels on faer matrices with explicit `Par::Seq` (safe inside rayon loops):
//! LU solves with a singularity check, null-space bases and independent-row selection.

use super::solve::Scalar;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::lu::partial_pivoting::{factor, solve};
use faer::{Mat, MatRef, Par};

/// LU factors with partial pivoting (in place) and the row permutation.
pub(crate) struct Lu<T: Scalar> {
    lu: Mat<T>,
    fwd: Vec<usize>,
    bwd: Vec<usize>,
}

/// Factors `a` (square) with partial pivoting, sequentially. Returns `None` when a pivot is
/// zero or smaller than `1e-14 ×` the largest pivot (numerically singular).
pub(crate) fn lu<T: Scalar>(mut a: Mat<T>) -> Option<Lu<T>> {
    let n = a.nrows();
    assert_eq!(n, a.ncols());
    let mut fwd = vec![0usize; n];
    let mut bwd = vec![0usize; n];
    let par = Par::Seq;
    let mut mem = MemBuffer::new(factor::lu_in_place_scratch::<usize, T>(
        n,
        n,
        par,
        Default::default(),
    ));
    factor::lu_in_place(
        a.as_mut(),
        &mut fwd,
        &mut bwd,
        par,
        MemStack::new(&mut mem),
        Default::default(),
    );
    let mut pmax = 0.0f64;
    let mut pmin = f64::INFINITY;
    for i in 0..n {
        let p = abs_of(&a[(i, i)]);
        pmax = pmax.max(p);
        pmin = pmin.min(p);
    }
    if n > 0 && (!(pmin > 1e-14 * pmax) || !pmax.is_finite()) {
        return None;
    }
    Some(Lu { lu: a, fwd, bwd })
}

fn abs_of<T: Scalar>(v: &T) -> f64 {
    v.mag()
}

impl<T: Scalar> Lu<T> {
    /// Solves A x = b in place (b: n × k).
    pub(crate) fn solve_in_place(&self, mut b: faer::MatMut<'_, T>) {
        let n = self.lu.nrows();
        let par = Par::Seq;
        let perm = unsafe { faer::perm::PermRef::new_unchecked(&self.fwd, &self.bwd, n) };
        let mut mem = MemBuffer::new(solve::solve_in_place_scratch::<usize, T>(n, b.ncols(), par));
        solve::solve_in_place(
            self.lu.as_ref(),
            self.lu.as_ref(),
            perm,
            b.as_mut(),
            par,
            MemStack::new(&mut mem),
        );
    }
}

/// Solves A x = b (A square); `None` if A is numerically singular.
pub(crate) fn solve<T: Scalar>(a: Mat<T>, mut b: Mat<T>) -> Option<Mat<T>> {
    let f = lu(a)?;
    f.solve_in_place(b.as_mut());
    Some(b)
}

/// Rows of `g` (m × n) that are linearly independent, chosen greedily in order by a pivoted
/// QR of gᵀ (relative tolerance `tol` on the diagonal of R); returns (independent, redundant)
/// row indices, each sorted.
pub(crate) fn independent_rows(g: MatRef<'_, f64>, tol: f64) -> (Vec<usize>, Vec<usize>) {
    let m = g.nrows();
    if m == 0 {
        return (vec![], vec![]);
    }
    // Modified Gram–Schmidt on the rows in their given order: a row is redundant when its
    // component orthogonal to the rows kept so far is below tol × its own norm.
    let n = g.ncols();
    let mut basis: Vec<Vec<f64>> = Vec::new();
    let (mut keep, mut drop) = (Vec::new(), Vec::new());
    for i in 0..m {
        let mut r: Vec<f64> = (0..n).map(|j| g[(i, j)]).collect();
        let norm0 = r.iter().map(|v| v * v).sum::<f64>().sqrt();
        for _pass in 0..2 {
            for b in &basis {
                let d: f64 = r.iter().zip(b).map(|(x, y)| x * y).sum();
                for (x, y) in r.iter_mut().zip(b) {
                    *x -= d * y;
                }
            }
        }
        let norm = r.iter().map(|v| v * v).sum::<f64>().sqrt();
        if norm0 > 0.0 && norm > tol * norm0 {
            for x in &mut r {
                *x /= norm;
            }
            basis.push(r);
            keep.push(i);
        } else {
            drop.push(i);
        }
    }
    (keep, drop)
}

/// Orthonormal basis N (n × (n − rank)) of the null space of `g` (m × n, full row rank
/// assumed after [`independent_rows`]), from the full SVD: the right singular vectors of the
/// zero singular values.
pub(crate) fn null_space(g: MatRef<'_, f64>) -> Result<Mat<f64>, String> {
    let (m, n) = (g.nrows(), g.ncols());
    if m == 0 {
        return Ok(Mat::identity(n, n));
    }
    let svd = g
        .svd()
        .map_err(|e| format!("SVD of the constraint Jacobian failed: {e:?}"))?;
    let s = svd.S().column_vector();
    let smax = if s.nrows() > 0 { s[0] } else { 0.0 };
    let rank = (0..s.nrows())
        .filter(|&i| s[i] > 1e-10 * smax.max(1e-300))
        .count();
    let v = svd.V();
    Ok(Mat::from_fn(n, n - rank, |i, j| v[(i, rank + j)]))
}

/// Copies a nalgebra 3×3 into rows/cols of a faer matrix with a scale.
pub(crate) fn add_block3(
    m: &mut Mat<f64>,
    r0: usize,
    c0: usize,
    b: &nalgebra::Matrix3<f64>,
    s: f64,
) {
    for i in 0..3 {
        for j in 0..3 {
            m[(r0 + i, c0 + j)] += s * b[(i, j)];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::c64;

    #[test]
    fn lu_solves_real_and_complex() {
        let a = Mat::from_fn(5, 5, |i, j| {
            if i == j {
                4.0
            } else {
                1.0 / (1.0 + (i + 2 * j) as f64)
            }
        });
        let x0 = Mat::from_fn(5, 2, |i, j| (i as f64) - 2.0 * j as f64);
        let b = &a * &x0;
        let x = solve(a.clone(), b).unwrap();
        assert!((&x - &x0).norm_max() < 1e-13);
        let ac = Mat::from_fn(4, 4, |i, j| c64::new(a[(i, j)], (i * j) as f64 * 0.1));
        let xc = Mat::from_fn(4, 1, |i, _| c64::new(i as f64, 1.0));
        let bc = &ac * &xc;
        let y = solve(ac, bc).unwrap();
        assert!((&y - &xc).norm_max() < 1e-13);
        let sing = Mat::from_fn(3, 3, |i, _| i as f64);
        assert!(lu(sing).is_none());
    }

    #[test]
    fn null_space_and_redundancy() {
        let g = Mat::from_fn(3, 4, |i, j| match (i, j) {
            (0, 0) | (1, 1) => 1.0,
            (2, 0) | (2, 1) => 2.0,
            _ => 0.0,
        });
        let (keep, drop) = independent_rows(g.as_ref(), 1e-9);
        assert_eq!(keep, vec![0, 1]);
        assert_eq!(drop, vec![2]);
        let gi = Mat::from_fn(2, 4, |i, j| g[(keep[i], j)]);
        let nn = null_space(gi.as_ref()).unwrap();
        assert_eq!(nn.ncols(), 2);
        assert!((&gi * &nn).norm_max() < 1e-14);
    }
}
