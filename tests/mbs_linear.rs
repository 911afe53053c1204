//! Linear analyses of rigid models against closed forms: 1- and 2-DOF spring–mass–damper
//! FRFs (1e-10 relative), a rigid body on a 6D bushing (six closed-form frequencies), each
//! joint's null space, and the named errors of statics.

use std::f64::consts::PI;

use faer::c64;
use modalflex::mbs::bodies::{Body, BodyKind, MassProperties};
use modalflex::mbs::forces::{Bushing, ForceElement, SpringDamper};
use modalflex::mbs::frf::{FrfOptions, Probe, frf, frf_dense};
use modalflex::mbs::joints::{Axis, Joint, JointSpring};
use modalflex::mbs::linearise::linearise;
use modalflex::mbs::modes::modes;
use modalflex::mbs::statics::{StaticOptions, solve_statics};
use modalflex::mbs::{MbsError, SystemBuilder};
use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};

fn sphere(name: &str, m: f64, x: f64) -> Body {
    Body {
        name: name.into(),
        kind: BodyKind::Rigid(MassProperties {
            mass: m,
            com: Vector3::zeros(),
            inertia: Matrix3::identity() * 1e-4,
        }),
        placement: Isometry3::from_parts(
            Translation3::new(x, 0.0, 0.0),
            UnitQuaternion::identity(),
        ),
    }
}

/// Marker axes with z along world x.
fn z_along_x() -> Matrix3<f64> {
    Matrix3::from_columns(&[Vector3::y(), Vector3::z(), Vector3::x()])
}

/// Masses along x on prismatic joints; springs-dampers ground–m1 (k1, c1), m1–m2 (k2, c2).
fn two_dof(m1: f64, m2: f64, k1: f64, c1: f64, k2: f64, c2: f64) -> modalflex::mbs::System {
    let mut b = SystemBuilder::new();
    b.add_body(sphere("m1", m1, 0.1)).unwrap();
    b.add_body(sphere("m2", m2, 0.2)).unwrap();
    b.add_marker("ground", "a", Vector3::zeros(), Matrix3::identity())
        .unwrap();
    for (name, x) in [("m1", 0.1), ("m2", 0.2)] {
        let g = b
            .add_marker(
                "ground",
                &format!("rail_{name}"),
                Vector3::new(x, 0.0, 0.0),
                z_along_x(),
            )
            .unwrap();
        let m = b
            .add_marker(name, "rail", Vector3::zeros(), z_along_x())
            .unwrap();
        b.add_joint(Joint::prismatic(&format!("p_{name}"), g, m))
            .unwrap();
    }
    let (a, p1, p2) = (
        b.marker("ground.a").unwrap(),
        b.marker("m1.cm").unwrap(),
        b.marker("m2.cm").unwrap(),
    );
    for (n, i, j, k, c) in [("s1", a, p1, k1, c1), ("s2", p1, p2, k2, c2)] {
        b.add_force(ForceElement::SpringDamper(SpringDamper {
            name: n.into(),
            i,
            j,
            stiffness: k,
            damping: c,
            free_length: None,
        }))
        .unwrap();
    }
    b.build().unwrap()
}

fn freqs() -> Vec<f64> {
    (2..=200).map(|i| i as f64 * 0.5).collect()
}

#[test]
fn one_dof_frf_equals_closed_form() {
    // m2 → 0 is not allowed; a 1-DOF system: m1 only (k2 = c2 = 0 leaves m2 free, so drop it).
    let mut b = SystemBuilder::new();
    b.add_body(sphere("m", 2.0, 0.1)).unwrap();
    let g = b
        .add_marker("ground", "rail", Vector3::new(0.1, 0.0, 0.0), z_along_x())
        .unwrap();
    let m = b
        .add_marker("m", "rail", Vector3::zeros(), z_along_x())
        .unwrap();
    b.add_joint(Joint::prismatic("p", g, m)).unwrap();
    let a = b
        .add_marker("ground", "a", Vector3::zeros(), Matrix3::identity())
        .unwrap();
    let pm = b.marker("m.cm").unwrap();
    b.add_force(ForceElement::SpringDamper(SpringDamper {
        name: "s".into(),
        i: a,
        j: pm,
        stiffness: 3.0e4,
        damping: 5.0,
        free_length: None,
    }))
    .unwrap();
    let sys = b.build().unwrap();
    let eq = solve_statics(&sys, &StaticOptions::default()).unwrap();
    let lin = linearise(&sys, &eq).unwrap();
    let probe = Probe {
        marker: pm,
        direction: Vector3::x(),
        rotational: false,
    };
    let r = frf(
        &sys,
        &lin,
        &FrfOptions {
            input: probe.clone(),
            output: probe,
            freqs_hz: freqs(),
        },
    )
    .unwrap();
    for (f, h) in r.freqs_hz.iter().zip(&r.receptance) {
        let w = 2.0 * PI * f;
        let exact = c64::new(1.0, 0.0) / c64::new(3.0e4 - 2.0 * w * w, 5.0 * w);
        assert!(
            (h - exact).norm() <= 1e-10 * exact.norm(),
            "{f} Hz: {h} vs {exact}"
        );
    }
}

#[test]
fn two_dof_impedance_equals_closed_form() {
    let (m1, m2, k1, c1, k2, c2) = (1.0, 0.5, 1.0e4, 2.0, 5.0e3, 1.0);
    let sys = two_dof(m1, m2, k1, c1, k2, c2);
    let eq = solve_statics(&sys, &StaticOptions::default()).unwrap();
    assert_eq!(eq.iterations, 0);
    let lin = linearise(&sys, &eq).unwrap();
    let p1 = sys.marker("m1.cm").unwrap();
    let probe = Probe {
        marker: p1,
        direction: Vector3::x(),
        rotational: false,
    };
    let opts = FrfOptions {
        input: probe.clone(),
        output: probe,
        freqs_hz: freqs(),
    };
    let r = frf(&sys, &lin, &opts).unwrap();
    let d = frf_dense(&sys, &lin, &opts).unwrap();
    let z = r.quantity(modalflex::mbs::FrfQuantity::Impedance);
    for (i, f) in r.freqs_hz.iter().enumerate() {
        let w = 2.0 * PI * f;
        let jw = c64::new(0.0, w);
        // Driving point at m1: x1/F = D22 / (D11 D22 − D12²).
        let d11 = c64::new(k1 + k2 - w * w * m1, w * (c1 + c2));
        let d22 = c64::new(k2 - w * w * m2, w * c2);
        let d12 = c64::new(-k2, -w * c2);
        let h = d22 / (d11 * d22 - d12 * d12);
        let zex = c64::new(1.0, 0.0) / (jw * h);
        assert!((z[i] - zex).norm() <= 1e-10 * zex.norm(), "{f} Hz");
        assert!((d.receptance[i] - h).norm() <= 1e-10 * h.norm());
    }
    let md = modes(&sys, &lin).unwrap();
    // Undamped: det(K − ω²M) = 0.
    let (a, bq, c) = (m1 * m2, -(m1 * k2 + m2 * (k1 + k2)), k1 * k2);
    let disc = (bq * bq - 4.0 * a * c).sqrt();
    let w1 = ((-bq - disc) / (2.0 * a)).sqrt() / (2.0 * PI);
    let w2 = ((-bq + disc) / (2.0 * a)).sqrt() / (2.0 * PI);
    assert_eq!(md.frequencies_hz.len(), 2);
    assert!((md.frequencies_hz[0] - w1).abs() < 1e-10 * w1);
    assert!((md.frequencies_hz[1] - w2).abs() < 1e-10 * w2);
    let dm = md.damped.unwrap();
    assert_eq!(dm.len(), 2);
    assert!((dm[0].frequency_hz - w1).abs() < 1e-3 * w1 && dm[0].damping_ratio > 0.0);
}

#[test]
fn rigid_body_on_bushing_has_six_closed_form_frequencies() {
    let mut b = SystemBuilder::new();
    let (m, jj) = (0.3, [2e-4, 3e-4, 4e-4]);
    b.add_body(Body {
        name: "b".into(),
        kind: BodyKind::Rigid(MassProperties {
            mass: m,
            com: Vector3::zeros(),
            inertia: Matrix3::from_diagonal(&Vector3::from(jj)),
        }),
        placement: Isometry3::from_parts(
            Translation3::new(0.0, 0.05, 0.0),
            UnitQuaternion::identity(),
        ),
    })
    .unwrap();
    let g = b
        .add_marker(
            "ground",
            "bush",
            Vector3::new(0.0, 0.05, 0.0),
            Matrix3::identity(),
        )
        .unwrap();
    let cm = b.marker("b.cm").unwrap();
    let k = [1e4, 2e4, 3e4, 5.0, 7.0, 11.0];
    b.add_force(ForceElement::Bushing(Bushing::diagonal(
        "bu", g, cm, k, [0.0; 6],
    )))
    .unwrap();
    let sys = b.build().unwrap();
    let eq = solve_statics(&sys, &StaticOptions::default()).unwrap();
    let lin = linearise(&sys, &eq).unwrap();
    let md = modes(&sys, &lin).unwrap();
    let mut exact: Vec<f64> = (0..6)
        .map(|i| (k[i] / if i < 3 { m } else { jj[i - 3] }).sqrt() / (2.0 * PI))
        .collect();
    exact.sort_by(f64::total_cmp);
    for (a, e) in md.frequencies_hz.iter().zip(&exact) {
        assert!((a - e).abs() < 1e-9 * e, "{a} vs {e}");
    }
}

#[test]
fn each_joint_leaves_exactly_its_free_motions() {
    // Body on ground through a joint at a marker 0.1 m from its centre of mass, in a rotated
    // frame; the null space of G in body coordinates must be the free relative motions.
    let rot = UnitQuaternion::from_euler_angles(0.3, -0.2, 0.5);
    for (kind, free) in [
        ("fixed", vec![]),
        ("revolute", vec![Axis::Rz]),
        ("universal", vec![Axis::Rx, Axis::Ry]),
        ("prismatic", vec![Axis::Z]),
        ("spherical", vec![Axis::Rx, Axis::Ry, Axis::Rz]),
    ] {
        let mut b = SystemBuilder::new();
        b.add_body(Body {
            name: "b".into(),
            kind: BodyKind::Rigid(MassProperties {
                mass: 1.0,
                com: Vector3::zeros(),
                inertia: Matrix3::identity() * 1e-3,
            }),
            placement: Isometry3::identity(),
        })
        .unwrap();
        let r = rot.to_rotation_matrix().into_inner();
        let p = Vector3::new(0.1, 0.0, 0.0);
        let gm = b.add_marker("ground", "j", p, r).unwrap();
        let bm = b.add_marker("b", "j", p, r).unwrap();
        b.add_joint(Joint::by_kind(kind, "j", gm, bm).unwrap())
            .unwrap();
        // Springs on all free axes so that statics and linearisation are regular.
        let sys = b.build().unwrap();
        let st = sys.initial_state();
        let lin =
            modalflex::mbs::linearise::linearise_at(&sys, &st, &vec![0.0; sys.n_constraints()])
                .unwrap();
        let n = &lin.null;
        assert_eq!(n.ncols(), free.len(), "{kind}");
        // Expected motion of each free axis: translation along the marker axis (world r·e),
        // or rotation about the marker axis through the marker point: δθ_body = Rᵀ(r e) = r e
        // (body at identity), δx = (r e) × (com − p).
        for a in &free {
            let e = r.column(a.index() % 3).into_owned();
            let mut v = [0.0; 6];
            if a.is_rotation() {
                let dx = e.cross(&(-p));
                v[..3].copy_from_slice(dx.as_slice());
                v[3..].copy_from_slice(e.as_slice());
            } else {
                v[..3].copy_from_slice(e.as_slice());
            }
            // Projection onto span(N) recovers v (for the cardan, rx is A's x and ry B's y:
            // at the assembly both are marker axes).
            let mut proj = [0.0; 6];
            for j in 0..n.ncols() {
                let d: f64 = (0..6).map(|i| n[(i, j)] * v[i]).sum();
                for i in 0..6 {
                    proj[i] += d * n[(i, j)];
                }
            }
            let err: f64 = (0..6).map(|i| (proj[i] - v[i]).powi(2)).sum::<f64>().sqrt();
            assert!(err < 1e-12, "{kind}: axis {} not free ({err})", a.name());
        }
    }
}

#[test]
fn unrestrained_motion_is_named() {
    // Two masses, no spring between m1 and m2 and no rail stiffness on m2: m2 is free along x.
    let sys = two_dof(1.0, 0.5, 1e4, 0.0, 0.0, 0.0);
    let e = solve_statics(&sys, &StaticOptions::default()).unwrap_err();
    assert!(matches!(e, MbsError::Unrestrained { .. }));
    let s = e.to_string();
    assert!(
        s.contains("body `m2` translation along x is unrestrained"),
        "{s}"
    );
}

#[test]
fn joint_spring_needs_a_free_axis_and_cardan_axes_must_be_orthogonal() {
    let j = Joint::revolute(
        "hinge",
        modalflex::mbs::MarkerId(0),
        modalflex::mbs::MarkerId(1),
    );
    let e = j
        .with_spring(JointSpring {
            axis: Axis::Rx,
            stiffness: 1.0,
            damping: 0.0,
            neutral: 0.0,
        })
        .unwrap_err()
        .to_string();
    assert!(e.contains("joint `hinge`") && e.contains("`rx`"), "{e}");
    let e = modalflex::mbs::joints::check_cardan_axes("mcp", [1.0, 0.0, 0.0], [0.1, 1.0, 0.0])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("joint `mcp`") && e.contains("non-orthogonal cardan axes"),
        "{e}"
    );
    // Through markers: x of the first and y of the second marker not orthogonal → not assembled.
    let mut b = SystemBuilder::new();
    b.add_body(sphere("p", 0.1, 0.0)).unwrap();
    let g = b
        .add_marker("ground", "m", Vector3::zeros(), Matrix3::identity())
        .unwrap();
    let r = UnitQuaternion::from_euler_angles(0.0, 0.0, 0.2)
        .to_rotation_matrix()
        .into_inner();
    let p = b.add_marker("p", "m", Vector3::zeros(), r).unwrap();
    b.add_joint(Joint::universal("mcp", g, p)).unwrap();
    let e = b.build().unwrap_err().to_string();
    assert!(
        e.contains("joint `mcp` is not assembled") && e.contains("not orthogonal"),
        "{e}"
    );
}
