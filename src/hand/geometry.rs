//! Hand geometry from the parameters: the 16 bones with their wobbling masses, the 15 joints,
//! every frame placed by forward kinematics from the posture angles, and the closed-form mass
//! properties of the rigid shapes (solid cylinders for the finger bones, tubes for the finger
//! wobbling masses, a block for the palm bone and a block with a block cavity for the palm
//! wobbling mass).
//!
//! Frames (see the header of `models/hand/default.toml`): the palm frame has x distal, y radial,
//! z dorsal, origin at the centre of the palm bone block. Every segment frame has its origin at
//! the centre of the segment's proximal joint and x along its bone; the bone occupies
//! 0 ≤ x ≤ length. A cardan joint applies its abduction about the parent's z axis first, then
//! its flexion about the rotated y axis; a hinge applies flexion about y. Positive flexion turns
//! x towards −z (the palm).

use nalgebra::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector3};

use super::params::{FINGER_SEGMENTS, FINGERS, HandParams, THUMB_SEGMENTS};

/// Mass properties of a rigid shape: mass (kg), centre of mass (m) and inertia tensor about the
/// centre of mass (kg·m²), both in the frame the shape is described in.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MassProperties {
    /// Mass (kg).
    pub mass: f64,
    /// Centre of mass (m).
    pub com: Vector3<f64>,
    /// Inertia tensor about the centre of mass (kg·m²).
    pub inertia: Matrix3<f64>,
}

/// A solid cylinder along x from 0 to `length`, diameter `d` (m), density `rho` (kg/m³).
pub fn cylinder_x(length: f64, d: f64, rho: f64) -> MassProperties {
    tube_x(length, d, 0.0, rho)
}

/// A tube (hollow cylinder) along x from 0 to `length`, outer/inner diameters `od`, `id` (m),
/// density `rho` (kg/m³): m = ρπ(R² − r²)L, I_xx = m(R² + r²)/2, I_yy = I_zz =
/// m(3(R² + r²) + L²)/12.
pub fn tube_x(length: f64, od: f64, id: f64, rho: f64) -> MassProperties {
    let (r_o, r_i) = (0.5 * od, 0.5 * id);
    let s = r_o * r_o + r_i * r_i;
    let mass = rho * std::f64::consts::PI * (r_o * r_o - r_i * r_i) * length;
    let ia = 0.5 * mass * s;
    let it = mass * (3.0 * s + length * length) / 12.0;
    MassProperties {
        mass,
        com: Vector3::new(0.5 * length, 0.0, 0.0),
        inertia: Matrix3::from_diagonal(&Vector3::new(ia, it, it)),
    }
}

/// A solid box centred at the origin with edges (lx, ly, lz) (m), density `rho` (kg/m³).
pub fn block(l: [f64; 3], rho: f64) -> MassProperties {
    let mass = rho * l[0] * l[1] * l[2];
    let sq = l.map(|x| x * x);
    MassProperties {
        mass,
        com: Vector3::zeros(),
        inertia: Matrix3::from_diagonal(&Vector3::new(
            mass * (sq[1] + sq[2]) / 12.0,
            mass * (sq[0] + sq[2]) / 12.0,
            mass * (sq[0] + sq[1]) / 12.0,
        )),
    }
}

/// A box centred at the origin with a concentric box cavity: the difference of two blocks.
pub fn block_with_cavity(outer: [f64; 3], cavity: [f64; 3], rho: f64) -> MassProperties {
    let (o, c) = (block(outer, rho), block(cavity, rho));
    MassProperties {
        mass: o.mass - c.mass,
        com: Vector3::zeros(),
        inertia: o.inertia - c.inertia,
    }
}

/// The two kinds of joint of the hand.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JointKind {
    /// Hinge (DIP, PIP, thumb IP): flexion about the joint's y axis.
    Hinge,
    /// Cardan (MCP, CMC): abduction about z, then flexion about the rotated y axis.
    Cardan,
}

/// A joint between a parent body (a bone or the palm) and a child bone.
#[derive(Clone, Debug, PartialEq)]
pub struct HandJoint {
    /// Parameter prefix, e.g. `middle.mcp`.
    pub name: String,
    /// Hinge or cardan.
    pub kind: JointKind,
    /// Parent bone key (`palm` or a segment key such as `middle.proximal`).
    pub parent: String,
    /// Child bone key.
    pub child: String,
    /// The joint frame in the palm frame at zero joint angles (the parent's axes, origin at
    /// the joint centre): flexion turns about its y axis, abduction about its z axis.
    pub frame: Isometry3<f64>,
    /// Posture: flexion angle (rad).
    pub flexion: f64,
    /// Posture: abduction angle (rad; 0 for a hinge).
    pub abduction: f64,
}

/// One bone of a finger or the thumb with its wobbling-mass tube.
#[derive(Clone, Debug, PartialEq)]
pub struct HandSegment {
    /// Parameter prefix and body name, e.g. `middle.proximal`.
    pub key: String,
    /// Digit (`thumb`, `index`, …).
    pub digit: &'static str,
    /// Segment (`metacarpal`, `proximal`, `middle`, `distal`).
    pub segment: &'static str,
    /// Bone length (m), joint to joint.
    pub length: f64,
    /// Bone diameter = bore of the wobbling mass (m).
    pub bone_diameter: f64,
    /// Outer diameter of the wobbling mass (m).
    pub outer_diameter: f64,
    /// Length of the wobbling-mass tube (m): the bone length plus the tip tissue for a
    /// distal segment.
    pub tube_length: f64,
    /// Segment frame in the palm frame in the posture (origin at the proximal joint, x along
    /// the bone).
    pub frame: Isometry3<f64>,
}

impl HandSegment {
    /// Position (palm frame, m) of a point given in the segment frame.
    pub fn point(&self, local: [f64; 3]) -> Point3<f64> {
        self.frame * Point3::new(local[0], local[1], local[2])
    }
}

/// The assembled geometry of the hand in its posture.
#[derive(Clone, Debug, PartialEq)]
pub struct HandGeometry {
    /// Palm bone block edges (m): x, y, z.
    pub palm_bone: [f64; 3],
    /// Palm wobbling-mass block edges (m), concentric with the bone block.
    pub palm_tissue: [f64; 3],
    /// The 15 segments: thumb metacarpal, proximal, distal; then each long finger's proximal,
    /// middle, distal.
    pub segments: Vec<HandSegment>,
    /// The 15 joints (CMC, thumb MCP, IP, then MCP, PIP, DIP of each long finger).
    pub joints: Vec<HandJoint>,
}

impl HandGeometry {
    /// The segment called `key` (e.g. `middle.distal`).
    pub fn segment(&self, key: &str) -> Option<&HandSegment> {
        self.segments.iter().find(|s| s.key == key)
    }
}

/// Rotation of a joint in its posture: abduction about z, then flexion about the new y.
fn joint_rotation(kind: JointKind, flexion: f64, abduction: f64) -> UnitQuaternion<f64> {
    let flex = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), flexion);
    match kind {
        JointKind::Hinge => flex,
        JointKind::Cardan => UnitQuaternion::from_axis_angle(&Vector3::z_axis(), abduction) * flex,
    }
}

/// Places every segment and joint of the hand from the parameters (forward kinematics).
pub fn hand_geometry(p: &HandParams) -> HandGeometry {
    hand_geometry_posed(p, &std::collections::BTreeMap::new())
}

/// [`hand_geometry`] with some posture angles replaced: `posture` maps posture keys
/// (`middle.mcp.flexion_deg`, `thumb.cmc.abduction_deg`, …) to angles in degrees, which take
/// the place of the file's values (a rig that closes the hand on its handle poses it so).
pub fn hand_geometry_posed(
    p: &HandParams,
    posture: &std::collections::BTreeMap<String, f64>,
) -> HandGeometry {
    let deg = |k: &str| {
        posture
            .get(k)
            .copied()
            .unwrap_or_else(|| p.v(k))
            .to_radians()
    };
    let mut segments = Vec::with_capacity(15);
    let mut joints = Vec::with_capacity(15);
    let mut chain = |digit: &'static str,
                     names: [&'static str; 3],
                     joint_names: [(&str, JointKind); 3],
                     base: Isometry3<f64>| {
        // `base`: the first joint's frame (parent axes at the joint centre).
        let mut joint_frame = base;
        let mut parent = "palm".to_string();
        for (seg, (jn, kind)) in names.into_iter().zip(joint_names) {
            let key = format!("{digit}.{seg}");
            let jkey = format!("{digit}.{jn}");
            let flexion = deg(&format!("{jkey}.flexion_deg"));
            let abduction = match kind {
                JointKind::Cardan => deg(&format!("{jkey}.abduction_deg")),
                JointKind::Hinge => 0.0,
            };
            let frame = joint_frame * joint_rotation(kind, flexion, abduction);
            let length = p.v(&format!("{key}.length"));
            let tip = if seg == "distal" {
                p.v(&format!("{key}.tip_length"))
            } else {
                0.0
            };
            joints.push(HandJoint {
                name: jkey,
                kind,
                parent: parent.clone(),
                child: key.clone(),
                frame: joint_frame,
                flexion,
                abduction,
            });
            segments.push(HandSegment {
                key: key.clone(),
                digit,
                segment: seg,
                length,
                bone_diameter: p.v(&format!("{key}.bone_diameter")),
                outer_diameter: p.v(&format!("{key}.outer_diameter")),
                tube_length: length + tip,
                frame,
            });
            // The next joint sits at the distal end of this bone, with this bone's axes.
            joint_frame = frame * Translation3::new(length, 0.0, 0.0);
            parent = key;
        }
    };
    let cmc = Isometry3::translation(
        p.v("thumb.cmc.position_x"),
        p.v("thumb.cmc.position_y"),
        p.v("thumb.cmc.position_z"),
    );
    chain(
        "thumb",
        THUMB_SEGMENTS,
        [
            ("cmc", JointKind::Cardan),
            ("mcp", JointKind::Cardan),
            ("ip", JointKind::Hinge),
        ],
        cmc,
    );
    let bone_length = p.v("palm.bone_length");
    for f in FINGERS {
        let mcp =
            Isometry3::translation(0.5 * bone_length, p.v(&format!("{f}.mcp.position_y")), 0.0);
        chain(
            f,
            FINGER_SEGMENTS,
            [
                ("mcp", JointKind::Cardan),
                ("pip", JointKind::Hinge),
                ("dip", JointKind::Hinge),
            ],
            mcp,
        );
    }
    HandGeometry {
        palm_bone: [
            p.v("palm.bone_length"),
            p.v("palm.bone_width"),
            p.v("palm.bone_thickness"),
        ],
        palm_tissue: [p.v("palm.length"), p.v("palm.width"), p.v("palm.thickness")],
        segments,
        joints,
    }
}

/// Rotation from a tube mesh's frame (generator: axis along z, 0 ≤ z ≤ length; polar angle
/// from +x towards +y) to the segment frame: mesh z → segment x (along the bone), mesh x →
/// segment −z (the palmar side, so a `sector:` patch centred on 0° is palmar), mesh y →
/// segment y.
pub fn tube_mesh_to_segment() -> UnitQuaternion<f64> {
    let r = Matrix3::from_columns(&[-Vector3::z(), Vector3::y(), Vector3::x()]);
    UnitQuaternion::from_matrix(&r)
}
