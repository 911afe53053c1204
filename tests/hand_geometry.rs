//! Hand geometry: forward kinematics and closed-form mass properties.

use modalflex::hand::HandParams;
use modalflex::hand::geometry::{
    block, block_with_cavity, hand_geometry, tube_mesh_to_segment, tube_x,
};
use nalgebra::{Point3, Vector3};

#[test]
fn straight_finger_lies_along_the_palm_axis() {
    let mut p = HandParams::defaults();
    for j in ["mcp", "pip", "dip"] {
        p.set(&format!("middle.{j}.flexion_deg"), 0.0).unwrap();
    }
    p.set("middle.mcp.abduction_deg", 0.0).unwrap();
    let g = hand_geometry(&p);
    let d = g.segment("middle.distal").unwrap();
    let tip = d.point([d.length, 0.0, 0.0]);
    let l: f64 = ["proximal", "middle", "distal"]
        .iter()
        .map(|s| p.get(&format!("middle.{s}.length")).unwrap())
        .sum();
    let x0 = 0.5 * p.get("palm.bone_length").unwrap();
    let y0 = p.get("middle.mcp.position_y").unwrap();
    assert!((tip - Point3::new(x0 + l, y0, 0.0)).norm() < 1e-14, "{tip}");
}

#[test]
fn flexion_turns_towards_the_palm_and_chains_add_up() {
    let mut p = HandParams::defaults();
    p.set("middle.mcp.flexion_deg", 90.0).unwrap();
    p.set("middle.mcp.abduction_deg", 0.0).unwrap();
    p.set("middle.pip.flexion_deg", 90.0).unwrap();
    p.set("middle.dip.flexion_deg", 0.0).unwrap();
    let g = hand_geometry(&p);
    let prox = g.segment("middle.proximal").unwrap();
    // After 90° at the MCP the proximal bone points palmar (−z).
    let dir = prox.frame.rotation * Vector3::x();
    assert!((dir - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-14);
    // After another 90° at the PIP the middle bone points back (−x).
    let mid = g.segment("middle.middle").unwrap();
    assert!((mid.frame.rotation * Vector3::x() - Vector3::new(-1.0, 0.0, 0.0)).norm() < 1e-14);
    // The middle bone starts where the proximal one ends.
    assert!((mid.point([0.0; 3]) - prox.point([prox.length, 0.0, 0.0])).norm() < 1e-15);
    assert_eq!(g.segments.len(), 15);
    assert_eq!(g.joints.len(), 15);
}

#[test]
fn tube_and_block_mass_properties_match_integration() {
    // Crude independent check: midpoint integration over a fine polar grid.
    let (l, od, id, rho) = (0.04, 0.02, 0.009, 1050.0);
    let mp = tube_x(l, od, id, rho);
    let (nr, nt, nx) = (200, 256, 200);
    let (mut m, mut ixx, mut iyy) = (0.0, 0.0, 0.0);
    for i in 0..nr {
        let r = 0.5 * id + (i as f64 + 0.5) * 0.5 * (od - id) / nr as f64;
        let dr = 0.5 * (od - id) / nr as f64;
        for j in 0..nt {
            let t = (j as f64 + 0.5) * std::f64::consts::TAU / nt as f64;
            for k in 0..nx {
                let x = (k as f64 + 0.5) * l / nx as f64 - 0.5 * l;
                let dm = rho * r * dr * (std::f64::consts::TAU / nt as f64) * (l / nx as f64);
                let (y, z) = (r * t.cos(), r * t.sin());
                m += dm;
                ixx += dm * (y * y + z * z);
                iyy += dm * (x * x + z * z);
            }
        }
    }
    assert!((mp.mass - m).abs() / m < 1e-9);
    assert!((mp.inertia[(0, 0)] - ixx).abs() / ixx < 1e-4);
    assert!((mp.inertia[(1, 1)] - iyy).abs() / iyy < 1e-4);
    let b = block([0.1, 0.08, 0.03], 1000.0);
    assert!((b.mass - 0.24).abs() < 1e-12);
    assert!((b.inertia[(2, 2)] - 0.24 * (0.01 + 0.0064) / 12.0).abs() < 1e-15);
    let c = block_with_cavity([0.1, 0.08, 0.03], [0.05, 0.04, 0.01], 1000.0);
    assert!((c.mass - (0.24 - 0.02)).abs() < 1e-12);
}

#[test]
fn tube_mesh_axes_map_to_the_segment() {
    let q = tube_mesh_to_segment();
    assert!((q * Vector3::z() - Vector3::x()).norm() < 1e-15);
    assert!((q * Vector3::x() + Vector3::z()).norm() < 1e-15);
    assert!((q * Vector3::y() - Vector3::y()).norm() < 1e-15);
}
