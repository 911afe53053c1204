//! Static equilibrium: Newton's method with a backtracking line search on the constrained
//! equilibrium Q(x, ξ) − Gᵀλ = 0, g(x) = 0, with the flexible bodies' elastic coordinates
//! condensed exactly in every Newton solve (`solve.rs`). Loads enter with their static values
//! (constants; harmonic and swept signals are dynamic). The result reports the residual norm
//! and the iterations; a singular tangent names the unrestrained free motion.

use faer::Mat;

use super::solve::{Coupling, FlexBlock, fold_w_rows, solve_hybrid};
use super::system::{EvalMode, State, System};
use super::{MbsError, Result};

/// Newton settings.
#[derive(Clone, Debug)]
pub struct StaticOptions {
    /// Absolute tolerance on the residual norm (N, N·m), and on the constraint violation
    /// (m, rad) scaled by 1e-2.
    pub tolerance: f64,
    /// Maximum Newton iterations.
    pub max_iterations: usize,
}

impl Default for StaticOptions {
    fn default() -> Self {
        Self {
            tolerance: 1e-10,
            max_iterations: 60,
        }
    }
}

/// A static equilibrium.
#[derive(Clone, Debug)]
pub struct StaticResult {
    /// The equilibrium state (at rest).
    pub state: State,
    /// Lagrange multipliers of the independent constraint equations (N or N·m).
    pub lambda: Vec<f64>,
    /// Newton iterations taken.
    pub iterations: usize,
    /// Residual norm of the generalised forces at the end (N, N·m).
    pub residual: f64,
    /// Largest constraint violation at the end (m, rad).
    pub constraint_violation: f64,
}

/// Residual (force part, constraint part) at a state.
fn residual(
    sys: &System,
    st: &State,
    lambda: &[f64],
    tangent: bool,
) -> (Vec<f64>, Vec<f64>, Vec<f64>, Option<Mat<f64>>) {
    let ev = sys.evaluate(
        st,
        Some(lambda),
        EvalMode {
            tangent,
            statics: true,
            geometric: true,
        },
    );
    let rx: Vec<f64> = ev.q.iter().map(|v| -v).collect();
    // Modal residual: Λξ + Φᵀ R_w.
    let mut rxi = vec![0.0; sys.n_xi];
    for f in &sys.flex {
        for (j, l) in f.data.lambda.iter().enumerate() {
            rxi[f.xi_off + j] = l * st.xi[f.xi_off + j];
        }
        let nw = 6 * f.data.n_interfaces();
        for j in 0..f.data.n_modes() {
            let mut s = 0.0;
            for i in 0..nw {
                s += f.data.phi[(i, j)] * rx[f.w_off + i];
            }
            rxi[f.xi_off + j] += s;
        }
    }
    let g = sys.constraint_values(st);
    (rx, rxi, g, ev.k)
}

fn force_norm(sys: &System, rx: &[f64], rxi: &[f64]) -> f64 {
    let mut s = 0.0;
    for (i, v) in rx.iter().enumerate() {
        if !is_w_row(sys, i) {
            s += v * v;
        }
    }
    (s + rxi.iter().map(|v| v * v).sum::<f64>()).sqrt()
}

pub(crate) fn is_w_row(sys: &System, i: usize) -> bool {
    sys.flex
        .iter()
        .any(|f| i >= f.w_off && i < f.w_off + 6 * f.data.n_interfaces())
}

/// Finds the static equilibrium from the initial placement.
pub fn solve_statics(sys: &System, opts: &StaticOptions) -> Result<StaticResult> {
    solve_statics_from(sys, sys.initial_state(), opts)
}

/// Finds the static equilibrium starting from `start` (velocities are set to zero).
pub fn solve_statics_from(
    sys: &System,
    mut st: State,
    opts: &StaticOptions,
) -> Result<StaticResult> {
    for v in st.v.iter_mut().chain(st.w.iter_mut()) {
        *v = nalgebra::Vector3::zeros();
    }
    st.xi_dot.iter_mut().for_each(|v| *v = 0.0);
    if !(opts.tolerance.is_finite() && opts.tolerance > 0.0) {
        return Err(MbsError::InvalidInput(format!(
            "statics.tolerance must be a positive number (N, N·m), got {}",
            opts.tolerance
        )));
    }
    let (nx, m) = (sys.n_x, sys.n_constraints());
    let mut lambda = vec![0.0; m];
    let mut it = 0;
    let mut estimated = false;
    loop {
        let (rx, rxi, g, k) = residual(sys, &st, &lambda, true);
        let fnorm = force_norm(sys, &rx, &rxi);
        let gmax = g.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        // A NaN or infinite residual (non-finite placement, gravity or load, or a load so large
        // that the forces overflow) can only get worse under Newton: name it.
        if !(fnorm.is_finite() && gmax.is_finite()) {
            return Err(non_finite(sys, &rx, it));
        }
        let k = k.expect("tangent requested");
        let scale = (0..nx).map(|i| k[(i, i)].abs()).fold(1e-300, f64::max);
        // Hybrid system on y = [x; λ].
        let ny = nx + m;
        let gm = sys.constraint_jacobian(&st);
        let a = Mat::from_fn(ny, ny, |i, j| {
            if i < nx && j < nx {
                k[(i, j)]
            } else if i < nx && j >= nx {
                gm[(j - nx, i)]
            } else if i >= nx && j < nx {
                gm[(i - nx, j)]
            } else {
                0.0
            }
        });
        let mut by: Vec<f64> = rx.iter().map(|v| -v).chain(g.iter().map(|v| -v)).collect();
        let mut bxi: Vec<f64> = vec![0.0; sys.n_xi];
        let mut blocks = Vec::new();
        for f in &sys.flex {
            for (j, l) in f.data.lambda.iter().enumerate() {
                bxi[f.xi_off + j] = -l * st.xi[f.xi_off + j];
            }
            fold_w_rows(&mut by, &mut bxi, &f.data.phi, f.w_off, f.xi_off);
            blocks.push(FlexBlock {
                phi: &f.data.phi,
                d: f.data.lambda.clone(),
                couple: Coupling::Rows((f.w_off..f.w_off + 6 * f.data.n_interfaces()).collect()),
                xi_off: f.xi_off,
                frame: None,
            });
        }
        let Some((dy, dxi)) = solve_hybrid(&a, &blocks, &by, &bxi, None) else {
            // With λ = 0 the tangent lacks the geometric stiffness of the constraint forces,
            // which is all that restrains e.g. a pendulum hanging under gravity. Before naming
            // a free motion, estimate the multipliers once from the forces (least squares of
            // Gᵀλ = Q on the body rows) and try again with that tangent — the one the
            // linearisation uses at the equilibrium.
            if !estimated && m > 0 {
                estimated = true;
                if let Some(l0) = multiplier_estimate(sys, &rx, &gm) {
                    lambda = l0;
                    continue;
                }
            }
            return Err(diagnose_singular(sys, &st, &k, &gm));
        };
        // Converged (checked after the solve, so that a singular tangent is reported even at
        // a state that happens to be in equilibrium).
        if fnorm <= opts.tolerance && gmax <= 1e-2 * opts.tolerance {
            return Ok(StaticResult {
                state: st,
                lambda,
                iterations: it,
                residual: fnorm,
                constraint_violation: gmax,
            });
        }
        if it >= opts.max_iterations {
            return Err(MbsError::NoConvergence {
                analysis: "statics".into(),
                iterations: it,
                residual: fnorm,
                tolerance: opts.tolerance,
                hint: format!(
                    "; constraint violation {gmax:e}; check loads, stiffnesses and the initial placement"
                ),
            });
        }
        // Line search on φ = |R|² + (scale·g)².
        let merit = |f: f64, g: &[f64]| f * f + g.iter().map(|v| (scale * v).powi(2)).sum::<f64>();
        let phi0 = merit(fnorm, &g);
        let mut alpha = 1.0;
        let mut best: Option<(f64, State, Vec<f64>)> = None;
        for _ in 0..12 {
            let mut trial = st.clone();
            sys.apply_increment(&mut trial, &dy[..nx], &dxi, alpha);
            let lam: Vec<f64> = (0..m).map(|r| lambda[r] + alpha * dy[nx + r]).collect();
            let (rx2, rxi2, g2, _) = residual(sys, &trial, &lam, false);
            let phi = merit(force_norm(sys, &rx2, &rxi2), &g2);
            if phi.is_finite() && best.as_ref().is_none_or(|b| phi < b.0) {
                best = Some((phi, trial, lam));
            }
            if phi.is_finite() && phi <= (1.0 - 1e-4 * alpha) * phi0 {
                break;
            }
            alpha *= 0.5;
        }
        let Some((_, s2, l2)) = best else {
            return Err(MbsError::Numerical(format!(
                "statics: every trial state of the line search at iteration {it} has a non-finite residual (from a residual norm {fnorm:e}): loads or stiffnesses too large for f64?"
            )));
        };
        st = s2;
        lambda = l2;
        it += 1;
    }
}

/// Least-squares multipliers λ of Gᵀλ = Q on the rows that are not interface coordinates
/// (those are balanced by the elastic modes, not by constraints), from the force residual
/// `rx` = −(Q − Gᵀλ) at λ = 0: λ = (G_r G_rᵀ)⁺ G_r Q_r, the pseudo-inverse cut at 1e-12 of the
/// largest eigenvalue. `None` if G_r is zero.
fn multiplier_estimate(sys: &System, rx: &[f64], gm: &Mat<f64>) -> Option<Vec<f64>> {
    let rows: Vec<usize> = (0..sys.n_x).filter(|&i| !is_w_row(sys, i)).collect();
    let m = gm.nrows();
    let gr = Mat::from_fn(m, rows.len(), |i, j| gm[(i, rows[j])]);
    let q = Mat::from_fn(rows.len(), 1, |i, _| -rx[rows[i]]);
    let a = &gr * gr.transpose();
    let b = &gr * &q;
    let evd = a.self_adjoint_eigen(faer::Side::Lower).ok()?;
    let (s, u) = (evd.S().column_vector(), evd.U());
    let smax = (0..m).map(|i| s[i]).fold(0.0, f64::max);
    if !(smax > 0.0) {
        return None;
    }
    let mut lam = vec![0.0; m];
    for k in 0..m {
        if s[k] > 1e-12 * smax {
            let c: f64 = (0..m).map(|i| u[(i, k)] * b[(i, 0)]).sum::<f64>() / s[k];
            for (i, l) in lam.iter_mut().enumerate() {
                *l += c * u[(i, k)];
            }
        }
    }
    lam.iter().all(|v| v.is_finite()).then_some(lam)
}

/// The error for a non-finite residual, naming the first coordinate where it is not finite.
fn non_finite(sys: &System, rx: &[f64], it: usize) -> MbsError {
    let at = rx
        .iter()
        .position(|v| !v.is_finite())
        .map(|i| format!(" (first at {})", sys.describe_coordinate(i)))
        .unwrap_or_else(|| " (its norm overflows f64)".into());
    MbsError::Numerical(format!(
        "statics: the residual is not finite at iteration {it}{at}; check gravity, placements and load values"
    ))
}

/// Names the free motion along which the reduced tangent is singular.
fn diagnose_singular(sys: &System, _st: &State, k: &Mat<f64>, gm: &Mat<f64>) -> MbsError {
    let nx = sys.n_x;
    let mut kk = k.clone();
    // Flexible interfaces: add the static interface stiffness (Φ Λ⁻¹ Φᵀ)⁻¹ so that only
    // rigid free motions remain.
    for f in &sys.flex {
        let h = super::solve::receptance(&f.data.phi, &f.data.lambda);
        let nw = h.nrows();
        if let Some(kw) = super::dense::solve(h, Mat::identity(nw, nw)) {
            for i in 0..nw {
                for j in 0..nw {
                    kk[(f.w_off + i, f.w_off + j)] += kw[(i, j)];
                }
            }
        }
    }
    let nsp = match super::dense::null_space(gm.as_ref()) {
        Ok(n) => n,
        Err(e) => return MbsError::Numerical(e),
    };
    let kr = nsp.transpose() * &kk * &nsp;
    let ks = Mat::from_fn(kr.nrows(), kr.ncols(), |i, j| {
        0.5 * (kr[(i, j)] + kr[(j, i)])
    });
    let Ok(evd) = ks.self_adjoint_eigen(faer::Side::Lower) else {
        return MbsError::Numerical("eigen-decomposition of the reduced tangent failed".into());
    };
    let s = evd.S().column_vector();
    let smax = (0..s.nrows()).map(|i| s[i].abs()).fold(0.0, f64::max);
    let mut motions = Vec::new();
    for i in 0..s.nrows() {
        if s[i].abs() <= 1e-9 * smax.max(1e-300) {
            let u = evd.U().col(i);
            let v = &nsp * u;
            let vmax = (0..nx).map(|r| v[r].abs()).fold(0.0, f64::max);
            let mut parts: Vec<(f64, usize)> = (0..nx)
                .filter(|&r| v[r].abs() > 0.3 * vmax)
                .map(|r| (v[r].abs(), r))
                .collect();
            parts.sort_by(|a, b| b.0.total_cmp(&a.0));
            let mut desc = sys.describe_coordinate(parts[0].1);
            if parts.len() > 1 {
                let others: Vec<String> = parts[1..]
                    .iter()
                    .take(3)
                    .map(|p| sys.describe_coordinate(p.1))
                    .collect();
                desc = format!("{desc} (together with {})", others.join(", "));
            }
            motions.push(desc);
        }
    }
    if motions.is_empty() {
        return MbsError::Numerical(
            "the static Newton system is singular, but no unrestrained motion was found (redundant or conflicting constraints?)".into(),
        );
    }
    MbsError::Unrestrained {
        motion: motions.join("; "),
    }
}
