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
