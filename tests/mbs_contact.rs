//! Contact of a massless handle (40 mm, on a prismatic joint, 10 N preload) with a sphere and
//! a cylinder on bodies mounted on bushings: static force balance below 1e-9 N, the
//! linearised contact stiffness k·e·δ^(e−1) in the frequency response, and lift-off in time
//! integration.

use modalflex::mbs::bodies::{Body, BodyKind, MassProperties};
use modalflex::mbs::contact::{Contact, ContactLaw, ContactShape};
use modalflex::mbs::forces::{Bushing, ForceElement, LoadFrame, PointLoad, Signal};
use modalflex::mbs::frf::{FrfOptions, Probe, frf};
use modalflex::mbs::integrate::{IntegratorOptions, OutputKind, TransientOutput, integrate};
use modalflex::mbs::joints::Joint;
use modalflex::mbs::linearise::linearise;
use modalflex::mbs::statics::{StaticOptions, solve_statics};
use modalflex::mbs::{System, SystemBuilder};
use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};

const LAW: ContactLaw = ContactLaw {
    stiffness: 2.0e6,
    exponent: 1.5,
    damping: 5.0,
    penetration_depth: 1e-4,
};

fn rigid(name: &str, m: f64, p: Vector3<f64>) -> Body {
    Body {
        name: name.into(),
        kind: BodyKind::Rigid(MassProperties {
            mass: m,
            com: Vector3::zeros(),
            inertia: Matrix3::identity() * 1e-6,
        }),
        placement: Isometry3::from_parts(Translation3::from(p), UnitQuaternion::identity()),
    }
}

/// Handle along z at the origin (massless, prismatic along y), pushed by `preload` N towards
/// +y; a sphere body (and optionally a cylinder body) above it on bushings to ground.
fn rig(preload: Signal, with_cylinder: bool) -> System {
    let mut b = SystemBuilder::new();
    b.add_body(Body {
        name: "handle".into(),
        kind: BodyKind::Massless,
        placement: Isometry3::identity(),
    })
    .unwrap();
    let ry = Matrix3::from_columns(&[Vector3::z(), Vector3::x(), Vector3::y()]); // z along world y
    let g = b
        .add_marker("ground", "slide", Vector3::zeros(), ry)
        .unwrap();
    let h = b
        .add_marker("handle", "slide", Vector3::zeros(), ry)
        .unwrap();
    b.add_joint(Joint::prismatic("slide", g, h)).unwrap();
    let axis = b.marker("handle.cm").unwrap();
    b.add_force(ForceElement::Load(PointLoad {
        name: "preload".into(),
        marker: axis,
        direction: Vector3::y(),
        torque: false,
        frame: LoadFrame::World,
        signal: preload,
    }))
    .unwrap();
    // Sphere straight above the axis, touching with 10 µm of penetration (a massless handle
    // needs a closed contact to be restrained at the start of Newton).
    let mut bodies = vec![(
        "tip",
        Vector3::new(0.0, 0.02 + 0.006 - 1e-5, 0.0),
        ContactShape::Sphere { radius: 0.006 },
    )];
    if with_cylinder {
        // Tilted, off-centre phalanx: the force then has x and z components too.
        bodies[0].1.x = 0.004;
        bodies.push((
            "phalanx",
            Vector3::new(-0.01, 0.02 + 0.005, 0.03),
            ContactShape::Cylinder {
                radius: 0.005,
                length: 0.03,
            },
        ));
    }
    for (name, p, shape) in bodies {
        b.add_body(rigid(name, 0.01, p)).unwrap();
        let gm = b
            .add_marker("ground", name, p, Matrix3::identity())
            .unwrap();
        let cm = b.marker(&format!("{name}.cm")).unwrap();
        b.add_force(ForceElement::Bushing(Bushing::diagonal(
            &format!("{name}_mount"),
            gm,
            cm,
            [3e3, 5e3, 4e3, 2.0, 2.0, 2.0],
            [1.0, 1.0, 1.0, 1e-3, 1e-3, 1e-3],
        )))
        .unwrap();
        // Cylinder axis along world x (marker z along x).
        let rot = if matches!(shape, ContactShape::Cylinder { .. }) {
            Matrix3::from_columns(&[Vector3::y(), Vector3::z(), Vector3::x()])
        } else {
            Matrix3::identity()
        };
        let sm = b
            .add_marker(name, "surface", Vector3::zeros(), rot)
            .unwrap();
        b.add_contact(Contact {
            name: format!("{name}_contact"),
            handle: axis,
            handle_radius: 0.02,
            handle_length: Some(0.12),
            other: sm,
            shape,
            law: LAW,
        })
        .unwrap();
    }
    b.build().unwrap()
}

#[test]
fn contact_statics_carry_the_10_n_preload() {
    let sys = rig(Signal::Constant(10.0), true);
    let eq = solve_statics(&sys, &StaticOptions::default()).unwrap();
    let cs = sys.contact_states(&eq.state);
    // The handle is massless and slides along y: the contact forces' y components carry the
    // preload exactly.
    let fy: f64 = cs.iter().map(|c| c.force * c.normal.y).sum();
    let balance = (fy - 10.0).abs();
    eprintln!(
        "iterations {}, residual {:e} N, contact forces {:?} N, balance {balance:e} N",
        eq.iterations,
        eq.residual,
        cs.iter().map(|c| c.force).collect::<Vec<_>>()
    );
    assert!(balance < 1e-9, "{balance}");
    assert!(cs.iter().all(|c| c.penetration > 0.0 && c.force > 0.0));
    // Each body's bushing carries its contact force (independent force balance per body).
    for (i, name) in ["tip", "phalanx"].iter().enumerate() {
        let b = sys.body_index(name).unwrap();
        let disp = eq.state.x[b] - sys.bodies[b].placement.translation.vector;
        let fmount = Vector3::new(3e3 * disp.x, 5e3 * disp.y, 4e3 * disp.z);
        let fc = cs[i].normal * cs[i].force;
        assert!(
            (fmount - fc).norm() < 1e-6 * fc.norm(),
            "{name}: {fmount} vs {fc}"
        );
    }
}

#[test]
fn linearised_contact_stiffness_in_the_frequency_response() {
    let sys = rig(Signal::Constant(10.0), false);
    let eq = solve_statics(&sys, &StaticOptions::default()).unwrap();
    let c = sys.contact_states(&eq.state)[0];
    assert!((c.force - 10.0).abs() < 1e-9);
    let delta = c.penetration;
    let kc = LAW.stiffness * LAW.exponent * delta.powf(LAW.exponent - 1.0);
    let lin = linearise(&sys, &eq).unwrap();
    let p = Probe {
        marker: sys.marker("handle.cm").unwrap(),
        direction: Vector3::y(),
        rotational: false,
    };
    let r = frf(
        &sys,
        &lin,
        &FrfOptions {
            input: p.clone(),
            output: p,
            freqs_hz: vec![1e-3],
        },
    )
    .unwrap();
    // Quasi-static: the handle sees the contact spring in series with the mount's y stiffness
    // (the normal is along y at this contact: the sphere sits on top of the handle).
    let expected = 1.0 / kc + 1.0 / 5e3;
    let got = r.receptance[0].re;
    eprintln!("delta {delta:e} m, k_c {kc:e} N/m, receptance {got:e} vs {expected:e}");
    assert!(
        (got - expected).abs() < 1e-6 * expected,
        "{got} vs {expected}"
    );
}

#[test]
fn lift_off_in_time_integration() {
    // Preload 10 N, released to 0 between 0.02 and 0.03 s and re-applied at 0.06–0.07 s.
    let table = Signal::Table {
        t_s: vec![0.0, 0.02, 0.03, 0.06, 0.07],
        values: vec![10.0, 10.0, 0.0, 0.0, 10.0],
    };
    let sys = rig(table, false);
    let eq = solve_statics(&sys, &StaticOptions::default()).unwrap();
    let outs = vec![TransientOutput {
        name: "fc".into(),
        kind: OutputKind::Contact(0),
    }];
    // The massless handle with zero load has no restraint once the contact opens; this is an
    // error the integrator must report, not a silent NaN.
    let opts = IntegratorOptions {
        duration_s: 0.1,
        step_s: 1e-4,
        ..Default::default()
    };
    let r = integrate(&sys, &eq.state, &opts, &outs);
    let e = r.unwrap_err().to_string();
    assert!(
        e.contains("singular iteration matrix") || e.contains("did not converge"),
        "{e}"
    );
    // With a small handle mass the contact lifts off and closes again.
    let mut b = sys.clone();
    let h = b.body_index("handle").unwrap();
    b.bodies[h].kind = BodyKind::Rigid(MassProperties {
        mass: 0.05,
        com: Vector3::zeros(),
        inertia: Matrix3::identity() * 1e-5,
    });
    let tr = integrate(&b, &eq.state, &opts, &outs).unwrap();
    let fc = tr.column("fc").unwrap();
    let open = fc.iter().filter(|f| **f == 0.0).count();
    eprintln!(
        "open steps {open} of {}, max force {}",
        fc.len(),
        fc.iter().cloned().fold(0.0, f64::max)
    );
    assert!(open > 50, "the contact never opened");
    assert!(fc[0] > 9.9, "{}", fc[0]);
    // It closes again once the preload is back (impacts, then bounces).
    let first_open = fc.iter().position(|f| *f == 0.0).unwrap();
    let reclosed = fc[first_open..]
        .iter()
        .position(|f| *f > 0.0)
        .map(|i| tr.t[first_open + i]);
    assert!(reclosed.is_some_and(|t| t > 0.06), "{reclosed:?}");
}
