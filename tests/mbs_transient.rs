//! Time integration of rigid models: the pendulum's period against the exact elliptic-integral
//! period, energy drift over ten large swings, constraint drift; time against frequency domain.

use std::f64::consts::PI;

use modalflex::mbs::bodies::{Body, BodyKind, MassProperties};
use modalflex::mbs::integrate::{IntegratorOptions, OutputKind, TransientOutput, integrate};
use modalflex::mbs::joints::{Axis, Joint};
use modalflex::mbs::{System, SystemBuilder};
use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};

const L: f64 = 0.5;
const G: f64 = 9.81;

fn pendulum(theta0: f64) -> System {
    let mut b = SystemBuilder::new();
    b.set_gravity(Vector3::new(0.0, -G, 0.0));
    let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), theta0);
    let com = q * Vector3::new(0.0, -L / 2.0, 0.0);
    b.add_body(Body {
        name: "rod".into(),
        kind: BodyKind::Rigid(MassProperties {
            mass: 1.0,
            com: Vector3::zeros(),
            inertia: Matrix3::from_diagonal(&Vector3::new(L * L / 12.0, 1e-6, L * L / 12.0)),
        }),
        placement: Isometry3::from_parts(Translation3::from(com), q),
    })
    .unwrap();
    let g = b
        .add_marker("ground", "pivot", Vector3::zeros(), Matrix3::identity())
        .unwrap();
    let r = b
        .add_marker(
            "rod",
            "end",
            Vector3::new(0.0, L / 2.0, 0.0),
            Matrix3::identity(),
        )
        .unwrap();
    b.add_joint(Joint::revolute("pivot", g, r)).unwrap();
    b.build().unwrap()
}

/// Complete elliptic integral of the first kind K(k) by the arithmetic–geometric mean.
fn ellk(k: f64) -> f64 {
    let (mut a, mut b) = (1.0f64, (1.0 - k * k).sqrt());
    for _ in 0..40 {
        let (a1, b1) = (0.5 * (a + b), (a * b).sqrt());
        a = a1;
        b = b1;
    }
    PI / (2.0 * a)
}

fn exact_period(theta0: f64) -> f64 {
    // Compound pendulum: I_p = m L²/3 about the pivot, centre of mass at L/2.
    let w0 = (G * (L / 2.0) / (L * L / 3.0)).sqrt();
    4.0 / w0 * ellk((theta0 / 2.0).sin())
}

/// Times of downward zero crossings of a sampled signal (linear interpolation).
fn crossings(t: &[f64], y: &[f64]) -> Vec<f64> {
    let mut out = Vec::new();
    for i in 1..y.len() {
        if y[i - 1] > 0.0 && y[i] <= 0.0 {
            out.push(t[i - 1] + (t[i] - t[i - 1]) * y[i - 1] / (y[i - 1] - y[i]));
        }
    }
    out
}

#[test]
fn pendulum_small_amplitude_period() {
    let th0 = 5f64.to_radians();
    let sys = pendulum(th0);
    let outs = vec![TransientOutput {
        name: "angle".into(),
        kind: OutputKind::Joint {
            joint: 0,
            axis: Axis::Rz,
        },
    }];
    let opts = IntegratorOptions {
        duration_s: 10.0,
        step_s: 1e-3,
        ..Default::default()
    };
    let tr = integrate(&sys, &sys.initial_state(), &opts, &outs).unwrap();
    let ang = tr.column("angle").unwrap();
    assert!((ang[0] - th0).abs() < 1e-12);
    let c = crossings(&tr.t, ang);
    assert!(c.len() >= 7, "{c:?}");
    let period = (c[c.len() - 1] - c[0]) / (c.len() - 1) as f64;
    let exact = exact_period(th0);
    let rel = (period - exact).abs() / exact;
    eprintln!(
        "period {period} s, exact {exact} s, rel {rel:e}, constraint {:e}",
        tr.max_constraint_violation
    );
    assert!(rel < 1e-3, "{rel}");
    assert!(tr.max_constraint_violation < 1e-10);
}

#[test]
fn pendulum_large_swing_energy_and_constraint_drift() {
    let th0 = 90f64.to_radians();
    let sys = pendulum(th0);
    let outs = vec![
        TransientOutput {
            name: "angle".into(),
            kind: OutputKind::Joint {
                joint: 0,
                axis: Axis::Rz,
            },
        },
        TransientOutput {
            name: "energy".into(),
            kind: OutputKind::Energy,
        },
        TransientOutput {
            name: "pivot_x".into(),
            kind: OutputKind::Position(sys.marker("rod.end").unwrap(), Vector3::x()),
        },
        TransientOutput {
            name: "pivot_y".into(),
            kind: OutputKind::Position(sys.marker("rod.end").unwrap(), Vector3::y()),
        },
    ];
    let dur = 10.0 * exact_period(th0);
    let opts = IntegratorOptions {
        duration_s: dur,
        step_s: 1e-3,
        rho_inf: 0.9,
        ..Default::default()
    };
    let tr = integrate(&sys, &sys.initial_state(), &opts, &outs).unwrap();
    let e = tr.column("energy").unwrap();
    // Relative to the swing energy m g (L/2)(1 − cos θ0).
    let swing = G * L / 2.0 * (1.0 - th0.cos());
    let drift = e.iter().map(|v| (v - e[0]).abs()).fold(0.0, f64::max) / swing;
    let px = tr.column("pivot_x").unwrap();
    let py = tr.column("pivot_y").unwrap();
    let pos = px
        .iter()
        .zip(py)
        .map(|(x, y)| x.hypot(*y))
        .fold(0.0, f64::max);
    eprintln!(
        "energy drift {drift:e}, pivot drift {pos:e} m, steps {}, newton {}, {:.3} s",
        tr.steps, tr.newton_iterations, tr.wall_s
    );
    assert!(drift < 1e-4, "{drift}");
    assert!(pos < 1e-10, "{pos}");
    assert!(tr.max_constraint_violation < 1e-10);
}

/// Complex amplitude at frequency f over the last `periods` periods (least squares).
fn amplitude(t: &[f64], y: &[f64], f: f64, periods: f64) -> faer::c64 {
    let t0 = t[t.len() - 1] - periods / f;
    let mut a = nalgebra::Matrix3::<f64>::zeros();
    let mut b = nalgebra::Vector3::<f64>::zeros();
    for (ti, yi) in t.iter().zip(y) {
        if *ti < t0 {
            continue;
        }
        let (s, c) = (2.0 * PI * f * ti).sin_cos();
        let r = nalgebra::Vector3::new(s, c, 1.0);
        a += r * r.transpose();
        b += r * *yi;
    }
    let x = a.lu().solve(&b).unwrap();
    faer::c64::new(x[1], -x[0])
}

fn finger_with_signal(
    sig: modalflex::mbs::model::SignalSpec,
) -> (modalflex::mbs::model::ModelFile, System) {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/examples/finger-rigid.toml");
    let mut m = modalflex::mbs::model::read_model(&path).unwrap();
    let d = m.forces.iter_mut().find(|f| f.name == "drive").unwrap();
    d.signal = Some(sig);
    let sys = m
        .build(
            path.parent().unwrap(),
            &mut modalflex::mbs::model::FileFlexSource::default(),
        )
        .unwrap();
    (m, sys)
}

#[test]
fn rigid_time_domain_matches_frequency_domain() {
    use modalflex::mbs::frf::{FrfOptions, Probe, frf};
    use modalflex::mbs::model::SignalSpec;
    let (_, base) = finger_with_signal(SignalSpec {
        kind: "constant".into(),
        value: Some(0.0),
        ..Default::default()
    });
    let eq = modalflex::mbs::statics::solve_statics(&base, &Default::default()).unwrap();
    let lin = modalflex::mbs::linearise::linearise(&base, &eq).unwrap();
    let pm = base.marker("middle.cm").unwrap();
    let probe = Probe {
        marker: pm,
        direction: Vector3::y(),
        rotational: false,
    };
    let drive = base
        .forces
        .iter()
        .position(|f| f.name() == "drive")
        .unwrap();
    let outs = vec![
        TransientOutput {
            name: "y".into(),
            kind: OutputKind::Displacement(pm, Vector3::y()),
        },
        TransientOutput {
            name: "f".into(),
            kind: OutputKind::Load(drive),
        },
        TransientOutput {
            name: "a".into(),
            kind: OutputKind::Acceleration(pm, Vector3::y()),
        },
    ];
    for f in [40.0, 150.0] {
        let (_, sys) = finger_with_signal(SignalSpec {
            kind: "harmonic".into(),
            amplitude: Some(1e-3),
            freq_hz: Some(f),
            ..Default::default()
        });
        let opts = IntegratorOptions {
            duration_s: 1.0,
            step_s: 1.0 / (200.0 * f),
            ..Default::default()
        };
        let tr = integrate(&sys, &eq.state, &opts, &outs).unwrap();
        let x = amplitude(&tr.t, tr.column("y").unwrap(), f, 10.0) / faer::c64::new(0.0, -1e-3);
        let h = frf(
            &base,
            &lin,
            &FrfOptions {
                input: probe.clone(),
                output: probe.clone(),
                freqs_hz: vec![f],
            },
        )
        .unwrap()
        .receptance[0];
        let e = (x - h).norm() / h.norm();
        eprintln!(
            "rigid stepped sine {f} Hz: {e:e} ({} steps, {:.2} s, {:.1} us/step)",
            tr.steps,
            tr.wall_s,
            1e6 * tr.wall_s / tr.steps as f64
        );
        assert!(e < 0.01, "{f} Hz: {e}");
    }
    let dur = 4.0;
    let (_, sys) = finger_with_signal(SignalSpec {
        kind: "chirp".into(),
        amplitude: Some(1e-3),
        f0_hz: Some(1.0),
        f1_hz: Some(300.0),
        duration_s: Some(dur),
        ..Default::default()
    });
    let h = 1.0 / 8192.0;
    let opts = IntegratorOptions {
        duration_s: dur + 0.5,
        step_s: h,
        ..Default::default()
    };
    let tr = integrate(&sys, &eq.state, &opts, &outs).unwrap();
    let est = modalflex::biodyn::h1_estimate(
        tr.column("f").unwrap(),
        tr.column("a").unwrap(),
        1.0 / h,
        &modalflex::biodyn::WelchOptions {
            segment_len: 8192,
            overlap: 0.75,
        },
        Some((30.0, 250.0)),
    )
    .unwrap();
    let am = est.apparent_mass;
    let r = frf(
        &base,
        &lin,
        &FrfOptions {
            input: probe.clone(),
            output: probe,
            freqs_hz: am.freqs_hz().to_vec(),
        },
    )
    .unwrap();
    let amref = r.quantity(modalflex::mbs::FrfQuantity::ApparentMass);
    let worst = (0..am.len())
        .map(|i| (am.values()[i] - amref[i]).norm() / amref[i].norm())
        .fold(0.0, f64::max);
    eprintln!(
        "rigid swept sine H1: worst {worst:e} over {} bins 30–250 Hz ({} steps, {:.2} s)",
        am.len(),
        tr.steps,
        tr.wall_s
    );
    assert!(worst < 0.02, "{worst}");
}
