//! Modal analysis of the assembled, linearised system on its independent coordinates.
//!
//! Undamped modes: K z = ω² M z after a static (Guyan) condensation of the massless
//! directions of M (coupling dummies, a handle without inertia — exact for the undamped
//! problem, since those directions carry no inertia), by Cholesky reduction to a symmetric
//! eigenproblem. Damped modes: the roots s of det(s²M + sC + K) = 0 as the eigenvalues of a
//! standard first-order system on the massive directions (unit mass) and the damped massless
//! ones, the undamped massless directions condensed statically (`damped_modes`), giving
//! f = |s|/2π and ζ = −Re s/|s| (an overdamped pair gives two real roots, each reported with
//! f = |s|/2π and ζ = 1 for s < 0); done when the first-order system has at most 800 states
//! (the solve is O(n³)).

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
        Some(damped_modes(&dm.k, &dm.c, &dm.m, &t1, &t0)?)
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

/// Eigenvalues s of (s²M + sC + K) q = 0, one per complex pair (Im s > 0) and every real
/// one, zero roots (rigid motions) dropped.
///
/// The pencil is brought to a standard eigenproblem instead of a QZ of
/// [[I, 0], [0, M]] z' = [[0, I], [−K, −C]] z: in the basis [T1 T0] (T1: the massive
/// directions of M scaled to unit mass, T0: the massless ones) the massless directions split
/// into those without damping, which are algebraic (condensed statically: exact, as they carry
/// neither inertia nor damping), and those with damping, which are first order
/// (C_DD q̇_D = −…, C_DD invertible). What remains is A z = s z with z = [q1; v1; q_D], of
/// order 2·n1 + n_D, balanced (diagonal similarity) before the Hessenberg–Schur solve. A QZ of
/// the unbalanced pencil (stiffness ~1e8 against unit masses) was both slow and fragile (faer's
/// generalised eigen failed for a 2 × 2 pencil); the standard problem is O(n³) with a small
/// constant. Only if the damping couples an undamped massless direction (a non-symmetric C)
/// does the code fall back to the QZ of the first-order pencil.
fn damped_modes(
    k: &Mat<f64>,
    c: &Mat<f64>,
    m: &Mat<f64>,
    t1: &Mat<f64>,
    t0: &Mat<f64>,
) -> Result<Vec<DampedMode>> {
    let n1 = t1.ncols();
    let n0 = t0.ncols();
    if n1 + n0 == 0 {
        return Ok(Vec::new());
    }
    let t = Mat::from_fn(n1 + n0, n1 + n0, |i, j| {
        if j < n1 { t1[(i, j)] } else { t0[(i, j - n1)] }
    });
    let kt = t.transpose() * k * &t;
    let ct = t.transpose() * c * &t;
    let cnorm = frob(&ct);
    let knorm = frob(&kt);
    // Massless directions: split by the damping they carry.
    let (damped_dirs, undamped_dirs) = if n0 > 0 {
        let c00 = Mat::from_fn(n0, n0, |i, j| {
            0.5 * (ct[(n1 + i, n1 + j)] + ct[(n1 + j, n1 + i)])
        });
        let e = c00.self_adjoint_eigen(Side::Lower).map_err(|e| {
            MbsError::Numerical(format!("damping eigen-decomposition failed: {e:?}"))
        })?;
        let s = e.S().column_vector();
        let tol = 1e-12 * cnorm.max(1e-300);
        let (mut d, mut u) = (Vec::new(), Vec::new());
        for i in 0..n0 {
            let col: Vec<f64> = (0..n0).map(|r| e.U()[(r, i)]).collect();
            if s[i].abs() > tol {
                d.push(col)
            } else {
                u.push(col)
            }
        }
        (d, u)
    } else {
        (Vec::new(), Vec::new())
    };
    let (nd, nu) = (damped_dirs.len(), undamped_dirs.len());
    // Basis of the reduced coordinates r = [q1; q_D] and of q_U inside [q1; q0].
    let n = n1 + n0;
    let r_basis = Mat::from_fn(n, n1 + nd, |i, j| {
        if j < n1 {
            if i == j { 1.0 } else { 0.0 }
        } else if i >= n1 {
            damped_dirs[j - n1][i - n1]
        } else {
            0.0
        }
    });
    let u_basis = Mat::from_fn(n, nu, |i, j| {
        if i >= n1 {
            undamped_dirs[j][i - n1]
        } else {
            0.0
        }
    });
    let krr = r_basis.transpose() * &kt * &r_basis;
    let crr = r_basis.transpose() * &ct * &r_basis;
    let (kr, cr) = if nu > 0 {
        let cu_rows = u_basis.transpose() * &ct;
        let cu_cols = &ct * &u_basis;
        if frob(&cu_rows).max(frob(&cu_cols)) > 1e-12 * cnorm.max(1e-300) {
            return damped_modes_qz(k, c, m);
        }
        let kuu = u_basis.transpose() * &kt * &u_basis;
        let kur = u_basis.transpose() * &kt * &r_basis;
        let kru = r_basis.transpose() * &kt * &u_basis;
        let Some(x) = super::dense::solve(kuu, kur) else {
            return Err(MbsError::Numerical(
                "a massless direction has neither stiffness nor damping (unrestrained massless body)".into(),
            ));
        };
        (&krr - &kru * &x, crr)
    } else {
        (krr, crr)
    };
    // First-order form z = [q1; v1; q_D], s z = A z.
    let na = 2 * n1 + nd;
    let mut a = Mat::<f64>::zeros(na, na);
    for i in 0..n1 {
        a[(i, n1 + i)] = 1.0;
    }
    // Rows of q_D: C_DD ṡq_D = −(K_D1 q1 + K_DD q_D + C_D1 v1)  ⇒  s q_D = −X [q1; v1; q_D].
    let x = if nd > 0 {
        let cdd = Mat::from_fn(nd, nd, |i, j| cr[(n1 + i, n1 + j)]);
        let rhs = Mat::from_fn(nd, na, |i, j| {
            if j < n1 {
                kr[(n1 + i, j)]
            } else if j < 2 * n1 {
                cr[(n1 + i, j - n1)]
            } else {
                kr[(n1 + i, n1 + (j - 2 * n1))]
            }
        });
        super::dense::solve(cdd, rhs).ok_or_else(|| {
            MbsError::Numerical("the damping of the massless directions is singular".into())
        })?
    } else {
        Mat::zeros(0, na)
    };
    for i in 0..n1 {
        for j in 0..na {
            // s v1 = −K11 q1 − K1D q_D − C11 v1 − C1D (s q_D).
            let direct = if j < n1 {
                -kr[(i, j)]
            } else if j < 2 * n1 {
                -cr[(i, j - n1)]
            } else {
                -kr[(i, n1 + (j - 2 * n1))]
            };
            let mut via_d = 0.0;
            for d in 0..nd {
                via_d += cr[(i, n1 + d)] * x[(d, j)];
            }
            a[(n1 + i, j)] = direct + via_d;
        }
    }
    for d in 0..nd {
        for j in 0..na {
            a[(2 * n1 + d, j)] = -x[(d, j)];
        }
    }
    balance(&mut a);
    let ev = a.eigenvalues().map_err(|e| {
        MbsError::Numerical(format!(
            "eigenvalues of the first-order system failed: {e:?}"
        ))
    })?;
    // Scale of the spectrum (the largest undamped ω, or the damping's rate): zero roots
    // (rigid motions) come out at rounding level of it — a double root at 0 is split by
    // about √ε times the scale —, so roots below 1e-7 of it are taken as zero.
    let scale = knorm.sqrt().max(cnorm);
    Ok(collect(ev.into_iter(), 1e-7 * scale))
}

fn frob(a: &Mat<f64>) -> f64 {
    let mut s = 0.0;
    for j in 0..a.ncols() {
        for i in 0..a.nrows() {
            s += a[(i, j)] * a[(i, j)];
        }
    }
    s.sqrt()
}

/// Keeps one root of each complex pair (Im s ≥ 0) and the real ones above `zero` in modulus,
/// sorted by |s|.
fn collect(roots: impl Iterator<Item = c64>, zero: f64) -> Vec<DampedMode> {
    let mut out: Vec<DampedMode> = roots
        .filter(|s| s.im >= 0.0 && s.norm() > zero)
        .map(|s| {
            let mag = s.norm();
            DampedMode {
                frequency_hz: mag / (2.0 * std::f64::consts::PI),
                damping_ratio: -s.re / mag,
                eigenvalue: s,
            }
        })
        .collect();
    out.sort_by(|a, b| a.frequency_hz.total_cmp(&b.frequency_hz));
    out
}

/// Diagonal similarity balancing (Parlett–Reinsch, powers of two: exact in floating point),
/// so that rows and columns of A have comparable norms before the eigenvalue solve.
fn balance(a: &mut Mat<f64>) {
    let n = a.nrows();
    for _ in 0..100 {
        let mut done = true;
        for i in 0..n {
            let (mut r, mut c) = (0.0, 0.0);
            for j in 0..n {
                if j != i {
                    r += a[(i, j)].abs();
                    c += a[(j, i)].abs();
                }
            }
            if r == 0.0 || c == 0.0 || !r.is_finite() || !c.is_finite() {
                continue;
            }
            let mut f = 1.0;
            let s = r + c;
            let (mut rr, mut cc) = (r, c);
            while cc < rr / 2.0 {
                cc *= 2.0;
                rr /= 2.0;
                f *= 2.0;
            }
            while cc >= rr * 2.0 {
                cc /= 2.0;
                rr *= 2.0;
                f /= 2.0;
            }
            if (rr + cc) < 0.95 * s {
                done = false;
                for j in 0..n {
                    a[(i, j)] /= f;
                    a[(j, i)] *= f;
                }
            }
        }
        if done {
            break;
        }
    }
}

/// The QZ of the first-order pencil, for damping that couples undamped massless directions.
fn damped_modes_qz(k: &Mat<f64>, c: &Mat<f64>, m: &Mat<f64>) -> Result<Vec<DampedMode>> {
    let n = k.nrows();
    let a = Mat::from_fn(2 * n, 2 * n, |i, j| match (i < n, j < n) {
        (true, false) if i == j - n => 1.0,
        (false, true) => -k[(i - n, j)],
        (false, false) => -c[(i - n, j - n)],
        _ => 0.0,
    });
    let b = Mat::from_fn(2 * n, 2 * n, |i, j| match (i < n, j < n) {
        (true, true) if i == j => 1.0,
        (false, false) => m[(i - n, j - n)],
        _ => 0.0,
    });
    let ge = a
        .generalized_eigen(&b)
        .map_err(|e| MbsError::Numerical(format!("QZ failed: {e:?}")))?;
    let (sa, sb) = (ge.S_a().column_vector(), ge.S_b().column_vector());
    let amax = (0..2 * n).map(|i| sa[i].norm()).fold(0.0, f64::max);
    let roots: Vec<c64> = (0..2 * n)
        .filter(|&i| !(sb[i].norm() <= 1e-12 * sa[i].norm().max(1e-300) || sb[i].norm() == 0.0))
        .map(|i| sa[i] / sb[i])
        .collect();
    Ok(collect(roots.into_iter(), 1e-12 * amax.max(1.0)))
}
