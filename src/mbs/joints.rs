//! One generic joint between two markers with a per-axis lock mask over the six relative
//! coordinates of [`super::kinematics`] (x, y, z translations of B in A's axes; Bryant angles
//! rx, ry, rz of B relative to A), and thin presets (rapier's `JointAxesMask` idea). Each free
//! axis may carry a joint spring-damper with a neutral position: the joint torque (rotation,
//! N·m/rad, N·m·s/rad) or joint force (translation, N/m, N·s/m).
//!
//! | preset | free axes | meaning |
//! |---|---|---|
//! | fixed | — | B welded to A |
//! | revolute (hinge) | rz | rotation about the common z axis |
//! | universal (cardan) | rx, ry | first axis A's x, second axis B's y (orthogonal) |
//! | prismatic | z | translation along A's z |
//! | spherical | rx, ry, rz | ball joint |
//! | generic | any | any mask, e.g. translations free and rotations locked |

use super::system::MarkerId;
use super::{Result, invalid};

/// A relative coordinate of a joint (index into s = [x, y, z, rx, ry, rz]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Axis {
    /// Translation along A's x, m.
    X,
    /// Translation along A's y, m.
    Y,
    /// Translation along A's z, m.
    Z,
    /// First Bryant angle (about A's x), rad.
    Rx,
    /// Second Bryant angle, rad.
    Ry,
    /// Third Bryant angle (about B's z), rad.
    Rz,
}

impl Axis {
    /// All six, in coordinate order.
    pub const ALL: [Axis; 6] = [Axis::X, Axis::Y, Axis::Z, Axis::Rx, Axis::Ry, Axis::Rz];

    /// Index 0..6 into the relative coordinates.
    pub fn index(self) -> usize {
        self as usize
    }
    /// Name as written in model files: `x`, `y`, `z`, `rx`, `ry`, `rz`.
    pub fn name(self) -> &'static str {
        ["x", "y", "z", "rx", "ry", "rz"][self.index()]
    }
    /// Parses [`Axis::name`].
    pub fn from_name(s: &str) -> Option<Axis> {
        Axis::ALL.into_iter().find(|a| a.name() == s)
    }
    /// True for the three rotations.
    pub fn is_rotation(self) -> bool {
        self.index() >= 3
    }
}

/// A linear spring-damper on a free joint axis: force/torque −k(s − s₀) − c ṡ.
#[derive(Clone, Debug, PartialEq)]
pub struct JointSpring {
    /// Free axis it acts on.
    pub axis: Axis,
    /// Stiffness, N/m or N·m/rad.
    pub stiffness: f64,
    /// Damping, N·s/m or N·m·s/rad.
    pub damping: f64,
    /// Neutral position s₀, m or rad.
    pub neutral: f64,
}

/// The generic joint.
#[derive(Clone, Debug)]
pub struct Joint {
    /// Unique name.
    pub name: String,
    /// Preset name (`fixed`, `revolute`, `universal`, `prismatic`, `spherical`, `generic`).
    pub kind: &'static str,
    /// Marker A (on the first body).
    pub i: MarkerId,
    /// Marker B (on the second body).
    pub j: MarkerId,
    /// Locked flags of x, y, z, rx, ry, rz.
    pub locked: [bool; 6],
    /// Joint spring-dampers on free axes.
    pub springs: Vec<JointSpring>,
}

impl Joint {
    /// A joint with an explicit lock mask.
    pub fn generic(name: &str, i: MarkerId, j: MarkerId, locked: [bool; 6]) -> Self {
        Self {
            name: name.to_string(),
            kind: "generic",
            i,
            j,
            locked,
            springs: Vec::new(),
        }
    }
    fn preset(name: &str, kind: &'static str, i: MarkerId, j: MarkerId, free: &[Axis]) -> Self {
        let mut locked = [true; 6];
        for a in free {
            locked[a.index()] = false;
        }
        Self {
            kind,
            ..Self::generic(name, i, j, locked)
        }
    }
    /// Fixed joint: no relative motion.
    pub fn fixed(name: &str, i: MarkerId, j: MarkerId) -> Self {
        Self::preset(name, "fixed", i, j, &[])
    }
    /// Revolute joint (hinge) about the markers' common z axis.
    pub fn revolute(name: &str, i: MarkerId, j: MarkerId) -> Self {
        Self::preset(name, "revolute", i, j, &[Axis::Rz])
    }
    /// Universal joint (cardan): first axis x of marker A, second axis y of marker B.
    pub fn universal(name: &str, i: MarkerId, j: MarkerId) -> Self {
        Self::preset(name, "universal", i, j, &[Axis::Rx, Axis::Ry])
    }
    /// Prismatic joint along marker A's z axis.
    pub fn prismatic(name: &str, i: MarkerId, j: MarkerId) -> Self {
        Self::preset(name, "prismatic", i, j, &[Axis::Z])
    }
    /// Spherical joint (ball).
    pub fn spherical(name: &str, i: MarkerId, j: MarkerId) -> Self {
        Self::preset(name, "spherical", i, j, &[Axis::Rx, Axis::Ry, Axis::Rz])
    }
    /// Builds a preset by name (`fixed`, `revolute`, `hinge`, `universal`, `cardan`,
    /// `prismatic`, `spherical`); `None` for an unknown name.
    pub fn by_kind(kind: &str, name: &str, i: MarkerId, j: MarkerId) -> Option<Self> {
        Some(match kind {
            "fixed" => Self::fixed(name, i, j),
            "revolute" | "hinge" => Self::revolute(name, i, j),
            "universal" | "cardan" => Self::universal(name, i, j),
            "prismatic" => Self::prismatic(name, i, j),
            "spherical" => Self::spherical(name, i, j),
            _ => return None,
        })
    }

    /// Adds a spring-damper on a free axis (error if the axis is locked or values are bad).
    pub fn with_spring(mut self, spring: JointSpring) -> Result<Self> {
        let item = format!("joint `{}`", self.name);
        if self.locked[spring.axis.index()] {
            return Err(invalid(
                item,
                format!(
                    "a joint spring on axis `{}` needs a free axis, but the {} joint locks it",
                    spring.axis.name(),
                    self.kind
                ),
            ));
        }
        for (what, v) in [("stiffness", spring.stiffness), ("damping", spring.damping)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(invalid(
                    item,
                    format!(
                        "joint spring {what} on `{}` must be >= 0, got {v}",
                        spring.axis.name()
                    ),
                ));
            }
        }
        if !spring.neutral.is_finite() {
            return Err(invalid(item, "joint spring neutral position is not finite"));
        }
        if self.springs.iter().any(|s| s.axis == spring.axis) {
            return Err(invalid(
                item,
                format!("two joint springs on axis `{}`", spring.axis.name()),
            ));
        }
        self.springs.push(spring);
        Ok(self)
    }

    /// Free axes, in coordinate order.
    pub fn free_axes(&self) -> Vec<Axis> {
        Axis::ALL
            .into_iter()
            .filter(|a| !self.locked[a.index()])
            .collect()
    }
    /// Locked axes, in coordinate order.
    pub fn locked_axes(&self) -> Vec<Axis> {
        Axis::ALL
            .into_iter()
            .filter(|a| self.locked[a.index()])
            .collect()
    }
}

/// Checks that two cardan axes (world directions) are orthogonal: |a₁·a₂| ≤ 1e-9 |a₁||a₂|.
pub fn check_cardan_axes(joint: &str, a1: [f64; 3], a2: [f64; 3]) -> Result<()> {
    let n1 = (a1[0] * a1[0] + a1[1] * a1[1] + a1[2] * a1[2]).sqrt();
    let n2 = (a2[0] * a2[0] + a2[1] * a2[1] + a2[2] * a2[2]).sqrt();
    if !(n1 > 0.0 && n2 > 0.0) {
        return Err(invalid(
            format!("joint `{joint}`"),
            "cardan axes must be non-zero vectors",
        ));
    }
    let c = (a1[0] * a2[0] + a1[1] * a2[1] + a1[2] * a2[2]) / (n1 * n2);
    if c.abs() > 1e-9 {
        return Err(invalid(
            format!("joint `{joint}`"),
            format!(
                "non-orthogonal cardan axes: they meet at {:.6} degrees, a universal joint needs 90",
                c.clamp(-1.0, 1.0).acos().to_degrees()
            ),
        ));
    }
    Ok(())
}
