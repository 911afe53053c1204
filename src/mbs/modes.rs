//! Modal analysis of the assembled, linearised system on its independent coordinates.
//!
//! Undamped modes: K z = ω² M z after a static (Guyan) condensation of the massless
//! directions of M (coupling dummies, a handle without inertia — exact for the undamped
//! problem, since those directions carry no inertia), by Cholesky reduction to a symmetric
//! eigenproblem. Damped modes: the eigenvalues s of the first-order pencil
//! [[I, 0], [0, M]] ż = [[0, I], [−K, −C]] z by QZ (infinite eigenvalues of massless
//! directions dropped), giving f = |s|/2π and ζ = −Re s/|s|; done when the pencil is at most
//! 800 states (the QZ is O(n³)).

use faer::{Mat, Side, c64};

use super::linearise::LinearModel;
use super::system::System;
use super::{MbsError, Result};

/// A damped mode.
#[derive(Clone, Copy, Debug)]
pub struct DampedMode {
    /// Damped natural frequency |s|/2π, Hz.
    pub frequency_hz: f64,
    /// Damping ratio −Re s/|s|.
    pub damping_ratio: f64,
    /// Eigenvalue s, 1/s.
    pub eigenvalue: c64,
}

/// Modes of the assembled system.
#[derive(Clone, Debug)]
pub struct SystemModes {
    /// Undamped natural frequencies, Hz, ascending.
    pub frequencies_hz: Vec<f64>,
    /// Mode shapes on the independent coordinates u of [`super::linearise::DenseModel`]
    /// (columns, M-normalised); map to x with P·N.
    pub shapes: Mat<f64>,
    /// Damped modes (one per complex pair, ascending frequency), if computed.
    pub damped: Option<Vec<DampedMode>>,
    /// Directions without inertia that were condensed statically.
    pub massless: usize,
}

/// Computes the modes of a linear model.
pub fn modes(sys: &System, lin: &LinearModel) -> Result<SystemModes> {
    let dm = lin.dense(sys)?;
    let n = dm.k.nrows();
    let err = |e: String| MbsError::Numerical(e);
    let sym =
        |a: &Mat<f64>| Mat::from_fn(a.nrows(), a.ncols(), |i, j| 0.5 * (a[(i, j)] + a[(j, i)]));
    let m = sym(&dm.m);
    let k = sym(&dm.k);
    let me = m
        .self_adjoint_eigen(Side::Lower)
        .map_err(|e| err(format!("mass eigen-decomposition failed: {e:?}")))?;
    let s = me.S().column_vector();
    let smax = (0..n).map(|i| s[i]).fold(0.0, f64::max);
    let massive: Vec<usize> = (0..n).filter(|&i| s[i] > 1e-12 * smax).collect();
    let massless: Vec<usize> = (0..n).filter(|&i| s[i] <= 1e-12 * smax).collect();
    let u = me.U();
    // Basis: massive directions scaled by 1/sqrt(mu) (unit mass), massless ones.
    let n1 = massive.len();
    let t1 = Mat::from_fn(n, n1, |i, j| u[(i, massive[j])] / s[massive[j]].sqrt());
    let t0 = Mat::from_fn(n, massless.len(), |i, j| u[(i, massless[j])]);
    let k11 = t1.transpose() * &k * &t1;
    let (kstar, back) = if massless.is_empty() {
        (k11, Mat::<f64>::zeros(0, n1))
    } else {
        let k00 = t0.transpose() * &k * &t0;
        let k01 = t0.transpose() * &k * &t1;
        let x = super::dense::solve(k00, k01.clone()).ok_or_else(|| {
            err("a massless direction has no stiffness (unrestrained massless body)".into())
        })?;
        (&k11 - k01.transpose() * &x, -x)
    };
    let ks = sym(&kstar);
    let evd = ks
        .self_adjoint_eigen(Side::Lower)
        .map_err(|e| err(format!("eigen-decomposition failed: {e:?}")))?;
    let lam = evd.S().column_vector();
    let frequencies_hz: Vec<f64> = (0..n1)
        .map(|i| lam[i].max(0.0).sqrt() / (2.0 * std::f64::consts::PI))
        .collect();
    let v = evd.U();
    // z = T1 v + T0 (back v).
    let mut shapes = &t1 * v;
    if !massless.is_empty() {
        shapes += &t0 * (&back * v);
    }
    let damped = if 2 * n <= 800 {
        Some(damped_modes(&dm.k, &dm.c, &dm.m)?)
    } else {
        None
    };
    Ok(SystemModes {
        frequencies_hz,
        shapes,
        damped,
        massless: massless.len(),
    })
}

fn damped_modes(k: &Mat<f64>, c: &Mat<f64>, m: &Mat<f64>) -> Result<Vec<DampedMode>> {
    let n = k.nrows();
    let a = Mat::from_fn(2 * n, 2 * n, |i, j| match (i < n, j < n) {
        (true, false) => {
            if i == j - n {
                1.0
            } else {
                0.0
            }
        }
        (false, true) => -k[(i - n, j)],
        (false, false) => -c[(i - n, j - n)],
        _ => 0.0,
    });
    let b = Mat::from_fn(2 * n, 2 * n, |i, j| match (i < n, j < n) {
        (true, true) => {
            if i == j {
                1.0
            } else {
                0.0
            }
        }
        (false, false) => m[(i - n, j - n)],
        _ => 0.0,
    });
    let ge = a
        .generalized_eigen(&b)
        .map_err(|e| MbsError::Numerical(format!("QZ failed: {e:?}")))?;
    let (sa, sb) = (ge.S_a().column_vector(), ge.S_b().column_vector());
    let amax = (0..2 * n).map(|i| sa[i].norm()).fold(0.0, f64::max);
    let mut out = Vec::new();
    for i in 0..2 * n {
        let (al, be) = (sa[i], sb[i]);
        if be.norm() <= 1e-12 * al.norm().max(1e-300) || be.norm() == 0.0 {
            continue;
        }
        let s = al / be;
        if s.im < 0.0 || (s.norm() <= 1e-12 * amax.max(1.0)) {
            continue;
        }
        let mag = s.norm();
        out.push(DampedMode {
            frequency_hz: mag / (2.0 * std::f64::consts::PI),
            damping_ratio: -s.re / mag,
            eigenvalue: s,
        });
    }
    out.sort_by(|a, b| a.frequency_hz.total_cmp(&b.frequency_hz));
    Ok(out)
}
