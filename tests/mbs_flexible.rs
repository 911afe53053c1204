//! Flexible (Craig–Bampton) bodies in the multibody solver: a tube clamped at its bone
//! interface and driven at a dummy interface gives the FRF of the CB superelement alone
//! (1e-8) and of the full FE model (1 %); the condensed solve equals a plain dense solve of the
//! assembled system (1e-10); a floating tube on a 6D bushing linearised at rest is the CB
//! superelement with the bushing added on its interface DOFs (FRF and modes); time domain
//! against frequency domain (stepped sine, swept sine through H1) for this flexible model.
#![allow(clippy::needless_range_loop)] // index loops over paired reference arrays read clearer

mod cb_common;
mod mbs_common;

use std::f64::consts::PI;
use std::sync::Arc;

use faer::{Mat, c64};
use modalflex::fe::Material;
use modalflex::mbs::bodies::{Body, BodyKind};
use modalflex::mbs::forces::{Bushing, ForceElement, LoadFrame, PointLoad, Signal};
use modalflex::mbs::frf::{FrfOptions, Probe, frf, frf_dense, frf_hybrid, frf_matrix};
use modalflex::mbs::integrate::{IntegratorOptions, OutputKind, TransientOutput, integrate};
use modalflex::mbs::joints::Joint;
use modalflex::mbs::linearise::linearise;
use modalflex::mbs::statics::{StaticOptions, solve_statics};
use modalflex::mbs::{System, SystemBuilder};
use modalflex::mesh::ElementOrder;
use modalflex::mesh::generate::{TubeSpec, tube};
use modalflex::modal::build::{ReduceOptions, reduce_mesh};
use modalflex::modal::damping::Damping;
use modalflex::modal::interface::InterfaceSpec;
use modalflex::modal::reduced::ReducedBody;
use nalgebra::{Isometry3, Matrix3, Vector3};

fn mesh() -> modalflex::mesh::TetMesh {
    tube(&TubeSpec {
        outer_diameter: 0.018,
        inner_diameter: 0.008,
        length: 0.025,
        size: 0.005,
        order: ElementOrder::Tet4,
    })
    .unwrap()
}

fn material() -> Material {
    Material::new(1.0e6, 0.45, 1050.0).unwrap()
}

fn reduce(damping: Damping) -> (modalflex::mesh::TetMesh, ReducedBody) {
    let m = mesh();
    let rb = reduce_mesh(
        &m,
        &material(),
        &[("dummy".into(), "sector:-50,50,0.006,0.019".into())],
        &[
            InterfaceSpec::parse("bone=bore:rigid").unwrap(),
            InterfaceSpec::parse("dummy=dummy:rigid").unwrap(),
        ],
        &ReduceOptions {
            max_freq_hz: 2500.0,
            damping,
            ..Default::default()
        },
    )
    .unwrap();
    (m, rb)
}

fn freqs() -> Vec<f64> {
    (1..=50).map(|i| i as f64 * 10.0).collect()
}

/// Tube with its bone interface fixed to ground (`clamp`) or on a 6D bushing.
fn system(rb: &ReducedBody, bushing: Option<([f64; 6], [f64; 6])>) -> System {
    let fb = modalflex::mbs::flexible::from_reduced("tube", rb, "test").unwrap();
    let bone = fb.interface_positions[0];
    let mut b = SystemBuilder::new();
    b.add_body(Body {
        name: "tube".into(),
        kind: BodyKind::Flexible(Arc::new(fb)),
        placement: Isometry3::identity(),
    })
    .unwrap();
    let g = b
        .add_marker("ground", "bone", bone, Matrix3::identity())
        .unwrap();
    let t = b.marker("tube.bone").unwrap();
    match bushing {
        None => b.add_joint(Joint::fixed("clamp", g, t)).unwrap(),
        Some((k, c)) => b
            .add_force(ForceElement::Bushing(Bushing::diagonal(
                "mount", g, t, k, c,
            )))
            .unwrap(),
    }
    b.build().unwrap()
}

fn probe(sys: &System) -> Probe {
    Probe {
        marker: sys.marker("tube.dummy").unwrap(),
        direction: Vector3::x(),
        rotational: false,
    }
}

/// Receptance of the dummy x DOF of the CB superelement, with `kb`, `cb` added on the bone
/// interface DOFs (clamped when `None`).
fn cb_alone(rb: &ReducedBody, bushing: Option<([f64; 6], [f64; 6])>, f: &[f64]) -> Vec<c64> {
    let (k, m, c) = (rb.stiffness_matrix(), rb.mass_matrix(), rb.damping_matrix());
    let eta = rb.loss_factor().unwrap_or(0.0);
    let n = k.nrows();
    let keep: Vec<usize> = if bushing.is_some() {
        (0..n).collect()
    } else {
        (6..n).collect()
    };
    let d = rb.interface_index("dummy").unwrap();
    let out = keep.iter().position(|&i| i == 6 * d).unwrap();
    f.iter()
        .map(|fhz| {
            let w = 2.0 * PI * fhz;
            let mut z = Mat::from_fn(keep.len(), keep.len(), |i, j| {
                let (a, b) = (keep[i], keep[j]);
                c64::new(
                    k[(a, b)] - w * w * m[(a, b)],
                    eta * k[(a, b)] + w * c[(a, b)],
                )
            });
            if let Some((kb, cbb)) = bushing {
                for i in 0..6 {
                    z[(i, i)] += c64::new(kb[i], w * cbb[i]);
                }
            }
            let rhs = Mat::from_fn(keep.len(), 1, |i, _| {
                c64::new(if i == out { 1.0 } else { 0.0 }, 0.0)
            });
            let x = faer::linalg::solvers::Solve::solve(&z.partial_piv_lu(), &rhs);
            x[(out, 0)]
        })
        .collect()
}

#[test]
fn clamped_tube_through_mbs_equals_cb_superelement_and_dense_solve() {
    let (_, rb) = reduce(Damping::ConstantRatio { ratio: 0.05 });
    assert!(rb.n_modes() >= 3, "{} modes", rb.n_modes());
    let sys = system(&rb, None);
    let eq = solve_statics(&sys, &StaticOptions::default()).unwrap();
    let lin = linearise(&sys, &eq).unwrap();
    let opts = FrfOptions {
        input: probe(&sys),
        output: probe(&sys),
        freqs_hz: freqs(),
    };
    let fast = frf(&sys, &lin, &opts).unwrap();
    let dense = frf_dense(&sys, &lin, &opts).unwrap();
    let hyb = frf_hybrid(&sys, &lin, &opts).unwrap();
    for i in 0..fast.receptance.len() {
        let e = (hyb.receptance[i] - dense.receptance[i]).norm() / dense.receptance[i].norm();
        assert!(e < 1e-10, "hybrid vs dense {e}");
    }
    let cb = cb_alone(&rb, None, &opts.freqs_hz);
    let (mut e_dense, mut e_cb) = (0.0f64, 0.0f64);
    for i in 0..cb.len() {
        e_dense = e_dense
            .max((fast.receptance[i] - dense.receptance[i]).norm() / dense.receptance[i].norm());
        e_cb = e_cb.max((fast.receptance[i] - cb[i]).norm() / cb[i].norm());
    }
    eprintln!(
        "modes {}, condensed vs dense {e_dense:e}, MBS vs CB alone {e_cb:e}",
        rb.n_modes()
    );
    assert!(e_dense < 1e-10, "{e_dense}");
    assert!(e_cb < 1e-8, "{e_cb}");
}

#[test]
fn clamped_tube_through_mbs_equals_full_fe_model_within_1_percent() {
    // Structural damping in both models (K(1 + iη) is reduced exactly by the CB basis).
    let (mesh, rb) = reduce(Damping::LossFactor { eta: 0.05 });
    let sys = system(&rb, None);
    let eq = solve_statics(&sys, &StaticOptions::default()).unwrap();
    let lin = linearise(&sys, &eq).unwrap();
    let f: Vec<f64> = (1..=10).map(|i| i as f64 * 50.0).collect();
    let opts = FrfOptions {
        input: probe(&sys),
        output: probe(&sys),
        freqs_hz: f.clone(),
    };
    let mbs = frf(&sys, &lin, &opts).unwrap();
    // Full model: nodal DOFs u and the dummy master u_D, spider rows C_u u + C_D u_D = 0 (the
    // bone master is zero), eliminated by a null-space basis; K(1 + iη) − ω²M.
    let (k, m) = cb_common::dense_km(&mesh, &material());
    let (cu, cbm) = cb_common::constraints(rb.nodes(), rb.interfaces());
    let n = k.nrows();
    let d = rb.interface_index("dummy").unwrap();
    let nz = n + 6;
    let a = Mat::from_fn(cu.nrows(), nz, |i, j| {
        if j < n {
            cu[(i, j)]
        } else {
            cbm[(i, 6 * d + j - n)]
        }
    });
    let svd = a.svd().unwrap();
    let s = svd.S().column_vector();
    let rank = (0..s.nrows()).filter(|&i| s[i] > 1e-10 * s[0]).count();
    let v = svd.V();
    let nn = Mat::from_fn(nz, nz - rank, |i, j| v[(i, rank + j)]);
    let kz = Mat::from_fn(nz, nz, |i, j| if i < n && j < n { k[(i, j)] } else { 0.0 });
    let mz = Mat::from_fn(nz, nz, |i, j| if i < n && j < n { m[(i, j)] } else { 0.0 });
    let kr = nn.transpose() * &kz * &nn;
    let mr = nn.transpose() * &mz * &nn;
    let b = Mat::from_fn(nn.ncols(), 1, |i, _| nn[(n, i)]);
    let mut worst = 0.0f64;
    for (i, fhz) in f.iter().enumerate() {
        let w = 2.0 * PI * fhz;
        let z = Mat::from_fn(kr.nrows(), kr.ncols(), |r, c| {
            c64::new(kr[(r, c)] - w * w * mr[(r, c)], 0.05 * kr[(r, c)])
        });
        let bc = Mat::from_fn(b.nrows(), 1, |r, _| c64::new(b[(r, 0)], 0.0));
        let x = faer::linalg::solvers::Solve::solve(&z.partial_piv_lu(), &bc);
        let h: c64 = (0..b.nrows()).map(|r| x[(r, 0)] * b[(r, 0)]).sum();
        let e = (mbs.receptance[i] - h).norm() / h.norm();
        worst = worst.max(e);
    }
    eprintln!(
        "MBS vs full FE: worst relative difference {worst:e} over 50–500 Hz ({} nodal DOFs)",
        n
    );
    assert!(worst < 0.01, "{worst}");
}

#[test]
fn floating_tube_on_bushing_linearised_at_rest_is_the_cb_superelement() {
    let (_, rb) = reduce(Damping::ConstantRatio { ratio: 0.05 });
    let kb = [800.0, 900.0, 1000.0, 0.3, 0.4, 0.5];
    let cb = [0.3, 0.3, 0.3, 1e-4, 1e-4, 1e-4];
    let sys = system(&rb, Some((kb, cb)));
    let eq = solve_statics(&sys, &StaticOptions::default()).unwrap();
    let lin = linearise(&sys, &eq).unwrap();
    let opts = FrfOptions {
        input: probe(&sys),
        output: probe(&sys),
        freqs_hz: freqs(),
    };
    let fast = frf(&sys, &lin, &opts).unwrap();
    let dense = frf_dense(&sys, &lin, &opts).unwrap();
    let hyb = frf_hybrid(&sys, &lin, &opts).unwrap();
    for i in 0..fast.receptance.len() {
        let e = (hyb.receptance[i] - dense.receptance[i]).norm() / dense.receptance[i].norm();
        assert!(e < 1e-10, "hybrid vs dense {e}");
    }
    let refr = cb_alone(&rb, Some((kb, cb)), &opts.freqs_hz);
    let (mut e1, mut e2) = (0.0f64, 0.0f64);
    for i in 0..refr.len() {
        e1 = e1.max((fast.receptance[i] - refr[i]).norm() / refr[i].norm());
        e2 = e2.max((fast.receptance[i] - dense.receptance[i]).norm() / dense.receptance[i].norm());
    }
    eprintln!("floating: MBS vs CB+bushing {e1:e}, condensed vs dense {e2:e}");
    assert!(e1 < 1e-8, "{e1}");
    assert!(e2 < 1e-10, "{e2}");
    // Undamped modes: generalized eigenvalues of (K_r + K_bushing, M_r).
    let md = modalflex::mbs::modes::modes(&sys, &lin).unwrap();
    let mut kk = rb.stiffness_matrix().to_owned();
    for i in 0..6 {
        kk[(i, i)] += kb[i];
    }
    let (lam, _) =
        modalflex::modal::reduced::dense_generalized_eigen(kk.as_ref(), rb.mass_matrix()).unwrap();
    assert_eq!(md.frequencies_hz.len(), lam.len());
    for (a, l) in md.frequencies_hz.iter().zip(&lam) {
        let e = l.sqrt() / (2.0 * PI);
        assert!((a - e).abs() < 1e-8 * e, "{a} vs {e}");
    }
}

fn drive(sys: &mut System, signal: Signal) {
    let m = sys.marker("tube.dummy").unwrap();
    sys.forces.push(ForceElement::Load(PointLoad {
        name: "drive".into(),
        marker: m,
        direction: Vector3::x(),
        torque: false,
        frame: LoadFrame::World,
        signal,
    }));
}

#[test]
fn flexible_time_domain_matches_frequency_domain() {
    let (_, rb) = reduce(Damping::ConstantRatio { ratio: 0.05 });
    let kb = [800.0, 900.0, 1000.0, 0.3, 0.4, 0.5];
    let cb = [1.5, 1.5, 1.5, 2e-4, 2e-4, 2e-4];
    let base = system(&rb, Some((kb, cb)));
    let eq = solve_statics(&base, &StaticOptions::default()).unwrap();
    let lin = linearise(&base, &eq).unwrap();
    let pm = base.marker("tube.dummy").unwrap();
    let outs = vec![
        TransientOutput {
            name: "x".into(),
            kind: OutputKind::Displacement(pm, Vector3::x()),
        },
        // The drive is appended after the bushing (force #1).
        TransientOutput {
            name: "f".into(),
            kind: OutputKind::Load(1),
        },
        TransientOutput {
            name: "a".into(),
            kind: OutputKind::Acceleration(pm, Vector3::x()),
        },
    ];
    // Stepped sine: steady-state amplitude against the receptance (1 %).
    for f in [50.0, 250.0] {
        let mut sys = base.clone();
        drive(
            &mut sys,
            Signal::Harmonic {
                amplitude: 1e-3,
                freq_hz: f,
                phase_deg: 0.0,
            },
        );
        let h = 1.0 / (f * 200.0);
        let opts = IntegratorOptions {
            duration_s: 0.4,
            step_s: h,
            rho_inf: 0.9,
            ..Default::default()
        };
        let tr = integrate(&sys, &eq.state, &opts, &outs).unwrap();
        let x = mbs_common::amplitude(&tr.t, tr.column("x").unwrap(), f, 10.0);
        // F = 1e-3 sin(ωt) = Re{−i 1e-3 e^{iωt}}.
        let fa = c64::new(0.0, -1e-3);
        let hr = frf(
            &sys,
            &lin,
            &FrfOptions {
                input: probe(&sys),
                output: probe(&sys),
                freqs_hz: vec![f],
            },
        )
        .unwrap()
        .receptance[0];
        let e = (x / fa - hr).norm() / hr.norm();
        eprintln!(
            "stepped sine {f} Hz: time {} vs frequency {hr}: {e:e} ({} steps, {:.2} s)",
            x / fa,
            tr.steps,
            tr.wall_s
        );
        assert!(e < 0.01, "{f} Hz: {e}");
    }
    // Swept sine 2 → 400 Hz through the H1 estimator: apparent mass within 2 % over 50–350 Hz.
    // The sweep starts far below the band: the start-up transient rings at the mount
    // resonance (~60 Hz), and a sweep started at 20 Hz biased the estimate there by 4 %
    // (a property of windowed estimates of a transient, not of the solver: x- and a-based
    // estimates agreed, and the stepped sine at 50 Hz matches to 2e-4).
    let mut sys = base.clone();
    let dur = 4.0;
    drive(
        &mut sys,
        Signal::Chirp {
            amplitude: 1e-3,
            f0_hz: 2.0,
            f1_hz: 400.0,
            duration_s: dur,
        },
    );
    let h = 1.0 / 16384.0;
    let opts = IntegratorOptions {
        duration_s: dur + 0.25,
        step_s: h,
        rho_inf: 0.9,
        ..Default::default()
    };
    let tr = integrate(&sys, &eq.state, &opts, &outs).unwrap();
    let (worst, bins) =
        mbs_common::h1_worst(&sys, &lin, &probe(&sys), &tr, 1.0 / h, 16384, (50.0, 350.0));
    eprintln!(
        "swept sine H1: worst {worst:e} over {bins} bins 50–350 Hz ({} steps, {:.2} s)",
        tr.steps, tr.wall_s
    );
    assert!(worst < 0.02, "{worst}");
}

/// The receptance matrix between several probes (one LU per frequency for all pairs) equals
/// the dense full-model solve of each (input, output) pair on the clamped flexible tube.
#[test]
fn receptance_matrix_equals_the_dense_solve_of_each_pair() {
    let (_, rb) = reduce(Damping::ConstantRatio { ratio: 0.05 });
    let sys = system(&rb, None);
    let eq = solve_statics(&sys, &StaticOptions::default()).unwrap();
    let lin = linearise(&sys, &eq).unwrap();
    let marker = sys.marker("tube.dummy").unwrap();
    let probes: Vec<Probe> = [Vector3::x(), Vector3::y(), Vector3::z()]
        .into_iter()
        .map(|direction| Probe {
            marker,
            direction,
            rotational: false,
        })
        .collect();
    let f = freqs();
    let h = frf_matrix(&sys, &lin, &probes, &f).unwrap();
    assert_eq!(h.len(), f.len());
    let (mut worst, mut same) = (0.0f64, 0.0f64);
    for i in 0..3 {
        for j in 0..3 {
            let opts = FrfOptions {
                input: probes[j].clone(),
                output: probes[i].clone(),
                freqs_hz: f.clone(),
            };
            let dense = frf_dense(&sys, &lin, &opts).unwrap();
            let single = frf(&sys, &lin, &opts).unwrap();
            for (k, d) in dense.receptance.iter().enumerate() {
                // Normwise per frequency: the cross terms of the axisymmetric tube are near
                // zero, so each entry is measured against the matrix's largest.
                let scale = (0..3)
                    .flat_map(|a| (0..3).map(move |b| (a, b)))
                    .map(|(a, b)| h[k][(a, b)].norm())
                    .fold(0.0f64, f64::max);
                let e = (h[k][(i, j)] - d).norm() / scale;
                worst = worst.max(e);
                same = same.max((h[k][(i, j)] - single.receptance[k]).norm() / scale);
            }
        }
    }
    // The condensed path's own accuracy off the x driving point (5.8e-9 measured, the
    // single-pair `frf` the same), not the matrix form's: that equals `frf` to rounding.
    assert!(worst < 1e-8, "receptance matrix vs dense pairs: {worst:e}");
    assert!(
        same < 1e-13,
        "receptance matrix vs single-pair frf: {same:e}"
    );
}
