//! Time integration: the generalised-α method of Chung & Hulbert (1993) in the Lie-group form
//! of Brüls, Cardona & Arnold (2012, "Lie group generalized-α time integration of constrained
//! flexible multibody systems", Mech. Mach. Theory 48) on R³ × SO(3) per body, index 3 with
//! Lagrange multipliers, fixed step, Newton iterations at every step.
//!
//! With velocities V (world translation, body angular velocity, modal rates) and the
//! algorithmic accelerations a:
//!   Δq = h V_n + h²(½ − β) a_n + h²β a_{n+1},  q_{n+1} = q_n ∘ exp(Δq)  (R ← R exp([Δθ]×)),
//!   V_{n+1} = V_n + h(1 − γ) a_n + hγ a_{n+1},
//!   (1 − α_m) a_{n+1} + α_m a_n = (1 − α_f) V̇_{n+1} + α_f V̇_n,
//! and at t_{n+1}: M V̇ + h(q, V) − Q(q, V, t) + Gᵀλ = 0, g(q) = 0 (positions exactly: no
//! drift), h the velocity terms (Ω×JΩ of a rigid body).
//! Parameters from the spectral radius ρ∞: α_m = (2ρ∞ − 1)/(ρ∞ + 1), α_f = ρ∞/(ρ∞ + 1),
//! γ = ½ + α_f − α_m, β = ¼(γ + ½)². Newton corrects Δq by δ with the iteration matrix
//! [[β'M + γ'C_t + K_t, Gᵀ], [G, 0]], β' = (1 − α_m)/(βh²(1 − α_f)), γ' = γ/(βh) (tangent
//! operator of exp taken as the identity, which changes only the convergence rate); the
//! flexible bodies' modal block β' + γ'·2ζω + λ is diagonal and condensed exactly
//! (`solve.rs`). Massless bodies are algebraic unknowns: their rows of M are zero and the
//! iteration matrix stays regular through their stiffness.
//!
//! Flexible bodies follow the floating frame of reference with a mean-axis frame at the centre
//! of mass (see [`super::bodies::FlexBody`]), by default with the full floating-frame inertia
//! ([`super::ffr`]: M(ξ) and the quadratic velocity vector from the invariants I1–I9): the
//! frame–elastic mass coupling enters the iteration matrix as frame rows/columns of the
//! condensed modal block (`FrameCoupling` in `solve.rs`), so the modal block stays diagonal
//! and the condensation exact. A structural loss factor has no causal time-domain form and is
//! not applied here (use modal damping ratios for transients).

use std::time::Instant;

use faer::Mat;
use nalgebra::{SMatrix, Vector3};

use super::ffr::{FfrInertia, FfrTangent};
use super::joints::Axis;
use super::solve::{Coupling, FlexBlock, FrameCoupling, fold_w_rows, solve_hybrid};
use super::system::{EvalMode, MarkerId, State, System};
use super::{MbsError, Result};

/// How the inertia of flexible bodies enters a transient.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum FlexInertia {
    /// The full floating-frame inertia from the body's invariants ([`super::ffr`]):
    /// deformation-dependent inertia, centrifugal and Coriolis coupling. A body without
    /// invariants falls back to `Partial` (noted in [`Transient::notes`]).
    #[default]
    Full,
    /// Partial coupling: the frame carries the rigid inertia of the undeformed body, the
    /// modes their unit modal mass, and nothing couples them (exact for small deformation
    /// and slow rotation; about 3 n² fewer operations per evaluation for n modes).
    Partial,
}

/// Integrator settings.
#[derive(Clone, Debug)]
pub struct IntegratorOptions {
    /// End time, s.
    pub duration_s: f64,
    /// Fixed step, s.
    pub step_s: f64,
    /// Spectral radius at infinite frequency ρ∞ ∈ [0, 1] (1: no numerical dissipation).
    pub rho_inf: f64,
    /// Absolute Newton tolerance on the residual (N, N·m).
    pub tolerance: f64,
    /// Maximum Newton iterations per step.
    pub max_iterations: usize,
    /// Record every n-th step.
    pub output_every: usize,
    /// Inertia of the flexible bodies (default full floating-frame coupling).
    pub flexible_inertia: FlexInertia,
}

impl Default for IntegratorOptions {
    fn default() -> Self {
        Self {
            duration_s: 1.0,
            step_s: 1e-3,
            rho_inf: 0.9,
            tolerance: 1e-9,
            max_iterations: 30,
            output_every: 1,
            flexible_inertia: FlexInertia::Full,
        }
    }
}

/// What a transient output column records.
#[derive(Clone, Debug, PartialEq)]
pub enum OutputKind {
    /// A joint coordinate (m or rad).
    Joint {
        /// Joint index.
        joint: usize,
        /// Axis.
        axis: Axis,
    },
    /// Marker origin position along a world direction, m.
    Position(MarkerId, Vector3<f64>),
    /// Marker displacement from its initial position along a world direction, m.
    Displacement(MarkerId, Vector3<f64>),
    /// Marker velocity along a world direction, m/s.
    Velocity(MarkerId, Vector3<f64>),
    /// Marker acceleration along a world direction, m/s².
    Acceleration(MarkerId, Vector3<f64>),
    /// Marker angular velocity about a world direction, rad/s.
    AngularVelocity(MarkerId, Vector3<f64>),
    /// Elastic deformation (translation) of a flexible body's interface marker along a
    /// direction in the body axes, m: the interface displacement relative to the floating
    /// frame, Φ_t ξ (0 for other markers).
    Deformation(MarkerId, Vector3<f64>),
    /// Value of a point load (signal × |direction|), N or N·m.
    Load(usize),
    /// Normal force of a contact, N.
    Contact(usize),
    /// Kinetic + potential energy, J.
    Energy,
}

/// A named output column.
#[derive(Clone, Debug, PartialEq)]
pub struct TransientOutput {
    /// Column name.
    pub name: String,
    /// What it records.
    pub kind: OutputKind,
}

/// A computed transient.
#[derive(Clone, Debug)]
pub struct Transient {
    /// Times, s.
    pub t: Vec<f64>,
    /// Column names.
    pub names: Vec<String>,
    /// Columns, one per name.
    pub columns: Vec<Vec<f64>>,
    /// Steps taken.
    pub steps: usize,
    /// Newton iterations over all steps.
    pub newton_iterations: usize,
    /// Largest constraint violation after any step (m, rad).
    pub max_constraint_violation: f64,
    /// Wall time of the integration, s.
    pub wall_s: f64,
    /// Final state.
    pub final_state: State,
    /// Notes, e.g. flexible bodies that fell back to the partial inertia coupling.
    pub notes: Vec<String>,
}

impl Transient {
    /// A column by name.
    pub fn column(&self, name: &str) -> Option<&[f64]> {
        self.names
            .iter()
            .position(|n| n == name)
            .map(|i| self.columns[i].as_slice())
    }
}

struct Coeffs {
    am: f64,
    af: f64,
    gamma: f64,
    beta: f64,
}

impl Coeffs {
    fn new(rho: f64) -> Self {
        let am = (2.0 * rho - 1.0) / (rho + 1.0);
        let af = rho / (rho + 1.0);
        let gamma = 0.5 + af - am;
        let beta = 0.25 * (gamma + 0.5).powi(2);
        Self {
            am,
            af,
            gamma,
            beta,
        }
    }
}

/// The velocity vector V on x (w rows zero) and ξ̇.
fn velocities(sys: &System, st: &State) -> Vec<f64> {
    let mut v = vec![0.0; sys.n_x];
    for (b, off) in sys.body_off.iter().enumerate() {
        if let Some(o) = *off {
            for i in 0..3 {
                v[o + i] = st.v[b][i];
                v[o + 3 + i] = st.w[b][i];
            }
        }
    }
    v
}

fn set_velocities(sys: &System, st: &mut State, v: &[f64]) {
    for (b, off) in sys.body_off.iter().enumerate() {
        if let Some(o) = *off {
            st.v[b] = Vector3::new(v[o], v[o + 1], v[o + 2]);
            st.w[b] = Vector3::new(v[o + 3], v[o + 4], v[o + 5]);
        }
    }
}

/// Dynamic residuals r_x = M V̇ + h − Q_total, r_ξ = own + Φᵀ r_w with
/// own = ξ̈ + Cξ̇ + Λξ (+ the floating-frame inertia terms of full-coupling bodies), and the
/// tangents.
struct Residual {
    rx: Vec<f64>,
    /// r_ξ without the interface forces Φᵀ r_w.
    rxi_own: Vec<f64>,
    /// r_ξ with them.
    rxi: Vec<f64>,
    k: Mat<f64>,
    c: Mat<f64>,
    /// Mass corrections (frame offset, M_ffr − M_rigid) of full-coupling bodies.
    dmass: Vec<(usize, SMatrix<f64, 6, 6>)>,
    /// Per flexible slot: the floating-frame tangent pieces of a full-coupling body.
    ffr: Vec<Option<FfrTangent>>,
}

/// The full floating-frame inertia of each flexible slot (`None`: partial coupling).
type FfrSet<'a> = [Option<&'a FfrInertia>];

#[allow(clippy::too_many_arguments)]
fn dyn_residual(
    sys: &System,
    st: &State,
    vdot: &[f64],
    xidd: &[f64],
    lambda: &[f64],
    m: &Mat<f64>,
    ffr: &FfrSet<'_>,
) -> Residual {
    let ev = sys.evaluate(
        st,
        Some(lambda),
        EvalMode {
            tangent: true,
            statics: false,
            geometric: false,
        },
    );
    let mut rx: Vec<f64> = ev.q.iter().map(|v| -v).collect();
    let mut c = ev.c.expect("tangent");
    for i in 0..sys.n_x {
        let mut s = 0.0;
        for j in 0..sys.n_x {
            s += m[(i, j)] * vdot[j];
        }
        rx[i] += s;
    }
    let full_body: Vec<bool> = (0..sys.bodies.len())
        .map(|b| {
            sys.flex
                .iter()
                .zip(ffr)
                .any(|(f, i)| f.body == b && i.is_some())
        })
        .collect();
    for (b, off) in sys.body_off.iter().enumerate() {
        if let Some(o) = *off
            && !full_body[b]
        {
            let (_, j) = sys.bodies[b].mass_inertia();
            let w = st.w[b];
            let g = w.cross(&(j * w));
            for i in 0..3 {
                rx[o + 3 + i] += g[i];
            }
            let dg = w.cross_matrix() * j - (j * w).cross_matrix();
            super::dense::add_block3(&mut c, o + 3, o + 3, &dg, 1.0);
        }
    }
    let mut rxi_own = vec![0.0; sys.n_xi];
    let mut dmass = Vec::new();
    let mut tangents = Vec::with_capacity(sys.flex.len());
    for (f, fi) in sys.flex.iter().zip(ffr) {
        let d = &f.data;
        let ne = d.n_modes();
        for j in 0..ne {
            let i = f.xi_off + j;
            rxi_own[i] = xidd[i]
                + 2.0 * d.zeta[j] * d.lambda[j].sqrt() * st.xi_dot[i]
                + d.lambda[j] * st.xi[i];
        }
        let Some(fi) = fi else {
            tangents.push(None);
            continue;
        };
        let b = f.body;
        let o = sys.body_off[b].expect("moving body");
        let xs = &st.xi[f.xi_off..f.xi_off + ne];
        let xds = &st.xi_dot[f.xi_off..f.xi_off + ne];
        let terms = fi.terms(xs, xds);
        let a = st.q[b].to_rotation_matrix().into_inner();
        let w = st.w[b];
        let rdd = Vector3::new(vdot[o], vdot[o + 1], vdot[o + 2]);
        let wd = Vector3::new(vdot[o + 3], vdot[o + 4], vdot[o + 5]);
        let fo = fi.forces(
            &terms,
            &a,
            &w,
            &rdd,
            &wd,
            &xidd[f.xi_off..f.xi_off + ne],
            &sys.gravity,
        );
        // rx already holds m R̈ − m g and J_c ω̇ (constant mass matrix and gravity at the
        // centre of mass); replace them by the floating-frame forces.
        let (mass, jc) = sys.bodies[b].mass_inertia();
        let fr = fo.f_r - mass * (rdd - sys.gravity);
        let ft = fo.f_theta - jc * wd;
        for i in 0..3 {
            rx[o + i] += fr[i];
            rx[o + 3 + i] += ft[i];
        }
        for j in 0..ne {
            rxi_own[f.xi_off + j] += fo.f_xi[j] - xidd[f.xi_off + j];
        }
        let tg = fi.tangent(&terms, &a, &w);
        let mut dm = tg.m_ff;
        for i in 0..3 {
            dm[(i, i)] -= mass;
            for j in 0..3 {
                dm[(3 + i, 3 + j)] -= jc[(i, j)];
            }
        }
        dmass.push((o, dm));
        for i in 0..6 {
            for j in 0..6 {
                c[(o + i, o + j)] += tg.c_ff[(i, j)];
            }
        }
        tangents.push(Some(tg));
    }
    let mut rxi = rxi_own.clone();
    for f in &sys.flex {
        let d = &f.data;
        for j in 0..d.n_modes() {
            let mut s = 0.0;
            for r in 0..6 * d.n_interfaces() {
                s += d.phi[(r, j)] * rx[f.w_off + r];
            }
            rxi[f.xi_off + j] += s;
        }
    }
    Residual {
        rx,
        rxi_own,
        rxi,
        k: ev.k.expect("tangent"),
        c,
        dmass,
        ffr: tangents,
    }
}

/// The flexible blocks of an iteration matrix a·M + b·C + K (a = β', b = γ' in a step;
/// a = 1, b = h γ, K scaled by h²β in the regularised start).
fn flex_blocks<'a>(
    sys: &'a System,
    r: &Residual,
    am: f64,
    bc: f64,
    kk: f64,
) -> Vec<FlexBlock<'a, f64>> {
    let mut blocks = Vec::with_capacity(sys.flex.len());
    for (f, tg) in sys.flex.iter().zip(&r.ffr) {
        let d = &f.data;
        let ne = d.n_modes();
        let mut diag: Vec<f64> = (0..ne)
            .map(|j| am + bc * 2.0 * d.zeta[j] * d.lambda[j].sqrt() + kk * d.lambda[j])
            .collect();
        let frame = tg.as_ref().map(|tg| {
            for (dj, kx) in diag.iter_mut().zip(&tg.k_xx) {
                *dj += kk * kx;
            }
            FrameCoupling {
                off: sys.body_off[f.body].expect("moving body"),
                l: Mat::from_fn(6, ne, |i, j| am * tg.m_fx[j][i] + bc * tg.c_fx[j][i]),
                r: Mat::from_fn(ne, 6, |j, i| am * tg.m_xf[j][i] + bc * tg.c_xf[j][i]),
            }
        });
        blocks.push(FlexBlock {
            phi: &d.phi,
            d: diag,
            couple: Coupling::Rows((f.w_off..f.w_off + 6 * d.n_interfaces()).collect()),
            xi_off: f.xi_off,
            frame,
        });
    }
    blocks
}

/// Adds a·(M_ffr − M_rigid) of the full-coupling bodies to an iteration matrix.
fn add_dmass(amat: &mut Mat<f64>, r: &Residual, a: f64) {
    for (o, dm) in &r.dmass {
        for i in 0..6 {
            for j in 0..6 {
                amat[(o + i, o + j)] += a * dm[(i, j)];
            }
        }
    }
}

/// The full floating-frame inertia per flexible slot for `mode`, and notes on the bodies
/// that fall back to the partial coupling.
fn ffr_set(sys: &System, mode: FlexInertia) -> (Vec<Option<&FfrInertia>>, Vec<String>) {
    let mut notes = Vec::new();
    let set = sys
        .flex
        .iter()
        .map(|f| match mode {
            FlexInertia::Partial => None,
            FlexInertia::Full => match f.data.ffr_inertia() {
                Ok(i) => Some(i),
                Err(e) => {
                    notes.push(format!(
                        "flexible body `{}`: partial inertia coupling ({e})",
                        sys.bodies[f.body].name
                    ));
                    None
                }
            },
        })
        .collect();
    (set, notes)
}

/// Integrates from `start` over `opts.duration_s`, recording `outputs`.
pub fn integrate(
    sys: &System,
    start: &State,
    opts: &IntegratorOptions,
    outputs: &[TransientOutput],
) -> Result<Transient> {
    if !(opts.step_s > 0.0 && opts.duration_s > 0.0 && opts.step_s <= opts.duration_s) {
        return Err(MbsError::InvalidInput(format!(
            "transient: need 0 < step_s <= duration_s, got step {} s, duration {} s",
            opts.step_s, opts.duration_s
        )));
    }
    if !(0.0..=1.0).contains(&opts.rho_inf) {
        return Err(MbsError::InvalidInput(format!(
            "transient: rho_inf must be in [0, 1], got {}",
            opts.rho_inf
        )));
    }
    let t0 = Instant::now();
    let co = Coeffs::new(opts.rho_inf);
    let mass = sys.mass_matrix();
    let (ffr, notes) = ffr_set(sys, opts.flexible_inertia);
    let mut st = start.clone();
    let initial = start.clone();
    // Consistent initial accelerations: [[M, Gᵀ], [G, 0]] [V̇; λ] = [Q − h; 0] (the
    // velocity-product term of the acceleration constraint is omitted: exact from rest).
    let (mut vdot, mut xidd, mut lambda) =
        initial_accelerations(sys, &st, &mass, opts.step_s, &co, &ffr)?;
    let mut a = vdot.clone();
    let mut axi = xidd.clone();
    let mut rec = Recorder::new(sys, outputs, &initial);
    rec.record(sys, &st, &vdot, &xidd);
    let mut newton_total = 0;
    let mut max_viol = 0.0f64;
    let nsteps = (opts.duration_s / opts.step_s - 1e-9).ceil() as usize;
    for k in 0..nsteps {
        let t1 = (k + 1) as f64 * opts.step_s;
        let o = step(
            sys,
            &st,
            &vdot,
            &xidd,
            &a,
            &axi,
            &lambda,
            &mass,
            &ffr,
            &co,
            t1,
            opts.step_s,
            opts,
        )?;
        newton_total += o.iterations;
        max_viol = max_viol.max(o.violation);
        (a, axi, vdot, xidd, lambda, st) = (o.a, o.axi, o.vdot, o.xidd, o.lambda, o.state);
        if (k + 1) % opts.output_every.max(1) == 0 || k + 1 == nsteps {
            rec.record(sys, &st, &vdot, &xidd);
        }
    }
    Ok(Transient {
        t: rec.t,
        names: outputs.iter().map(|o| o.name.clone()).collect(),
        columns: rec.cols,
        steps: nsteps,
        newton_iterations: newton_total,
        max_constraint_violation: max_viol,
        wall_s: t0.elapsed().as_secs_f64(),
        final_state: st,
        notes,
    })
}

/// The result of one step.
struct StepOut {
    state: State,
    vdot: Vec<f64>,
    xidd: Vec<f64>,
    a: Vec<f64>,
    axi: Vec<f64>,
    lambda: Vec<f64>,
    iterations: usize,
    violation: f64,
}

/// One generalised-α step of size `h` from `st` to `t1`.
#[allow(clippy::too_many_arguments)]
fn step(
    sys: &System,
    st: &State,
    vdot: &[f64],
    xidd: &[f64],
    a: &[f64],
    axi: &[f64],
    lambda: &[f64],
    mass: &Mat<f64>,
    ffr: &FfrSet<'_>,
    co: &Coeffs,
    t1: f64,
    h: f64,
    opts: &IntegratorOptions,
) -> Result<StepOut> {
    let (nx, nxi, m) = (sys.n_x, sys.n_xi, sys.n_constraints());
    let bp = (1.0 - co.am) / (co.beta * h * h * (1.0 - co.af));
    let gp = co.gamma / (co.beta * h);
    let v0 = velocities(sys, st);
    let xd0 = st.xi_dot.clone();
    // Predictor with V̇_{n+1} = V̇_n.
    let a_new: Vec<f64> = (0..nx)
        .map(|i| ((1.0 - co.af) * vdot[i] + co.af * vdot[i] - co.am * a[i]) / (1.0 - co.am))
        .collect();
    let axi_new: Vec<f64> = (0..nxi)
        .map(|i| ((1.0 - co.af) * xidd[i] + co.af * xidd[i] - co.am * axi[i]) / (1.0 - co.am))
        .collect();
    let dq: Vec<f64> = (0..nx)
        .map(|i| h * v0[i] + h * h * ((0.5 - co.beta) * a[i] + co.beta * a_new[i]))
        .collect();
    let dxi: Vec<f64> = (0..nxi)
        .map(|i| h * xd0[i] + h * h * ((0.5 - co.beta) * axi[i] + co.beta * axi_new[i]))
        .collect();
    let mut vd1 = vdot.to_vec();
    let mut xdd1 = xidd.to_vec();
    let mut next = st.clone();
    next.t = t1;
    sys.apply_increment(&mut next, &dq, &dxi, 1.0);
    let mut v1: Vec<f64> = (0..nx)
        .map(|i| v0[i] + h * ((1.0 - co.gamma) * a[i] + co.gamma * a_new[i]))
        .collect();
    set_velocities(sys, &mut next, &v1);
    for i in 0..nxi {
        next.xi_dot[i] = xd0[i] + h * ((1.0 - co.gamma) * axi[i] + co.gamma * axi_new[i]);
    }
    let mut lam = lambda.to_vec();
    let mut it = 0;
    let violation;
    loop {
        let r = dyn_residual(sys, &next, &vd1, &xdd1, &lam, mass, ffr);
        let g = sys.constraint_values(&next);
        let fnorm = {
            let mut s = 0.0;
            for (i, v) in r.rx.iter().enumerate() {
                if !super::statics::is_w_row(sys, i) {
                    s += v * v;
                }
            }
            (s + r.rxi.iter().map(|v| v * v).sum::<f64>()).sqrt()
        };
        let gmax = g.iter().fold(0.0f64, |x, v| x.max(v.abs()));
        if it > 0 && fnorm <= opts.tolerance && gmax <= 1e-12 {
            violation = gmax;
            break;
        }
        if it >= opts.max_iterations || !fnorm.is_finite() {
            return Err(MbsError::NoConvergence {
                analysis: format!("time step at t = {} s", fmt_time(t1)),
                iterations: it,
                residual: fnorm,
                tolerance: opts.tolerance,
                hint: format!("; constraint violation {gmax:e}; try a smaller step_s"),
            });
        }
        let gm = sys.constraint_jacobian(&next);
        let ny = nx + m;
        let mut amat = Mat::from_fn(ny, ny, |i, j| {
            if i < nx && j < nx {
                bp * mass[(i, j)] + gp * r.c[(i, j)] + r.k[(i, j)]
            } else if i < nx {
                gm[(j - nx, i)]
            } else if j < nx {
                gm[(i - nx, j)]
            } else {
                0.0
            }
        });
        add_dmass(&mut amat, &r, bp);
        let mut s_diag = 0.0f64;
        for i in 0..nx {
            s_diag = s_diag.max(amat[(i, i)].abs());
        }
        // Scale the constraint rows/columns by s for conditioning (λ unknown is λ/s).
        let sc = s_diag.max(1e-300);
        for i in nx..ny {
            for j in 0..nx {
                amat[(i, j)] *= sc;
                amat[(j, i)] *= sc;
            }
        }
        let mut by: Vec<f64> =
            r.rx.iter()
                .map(|v| -v)
                .chain(g.iter().map(|v| -sc * v))
                .collect();
        let mut bxi: Vec<f64> = r.rxi_own.iter().map(|v| -v).collect();
        for f in &sys.flex {
            fold_w_rows(&mut by, &mut bxi, &f.data.phi, f.w_off, f.xi_off);
        }
        let blocks = flex_blocks(sys, &r, bp, gp, 1.0);
        let (dy, ddxi) = solve_hybrid(&amat, &blocks, &by, &bxi, None).ok_or_else(|| {
            MbsError::Numerical(format!(
                "singular iteration matrix at t = {} s (unrestrained massless body?)",
                fmt_time(t1)
            ))
        })?;
        sys.apply_increment(&mut next, &dy[..nx], &ddxi, 1.0);
        for i in 0..nx {
            v1[i] += gp * dy[i];
            vd1[i] += bp * dy[i];
        }
        set_velocities(sys, &mut next, &v1);
        for i in 0..nxi {
            next.xi_dot[i] += gp * ddxi[i];
            xdd1[i] += bp * ddxi[i];
        }
        for k in 0..m {
            lam[k] += sc * dy[nx + k];
        }
        it += 1;
    }
    let a1: Vec<f64> = (0..nx)
        .map(|i| ((1.0 - co.af) * vd1[i] + co.af * vdot[i] - co.am * a[i]) / (1.0 - co.am))
        .collect();
    let axi1: Vec<f64> = (0..nxi)
        .map(|i| ((1.0 - co.af) * xdd1[i] + co.af * xidd[i] - co.am * axi[i]) / (1.0 - co.am))
        .collect();
    Ok(StepOut {
        state: next,
        vdot: vd1,
        xidd: xdd1,
        a: a1,
        axi: axi1,
        lambda: lam,
        iterations: it,
        violation,
    })
}

fn initial_accelerations(
    sys: &System,
    st: &State,
    mass: &Mat<f64>,
    h: f64,
    co: &Coeffs,
    ffr: &FfrSet<'_>,
) -> Result<(Vec<f64>, Vec<f64>, Vec<f64>)> {
    let (nx, nxi, m) = (sys.n_x, sys.n_xi, sys.n_constraints());
    let zero_x = vec![0.0; nx];
    let zero_xi = vec![0.0; nxi];
    let lam0 = vec![0.0; m];
    let r = dyn_residual(sys, st, &zero_x, &zero_xi, &lam0, mass, ffr);
    let gm = sys.constraint_jacobian(st);
    for attempt in 0..2 {
        // attempt 1 regularises massless directions with one step's stiffness.
        let (kr, cr) = if attempt == 0 {
            (0.0, 0.0)
        } else {
            (h * h * co.beta, h * co.gamma)
        };
        let ny = nx + m;
        let mut amat = Mat::from_fn(ny, ny, |i, j| {
            if i < nx && j < nx {
                mass[(i, j)] + kr * r.k[(i, j)] + cr * r.c[(i, j)]
            } else if i < nx {
                gm[(j - nx, i)]
            } else if j < nx {
                gm[(i - nx, j)]
            } else {
                0.0
            }
        });
        add_dmass(&mut amat, &r, 1.0);
        let mut by: Vec<f64> =
            r.rx.iter()
                .map(|v| -v)
                .chain(std::iter::repeat_n(0.0, m))
                .collect();
        let mut bxi: Vec<f64> = r.rxi_own.iter().map(|v| -v).collect();
        for f in &sys.flex {
            fold_w_rows(&mut by, &mut bxi, &f.data.phi, f.w_off, f.xi_off);
        }
        let blocks = flex_blocks(sys, &r, 1.0, cr, kr);
        if let Some((y, xi)) = solve_hybrid(&amat, &blocks, &by, &bxi, None) {
            return Ok((y[..nx].to_vec(), xi, y[nx..].to_vec()));
        }
    }
    Err(MbsError::Numerical(
        "cannot find consistent initial accelerations (unrestrained massless body?)".into(),
    ))
}

struct Recorder {
    t: Vec<f64>,
    cols: Vec<Vec<f64>>,
    outputs: Vec<TransientOutput>,
    p0: Vec<Vector3<f64>>,
}

impl Recorder {
    fn new(sys: &System, outputs: &[TransientOutput], init: &State) -> Self {
        let p0 = outputs
            .iter()
            .map(|o| match &o.kind {
                OutputKind::Displacement(m, _) => sys.marker_position(init, *m),
                _ => Vector3::zeros(),
            })
            .collect();
        Self {
            t: Vec::new(),
            cols: vec![Vec::new(); outputs.len()],
            outputs: outputs.to_vec(),
            p0,
        }
    }

    fn record(&mut self, sys: &System, st: &State, vdot: &[f64], xidd: &[f64]) {
        self.t.push(st.t);
        for (k, o) in self.outputs.iter().enumerate() {
            let v = match &o.kind {
                OutputKind::Joint { joint, axis } => sys.joint_coordinate(st, *joint, *axis),
                OutputKind::Position(m, d) => sys.marker_position(st, *m).dot(d),
                OutputKind::Displacement(m, d) => (sys.marker_position(st, *m) - self.p0[k]).dot(d),
                OutputKind::Velocity(m, d) => sys.marker_velocity(st, *m).fixed_rows::<3>(0).dot(d),
                OutputKind::AngularVelocity(m, d) => {
                    sys.marker_velocity(st, *m).fixed_rows::<3>(3).dot(d)
                }
                OutputKind::Acceleration(m, d) => {
                    marker_acceleration(sys, st, *m, vdot, xidd).dot(d)
                }
                OutputKind::Deformation(m, d) => {
                    let mk = &sys.markers[m.0];
                    match (sys.flex_slot(mk.body), mk.interface) {
                        (Some(slot), Some(k)) => sys.iface_deformation(slot, k, &st.xi).0.dot(d),
                        _ => 0.0,
                    }
                }
                OutputKind::Load(i) => match &sys.forces[*i] {
                    super::forces::ForceElement::Load(l) => {
                        l.signal.value(st.t) * l.direction.norm()
                    }
                    _ => 0.0,
                },
                OutputKind::Contact(i) => sys.contact_states(st)[*i].force,
                OutputKind::Energy => sys.kinetic_energy(st) + sys.potential_energy(st),
            };
            self.cols[k].push(v);
        }
    }
}

/// Marker acceleration a = J V̇ + ω×(ω×r) + 2ω×(R ẇ) (world), m/s².
fn marker_acceleration(
    sys: &System,
    st: &State,
    m: MarkerId,
    vdot: &[f64],
    xidd: &[f64],
) -> Vector3<f64> {
    let me = sys.marker_eval(st, m);
    let mut a = Vector3::zeros();
    for (k, (off, blk)) in me.blocks.iter().enumerate() {
        let mut seg = [0.0; 6];
        if k == 0 && me.body_off == Some(*off) {
            seg.copy_from_slice(&vdot[*off..*off + 6]);
        } else if let Some(slot) = sys.flex_slot(sys.markers[m.0].body) {
            let kk = sys.markers[m.0].interface.unwrap_or(0);
            let (t, r) = sys.iface_deformation(slot, kk, xidd);
            seg[..3].copy_from_slice(t.as_slice());
            seg[3..].copy_from_slice(r.as_slice());
        }
        for r in 0..3 {
            for c in 0..6 {
                a[r] += blk[(r, c)] * seg[c];
            }
        }
    }
    let b = sys.markers[m.0].body;
    let w = me.rot * st.w[b];
    let r = me.rot * me.arm;
    a += w.cross(&w.cross(&r));
    if let Some(slot) = sys.flex_slot(b) {
        let kk = sys.markers[m.0].interface.unwrap_or(0);
        if sys.markers[m.0].interface.is_some() {
            let (td, _) = sys.iface_deformation(slot, kk, &st.xi_dot);
            a += 2.0 * w.cross(&(me.rot * td));
        }
    }
    a
}

/// A time for messages: nine decimals without trailing zeros (t = 0.0003, not the
/// accumulated 0.00030000000000000003 of repeated steps).
fn fmt_time(t: f64) -> String {
    let s = format!("{t:.9}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s.is_empty() || s == "-" {
        "0".into()
    } else {
        s.to_string()
    }
}

#[cfg(test)]
mod fmt_tests {
    #[test]
    fn times_print_short() {
        let t = (0..3).fold(0.0, |t, _| t + 1e-4);
        assert_ne!(format!("{t}"), "0.0003");
        assert_eq!(super::fmt_time(t), "0.0003");
        assert_eq!(super::fmt_time(1.5), "1.5");
        assert_eq!(super::fmt_time(100.0), "100");
        assert_eq!(super::fmt_time(0.0), "0");
    }
}
