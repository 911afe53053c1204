//! The grip rig: the whole 32-body hand closed on the handle — the palm and the pads of all
//! five digits pressing on it — with the impedance at the handle along each axis and the 3×3
//! impedance matrix (the hand paper measured the impedance of every finger and of the palm in
//! a grip; ISO 10819 defines the grip and push forces of such a test).
//!
//! Set-up (palm frame = world; x distal along the forearm axis, y radial, z dorsal):
//! - **Handle**: a massless cylinder of `handle.diameter` across the palm (its axis along y),
//!   `rig.grip_handle_x` along the palm from the palm bone's centre, pressed
//!   `rig.grip_penetration` into the palmar face. It is an instrumented handle split in the
//!   plane through its axis normal to the palm (as ISO 10819's grip-force handles are): the
//!   palm half `handle` is held by the drive (free in x, y, z, rotations held), the finger half
//!   `handle_fingers` slides on it along the palm normal against the grip-force sensor, a
//!   spring of `rig.handle_split_stiffness`. A contact belongs to the half its pad touches at
//!   assembly (the side of the split plane its pad centre lies on).
//! - **Hand**: [`super::build::build_hand`]'s bodies, joints and bushings; the palm bone is
//!   welded to the coupling dummy at the wrist end of the palm bone, which sits on the 3D
//!   spring-damper `rig.coupling_*` to ground (the arm), rotations held.
//! - **Posture**: every digit is closed on the handle: the flexion of each of its joints, base
//!   to tip, is solved so that its segment's wobbling mass (a sphere of its outer radius at the
//!   point of its axis nearest to the handle axis) presses `rig.grip_penetration` into the
//!   handle with the nearest point inside the segment, the segment closing onto the handle
//!   (more flexion, more penetration). Abductions stay the file's. The solved angles are the
//!   joints' posture and the neutral of their torques.
//! - **Grip force**: the flexor action is one activation angle added to the neutral of every
//!   digit joint's flexion torque (a uniform closing of the hand); it is found by a secant
//!   iteration over static equilibria so that the grip-force sensor reads `rig.grip_force`, as
//!   a subject holds a target grip force shown by the test's display (ISO 10819). By the static
//!   balance of the massless finger half along the palm normal, the contact forces on it sum
//!   to the sensor's force there — the grip force, shared by the contacts as statics decides.
//! - **Push**: a constant force `rig.push_force` on the palm half against the hand along −x: the
//!   hand pushes the handle along the forearm axis, the coupling springs carry it.
//! - **Skin on the handle**: frictionless contacts leave the handle free along its own axis;
//!   each pad holds it there with a spring-damper along the handle axis (`rig.pad_shear_*`, the
//!   pad's tissue in shear: the skin does not slide at vibration amplitudes).
//! - **Impedance**: the 3×3 receptance H of the handle's palm half (force along x, y, z in,
//!   displacement along x, y, z out) from the linearised model, the impedance matrix
//!   Z = (iωH)⁻¹ (N·s/m; Z_ij = F_i/v_j with the handle's other two translations held), and
//!   per direction d its driving-point entry Z_dd: the handle driven along d and guided in the
//!   two other directions, as a shaker's handle is.

use std::collections::BTreeMap;
use std::time::Instant;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

use super::build::{
    Builder, FileLayout, HandError, HandModel, PalmDummy, Variant, body_name, palm, parr, z_onto,
};
use super::compare::{ReducedSet, StageTimes, VariantRun, build_system};
use super::geometry::{HandGeometry, HandSegment, hand_geometry_posed};
use super::params::{FINGER_SEGMENTS, FINGERS, HandParams, THUMB_SEGMENTS};
use crate::biodyn::{FrequencyResponse, ResponseKind, c64};
use crate::mbs::System;
use crate::mbs::frf::{Probe, frf_matrix};
use crate::mbs::joints::Axis;
use crate::mbs::linearise::linearise;
use crate::mbs::model::{ForceSpec, JointSpec, JointSpringSpec, OneOrSix, SignalSpec, StaticsSpec};
use crate::mbs::statics::{StaticOptions, StaticResult, solve_statics_from};

/// Static tolerance of the grip's equilibria (N, N·m) and of the grip-force calibration (the
/// sensor reads `rig.grip_force` to this): far below the grip force, and reachable in double
/// precision — the rigid hand's equilibria reach 1e-9 N, the flexible hand's (thousands of
/// modal coordinates, stiff bushings and the sensor) stall near 3e-9 N, so 1e-7 N there.
pub fn grip_tolerance(variant: Variant) -> f64 {
    match variant {
        Variant::Rigid => 1e-9,
        Variant::Flexible => 1e-7,
    }
}

/// The handle direction(s) of the grip's impedance (`--direction`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Direction {
    /// Along the forearm axis (palm x, distal), the default: the direction of ISO 10819's
    /// glove test and of the push.
    #[default]
    X,
    /// Along the handle axis (palm y, radial).
    Y,
    /// Along the palm normal (palm z, dorsal).
    Z,
    /// All three, with the 3×3 impedance matrix.
    All,
}

impl Direction {
    /// Every direction, in list order.
    pub const ALL: [Direction; 4] = [Direction::X, Direction::Y, Direction::Z, Direction::All];

    /// `x`, `y`, `z` or `all`.
    pub fn name(self) -> &'static str {
        match self {
            Direction::X => "x",
            Direction::Y => "y",
            Direction::Z => "z",
            Direction::All => "all",
        }
    }

    /// The direction named `name`, or an error naming the flag and the directions.
    pub fn parse(name: &str) -> Result<Direction, HandError> {
        Direction::ALL
            .into_iter()
            .find(|d| d.name() == name)
            .ok_or_else(|| {
                HandError::Option(format!(
                    "--direction: unknown direction `{name}`; the directions are {}",
                    Direction::ALL.map(|d| d.name()).join(", ")
                ))
            })
    }

    /// The world axes (0 = x, 1 = y, 2 = z) the impedance is reported along.
    pub fn axes(self) -> Vec<usize> {
        match self {
            Direction::X => vec![0],
            Direction::Y => vec![1],
            Direction::Z => vec![2],
            Direction::All => vec![0, 1, 2],
        }
    }
}

/// The name of world axis `i` (`x`, `y`, `z`).
pub fn axis_name(i: usize) -> &'static str {
    ["x", "y", "z"][i]
}

/// Which half of the split handle a contact presses on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Half {
    /// The palm half (`handle`, held by the drive).
    Palm,
    /// The finger half (`handle_fingers`, on the grip-force sensor).
    Finger,
}

impl Half {
    /// `palm` or `finger`.
    pub fn name(self) -> &'static str {
        match self {
            Half::Palm => "palm",
            Half::Finger => "finger",
        }
    }
}

/// One contact of the grip.
#[derive(Clone, Debug, PartialEq)]
pub struct GripContact {
    /// Contact name in the model (`WM_handle`).
    pub name: String,
    /// The half it presses on.
    pub half: Half,
    /// Penetration at assembly (m; negative: a gap).
    pub penetration: f64,
    /// A pad meant to press on the handle (false: a middle phalanx bridging it).
    pub pressed: bool,
}

/// The grip rig's geometry and what its runs need (palm frame = world, m, rad).
#[derive(Clone, Debug, PartialEq)]
pub struct GripGeometry {
    /// Handle axis point (m).
    pub handle_centre: [f64; 3],
    /// Handle axis direction (unit; palm y).
    pub handle_axis: [f64; 3],
    /// The grip axis: the palm normal from the handle towards the palm (unit; palm z), the
    /// direction of the split handle's sensor.
    pub grip_axis: [f64; 3],
    /// The contacts and their halves.
    pub contacts: Vec<GripContact>,
    /// Solved flexion of every digit joint (deg), by posture key (`index.mcp.flexion_deg`).
    pub posture_deg: BTreeMap<String, f64>,
    /// Digit-joint torques that the activation sets: (joint name in the model, spring axis,
    /// neutral at zero activation in rad, neutral shift per newton of activation in rad/N).
    pub activation_springs: Vec<(String, String, f64, f64)>,
    /// The activation the model was built with (N: the force its joint torques hold on every
    /// digit pad in the closed posture).
    pub activation_n: f64,
}

/// The statics and impedances of one variant on the grip rig.
#[derive(Clone, Debug)]
pub struct GripRun {
    /// The direction(s) reported.
    pub direction: Direction,
    /// Driving-point impedance Z_dd (N·s/m) along each reported axis d, with the handle's
    /// other two translations held.
    pub impedances: Vec<(usize, FrequencyResponse)>,
    /// `--direction all`: the impedance matrix Z (N·s/m) per frequency, `[i][j]` = force
    /// along axis i per velocity along axis j.
    pub matrix: Option<Vec<[[c64; 3]; 3]>>,
    /// Resonance (|Z_dd| minimum, Hz) per reported axis.
    pub resonance_hz: Vec<(usize, f64)>,
    /// Force of the grip-force sensor at the equilibrium (N): the grip force.
    pub grip_force_n: f64,
    /// Sum over the finger half's contacts of their force on the handle along the grip axis
    /// (N): equals the sensor's force by the half's static balance.
    pub finger_half_contacts_n: f64,
    /// Minus the sum over the palm half's contacts of their force on the handle along the grip
    /// axis (N): the same squeeze seen from the palm half.
    pub palm_half_contacts_n: f64,
    /// Push force of the parameters (N).
    pub push_force_n: f64,
    /// Sum of every contact and pad-shear force on the handle (N, world): equals the push the
    /// drive holds, `rig.push_force` along +x, at the equilibrium.
    pub handle_load_n: [f64; 3],
    /// Force of the coupling springs on the hand (N, world): the arm's reaction to the push.
    pub coupling_force_n: [f64; 3],
    /// Activation found (N: the force its joint torques hold on every digit pad in the
    /// closed posture).
    pub activation_n: f64,
    /// Static solves of the calibration.
    pub calibration_solves: usize,
    /// Each contact's half (name, `palm` | `finger`), in model order.
    pub halves: Vec<(String, &'static str)>,
}

/// Signed distance of the handle axis from a segment's axis line, on the segment's palmar
/// side (m), and the position along the segment (m from its proximal joint) of its point
/// nearest to the handle axis. `None` when the two axes are parallel.
fn pad_distance(seg: &HandSegment, c: &Point3<f64>, a: &Vector3<f64>) -> Option<(f64, f64)> {
    let p0 = Point3::from(seg.frame.translation.vector);
    let u = seg.frame.rotation * Vector3::x();
    let palmar = seg.frame.rotation * -Vector3::z();
    let w = u.cross(a);
    if w.norm() < 1e-9 {
        return None;
    }
    let mut w = w.normalize();
    if w.dot(&palmar) < 0.0 {
        w = -w;
    }
    let d = c - p0;
    let ua = u.dot(a);
    let t = (d.dot(&u) - d.dot(a) * ua) / (1.0 - ua * ua);
    Some((d.dot(&w), t))
}

/// The pads of the grip: (digit, segment, the joint whose flexion closes it), thumb first,
/// base to tip. The thumb's metacarpal keeps the grip's CMC posture and does not touch.
fn grip_pads() -> Vec<(&'static str, &'static str, &'static str)> {
    let mut v = vec![
        ("thumb", THUMB_SEGMENTS[1], "mcp"),
        ("thumb", THUMB_SEGMENTS[2], "ip"),
    ];
    for f in FINGERS {
        for (s, j) in FINGER_SEGMENTS.into_iter().zip(["mcp", "pip", "dip"]) {
            v.push((f, s, j));
        }
    }
    v
}

/// Where the handle sits and the posture closing every digit on it.
struct GripPlacement {
    r_handle: f64,
    centre: Point3<f64>,
    axis: Vector3<f64>,
    grip_axis: Vector3<f64>,
    posture: BTreeMap<String, f64>,
    geometry: HandGeometry,
    /// Per segment key on the handle: the dummy position along its tube (m) and whether it is
    /// a pad meant to press (false: a middle phalanx bridging the handle with a clearance).
    pads: BTreeMap<String, (f64, bool)>,
}

impl GripPlacement {
    fn new(p: &HandParams) -> Result<Self, HandError> {
        let r_handle = 0.5 * p.v("handle.diameter");
        let t_palm = p.v("palm.thickness");
        let delta = p.v("rig.grip_penetration");
        let centre = Point3::new(
            p.v("rig.grip_handle_x"),
            0.0,
            -(0.5 * t_palm + r_handle - delta),
        );
        let axis = Vector3::y();
        let grip_axis = Vector3::z();
        let mut posture = BTreeMap::new();
        for a in ["flexion", "abduction"] {
            posture.insert(
                format!("thumb.cmc.{a}_deg"),
                p.v(&format!("rig.grip_thumb_cmc_{a}_deg")),
            );
        }
        let mut pads = BTreeMap::new();
        let clearance = p.v("rig.grip_middle_clearance");
        for (digit, seg, joint) in grip_pads() {
            let key = format!("{digit}.{joint}.flexion_deg");
            let seg_key = format!("{digit}.{seg}");
            let cardan = joint == "mcp" || joint == "cmc";
            // A long finger's middle phalanx bridges the handle between its proximal and
            // distal pads, `rig.grip_middle_clearance` off it.
            let bridge = digit != "thumb" && seg == "middle";
            let d = if bridge { -clearance } else { delta };
            let (theta, foot) = close_on_handle(
                p,
                &mut posture,
                &key,
                &seg_key,
                cardan,
                &centre,
                &axis,
                r_handle,
                d,
            )?;
            posture.insert(key, theta);
            pads.insert(seg_key, (foot, !bridge));
        }
        let geometry = hand_geometry_posed(p, &posture);
        Ok(GripPlacement {
            r_handle,
            centre,
            axis,
            grip_axis,
            posture,
            geometry,
            pads,
        })
    }
}

/// Solves the flexion (deg) of the joint `key` that closes segment `seg_key` on the handle:
/// the pad's penetration equals `delta` with its nearest point inside the segment (5–95 % of
/// its tube) and the segment closing onto the handle. Cardans stay below 85° (their flexion is
/// the second cardan angle, singular at 90°). Returns the angle and the pad position (m).
#[allow(clippy::too_many_arguments)]
fn close_on_handle(
    p: &HandParams,
    posture: &mut BTreeMap<String, f64>,
    key: &str,
    seg_key: &str,
    cardan: bool,
    c: &Point3<f64>,
    a: &Vector3<f64>,
    r_handle: f64,
    delta: f64,
) -> Result<(f64, f64), HandError> {
    let mut eval = |deg: f64| -> Option<(f64, f64, f64)> {
        posture.insert(key.to_string(), deg);
        let g = hand_geometry_posed(p, posture);
        let seg = g.segment(seg_key)?;
        let (s, t) = pad_distance(seg, c, a)?;
        let target = r_handle + 0.5 * seg.outer_diameter - delta;
        Some((s - target, t, seg.tube_length))
    };
    let (lo, hi) = (-60.0, if cardan { 85.0 } else { 150.0 });
    let step = 0.25;
    let mut prev: Option<(f64, f64)> = None;
    let mut found = None;
    let mut th = lo;
    while th <= hi + 1e-12 {
        if let Some((f, t, len)) = eval(th) {
            if let Some((th0, f0)) = prev
                && f0 > 0.0
                && f <= 0.0
                && t > 0.05 * len
                && t < 0.95 * len
            {
                found = Some((th0, th));
                break;
            }
            prev = Some((th, f));
        } else {
            prev = None;
        }
        th += step;
    }
    let (mut a0, mut a1) = found.ok_or_else(|| {
        HandError::Geometry(format!(
            "grip: no flexion of `{key}` closes `{seg_key}` on the handle (its pad never reaches `rig.grip_penetration` with its nearest point on the segment): check `rig.grip_handle_x`, `handle.diameter` and the segment lengths"
        ))
    })?;
    for _ in 0..80 {
        let m = 0.5 * (a0 + a1);
        match eval(m) {
            Some((f, _, _)) if f > 0.0 => a0 = m,
            _ => a1 = m,
        }
    }
    let th = 0.5 * (a0 + a1);
    let (_, t, _) = eval(th).ok_or_else(|| HandError::Geometry(format!("grip: `{key}`")))?;
    Ok((th, t))
}

/// Builds the grip rig at the activation calibrated on its rigid variant (the flexible run of
/// [`run_grip`] calibrates its own, starting there). The model is named `grip-rig-VARIANT`.
pub fn build_grip_rig(
    p: &HandParams,
    variant: Variant,
    files: &FileLayout,
) -> Result<HandModel, HandError> {
    let rigid = build_grip_model(p, Variant::Rigid, files, 0.0)?;
    let mut sys = build_system(p, &rigid, &ReducedSet::default())?;
    let grip = rigid.grip.as_ref().expect("a grip model");
    let (_, a, _) = calibrate(p, &mut sys, grip, Variant::Rigid, 0.0)?;
    build_grip_model(p, variant, files, a)
}

/// Builds the grip rig at the activation `activation` (N): its digit-joint torques, as
/// neutral-angle shifts of their springs, hold that force on every digit pad in the closed
/// posture.
pub fn build_grip_model(
    p: &HandParams,
    variant: Variant,
    files: &FileLayout,
    activation: f64,
) -> Result<HandModel, HandError> {
    let place = GripPlacement::new(p)?;
    let g = &place.geometry;
    let mut b = Builder::new(p, variant, files, "grip-rig");
    b.model.statics = Some(StaticsSpec {
        tolerance: grip_tolerance(variant),
        max_iterations: 300,
    });
    // The hand's base: the wrist end of the palm bone on the coupling spring-damper.
    let wrist = Point3::new(-0.5 * p.v("palm.bone_length"), 0.0, 0.0);
    b.coupling_dummy(wrist);
    // The palm's contact: a sphere of half the palm's thickness centred in its mid-plane under
    // the handle axis, so that its surface is the palmar face there.
    let t_palm = p.v("palm.thickness");
    let lt = g.palm_tissue[0];
    palm(
        &mut b,
        g,
        "coupling.palm",
        &[PalmDummy {
            name: "dummy",
            x: place.centre.x,
            patch_x: place.centre.x,
            half_length: 0.15 * lt,
            z: 0.0,
        }],
    )?;
    let mut pads = vec![(
        "palm_wm".to_string(),
        0.5 * t_palm,
        Point3::new(place.centre.x, 0.0, 0.0),
        true,
    )];
    for s in &g.segments {
        // A segment off the handle (the thumb's metacarpal) keeps its dummy mid-tube.
        let pad = place.pads.get(&s.key).copied();
        let (wm, _) = b.segment(s, pad.map_or(0.5 * s.tube_length, |p| p.0))?;
        if let Some((x, pressed)) = pad {
            pads.push((wm, 0.5 * s.outer_diameter, s.point([x, 0.0, 0.0]), pressed));
        }
    }
    for j in &g.joints {
        b.joint(j, &body_name(&j.parent), &body_name(&j.child));
    }
    // The flexor action: the joint torques that hold a force of 1 N on every digit pad in the
    // closed posture (each pad's force passes through the handle axis), from the moment of the
    // pads beyond each joint about its spring axes; the activation scales them.
    let digit_pads: Vec<(&HandSegment, Point3<f64>, Vector3<f64>)> = g
        .segments
        .iter()
        .filter_map(|s| {
            let (x, pressed) = *place.pads.get(&s.key)?;
            if !pressed {
                return None;
            }
            let r = s.point([x, 0.0, 0.0]);
            let d = r - place.centre;
            Some((s, r, (d - place.axis * d.dot(&place.axis)).normalize()))
        })
        .collect();
    let order = |seg: &HandSegment| {
        THUMB_SEGMENTS
            .iter()
            .chain(FINGER_SEGMENTS.iter())
            .position(|n| *n == seg.segment)
            .map(|i| if seg.digit == "thumb" { i } else { i - 3 })
            .unwrap_or(0)
    };
    let mut springs = Vec::new();
    for j in &g.joints {
        let child = g
            .segment(&j.child)
            .ok_or_else(|| HandError::Geometry(format!("grip: no segment {}", j.child)))?;
        let p_j = Point3::from(j.frame.translation.vector);
        let moment = digit_pads
            .iter()
            .filter(|(s, _, _)| s.digit == child.digit && order(s) >= order(child))
            .fold(Vector3::zeros(), |m, (_, r, n)| m + (r - p_j).cross(n));
        let moment = if child.digit == "thumb" {
            moment * p.v("rig.grip_thumb_share")
        } else {
            moment
        };
        let q = j.frame.rotation;
        let axes: Vec<(&str, Vector3<f64>, String)> = match j.kind {
            super::geometry::JointKind::Cardan => vec![
                ("rx", q * Vector3::z(), format!("{}.k_abduction", j.name)),
                (
                    "ry",
                    q * (UnitQuaternion::from_axis_angle(&Vector3::z_axis(), j.abduction)
                        * Vector3::y()),
                    format!("{}.k_flexion", j.name),
                ),
            ],
            super::geometry::JointKind::Hinge => {
                vec![("rz", q * Vector3::y(), format!("{}.k_flexion", j.name))]
            }
        };
        let jn = j.name.replace('.', "_");
        for (axis, e, k) in axes {
            springs.push((jn.clone(), axis.to_string(), -moment.dot(&e) / p.v(&k)));
        }
    }
    let mut activation_springs = Vec::new();
    for (jn, axis, per_newton) in springs {
        let js = b
            .model
            .joints
            .iter_mut()
            .find(|js| js.name == jn)
            .ok_or_else(|| HandError::Geometry(format!("grip: no joint {jn}")))?;
        for s in js.springs.iter_mut().filter(|s| s.axis == axis) {
            activation_springs.push((jn.clone(), axis.clone(), s.neutral, per_newton));
            s.neutral += activation * per_newton;
        }
    }
    // The split handle: palm half on the drive, finger half on the grip-force sensor.
    handle_halves(&mut b, &place);
    let mut contacts = Vec::new();
    let g_axis = place.grip_axis;
    for (wm, radius, centre, pressed) in &pads {
        // The half the pad's centre faces: above or below the split plane.
        let half = if (centre - place.centre).dot(&g_axis) > 0.0 {
            Half::Palm
        } else {
            Half::Finger
        };
        let handle = match half {
            Half::Palm => "handle",
            Half::Finger => "handle_fingers",
        };
        let name = b.handle_contact(
            wm,
            "dummy",
            &format!("{handle}.axis"),
            *radius,
            place.r_handle,
        );
        // The palm's skin holds the handle along the forearm axis as well: frictionless
        // contacts leave nothing on the handle's wrist side to take the fingers' pull.
        let shear = if wm == "palm_wm" {
            let (k, c) = (
                p.v("rig.palm_shear_stiffness"),
                p.v("rig.palm_shear_damping"),
            );
            ([k, 0.0, k], [c, 0.0, c])
        } else {
            let (k, c) = (p.v("rig.pad_shear_stiffness"), p.v("rig.pad_shear_damping"));
            ([0.0, 0.0, k], [0.0, 0.0, c])
        };
        pad_shear(&mut b, wm, handle, centre, &place.axis, shear);
        let rho = {
            let d = centre - place.centre;
            (d - place.axis * d.dot(&place.axis)).norm()
        };
        contacts.push(GripContact {
            name,
            half,
            penetration: place.r_handle + radius - rho,
            pressed: *pressed,
        });
    }
    let push = p.v("rig.push_force");
    if push > 0.0 {
        b.model.forces.push(ForceSpec {
            name: "push".into(),
            kind: "force".into(),
            marker: Some("handle.drive".into()),
            direction: Some([-1.0, 0.0, 0.0]),
            signal: Some(SignalSpec {
                kind: "constant".into(),
                value: Some(push),
                ..Default::default()
            }),
            ..Default::default()
        });
    }
    // `modalflex run` of an exported grip sweeps the driving point along x with the handle
    // free across it (the compare run holds it there: see the module docs).
    b.model.frf = Some(super::build::impedance_spec(
        p,
        "handle.drive",
        Vector3::x(),
    ));
    if let Some(d) = b.model.model.description.as_mut() {
        d.push_str(&format!(
            "; grip rig, activation {activation:.9} N (the force its flexor torques hold on every digit pad)"
        ));
    }
    let mut model = b.finish(None);
    model.grip = Some(GripGeometry {
        handle_centre: parr(place.centre),
        handle_axis: [place.axis.x, place.axis.y, place.axis.z],
        grip_axis: [g_axis.x, g_axis.y, g_axis.z],
        contacts,
        posture_deg: place.posture.clone(),
        activation_springs,
        activation_n: activation,
    });
    Ok(model)
}

/// The split handle: massless halves, the palm half on a joint to ground free in x, y, z
/// (rotations held: the drive), the finger half on a prismatic joint along the grip axis with
/// the grip-force sensor's spring.
fn handle_halves(b: &mut Builder<'_>, place: &GripPlacement) {
    let at = Translation3::from(place.centre.coords);
    let world = Isometry3::from_parts(at, UnitQuaternion::identity());
    let along_axis = Isometry3::from_parts(at, z_onto(&place.axis));
    let along_grip = Isometry3::from_parts(at, z_onto(&place.grip_axis));
    for half in ["handle", "handle_fingers"] {
        b.model.bodies.push(crate::mbs::model::BodySpec {
            name: half.into(),
            kind: "massless".into(),
            position: Some(parr(place.centre)),
            ..Default::default()
        });
        b.marker(half, "axis", &along_axis);
    }
    b.marker("ground", "handle", &world);
    b.marker("handle", "drive", &world);
    b.model.joints.push(JointSpec {
        name: "handle_drive".into(),
        kind: "generic".into(),
        i: "ground.handle".into(),
        j: "handle.drive".into(),
        free: Some(vec!["x".into(), "y".into(), "z".into()]),
        springs: vec![],
    });
    b.marker("handle", "split", &along_grip);
    b.marker("handle_fingers", "split", &along_grip);
    b.model.joints.push(JointSpec {
        name: "handle_split".into(),
        kind: "prismatic".into(),
        i: "handle.split".into(),
        j: "handle_fingers.split".into(),
        free: None,
        springs: vec![JointSpringSpec {
            axis: "z".into(),
            stiffness: b.p.v("rig.handle_split_stiffness"),
            damping: 0.0,
            neutral: 0.0,
        }],
    });
}

/// A pad's tissue in shear on the handle: a bushing between the handle half and the pad's
/// dummy, its marker on the handle with z along the handle axis and x along the palm's x (the
/// forearm axis), with translational stiffness `k` (N/m) and damping `c` (N·s/m) along its
/// x, y, z and nothing across the normal or in rotation (the contact carries the normal).
fn pad_shear(
    b: &mut Builder<'_>,
    wm: &str,
    handle: &str,
    pad: &Point3<f64>,
    axis: &Vector3<f64>,
    (k, c): ([f64; 3], [f64; 3]),
) {
    let name = format!("{wm}_shear");
    let rot = UnitQuaternion::face_towards(axis, &Vector3::x());
    // face_towards: z onto `axis`, y onto the component of x across it; turn y to x.
    let rot =
        rot * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2);
    let at = Isometry3::from_parts(Translation3::from(pad.coords), rot);
    b.marker(handle, &name, &at);
    b.model.forces.push(ForceSpec {
        name: name.clone(),
        kind: "bushing".into(),
        i: Some(format!("{handle}.{name}")),
        j: Some(format!("{wm}.dummy")),
        stiffness: Some(OneOrSix::Six([k[0], k[1], k[2], 0.0, 0.0, 0.0])),
        damping: Some(OneOrSix::Six([c[0], c[1], c[2], 0.0, 0.0, 0.0])),
        ..Default::default()
    });
}

/// Index of the joint called `name`.
fn joint_index(sys: &System, name: &str) -> Result<usize, HandError> {
    sys.joints
        .iter()
        .position(|j| j.name == name)
        .ok_or_else(|| HandError::Geometry(format!("grip: no joint `{name}`")))
}

/// Sets the digit-joint torques of activation `activation` (N).
fn set_activation(sys: &mut System, grip: &GripGeometry, activation: f64) -> Result<(), HandError> {
    for (joint, axis, neutral, per_newton) in &grip.activation_springs {
        let ax = Axis::from_name(axis).expect("rx, ry or rz");
        let ji = joint_index(sys, joint)?;
        for s in sys.joints[ji].springs.iter_mut().filter(|s| s.axis == ax) {
            s.neutral = neutral + activation * per_newton;
        }
    }
    Ok(())
}

/// The grip-force sensor's force at a state (N): its spring's compression times stiffness.
fn sensor_force(sys: &System, st: &crate::mbs::system::State) -> Result<f64, HandError> {
    let ji = joint_index(sys, "handle_split")?;
    let s = sys.joint_coordinate(st, ji, Axis::Z);
    let k = sys.joints[ji]
        .springs
        .iter()
        .find(|sp| sp.axis == Axis::Z)
        .map_or(0.0, |sp| sp.stiffness);
    Ok(k * s)
}

/// Finds the activation (N) at which the grip-force sensor reads `rig.grip_force`, by a
/// secant iteration over static equilibria (each one started from the last), beginning at
/// `start`. Returns the equilibrium, the activation and the number of static solves; `sys`
/// is left at that activation.
pub fn calibrate(
    p: &HandParams,
    sys: &mut System,
    grip: &GripGeometry,
    variant: Variant,
    start: f64,
) -> Result<(StaticResult, f64, usize), HandError> {
    let target = p.v("rig.grip_force");
    let tol = grip_tolerance(variant);
    let opts = StaticOptions {
        tolerance: tol,
        max_iterations: 300,
    };
    let mut solves = 0;
    let mut state = sys.initial_state();
    // Moves the equilibrium from the activation of `state` (`from`) to `to`, in steps that
    // halve when Newton fails from the last equilibrium and double (up to 2 N) when it
    // converges: large steps of the activation do not always converge from the last grip.
    let mut reach = |sys: &mut System,
                     state: &mut crate::mbs::system::State,
                     from: f64,
                     to: f64|
     -> Result<(StaticResult, f64), HandError> {
        let (mut at, mut step) = (from, 0.5f64);
        loop {
            let next = if (to - at).abs() <= step {
                to
            } else {
                at + step * (to - at).signum()
            };
            set_activation(sys, grip, next)?;
            solves += 1;
            match solve_statics_from(sys, state.clone(), &opts) {
                Ok(eq) => {
                    *state = eq.state.clone();
                    if next == to {
                        let g = sensor_force(sys, &eq.state)?;
                        return Ok((eq, g));
                    }
                    at = next;
                    step = (2.0 * step).min(2.0);
                }
                Err(_) if step > 1e-3 && next != at => step *= 0.5,
                Err(e) => return Err(e.into()),
            }
        }
    };
    let (mut eq0, mut g0) = reach(sys, &mut state, 0.0, 0.0)?;
    (eq0, g0) = if start != 0.0 {
        reach(sys, &mut state, 0.0, start)?
    } else {
        (eq0, g0)
    };
    let mut a0 = start;
    if (g0 - target).abs() <= tol {
        return Ok((eq0, a0, solves));
    }
    let n_finger = grip
        .contacts
        .iter()
        .filter(|c| c.half == Half::Finger && c.pressed)
        .count()
        .max(1);
    // A first step by the grip force's shortfall (each newton of activation adds about a
    // newton per finger-side pad), then secant steps (the grip force grows smoothly with the
    // activation while every pad stays pressed).
    let mut a1 = a0 + (target - g0) / n_finger as f64;
    let mut at = a0;
    for _ in 0..60 {
        let (eq1, g1) = reach(sys, &mut state, at, a1)?;
        at = a1;
        if (g1 - target).abs() <= tol {
            return Ok((eq1, a1, solves));
        }
        if !(g1 - g0).is_normal() {
            break;
        }
        let a2 = a1 + (target - g1) * (a1 - a0) / (g1 - g0);
        (a0, g0, eq0) = (a1, g1, eq1);
        a1 = a2;
    }
    let _ = eq0;
    Err(HandError::Geometry(format!(
        "grip: no activation of the digits' flexor torques makes the grip-force sensor read `rig.grip_force` = {target} N (last {g0:.6} N): the pads may lift off the handle; check the posture keys `rig.grip_*` and the joint stiffnesses"
    )))
}

/// The contacts at a state (name, penetration m, force N), the finger half's and the palm
/// half's squeeze along the grip axis (N) and the contacts' total force on the handle (N).
type HandleLoads = (Vec<(String, f64, f64)>, f64, f64, Vector3<f64>);

/// The contacts' forces on the handle at a state (see [`HandleLoads`]).
fn handle_loads(sys: &System, st: &crate::mbs::system::State, grip: &GripGeometry) -> HandleLoads {
    let g = Vector3::from(grip.grip_axis);
    let states = sys.contact_states(st);
    let mut finger = 0.0;
    let mut palm = 0.0;
    let mut total = Vector3::zeros();
    let mut out = Vec::new();
    for (s, c) in states.iter().zip(&sys.contacts) {
        // The normal points from the handle to the other body: the handle is pushed along −n.
        let on_handle = -s.normal * s.force;
        total += on_handle;
        match grip
            .contacts
            .iter()
            .find(|gc| gc.name == c.name)
            .map(|gc| gc.half)
        {
            Some(Half::Finger) => finger += on_handle.dot(&g),
            _ => palm -= on_handle.dot(&g),
        }
        out.push((c.name.clone(), s.penetration, s.force));
    }
    (out, finger, palm, total)
}

/// Runs one variant of the grip rig: build, calibrate the grip force, linearise, the 3×3
/// receptance and the impedance per `direction` over the rig's band.
pub fn run_grip(
    p: &HandParams,
    model: &HandModel,
    set: &ReducedSet,
    direction: Direction,
) -> Result<VariantRun, HandError> {
    let freqs = crate::mbs::model::FreqRange {
        start: p.v("rig.f_min"),
        stop: p.v("rig.f_max"),
        step: p.v("rig.f_step"),
    }
    .values()?;
    run_grip_at(p, model, set, direction, &freqs)
}

/// [`run_grip`] at the given frequencies (Hz).
pub fn run_grip_at(
    p: &HandParams,
    model: &HandModel,
    set: &ReducedSet,
    direction: Direction,
    freqs: &[f64],
) -> Result<VariantRun, HandError> {
    let grip = model
        .grip
        .as_ref()
        .ok_or_else(|| HandError::Geometry("not a grip model".into()))?;
    let mut timing = StageTimes::default();
    let t = Instant::now();
    let mut sys = build_system(p, model, set)?;
    timing.build = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let (eq, activation, solves) = calibrate(p, &mut sys, grip, model.variant, grip.activation_n)
        .map_err(|e| {
        HandError::Geometry(format!(
            "grip rig, {} variant: setting the grip force ({} N): {e}",
            model.variant.name(),
            p.v("rig.grip_force")
        ))
    })?;
    let grip_force = sensor_force(&sys, &eq.state)?;
    let (contact_forces, finger, palm, contacts_total) = handle_loads(&sys, &eq.state, grip);
    // The pad-shear bushings' pull on the handle: from the handle's static balance, the drive
    // holds what the contacts and shear springs together push (the push force).
    let shear = shear_load(&sys, &eq.state, model)?;
    let coupling = {
        let m = sys.marker("coupling.ground")?;
        let d = sys.marker_position(&eq.state, m) - sys.marker_position(&sys.initial_state(), m);
        Vector3::new(
            -p.v("rig.coupling_k_x") * d.x,
            -p.v("rig.coupling_k_y") * d.y,
            -p.v("rig.coupling_k_z") * d.z,
        )
    };
    timing.statics = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let lin = linearise(&sys, &eq)?;
    let drive = sys.marker("handle.drive")?;
    let probe = |i: usize| Probe {
        marker: drive,
        direction: Vector3::ith(i, 1.0),
        rotational: false,
    };
    // The 3×3 receptance: one dynamic stiffness and one LU per frequency for all nine pairs.
    let hm = frf_matrix(&sys, &lin, &[probe(0), probe(1), probe(2)], freqs)?;
    let h: Vec<[[c64; 3]; 3]> = hm
        .iter()
        .map(|m| std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)])))
        .collect();
    let mut zm = Vec::with_capacity(freqs.len());
    for (k, f) in freqs.iter().enumerate() {
        let jw = c64::new(0.0, 2.0 * std::f64::consts::PI * f);
        let y = h[k].map(|row| row.map(|v| jw * v));
        zm.push(inverse3(&y).ok_or_else(|| {
            HandError::Geometry(format!(
                "grip: the handle's mobility matrix is singular at {f} Hz (a handle direction the hand does not restrain)"
            ))
        })?);
    }
    let mut impedances = Vec::new();
    let mut resonance = Vec::new();
    for d in direction.axes() {
        let z = FrequencyResponse::new(
            ResponseKind::Impedance,
            freqs.to_vec(),
            zm.iter().map(|m| m[d][d]).collect(),
        )
        .map_err(|e| HandError::Geometry(e.to_string()))?;
        resonance.push((d, super::compare::resonance_hz(&z)));
        impedances.push((d, z));
    }
    timing.sweep = t.elapsed().as_secs_f64();
    let total = contacts_total + shear;
    let impedance = impedances[0].1.clone();
    Ok(VariantRun {
        variant: model.variant,
        resonance_hz: resonance[0].1,
        impedance,
        bodies: sys.bodies.len() - 1,
        dofs: sys.n_dofs(),
        reduced: set.bodies.values().map(|(_, i)| i.clone()).collect(),
        finger_mass_kg: model.mass_kg,
        statics_residual: eq.residual,
        statics_iterations: eq.iterations,
        contact_forces,
        timing,
        grip: Some(GripRun {
            direction,
            impedances,
            matrix: (direction == Direction::All).then_some(zm),
            resonance_hz: resonance,
            grip_force_n: grip_force,
            finger_half_contacts_n: finger,
            palm_half_contacts_n: palm,
            push_force_n: p.v("rig.push_force"),
            handle_load_n: [total.x, total.y, total.z],
            coupling_force_n: [coupling.x, coupling.y, coupling.z],
            activation_n: activation,
            calibration_solves: solves,
            halves: grip
                .contacts
                .iter()
                .map(|c| (c.name.clone(), c.half.name()))
                .collect(),
        }),
    })
}

/// The shear bushings' force on the handle (world, N): each one's stiffness times its
/// stretch in its handle marker's axes (their damping is idle at rest).
fn shear_load(
    sys: &System,
    st: &crate::mbs::system::State,
    model: &HandModel,
) -> Result<Vector3<f64>, HandError> {
    let mut total = Vector3::zeros();
    let st0 = sys.initial_state();
    for f in model
        .model
        .forces
        .iter()
        .filter(|f| f.name.ends_with("_shear"))
    {
        let (i, j) = (
            sys.marker(f.i.as_deref().unwrap_or_default())?,
            sys.marker(f.j.as_deref().unwrap_or_default())?,
        );
        let k = match f.stiffness {
            Some(OneOrSix::Six(k)) => Vector3::new(k[0], k[1], k[2]),
            _ => Vector3::zeros(),
        };
        let rel = |s: &crate::mbs::system::State| {
            sys.marker_frame(s, i).r.transpose()
                * (sys.marker_position(s, j) - sys.marker_position(s, i))
        };
        // The spring pulls the handle marker towards the pad by k times the stretch.
        let stretch = rel(st) - rel(&st0);
        total += sys.marker_frame(st, i).r * k.component_mul(&stretch);
    }
    Ok(total)
}

/// Inverse of a complex 3×3 matrix (`None` if singular to working precision).
fn inverse3(m: &[[c64; 3]; 3]) -> Option<[[c64; 3]; 3]> {
    let c = |i: usize, j: usize| {
        let (r0, r1) = ((i + 1) % 3, (i + 2) % 3);
        let (c0, c1) = ((j + 1) % 3, (j + 2) % 3);
        m[r0][c0] * m[r1][c1] - m[r0][c1] * m[r1][c0]
    };
    let det = m[0][0] * c(0, 0) + m[0][1] * c(0, 1) + m[0][2] * c(0, 2);
    let scale = m.iter().flatten().map(|v| v.norm()).fold(0.0, f64::max);
    if !(det.norm() > 1e-300 && det.norm() > 1e-14 * scale.powi(3)) {
        return None;
    }
    let mut out = [[c64::new(0.0, 0.0); 3]; 3];
    for (i, row) in out.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            // The inverse is the transposed cofactor matrix over the determinant.
            *v = c(j, i) / det;
        }
    }
    Some(out)
}

/// Builds, reduces (cache permitting) and runs one variant of the grip rig: the grip's
/// counterpart of [`super::compare::run_variant`].
pub fn run_grip_variant(
    p: &HandParams,
    variant: Variant,
    direction: Direction,
    cache: &std::path::Path,
    progress: &(dyn Fn(&str) + Sync),
) -> Result<VariantRun, HandError> {
    let files = super::compare::layout(cache);
    let model = build_grip_rig(p, variant, &files)?;
    let (set, meshing, reduction) = match variant {
        Variant::Rigid => (ReducedSet::default(), 0.0, 0.0),
        Variant::Flexible => super::compare::reduce_all(&model, progress)?,
    };
    super::compare::check_cutoff(p, &set, "`reduction.cutoff`")?;
    let mut run = run_grip(p, &model, &set, direction)?;
    run.timing.meshing = meshing;
    run.timing.reduction = reduction;
    Ok(run)
}

/// The grip part of `summary.json` for the runs of a comparison (`grip`): per variant the grip
/// statics and every contact's half, penetration and force; with `--direction all` also
/// `impedance_matrix` (see [`impedance_matrix_json`]).
pub fn summary(runs: &[VariantRun]) -> serde_json::Value {
    use serde_json::{Map, Value, json};
    let mut m = Map::new();
    for r in runs {
        let Some(g) = &r.grip else { continue };
        m.insert(
            r.variant.name().into(),
            json!({
                "direction": g.direction.name(),
                "grip_force_n": g.grip_force_n,
                "finger_half_contacts_n": g.finger_half_contacts_n,
                "palm_half_contacts_n": g.palm_half_contacts_n,
                "push_force_n": g.push_force_n,
                "handle_load_n": g.handle_load_n,
                "coupling_force_n": g.coupling_force_n,
                "activation_n": g.activation_n,
                "calibration_solves": g.calibration_solves,
                "resonance_hz": g.resonance_hz.iter().map(|(d, f)| (axis_name(*d).to_string(), json!(f))).collect::<Map<_, _>>(),
                "contacts": r.contact_forces.iter().map(|(n, d, f)| json!({
                    "name": n,
                    "half": g.halves.iter().find(|h| &h.0 == n).map_or("", |h| h.1),
                    "penetration_m": d,
                    "force_n": f,
                })).collect::<Vec<_>>(),
            }),
        );
    }
    Value::Object(m)
}

/// `impedance_matrix` of `summary.json` (`--direction all`): `{"unit": "N*s/m", "rows":
/// ["x","y","z"], "columns": ["x","y","z"], "freq_hz": [...], "rigid": Z, "flexible": Z}` with
/// `Z[k][i][j] = [re, im]`, the impedance matrix at `freq_hz[k]`: the force on the handle along
/// row axis i per unit velocity along column axis j, the other two translations held (its
/// diagonal is the per-direction impedance of `impedance_x.csv` …). `None` unless every run
/// has the matrix.
pub fn impedance_matrix_json(runs: &[VariantRun]) -> Option<serde_json::Value> {
    use serde_json::{Map, Value, json};
    let mut m = Map::new();
    m.insert("unit".into(), json!("N*s/m"));
    m.insert("rows".into(), json!(["x", "y", "z"]));
    m.insert("columns".into(), json!(["x", "y", "z"]));
    m.insert("freq_hz".into(), json!(runs.first()?.impedance.freqs_hz()));
    for r in runs {
        let z = r.grip.as_ref()?.matrix.as_ref()?;
        let v: Vec<Value> = z
            .iter()
            .map(|zk| json!(zk.map(|row| row.map(|c| [c.re, c.im]))))
            .collect();
        m.insert(r.variant.name().into(), Value::Array(v));
    }
    Some(Value::Object(m))
}
