//! The full floating-frame-of-reference inertia of flexible bodies in time integration,
//! against references that share no code with `mbs::ffr`:
//! - a free-floating slender beam given a large spin and a large elastic deformation conserves
//!   its energy and angular momentum, both computed node by node from the FE mass and
//!   stiffness matrices (the partial coupling visibly does not);
//! - the same beam spinning about its major axis: the in-plane (lag) bending frequency drops
//!   by spin softening, ω² ≈ ω₀² − Ω², the out-of-plane (flap) one does not; measured in the
//!   transient against the eigenvalues of the FE model written in the rotating frame
//!   (M q̈ + 2M(1 ⊗ Ω̃) q̇ + (K + M(1 ⊗ Ω̃Ω̃)) q = f, Coriolis and centrifugal matrices from the
//!   nodal mass), in the Craig–Bampton subspace and in the full spidered FE space.
#![allow(clippy::needless_range_loop)] // index loops over paired reference arrays read clearer

mod cb_common;

use std::f64::consts::PI;
use std::sync::Arc;

use faer::Mat;
use modalflex::fe::Material;
use modalflex::mbs::bodies::{Body, BodyKind};
use modalflex::mbs::integrate::{
    FlexInertia, IntegratorOptions, OutputKind, TransientOutput, integrate,
};
use modalflex::mbs::{State, System, SystemBuilder};
use modalflex::mesh::ElementOrder;
use modalflex::mesh::generate::{TubeSpec, tube};
use modalflex::modal::build::{ReduceOptions, reduce_mesh};
use modalflex::modal::damping::Damping;
use modalflex::modal::interface::InterfaceSpec;
use modalflex::modal::reduced::ReducedBody;
use nalgebra::{Isometry3, Vector3};

const LEN: f64 = 0.2;

/// A slender tube along z (OD 20 mm, bore 12 mm, 200 mm, Tet4, 8 sectors), E = 10 MPa,
/// ρ = 1000 kg/m³, undamped, with rigid interfaces on its two end faces; its bending modes
/// come in pairs (the octagonal section bends alike in every direction).
fn beam() -> (modalflex::mesh::TetMesh, Material, ReducedBody) {
    let mesh = tube(&TubeSpec {
        outer_diameter: 0.02,
        inner_diameter: 0.012,
        length: LEN,
        size: 0.008,
        order: ElementOrder::Tet4,
    })
    .unwrap();
    let mat = Material::new(1.0e7, 0.3, 1000.0).unwrap();
    let e = 1e-6;
    let rb = reduce_mesh(
        &mesh,
        &mat,
        &[
            ("hub".into(), format!("box:-1,1,-1,1,{},{}", -e, e)),
            (
                "tip".into(),
                format!("box:-1,1,-1,1,{},{}", LEN - e, LEN + e),
            ),
        ],
        &[
            InterfaceSpec::parse("hub=hub:rigid").unwrap(),
            InterfaceSpec::parse("tip=tip:rigid").unwrap(),
        ],
        &ReduceOptions {
            max_freq_hz: 1500.0,
            damping: Damping::ConstantRatio { ratio: 0.0 },
            ..Default::default()
        },
    )
    .unwrap();
    (mesh, mat, rb)
}

fn system(rb: &ReducedBody) -> System {
    let fb = modalflex::mbs::flexible::from_reduced("beam", rb, "test").unwrap();
    let mut b = SystemBuilder::new();
    b.add_body(Body {
        name: "beam".into(),
        kind: BodyKind::Flexible(Arc::new(fb)),
        placement: Isometry3::identity(),
    })
    .unwrap();
    b.build().unwrap()
}

/// Nodal reference quantities of the FE model (independent of the invariants).
struct Nodal {
    x: Vec<Vector3<f64>>,
    shapes: Mat<f64>,
    m: Mat<f64>,
    k: Mat<f64>,
    com: Vector3<f64>,
}

impl Nodal {
    fn new(mesh: &modalflex::mesh::TetMesh, mat: &Material, rb: &ReducedBody) -> Self {
        let (k, m) = cb_common::dense_km(mesh, mat);
        let nr = rb.n_coordinates();
        let modes: Vec<usize> = (6..nr).collect();
        let shapes = rb.orthonormal_shapes(&modes).unwrap();
        Self {
            x: rb.nodes().iter().map(|p| Vector3::from(*p)).collect(),
            shapes,
            m,
            k,
            com: Vector3::from(rb.center_of_mass()),
        }
    }

    /// (kinetic energy, strain energy, linear momentum, angular momentum about the world
    /// origin).
    fn energy_momentum(&self, st: &State) -> (f64, f64, Vector3<f64>, Vector3<f64>) {
        let n = self.x.len();
        let ne = self.shapes.ncols();
        let a = st.q[1].to_rotation_matrix().into_inner();
        let (rc, v, w) = (st.x[1], st.v[1], st.w[1]);
        let mut u = vec![0.0; 3 * n];
        let mut ud = vec![0.0; 3 * n];
        for i in 0..3 * n {
            for j in 0..ne {
                u[i] += self.shapes[(i, j)] * st.xi[j];
                ud[i] += self.shapes[(i, j)] * st.xi_dot[j];
            }
        }
        let mut r = vec![0.0; 3 * n];
        let mut rd = vec![0.0; 3 * n];
        for p in 0..n {
            let s = self.x[p] - self.com + Vector3::new(u[3 * p], u[3 * p + 1], u[3 * p + 2]);
            let sd = Vector3::new(ud[3 * p], ud[3 * p + 1], ud[3 * p + 2]);
            let rp = rc + a * s;
            let vp = v + a * (w.cross(&s) + sd);
            for c in 0..3 {
                r[3 * p + c] = rp[c];
                rd[3 * p + c] = vp[c];
            }
        }
        let (mut t, mut e) = (0.0, 0.0);
        let mut mrd = vec![0.0; 3 * n];
        for i in 0..3 * n {
            let (mut s1, mut s2) = (0.0, 0.0);
            for j in 0..3 * n {
                s1 += self.m[(i, j)] * rd[j];
                s2 += self.k[(i, j)] * u[j];
            }
            mrd[i] = s1;
            t += 0.5 * rd[i] * s1;
            e += 0.5 * u[i] * s2;
        }
        let (mut lin, mut h) = (Vector3::zeros(), Vector3::zeros());
        for p in 0..n {
            let rp = Vector3::new(r[3 * p], r[3 * p + 1], r[3 * p + 2]);
            let fp = Vector3::new(mrd[3 * p], mrd[3 * p + 1], mrd[3 * p + 2]);
            lin += fp;
            h += rp.cross(&fp);
        }
        (t, e, lin, h)
    }
}

/// ξ of the lowest bending pair (elastic modes 0 and 1) whose tip translation is `amp` (m)
/// along body axis `dir` (the pair is degenerate: any direction in the section plane).
fn bending(rb: &ReducedBody, dir: usize, amp: f64) -> Vec<f64> {
    let tip = rb.interface_index("tip").unwrap();
    let x = rb.orthonormal_basis();
    let ne = rb.n_coordinates() - 6;
    let t = |j: usize, c: usize| x[(6 * tip + c, 6 + j)];
    // Least-squares combination of the pair with tip motion along `dir` only.
    let a = nalgebra::Matrix3x2::from_fn(|c, j| t(j, c));
    let mut e = Vector3::zeros();
    e[dir] = amp;
    let c = (a.transpose() * a).try_inverse().unwrap() * a.transpose() * e;
    let mut xi = vec![0.0; ne];
    xi[0] = c[0];
    xi[1] = c[1];
    xi
}

/// Spin about body x at `omega` (rad/s) with elastic coordinates `xi` and rates `xid`.
fn spinning(sys: &System, omega: f64, xi: &[f64], xid: &[f64]) -> State {
    let mut st = sys.initial_state();
    st.w[1] = Vector3::new(omega, 0.0, 0.0);
    st.xi.copy_from_slice(xi);
    st.xi_dot.copy_from_slice(xid);
    st
}

/// Angular frequency of the largest spectral peak of y in [lo, hi] (rad/s): Hann window,
/// grid scan, then golden-section refinement of the DFT magnitude.
fn peak(t: &[f64], y: &[f64], lo: f64, hi: f64) -> f64 {
    let n = y.len();
    let mean = y.iter().sum::<f64>() / n as f64;
    let win: Vec<f64> = (0..n)
        .map(|i| 0.5 - 0.5 * (2.0 * PI * i as f64 / (n - 1) as f64).cos())
        .collect();
    let mag = |w: f64| {
        let (mut re, mut im) = (0.0, 0.0);
        for i in 0..n {
            let v = win[i] * (y[i] - mean);
            re += v * (w * t[i]).cos();
            im -= v * (w * t[i]).sin();
        }
        re * re + im * im
    };
    let m = 600;
    let dw = (hi - lo) / m as f64;
    let best = (0..=m)
        .map(|i| lo + i as f64 * dw)
        .max_by(|a, b| mag(*a).total_cmp(&mag(*b)))
        .unwrap();
    let (mut a, mut b) = (best - dw, best + dw);
    let g = 0.5 * (5f64.sqrt() - 1.0);
    while b - a > 1e-10 * best {
        let (c, d) = (b - g * (b - a), a + g * (b - a));
        if mag(c) > mag(d) {
            b = d;
        } else {
            a = c;
        }
    }
    0.5 * (a + b)
}

/// Undamped natural frequencies (rad/s, ascending) of the FE model in a frame spinning at
/// Ω (world x), M q̈ + G q̇ + (K + K_Ω) q = 0 with G = 2 M (1 ⊗ Ω̃), K_Ω = M (1 ⊗ Ω̃Ω̃),
/// projected on the nodal shapes `n` (3·nodes × m).
fn rotating_fe_frequencies(nod: &Nodal, n: &Mat<f64>, omega: f64) -> Vec<f64> {
    let w = Vector3::new(omega, 0.0, 0.0);
    let ap = |f: &dyn Fn(&Vector3<f64>) -> Vector3<f64>| {
        Mat::from_fn(n.nrows(), n.ncols(), |i, j| {
            let p = i / 3;
            let v = Vector3::new(n[(3 * p, j)], n[(3 * p + 1, j)], n[(3 * p + 2, j)]);
            f(&v)[i % 3]
        })
    };
    let wn = ap(&|v| w.cross(v));
    let wwn = ap(&|v| w.cross(&w.cross(v)));
    let mm = n.transpose() * &nod.m * n;
    let g = 2.0 * (n.transpose() * &nod.m * &wn);
    let k = n.transpose() * &nod.k * n + n.transpose() * &nod.m * &wwn;
    let m = n.ncols();
    let lu = mm.partial_piv_lu();
    let mk = faer::linalg::solvers::Solve::solve(&lu, &k);
    let mg = faer::linalg::solvers::Solve::solve(&lu, &g);
    let a = Mat::from_fn(2 * m, 2 * m, |i, j| match (i < m, j < m) {
        (true, false) => f64::from(i == j - m),
        (false, true) => -mk[(i - m, j)],
        (false, false) => -mg[(i - m, j - m)],
        _ => 0.0,
    });
    let mut f: Vec<f64> = a
        .eigenvalues()
        .unwrap()
        .iter()
        .filter(|s| s.im > 1e-6 * omega)
        .map(|s| s.im)
        .collect();
    f.sort_by(f64::total_cmp);
    f
}

fn nearest(f: &[f64], x: f64) -> f64 {
    *f.iter()
        .min_by(|a, b| (*a - x).abs().total_cmp(&(*b - x).abs()))
        .unwrap()
}

#[test]
fn spinning_deformed_free_body_conserves_energy_and_momenta() {
    let (mesh, mat, rb) = beam();
    let sys = system(&rb);
    let nod = Nodal::new(&mesh, &mat, &rb);
    let w1 = 2.0 * PI * rb.orthonormal_frequencies_hz()[6];
    let omega = 0.5 * w1;
    // Large spin about the (major) x axis, the tip bent by 8 mm in the spin plane (y) and
    // moving at 0.5 m/s out of it (x), the whole body drifting at 0.39 m/s.
    let xi = bending(&rb, 1, 0.008);
    let xid = bending(&rb, 0, 0.5);
    let mut st = spinning(&sys, omega, &xi, &xid);
    st.v[1] = Vector3::new(0.3, -0.2, 0.1);
    // The solver's kinetic energy, strain energy and momenta equal the node-by-node sums
    // (exact algebra of the invariants).
    let (t0, e0, p0, h0) = nod.energy_momentum(&st);
    let (ps, hs) = sys.momenta(&st);
    let (ts, es) = (sys.kinetic_energy(&st), sys.potential_energy(&st));
    eprintln!(
        "start: T {t0} J (solver {ts}), V {e0} J (solver {es}), |p| {} N s, |H| {} N m s",
        p0.norm(),
        h0.norm()
    );
    assert!((ts - t0).abs() < 1e-10 * t0, "{ts} vs {t0}");
    assert!((es - e0).abs() < 1e-10 * e0, "{es} vs {e0}");
    assert!((ps - p0).norm() < 1e-10 * p0.norm(), "{ps:?} vs {p0:?}");
    assert!((hs - h0).norm() < 1e-10 * h0.norm(), "{hs:?} vs {h0:?}");
    // Ten periods of the spinning first bending mode, ρ∞ = 1 (no numerical dissipation),
    // checked every half period; relative drifts of energy, linear and angular momentum.
    let period = 2.0 * PI / (w1 * w1 - omega * omega).sqrt();
    let run = |mode: FlexInertia, per_period: f64| {
        let opts = IntegratorOptions {
            duration_s: 0.5 * period,
            step_s: period / per_period,
            rho_inf: 1.0,
            flexible_inertia: mode,
            ..Default::default()
        };
        let mut s = st.clone();
        let (mut de, mut dp, mut dh) = (0.0f64, 0.0f64, 0.0f64);
        let (mut its, mut steps) = (0, 0);
        let tm = std::time::Instant::now();
        for _ in 0..20 {
            let tr = integrate(&sys, &s, &opts, &[]).unwrap();
            assert!(tr.notes.is_empty(), "{:?}", tr.notes);
            its += tr.newton_iterations;
            steps += tr.steps;
            s = tr.final_state;
            let (t1, e1, p1, h1) = nod.energy_momentum(&s);
            de = de.max(((t1 + e1) - (t0 + e0)).abs() / (t0 + e0));
            dp = dp.max((p1 - p0).norm() / p0.norm());
            dh = dh.max((h1 - h0).norm() / h0.norm());
        }
        eprintln!(
            "{mode:?} inertia, {per_period} steps per period: energy drift {de:.2e}, linear momentum drift {dp:.2e}, angular momentum drift {dh:.2e} over ten periods ({steps} steps, {its} Newton iterations, {:.2} s)",
            tm.elapsed().as_secs_f64()
        );
        (de, dp, dh)
    };
    let (de, dp, dh) = run(FlexInertia::Full, 200.0);
    let (de2, dp2, dh2) = run(FlexInertia::Full, 100.0);
    let (dep, _, dhp) = run(FlexInertia::Partial, 200.0);
    assert!(de < 1e-5, "full coupling: energy drift {de:e}");
    assert!(dh < 1e-5, "full coupling: angular momentum drift {dh:e}");
    assert!(
        dp < 1e-9 && dp2 < 1e-9,
        "linear momentum drift {dp:e}, {dp2:e}"
    );
    // The drifts are the integrator's (second order: halving the step divides them by about
    // four), not the model's: an inertia term inconsistent with the kinetic energy (an
    // invariant dropped or wrong in M or h) leaves a drift that does not vanish with the step.
    assert!(
        de2 > 3.0 * de && dh2 > 3.0 * dh,
        "step halving: energy {de2:e} → {de:e}, angular momentum {dh2:e} → {dh:e}"
    );
    // The partial coupling misses the rotation–deformation terms: visibly not conservative.
    assert!(
        dep > 20.0 * de && dhp > 100.0 * dh,
        "partial: {dep:e}, {dhp:e}"
    );
}

#[test]
fn spin_softens_in_plane_bending_as_the_rotating_fe_model() {
    let (mesh, mat, rb) = beam();
    let sys = system(&rb);
    let nod = Nodal::new(&mesh, &mat, &rb);
    let w1 = 2.0 * PI * rb.orthonormal_frequencies_hz()[6];
    // Reference: the FE model in the spinning frame, on the Craig–Bampton subspace (all n_r
    // orthonormal shapes, rigid ones included: the same Ritz space as the flexible body).
    let nr = rb.n_coordinates();
    let all: Vec<usize> = (0..nr).collect();
    let shapes = rb.orthonormal_shapes(&all).unwrap();
    let rest = nearest(&rotating_fe_frequencies(&nod, &shapes, 1e-9 * w1), w1);
    assert!((rest - w1).abs() < 1e-8 * w1, "{rest} vs {w1}");
    // Small bending in the spin plane (tip 0.02 mm along y) and out of it (along x).
    let mut xi = bending(&rb, 1, 2e-5);
    for (a, b) in xi.iter_mut().zip(bending(&rb, 0, 2e-5)) {
        *a += b;
    }
    let tip = sys.marker("beam.tip").unwrap();
    let outs = vec![
        TransientOutput {
            name: "lag".into(),
            kind: OutputKind::Deformation(tip, Vector3::y()),
        },
        TransientOutput {
            name: "flap".into(),
            kind: OutputKind::Deformation(tip, Vector3::x()),
        },
    ];
    let period = 2.0 * PI / w1;
    let mut full_lag_err = Vec::new();
    for fr in [0.25, 0.5] {
        let omega = fr * w1;
        let fref = rotating_fe_frequencies(&nod, &shapes, omega);
        let lag_cf = (w1 * w1 - omega * omega).sqrt();
        let lag_ref = nearest(&fref, lag_cf);
        let flap_ref = nearest(&fref, w1);
        eprintln!(
            "ω₁ = {w1:.4} rad/s, Ω = {omega:.4} rad/s: rotating FE lag {lag_ref:.4} (√(ω₁² − Ω²) = {lag_cf:.4}), flap {flap_ref:.4}"
        );
        // The physics of the reference: spin softening in the spin plane, (nearly) none out
        // of it (only the section rotations of the flap mode feel it).
        assert!(
            (lag_ref - lag_cf).abs() < 0.01 * lag_cf,
            "{lag_ref} vs {lag_cf}"
        );
        assert!((flap_ref - w1).abs() < 0.01 * w1, "{flap_ref} vs {w1}");
        let st = spinning(&sys, omega, &xi, &vec![0.0; xi.len()]);
        let mut errs = Vec::new();
        for mode in [FlexInertia::Full, FlexInertia::Partial] {
            let opts = IntegratorOptions {
                duration_s: 16.0 * period,
                step_s: period / 256.0,
                rho_inf: 1.0,
                flexible_inertia: mode,
                ..Default::default()
            };
            let tr = integrate(&sys, &st, &opts, &outs).unwrap();
            let lag = peak(&tr.t, tr.column("lag").unwrap(), 0.5 * w1, 1.5 * w1);
            let flap = peak(&tr.t, tr.column("flap").unwrap(), 0.5 * w1, 1.5 * w1);
            let (el, ef) = (
                (lag - lag_ref).abs() / lag_ref,
                (flap - flap_ref).abs() / flap_ref,
            );
            eprintln!(
                "  {mode:?} inertia: lag {lag:.4} rad/s (error {el:.2e}), flap {flap:.4} rad/s (error {ef:.2e}); {} steps, {} Newton iterations, {:.2} s",
                tr.steps, tr.newton_iterations, tr.wall_s
            );
            errs.push((el, ef));
        }
        // Partial coupling has no spin softening: its lag frequency stays at ω₁.
        let shift = (w1 - lag_ref) / lag_ref;
        assert!(
            errs[1].0 > 0.9 * shift,
            "partial: {:?}, shift {shift}",
            errs[1]
        );
        assert!(errs[0].1 < 1e-3, "full, flap: {:?}", errs[0]);
        full_lag_err.push((errs[0].0, shift));
    }
    // The full coupling agrees with the rotating FE model to first order in Ω²: at Ω = ω₁/4
    // within 1e-3 (the shift is 3.4 %); at Ω = ω₁/2 the two differ by the terms of the
    // centrifugal stretch (strain ρΩ²L²/8E ≈ 1.6 % there), which the FFR body's linear modes
    // and the linear rotating-frame FE model treat differently (neither has geometric
    // stiffening) and which grow like Ω⁴: more than 8 times, not 4, from Ω = ω₁/4 to ω₁/2.
    let ((e1, s1), (e2, s2)) = (full_lag_err[0], full_lag_err[1]);
    assert!(
        e1 < 1e-3 && e1 < 0.05 * s1,
        "Ω = ω₁/4: {e1:e} (shift {s1:e})"
    );
    assert!(
        e2 < 1e-2 && e2 < 0.1 * s2,
        "Ω = ω₁/2: {e2:e} (shift {s2:e})"
    );
    assert!(e2 > 8.0 * e1, "error growth {e1:e} → {e2:e}");
}

/// Norm of a stacked vector.
fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

#[test]
fn inertia_forces_and_mass_matrix_equal_nodal_sums() {
    use nalgebra::{Matrix3, UnitQuaternion};
    let (mesh, mat, rb) = beam();
    let nod = Nodal::new(&mesh, &mat, &rb);
    let fb = modalflex::mbs::flexible::from_reduced("beam", &rb, "test").unwrap();
    let fi = fb.ffr_inertia().unwrap();
    let inv = rb.inertia_invariants().unwrap();
    let n = nod.x.len();
    let ne = fi.n_modes;
    let phi = &nod.shapes;
    // Nodal field of modal amplitudes c, scaled so that its largest nodal value is `amp`.
    let field = |c: &[f64]| -> Vec<f64> {
        (0..3 * n)
            .map(|i| (0..ne).map(|j| phi[(i, j)] * c[j]).sum())
            .collect()
    };
    let scaled = |f: &dyn Fn(usize) -> f64, amp: f64| -> Vec<f64> {
        let c: Vec<f64> = (0..ne).map(f).collect();
        let m = field(&c).iter().fold(0.0f64, |a, v| a.max(v.abs()));
        c.iter().map(|v| v * amp / m).collect()
    };
    // A deformed, spinning, accelerating state with every mode excited: largest nodal
    // deformation 10 mm (5 % of the length), rates 1 m/s, accelerations 500 m/s².
    let xi = scaled(
        &|j| (1.3 * j as f64 + 0.4).sin() / (1.0 + 0.2 * j as f64),
        0.01,
    );
    let xd = scaled(
        &|j| (0.7 * j as f64 + 1.1).cos() / (1.0 + 0.2 * j as f64),
        1.0,
    );
    let xdd = scaled(
        &|j| (2.1 * j as f64 - 0.3).sin() / (1.0 + 0.2 * j as f64),
        500.0,
    );
    let a = UnitQuaternion::from_scaled_axis(Vector3::new(0.4, -0.9, 0.6))
        .to_rotation_matrix()
        .into_inner();
    let w = Vector3::new(150.0, -80.0, 60.0);
    let rdd = Vector3::new(1.0, -2.0, 3.0);
    let wd = Vector3::new(3000.0, -1000.0, 2000.0);
    let g = Vector3::new(0.0, -9.81, 0.0);
    let t = fi.terms(&xi, &xd);
    let fo = fi.forces(&t, &a, &w, &rdd, &wd, &xdd, &g);
    // Reference: d'Alembert node by node with the consistent mass, from the kinematics of a
    // material point, Aᵀr̈ = Aᵀ(R̈ − g) + ω̇ × s + ω × (ω × s) + 2ω × u̇ + ü.
    let (u, ud, udd) = (field(&xi), field(&xd), field(&xdd));
    let at = a.transpose();
    let v3 = |f: &[f64], p: usize| Vector3::new(f[3 * p], f[3 * p + 1], f[3 * p + 2]);
    let s: Vec<Vector3<f64>> = (0..n).map(|p| nod.x[p] - nod.com + v3(&u, p)).collect();
    let mut acc = vec![0.0; 3 * n];
    for p in 0..n {
        let ap = at * (rdd - g)
            + wd.cross(&s[p])
            + w.cross(&w.cross(&s[p]))
            + 2.0 * w.cross(&v3(&ud, p))
            + v3(&udd, p);
        acc[3 * p..3 * p + 3].copy_from_slice(ap.as_slice());
    }
    let facc: Vec<f64> = (0..3 * n)
        .map(|i| (0..3 * n).map(|j| nod.m[(i, j)] * acc[j]).sum())
        .collect();
    let (mut q_r, mut q_t) = (Vector3::zeros(), Vector3::zeros());
    for p in 0..n {
        q_r += v3(&facc, p);
        q_t += s[p].cross(&v3(&facc, p));
    }
    let q_r = a * q_r;
    let q_x: Vec<f64> = (0..ne)
        .map(|j| (0..3 * n).map(|i| phi[(i, j)] * facc[i]).sum())
        .collect();
    let er = (fo.f_r - q_r).norm() / q_r.norm();
    let et = (fo.f_theta - q_t).norm() / q_t.norm();
    let dx: Vec<f64> = (0..ne).map(|j| fo.f_xi[j] - q_x[j]).collect();
    let ex = norm(&dx) / norm(&q_x);
    // What each group of invariants contributes (computed from cb's invariants directly), so
    // that the bound below is seen to fail if one of them were dropped or wrong.
    let m3 = |a: [[f64; 3]; 3]| Matrix3::from_fn(|r, c| a[r][c]);
    let v = |a: [f64; 3]| Vector3::new(a[0], a[1], a[2]);
    let (mut c8_t, mut c9_t, mut c5_t) = (Vector3::zeros(), Vector3::zeros(), Vector3::zeros());
    let (mut c8_x, mut c9_x, mut c5_x) = (vec![0.0; ne], vec![0.0; ne], vec![0.0; ne]);
    for j in 0..ne {
        let i8 = fi.i8[j];
        let d8 = -xi[j] * (i8 + i8.transpose());
        c8_t += d8 * wd + w.cross(&(d8 * w)) - 2.0 * xd[j] * (i8 * w);
        c8_x[j] = w.dot(&(i8 * w));
        let mut pj = Matrix3::zeros();
        let mut mu5 = Vector3::zeros();
        for k in 0..ne {
            pj += m3(inv.i9(j, k)) * xi[k];
            mu5 += v(inv.i5(k, j)) * xi[k];
            c5_x[j] += 2.0 * xd[k] * w.dot(&v(inv.i5(k, j)));
        }
        let d9 = xi[j] * pj;
        c9_t += d9 * wd + w.cross(&(d9 * w)) + 2.0 * xd[j] * (pj.transpose() * w);
        c9_x[j] = -w.dot(&(pj * w));
        c5_t += mu5 * xdd[j];
        c5_x[j] += mu5.dot(&wd);
    }
    eprintln!(
        "inertia forces vs nodal sums: R {er:.2e}, θ {et:.2e}, ξ {ex:.2e} (relative); contributions to θ: I8 {:.2e}, I9 {:.2e}, I5 {:.2e} of {:.2e} N m; to ξ: I8 {:.2e}, I9 {:.2e}, I5 {:.2e} of {:.2e}",
        c8_t.norm(),
        c9_t.norm(),
        c5_t.norm(),
        q_t.norm(),
        norm(&c8_x),
        norm(&c9_x),
        norm(&c5_x),
        norm(&q_x)
    );
    assert!(er < 1e-10, "R: {er:e}");
    let tol = 1e-9;
    assert!(et < tol && ex < tol, "θ {et:e}, ξ {ex:e}");
    for c in [c8_t.norm(), c9_t.norm(), c5_t.norm()] {
        assert!(c > 1e3 * tol * q_t.norm(), "θ contribution {c:e}");
    }
    for c in [norm(&c8_x), norm(&c9_x), norm(&c5_x)] {
        assert!(c > 1e3 * tol * norm(&q_x), "ξ contribution {c:e}");
    }

    // Mass matrix M(ξ) on [Ṙ (world); ω (body); ξ̇] against GᵀMG, G the nodal velocity
    // Jacobian in body axes: v_p = AᵀṘ − s̃_p ω + Σ_j φ_j(p) ξ̇_j. Symmetric, positive definite.
    let nq = 6 + ne;
    let assemble = |tg: &modalflex::mbs::ffr::FfrTangent| {
        Mat::from_fn(nq, nq, |r, c| match (r < 6, c < 6) {
            (true, true) => tg.m_ff[(r, c)],
            (true, false) => tg.m_fx[c - 6][r],
            (false, true) => tg.m_xf[r - 6][c],
            (false, false) => f64::from(r == c),
        })
    };
    let mq = assemble(&fi.tangent(&t, &a, &w));
    let gj = Mat::from_fn(3 * n, nq, |i, c| {
        let (p, r) = (i / 3, i % 3);
        if c < 3 {
            at[(r, c)]
        } else if c < 6 {
            -s[p].cross_matrix()[(r, c - 3)]
        } else {
            phi[(i, c - 6)]
        }
    });
    let mref = gj.transpose() * &nod.m * &gj;
    let em = (&mq - &mref).norm_l2() / mref.norm_l2();
    let asym = (&mq - mq.transpose()).norm_l2() / mq.norm_l2();
    let ev = mq.self_adjoint_eigenvalues(faer::Side::Lower).unwrap();
    let (emin, emax) = (ev[0], ev[nq - 1]);
    // The deformation-dependent part of M, for scale.
    let rest = fi.terms(&vec![0.0; ne], &vec![0.0; ne]);
    let m0 = assemble(&fi.tangent(&rest, &a, &w));
    let dm = (&mq - &m0).norm_l2() / mref.norm_l2();
    eprintln!(
        "mass matrix vs GᵀMG: {em:.2e}, asymmetry {asym:.2e}, eigenvalues {emin:.3e} … {emax:.3e}, deformation-dependent part {dm:.2e} (relative)"
    );
    assert!(em < 1e-10, "{em:e}");
    assert!(asym < 1e-14, "{asym:e}");
    assert!(emin > 0.0 && emin > 1e-12 * emax, "{emin:e} … {emax:e}");
    assert!(mq.llt(faer::Side::Lower).is_ok());
    assert!(dm > 1e3 * 1e-10, "{dm:e}");

    // At rest the floating-frame body is the Craig–Bampton superelement: M = diag(m·1, J_c,
    // 1) (the mean-axis conditions), no velocity coupling and no spin softening.
    let tg0 = fi.tangent(&rest, &a, &Vector3::zeros());
    let m_cb = Mat::from_fn(nq, nq, |r, c| {
        if r < 3 {
            if r == c { fb.mass.mass } else { 0.0 }
        } else if r < 6 {
            if (3..6).contains(&c) {
                fb.mass.inertia[(r - 3, c - 3)]
            } else {
                0.0
            }
        } else {
            f64::from(r == c)
        }
    });
    // m_Rω = −A S̃ with S = I2 ≈ 0 about the centre of mass.
    let m_rest = assemble(&tg0);
    let e0 = (&m_rest - &m_cb).norm_l2() / m_cb.norm_l2();
    let c0 = tg0.c_ff.norm()
        + tg0.c_fx.iter().flatten().map(|v| v.abs()).sum::<f64>()
        + tg0.c_xf.iter().flatten().map(|v| v.abs()).sum::<f64>()
        + tg0.k_xx.iter().map(|v| v.abs()).sum::<f64>();
    eprintln!("at rest: M vs CB {e0:.2e}, velocity and spin terms {c0:e}");
    assert!(e0 < 1e-10, "{e0:e}");
    assert!(c0 == 0.0, "{c0:e}");
}
