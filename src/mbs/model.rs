//! Model files: a documented TOML format (every key in `docs/model-format.md`) for bodies,
//! markers, joints, forces, contacts, gravity and the analyses of `modalflex run`. Every table
//! denies unknown keys (serde `deny_unknown_fields`): a typo is an error naming the key and
//! its line, never silently ignored. Keys that do not apply to an element's `type` are errors
//! too. The same structs serialise back to TOML, so a model builder (the hand model in
//! `crate::hand`) can write model files. Values are checked when the model is built: non-finite
//! gravity, positions or rotation vectors, a rotation given in more than one form, a zero or
//! parallel axis, a repeated free axis, a contact of a body with itself and a non-positive
//! statics tolerance are errors naming the key and the element.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use nalgebra::{Isometry3, Matrix3, SMatrix, SVector, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::bodies::{Body, BodyKind, FlexBody, MassProperties, Shape};
use super::contact::{Contact, ContactLaw, ContactShape};
use super::forces::{Bushing, ForceElement, LoadFrame, PointLoad, Signal, SpringDamper};
use super::joints::{Axis, Joint, JointSpring};
use super::system::{System, SystemBuilder};
use super::{MbsError, Result, invalid};

/// A whole model file.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ModelFile {
    /// `[model]`: name and gravity.
    #[serde(default)]
    pub model: ModelHeader,
    /// `[[bodies]]`.
    #[serde(default)]
    pub bodies: Vec<BodySpec>,
    /// `[[markers]]`.
    #[serde(default)]
    pub markers: Vec<MarkerSpec>,
    /// `[[joints]]`.
    #[serde(default)]
    pub joints: Vec<JointSpec>,
    /// `[[forces]]`.
    #[serde(default)]
    pub forces: Vec<ForceSpec>,
    /// `[[contacts]]`.
    #[serde(default)]
    pub contacts: Vec<ContactSpec>,
    /// `[statics]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub statics: Option<StaticsSpec>,
    /// `[frf]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frf: Option<FrfSpec>,
    /// `[modal]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub modal: Option<ModalSpec>,
    /// `[transient]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub transient: Option<TransientSpec>,
}

/// `[model]`.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ModelHeader {
    /// Model name (reports).
    #[serde(default)]
    pub name: String,
    /// Free text.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
    /// Gravity acceleration vector, m/s² (world). Absent: gravity off.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gravity: Option<[f64; 3]>,
}

/// An orientation: `axis` + `angle` (rad), `euler` (Bryant x-y-z, rad), or `z_axis`
/// (+ optional `x_axis`).
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RotationSpec {
    /// Rotation axis (with `angle`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub axis: Option<[f64; 3]>,
    /// Rotation angle about `axis`, rad.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub angle: Option<f64>,
    /// Bryant angles R_x R_y R_z, rad.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub euler: Option<[f64; 3]>,
    /// Direction of the frame's z axis.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub z_axis: Option<[f64; 3]>,
    /// Direction of the frame's x axis (made orthogonal to z; default: any).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub x_axis: Option<[f64; 3]>,
}

impl RotationSpec {
    /// The rotation matrix; `item` names the owner for errors.
    pub fn matrix(&self, item: &str) -> Result<Matrix3<f64>> {
        let n = [
            self.axis.is_some() || self.angle.is_some(),
            self.euler.is_some(),
            self.z_axis.is_some(),
        ]
        .iter()
        .filter(|b| **b)
        .count();
        if n > 1 {
            return Err(invalid(
                item,
                "give one of `axis`+`angle`, `euler`, `z_axis` (+`x_axis`)",
            ));
        }
        if self.x_axis.is_some() && self.z_axis.is_none() {
            return Err(invalid(item, "`x_axis` needs `z_axis`"));
        }
        for (key, v) in [
            ("axis", self.axis),
            ("euler", self.euler),
            ("z_axis", self.z_axis),
            ("x_axis", self.x_axis),
        ] {
            if let Some(v) = v
                && !v.iter().all(|x| x.is_finite())
            {
                return Err(invalid(
                    item,
                    format!("rotation `{key}` must be finite, got {v:?}"),
                ));
            }
        }
        if let Some(e) = self.euler {
            return Ok(super::kinematics::from_bryant(&Vector3::from(e)));
        }
        if self.axis.is_some() || self.angle.is_some() {
            let (Some(a), Some(t)) = (self.axis, self.angle) else {
                return Err(invalid(item, "`axis` and `angle` go together"));
            };
            let a = Vector3::from(a);
            if !(a.norm() > 0.0) || !t.is_finite() {
                return Err(invalid(
                    item,
                    "rotation axis must be non-zero and the angle finite",
                ));
            }
            return Ok(
                nalgebra::Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(a), t)
                    .into_inner(),
            );
        }
        if let Some(z) = self.z_axis {
            let z = Vector3::from(z);
            if !(z.norm() > 0.0) {
                return Err(invalid(item, "`z_axis` must be non-zero"));
            }
            let z = z.normalize();
            let x0 = match self.x_axis {
                Some(x) => Vector3::from(x),
                None => {
                    if z.x.abs() < 0.9 {
                        Vector3::x()
                    } else {
                        Vector3::y()
                    }
                }
            };
            let x = x0 - x0.dot(&z) * z;
            if !(x.norm() > 1e-9 * x0.norm().max(1e-300)) {
                return Err(invalid(item, "`x_axis` is parallel to `z_axis`"));
            }
            let x = x.normalize();
            let y = z.cross(&x);
            return Ok(Matrix3::from_columns(&[x, y, z]));
        }
        Ok(Matrix3::identity())
    }
}

/// Shape of a rigid body (`type` = cylinder | tube | box | sphere).
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ShapeSpec {
    /// Shape type.
    #[serde(rename = "type")]
    pub kind: String,
    /// Radius (cylinder, sphere), m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub radius: Option<f64>,
    /// Outer radius (tube), m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub outer_radius: Option<f64>,
    /// Inner radius (tube), m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inner_radius: Option<f64>,
    /// Length along body z (cylinder, tube), m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub length: Option<f64>,
    /// Edge lengths (box), m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub size: Option<[f64; 3]>,
}

/// `[[bodies]]`.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct BodySpec {
    /// Unique name.
    pub name: String,
    /// `rigid` (default), `massless` or `flexible`.
    #[serde(rename = "type", default = "rigid")]
    pub kind: String,
    /// Mass, kg (rigid, without shape).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mass: Option<f64>,
    /// Principal inertia about the centre of mass in body axes, kg·m² (rigid, without shape).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inertia: Option<[f64; 3]>,
    /// Full inertia tensor about the centre of mass, kg·m² (instead of `inertia`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inertia_matrix: Option<[[f64; 3]; 3]>,
    /// Centre of mass in the body frame, m (default origin).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub com: Option<[f64; 3]>,
    /// Shape for mass properties from `density` (rigid).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shape: Option<ShapeSpec>,
    /// Density, kg/m³ (with `shape`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub density: Option<f64>,
    /// Body frame origin in world, m (default origin).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub position: Option<[f64; 3]>,
    /// Body frame orientation in world (default identity).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotation: Option<RotationSpec>,
    /// Flexible: path of a `.mfb` file (relative to the model file).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mfb: Option<String>,
    /// Flexible: a reduction to run (or take from the cache), instead of `mfb`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reduction: Option<crate::modal::build::ReductionSpec>,
    /// Flexible: cache file of the reduction (relative to the model file; default
    /// `.modalflex-cache/<first 16 hex digits of the provenance key>.mfb` beside the model).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cache: Option<String>,
    /// Flexible: modal damping ratio applied to every elastic mode (overrides the file's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub damping_ratio: Option<f64>,
    /// Flexible: structural loss factor η (frequency domain; overrides the file's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub loss_factor: Option<f64>,
}

fn rigid() -> String {
    "rigid".into()
}

/// `[[markers]]`.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct MarkerSpec {
    /// Name (the full name is `body.name`).
    pub name: String,
    /// Body it is fixed on (`ground` for the world).
    pub body: String,
    /// Origin, m, in the body frame (or in world with `frame = "world"`).
    #[serde(default)]
    pub position: [f64; 3],
    /// Orientation relative to the body frame (or world).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotation: Option<RotationSpec>,
    /// `body` (default) or `world`: where `position` and `rotation` are given (world: at the
    /// initial placement).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frame: Option<String>,
}

/// A joint spring-damper on a free axis.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct JointSpringSpec {
    /// Free axis: x, y, z, rx, ry, rz.
    pub axis: String,
    /// N/m or N·m/rad.
    #[serde(default)]
    pub stiffness: f64,
    /// N·s/m or N·m·s/rad.
    #[serde(default)]
    pub damping: f64,
    /// Neutral position, m or rad.
    #[serde(default)]
    pub neutral: f64,
}

/// `[[joints]]`.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct JointSpec {
    /// Unique name.
    pub name: String,
    /// fixed | revolute | universal | prismatic | spherical | generic.
    #[serde(rename = "type")]
    pub kind: String,
    /// First marker (A), `body.marker`.
    pub i: String,
    /// Second marker (B).
    pub j: String,
    /// Free axes (generic only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub free: Option<Vec<String>>,
    /// Joint torques/forces on free axes.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub springs: Vec<JointSpringSpec>,
}

/// A number or six numbers.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(untagged)]
pub enum OneOrSix {
    /// The same value on every axis.
    One(f64),
    /// Per axis x, y, z, rx, ry, rz.
    Six([f64; 6]),
}

/// A time signal.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SignalSpec {
    /// constant | harmonic | table | chirp.
    #[serde(rename = "type")]
    pub kind: String,
    /// Constant value.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub value: Option<f64>,
    /// Amplitude (harmonic, chirp).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub amplitude: Option<f64>,
    /// Frequency, Hz (harmonic).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub freq_hz: Option<f64>,
    /// Phase, degrees (harmonic).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub phase_deg: Option<f64>,
    /// Table times, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub t_s: Option<Vec<f64>>,
    /// Table values.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub values: Option<Vec<f64>>,
    /// Chirp start frequency, Hz.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub f0_hz: Option<f64>,
    /// Chirp end frequency, Hz.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub f1_hz: Option<f64>,
    /// Chirp duration, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub duration_s: Option<f64>,
}

/// `[[forces]]`.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ForceSpec {
    /// Unique name.
    pub name: String,
    /// spring_damper | bushing | force | torque.
    #[serde(rename = "type")]
    pub kind: String,
    /// First marker (spring_damper, bushing).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub i: Option<String>,
    /// Second marker (spring_damper, bushing).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub j: Option<String>,
    /// Stiffness: N/m (spring_damper); per axis N/m, N·m/rad (bushing).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stiffness: Option<OneOrSix>,
    /// Damping: N·s/m; per axis (bushing).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub damping: Option<OneOrSix>,
    /// Full 6×6 stiffness (bushing).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stiffness_matrix: Option<[[f64; 6]; 6]>,
    /// Full 6×6 damping (bushing).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub damping_matrix: Option<[[f64; 6]; 6]>,
    /// Free length, m (spring_damper; default: assembly length).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub free_length: Option<f64>,
    /// Neutral relative coordinates (bushing; default: assembly).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub neutral: Option<[f64; 6]>,
    /// Marker (force, torque).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub marker: Option<String>,
    /// Direction (force, torque), scaled by the signal.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub direction: Option<[f64; 3]>,
    /// `world` (default) or `marker` (follower).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frame: Option<String>,
    /// Time signal (force, torque).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub signal: Option<SignalSpec>,
}

/// `[[contacts]]`.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ContactSpec {
    /// Unique name.
    pub name: String,
    /// Handle marker (axis z, centred).
    pub handle: String,
    /// Handle radius, m.
    pub handle_radius: f64,
    /// Handle length, m (default infinite).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub handle_length: Option<f64>,
    /// Marker of the other shape.
    pub other: String,
    /// sphere | cylinder.
    pub shape: String,
    /// Radius of the other shape, m.
    pub radius: f64,
    /// Length of a cylinder, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub length: Option<f64>,
    /// k, N/m^e.
    pub stiffness: f64,
    /// e (default 1.5).
    #[serde(default = "default_exponent")]
    pub exponent: f64,
    /// c_max, N·s/m (default 0).
    #[serde(default)]
    pub damping: f64,
    /// d_max, m (default 1e-4).
    #[serde(default = "default_depth")]
    pub penetration_depth: f64,
}

fn default_exponent() -> f64 {
    1.5
}
fn default_depth() -> f64 {
    1e-4
}

/// `[statics]`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct StaticsSpec {
    /// Residual tolerance, N and N·m (default 1e-10).
    #[serde(default = "default_tol")]
    pub tolerance: f64,
    /// Newton iterations (default 60).
    #[serde(default = "default_iters")]
    pub max_iterations: usize,
}

impl StaticsSpec {
    /// Checks the settings before any work: a positive, finite tolerance.
    pub fn validate(&self) -> Result<()> {
        if !(self.tolerance.is_finite() && self.tolerance > 0.0) {
            return Err(invalid(
                "[statics] tolerance",
                format!("must be a positive number (N, N*m), got {}", self.tolerance),
            ));
        }
        Ok(())
    }
}

fn default_tol() -> f64 {
    1e-10
}
fn default_iters() -> usize {
    60
}

/// An input/output point of a frequency response.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ProbeSpec {
    /// Marker `body.marker`.
    pub marker: String,
    /// World direction.
    pub direction: [f64; 3],
    /// Torque/rotation instead of force/displacement (default false).
    #[serde(default)]
    pub rotational: bool,
}

/// A frequency grid `start:stop:step`, Hz.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct FreqRange {
    /// First frequency, Hz.
    pub start: f64,
    /// Last frequency, Hz (inclusive when on the grid).
    pub stop: f64,
    /// Step, Hz.
    pub step: f64,
}

impl FreqRange {
    /// The grid start, start + step, … ≤ stop (+1e-9 step).
    pub fn values(&self) -> Result<Vec<f64>> {
        if !(self.start > 0.0 && self.stop >= self.start && self.step > 0.0) {
            return Err(MbsError::InvalidInput(format!(
                "frf.freq_hz: need 0 < start <= stop and step > 0, got {}:{}:{}",
                self.start, self.stop, self.step
            )));
        }
        let n = ((self.stop - self.start) / self.step + 1e-9).floor() as usize + 1;
        if n > 10_000_000 {
            return Err(MbsError::InvalidInput(
                "frf.freq_hz: too many frequencies".into(),
            ));
        }
        Ok((0..n).map(|k| self.start + k as f64 * self.step).collect())
    }
}

/// `[frf]`.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct FrfSpec {
    /// Force input.
    pub input: ProbeSpec,
    /// Response output (default: the input, a driving point).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub output: Option<ProbeSpec>,
    /// receptance | mobility | accelerance | impedance | apparent_mass | apparent_stiffness.
    pub quantity: String,
    /// Frequency grid, Hz.
    pub freq_hz: FreqRange,
    /// condensed (default) | dense.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub method: Option<String>,
}

/// `[modal]`.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ModalSpec {
    /// Number of lowest modes to report (default all).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub count: Option<usize>,
}

/// A transient output column.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct OutputSpec {
    /// Column name in `transient.csv`.
    pub name: String,
    /// Joint coordinate: joint name (with `axis`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joint: Option<String>,
    /// Joint axis x, y, z, rx, ry, rz.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub axis: Option<String>,
    /// Marker motion: marker name (with `quantity` and `direction`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub marker: Option<String>,
    /// position | displacement | velocity | acceleration | angular_velocity.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub quantity: Option<String>,
    /// World direction of the component.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub direction: Option<[f64; 3]>,
    /// Applied load value: name of a `force`/`torque` element (its signal × |direction|).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub load: Option<String>,
    /// Contact normal force: contact name, N.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub contact: Option<String>,
    /// energy: total mechanical energy (kinetic + potential), J.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub energy: Option<bool>,
}

/// `[transient]`.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TransientSpec {
    /// End time, s.
    pub duration_s: f64,
    /// Time step, s.
    pub step_s: f64,
    /// Spectral radius at infinity ρ∞ ∈ [0, 1] (default 0.9).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rho_inf: Option<f64>,
    /// `initial` (default: the model placement) or `equilibrium` (the static equilibrium).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start: Option<String>,
    /// Write every n-th step (default 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub output_every: Option<usize>,
    /// Newton tolerance on the residual, N (default 1e-9).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tolerance: Option<f64>,
    /// `full` (default: the floating-frame inertia from the invariants) or `partial`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub flexible_inertia: Option<String>,
    /// Output columns.
    #[serde(default)]
    pub outputs: Vec<OutputSpec>,
}

/// Parses model TOML text; errors name the file, the key and the line.
pub fn parse_model(text: &str, path: &Path) -> Result<ModelFile> {
    toml::from_str(text).map_err(|e| MbsError::Parse {
        path: path.to_path_buf(),
        message: e.to_string().trim_end().to_string(),
    })
}

/// Reads a model file.
pub fn read_model(path: &Path) -> Result<ModelFile> {
    let text = std::fs::read_to_string(path).map_err(|source| MbsError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_model(&text, path)
}

/// Supplies flexible bodies by name (in-memory bodies of a model builder, or files).
pub trait FlexSource {
    /// The flexible body for a `[[bodies]]` entry of type `flexible`.
    fn flexible(&mut self, spec: &BodySpec, base_dir: &Path) -> Result<Arc<FlexBody>>;

    /// Called once with every flexible entry before the first [`Self::flexible`]: a source
    /// may prepare bodies side by side here (the default does nothing). Errors are not
    /// reported here: [`Self::flexible`] reports them for its body.
    fn prefetch(&mut self, _specs: &[&BodySpec], _base_dir: &Path) {}
}

/// The default source: reads `mfb` files, or runs an embedded `reduction` (reusing its cache
/// file when the provenance matches). Paths are relative to the model file.
#[derive(Clone, Debug, Default)]
pub struct FileFlexSource {
    /// Folder for reduction caches without an explicit `cache` key (default
    /// `<model folder>/.modalflex-cache`).
    pub cache_dir: Option<PathBuf>,
    /// For each flexible body: (name, whether it came from the cache, reduction seconds).
    pub log: Vec<(String, bool, f64)>,
    /// Bodies read from their caches by [`FlexSource::prefetch`] and not yet handed out, by
    /// body name, with their read time (s); empty outside a build.
    pub ready: std::collections::BTreeMap<String, (Arc<FlexBody>, f64)>,
}

impl FileFlexSource {
    /// The cache file of a reduction: its `cache` key, else one named by the reduction's
    /// provenance key, so that bodies and models with the same reduction share one file.
    fn cache_path(
        &self,
        spec: &BodySpec,
        red: &crate::modal::build::ReductionSpec,
        base_dir: &Path,
    ) -> std::result::Result<PathBuf, String> {
        Ok(match &spec.cache {
            Some(c) => base_dir.join(c),
            None => self.default_cache(&red.key().map_err(|e| e.to_string())?, base_dir),
        })
    }

    /// The cache file named by a reduction's provenance key (no `cache` key given).
    fn default_cache(&self, key: &str, base_dir: &Path) -> PathBuf {
        self.cache_dir
            .clone()
            .unwrap_or_else(|| base_dir.join(".modalflex-cache"))
            .join(format!("{}.mfb", &key[..key.len().min(16)]))
    }

    /// A reduction's body when its cache file holds it (read and checked); `None` when it
    /// must be reduced, or on any error (left to [`FlexSource::flexible`] to report).
    fn cached_body(&self, spec: &BodySpec, base_dir: &Path) -> Option<(Arc<FlexBody>, f64)> {
        let t = std::time::Instant::now();
        let mut red = spec.reduction.clone()?;
        if spec.mfb.is_some() {
            return None;
        }
        red.resolve_paths(base_dir);
        // The key once (it reads and hashes the mesh): it names the default cache file and
        // checks the cached body.
        let key = red.key().ok()?;
        let cache = match &spec.cache {
            Some(c) => base_dir.join(c),
            None => self.default_cache(&key, base_dir),
        };
        let rb = red.read_cached_with_key(&cache, &key).ok()??;
        let src = format!("{} (cache)", cache.display());
        let fb = super::flexible::from_reduced_arc(&spec.name, Arc::new(rb), &src).ok()?;
        Some((Arc::new(fb), t.elapsed().as_secs_f64()))
    }
}

impl FlexSource for FileFlexSource {
    /// Reads the bodies whose reduction caches hold them side by side (reading and checking
    /// the cached arrays' SHA-256 dominated a cached run of the whole flexible hand); the
    /// reductions still to be made run one after the other in [`Self::flexible`].
    fn prefetch(&mut self, specs: &[&BodySpec], base_dir: &Path) {
        use rayon::prelude::*;
        let this = &*self;
        let ready: Vec<(String, (Arc<FlexBody>, f64))> = specs
            .par_iter()
            .filter_map(|spec| {
                this.cached_body(spec, base_dir)
                    .map(|b| (spec.name.clone(), b))
            })
            .collect();
        self.ready.extend(ready);
    }

    fn flexible(&mut self, spec: &BodySpec, base_dir: &Path) -> Result<Arc<FlexBody>> {
        let ferr = |m: String| MbsError::Flexible {
            body: spec.name.clone(),
            message: m,
        };
        if let Some((fb, seconds)) = self.ready.remove(&spec.name) {
            self.log.push((spec.name.clone(), true, seconds));
            return Ok(fb);
        }
        match (&spec.mfb, &spec.reduction) {
            (Some(_), Some(_)) => Err(ferr("give `mfb` or `reduction`, not both".into())),
            (None, None) => Err(ferr(
                "needs `mfb` (a reduced body file) or `reduction` (a reduction spec)".into(),
            )),
            (Some(mfb), None) => {
                no_key(
                    spec.cache.is_some(),
                    &format!("body `{}`", spec.name),
                    "cache",
                    "flexible with `mfb`",
                )?;
                let path: PathBuf = base_dir.join(mfb);
                self.log.push((spec.name.clone(), true, 0.0));
                super::flexible::load_mfb(&spec.name, &path)
            }
            (None, Some(red)) => {
                let mut red = red.clone();
                red.resolve_paths(base_dir);
                let cache = self.cache_path(spec, &red, base_dir).map_err(ferr)?;
                if let Some(d) = cache.parent() {
                    std::fs::create_dir_all(d).map_err(|source| MbsError::Io {
                        path: d.to_path_buf(),
                        source,
                    })?;
                }
                let t = std::time::Instant::now();
                let (rb, cached) = red
                    .reduce_cached(&cache, &crate::modal::EigenOptions::default())
                    .map_err(|e| ferr(e.to_string()))?;
                self.log
                    .push((spec.name.clone(), cached, t.elapsed().as_secs_f64()));
                let src = format!(
                    "{} ({})",
                    cache.display(),
                    if cached { "cache" } else { "reduced" }
                );
                Ok(Arc::new(super::flexible::from_reduced_arc(
                    &spec.name,
                    Arc::new(rb),
                    &src,
                )?))
            }
        }
    }
}

fn unit_dir(v: [f64; 3], item: &str, key: &str) -> Result<Vector3<f64>> {
    let d = Vector3::from(v);
    if !(d.norm() > 0.0 && d.iter().all(|x| x.is_finite())) {
        return Err(invalid(item, format!("`{key}` must be a non-zero vector")));
    }
    Ok(d)
}

fn no_key(present: bool, item: &str, key: &str, kind: &str) -> Result<()> {
    if present {
        Err(invalid(
            item,
            format!("key `{key}` does not apply to type `{kind}`"),
        ))
    } else {
        Ok(())
    }
}

fn signal(s: &SignalSpec, item: &str) -> Result<Signal> {
    let need = |v: Option<f64>, k: &str| {
        v.ok_or_else(|| invalid(item, format!("signal type `{}` needs `{k}`", s.kind)))
    };
    let sig = match s.kind.as_str() {
        "constant" => Signal::Constant(need(s.value, "value")?),
        "harmonic" => Signal::Harmonic {
            amplitude: need(s.amplitude, "amplitude")?,
            freq_hz: need(s.freq_hz, "freq_hz")?,
            phase_deg: s.phase_deg.unwrap_or(0.0),
        },
        "table" => Signal::Table {
            t_s: s
                .t_s
                .clone()
                .ok_or_else(|| invalid(item, "signal type `table` needs `t_s`"))?,
            values: s
                .values
                .clone()
                .ok_or_else(|| invalid(item, "signal type `table` needs `values`"))?,
        },
        "chirp" => Signal::Chirp {
            amplitude: need(s.amplitude, "amplitude")?,
            f0_hz: need(s.f0_hz, "f0_hz")?,
            f1_hz: need(s.f1_hz, "f1_hz")?,
            duration_s: need(s.duration_s, "duration_s")?,
        },
        other => {
            return Err(invalid(
                item,
                format!("unknown signal type `{other}` (constant, harmonic, table, chirp)"),
            ));
        }
    };
    sig.validate(item)?;
    Ok(sig)
}

fn six(v: &OneOrSix) -> [f64; 6] {
    match v {
        OneOrSix::One(x) => [*x; 6],
        OneOrSix::Six(a) => *a,
    }
}

impl ModelFile {
    /// Builds the system; `base_dir` resolves relative file names.
    pub fn build(&self, base_dir: &Path, flex: &mut dyn FlexSource) -> Result<System> {
        let mut b = SystemBuilder::new();
        if let Some(g) = self.model.gravity {
            if !g.iter().all(|x| x.is_finite()) {
                return Err(invalid(
                    "[model] gravity",
                    format!("must be finite (m/s^2), got {g:?}"),
                ));
            }
            b.set_gravity(Vector3::from(g));
        }
        if let Some(s) = &self.statics {
            s.validate()?;
        }
        let flexible: Vec<&BodySpec> = self
            .bodies
            .iter()
            .filter(|bs| bs.kind == "flexible")
            .collect();
        flex.prefetch(&flexible, base_dir);
        for bs in &self.bodies {
            add_body_spec(&mut b, bs, base_dir, flex)?;
        }
        for ms in &self.markers {
            add_marker_spec(&mut b, ms)?;
        }
        for js in &self.joints {
            add_joint_spec(&mut b, js)?;
        }
        for fs in &self.forces {
            add_force_spec(&mut b, fs)?;
        }
        for cs in &self.contacts {
            add_contact_spec(&mut b, cs)?;
        }
        b.build()
    }
}

/// Adds one body: its placement, and its kind with the keys that kind accepts.
fn add_body_spec(
    b: &mut SystemBuilder,
    bs: &BodySpec,
    base_dir: &Path,
    flex: &mut dyn FlexSource,
) -> Result<()> {
    let item = format!("body `{}`", bs.name);
    let rot = match &bs.rotation {
        Some(r) => r.matrix(&item)?,
        None => Matrix3::identity(),
    };
    let pos = Vector3::from(bs.position.unwrap_or([0.0; 3]));
    if !pos.iter().all(|x| x.is_finite()) {
        return Err(invalid(
            &item,
            format!("`position` must be finite (m), got {:?}", pos.as_slice()),
        ));
    }
    let placement =
        Isometry3::from_parts(Translation3::from(pos), UnitQuaternion::from_matrix(&rot));
    let kind = match bs.kind.as_str() {
        "rigid" => {
            no_key(bs.mfb.is_some(), &item, "mfb", "rigid")?;
            no_key(bs.reduction.is_some(), &item, "reduction", "rigid")?;
            no_key(bs.cache.is_some(), &item, "cache", "rigid")?;
            no_key(bs.damping_ratio.is_some(), &item, "damping_ratio", "rigid")?;
            no_key(bs.loss_factor.is_some(), &item, "loss_factor", "rigid")?;
            let com = Vector3::from(bs.com.unwrap_or([0.0; 3]));
            let mp = if let Some(sh) = &bs.shape {
                if bs.mass.is_some() || bs.inertia.is_some() || bs.inertia_matrix.is_some() {
                    return Err(invalid(
                        &item,
                        "give either `shape` + `density` or `mass` + `inertia`, not both",
                    ));
                }
                let shape = shape(sh, &item)?;
                let density = bs
                    .density
                    .ok_or_else(|| invalid(&item, "`shape` needs `density` (kg/m^3)"))?;
                let mut mp = shape.mass_properties(density, &item)?;
                mp.com = com;
                mp
            } else {
                no_key(
                    bs.density.is_some(),
                    &item,
                    "density",
                    "rigid without shape",
                )?;
                let mass = bs.mass.ok_or_else(|| {
                    invalid(
                        &item,
                        "a rigid body needs `mass` and `inertia` (or `shape` and `density`)",
                    )
                })?;
                let inertia = match (bs.inertia, bs.inertia_matrix) {
                    (Some(d), None) => Matrix3::from_diagonal(&Vector3::from(d)),
                    (None, Some(m)) => Matrix3::from_fn(|i, j| m[i][j]),
                    (None, None) => {
                        return Err(invalid(
                            &item,
                            "a rigid body needs `inertia` or `inertia_matrix` (kg*m^2)",
                        ));
                    }
                    _ => {
                        return Err(invalid(
                            &item,
                            "give `inertia` or `inertia_matrix`, not both",
                        ));
                    }
                };
                MassProperties { mass, com, inertia }
            };
            BodyKind::Rigid(mp)
        }
        "massless" => {
            for (k, p) in [
                ("mass", bs.mass.is_some()),
                (
                    "inertia",
                    bs.inertia.is_some() || bs.inertia_matrix.is_some(),
                ),
                ("shape", bs.shape.is_some()),
                ("density", bs.density.is_some()),
                ("com", bs.com.is_some()),
                ("mfb", bs.mfb.is_some()),
                ("reduction", bs.reduction.is_some()),
                ("damping_ratio", bs.damping_ratio.is_some()),
                ("loss_factor", bs.loss_factor.is_some()),
            ] {
                no_key(p, &item, k, "massless")?;
            }
            BodyKind::Massless
        }
        "flexible" => {
            for (k, p) in [
                ("mass", bs.mass.is_some()),
                (
                    "inertia",
                    bs.inertia.is_some() || bs.inertia_matrix.is_some(),
                ),
                ("shape", bs.shape.is_some()),
                ("density", bs.density.is_some()),
                ("com", bs.com.is_some()),
            ] {
                no_key(p, &item, k, "flexible")?;
            }
            let mut f = (*flex.flexible(bs, base_dir)?).clone();
            if let Some(z) = bs.damping_ratio {
                f.zeta = vec![z; f.n_modes()];
            }
            if let Some(e) = bs.loss_factor {
                f.loss_factor = Some(e);
            }
            BodyKind::Flexible(Arc::new(f))
        }
        other => {
            return Err(invalid(
                &item,
                format!("unknown body type `{other}` (rigid, massless, flexible)"),
            ));
        }
    };
    b.add_body(Body {
        name: bs.name.clone(),
        kind,
        placement,
    })?;
    Ok(())
}

/// Adds one marker in its body's frame or in the world frame.
fn add_marker_spec(b: &mut SystemBuilder, ms: &MarkerSpec) -> Result<()> {
    let item = format!("marker `{}.{}`", ms.body, ms.name);
    let rot = match &ms.rotation {
        Some(r) => r.matrix(&item)?,
        None => Matrix3::identity(),
    };
    let p = Vector3::from(ms.position);
    if !p.iter().all(|x| x.is_finite()) {
        return Err(invalid(
            &item,
            format!("`position` must be finite (m), got {:?}", ms.position),
        ));
    }
    match ms.frame.as_deref().unwrap_or("body") {
        "body" => b.add_marker(&ms.body, &ms.name, p, rot)?,
        "world" => b.add_marker_world(&ms.body, &ms.name, p, rot)?,
        other => {
            return Err(invalid(
                item,
                format!("frame must be `body` or `world`, got `{other}`"),
            ));
        }
    };
    Ok(())
}

/// Adds one joint: a preset or a generic lock mask, and its spring-dampers.
fn add_joint_spec(b: &mut SystemBuilder, js: &JointSpec) -> Result<()> {
    let ctx = format!(" in joint `{}`", js.name);
    let (i, j) = (b.marker_in(&js.i, &ctx)?, b.marker_in(&js.j, &ctx)?);
    let item = format!("joint `{}`", js.name);
    let mut joint = if js.kind == "generic" {
        let free = js
            .free
            .as_ref()
            .ok_or_else(|| invalid(&item, "a generic joint needs `free` (list of axes)"))?;
        let mut locked = [true; 6];
        for a in free {
            let ax = Axis::from_name(a).ok_or_else(|| {
                invalid(&item, format!("unknown axis `{a}` (x, y, z, rx, ry, rz)"))
            })?;
            if !locked[ax.index()] {
                return Err(invalid(
                    &item,
                    format!("axis `{a}` is listed twice in `free`"),
                ));
            }
            locked[ax.index()] = false;
        }
        Joint::generic(&js.name, i, j, locked)
    } else {
        no_key(js.free.is_some(), &item, "free", &js.kind)?;
        Joint::by_kind(&js.kind, &js.name, i, j).ok_or_else(|| {
                invalid(&item, format!("unknown joint type `{}` (fixed, revolute, universal, prismatic, spherical, generic)", js.kind))
            })?
    };
    for s in &js.springs {
        let axis = Axis::from_name(&s.axis)
            .ok_or_else(|| invalid(&item, format!("unknown axis `{}`", s.axis)))?;
        joint = joint.with_spring(JointSpring {
            axis,
            stiffness: s.stiffness,
            damping: s.damping,
            neutral: s.neutral,
        })?;
    }
    b.add_joint(joint)?;
    Ok(())
}

/// Adds one force element with the keys its type accepts.
fn add_force_spec(b: &mut SystemBuilder, fs: &ForceSpec) -> Result<()> {
    let item = format!("force `{}`", fs.name);
    let ctx = format!(" in force `{}`", fs.name);
    let pair = |b: &SystemBuilder| -> Result<_> {
        let i =
            fs.i.as_ref()
                .ok_or_else(|| invalid(&item, format!("type `{}` needs `i`", fs.kind)))?;
        let j =
            fs.j.as_ref()
                .ok_or_else(|| invalid(&item, format!("type `{}` needs `j`", fs.kind)))?;
        Ok((b.marker_in(i, &ctx)?, b.marker_in(j, &ctx)?))
    };
    let el = match fs.kind.as_str() {
        "spring_damper" => {
            for (k, p) in [
                ("stiffness_matrix", fs.stiffness_matrix.is_some()),
                ("damping_matrix", fs.damping_matrix.is_some()),
                ("neutral", fs.neutral.is_some()),
                ("marker", fs.marker.is_some()),
                ("direction", fs.direction.is_some()),
                ("signal", fs.signal.is_some()),
                ("frame", fs.frame.is_some()),
            ] {
                no_key(p, &item, k, "spring_damper")?;
            }
            let (i, j) = pair(b)?;
            let one = |v: &Option<OneOrSix>, k: &str| -> Result<f64> {
                match v {
                    None => Ok(0.0),
                    Some(OneOrSix::One(x)) => Ok(*x),
                    Some(_) => Err(invalid(
                        &item,
                        format!("`{k}` of a spring_damper is one number"),
                    )),
                }
            };
            ForceElement::SpringDamper(SpringDamper {
                name: fs.name.clone(),
                i,
                j,
                stiffness: one(&fs.stiffness, "stiffness")?,
                damping: one(&fs.damping, "damping")?,
                free_length: fs.free_length,
            })
        }
        "bushing" => {
            for (k, p) in [
                ("free_length", fs.free_length.is_some()),
                ("marker", fs.marker.is_some()),
                ("direction", fs.direction.is_some()),
                ("signal", fs.signal.is_some()),
                ("frame", fs.frame.is_some()),
            ] {
                no_key(p, &item, k, "bushing")?;
            }
            let (i, j) = pair(b)?;
            let mat = |diag: &Option<OneOrSix>,
                       full: &Option<[[f64; 6]; 6]>,
                       k: &str|
             -> Result<SMatrix<f64, 6, 6>> {
                match (diag, full) {
                    (Some(_), Some(_)) => Err(invalid(
                        &item,
                        format!("give `{k}` or `{k}_matrix`, not both"),
                    )),
                    (Some(d), None) => Ok(SMatrix::from_diagonal(&SVector::from(six(d)))),
                    (None, Some(m)) => Ok(SMatrix::from_fn(|r, c| m[r][c])),
                    (None, None) => Ok(SMatrix::zeros()),
                }
            };
            ForceElement::Bushing(Bushing {
                name: fs.name.clone(),
                i,
                j,
                stiffness: mat(&fs.stiffness, &fs.stiffness_matrix, "stiffness")?,
                damping: mat(&fs.damping, &fs.damping_matrix, "damping")?,
                neutral: fs.neutral.map(SVector::from),
            })
        }
        "force" | "torque" => {
            for (k, p) in [
                ("i", fs.i.is_some()),
                ("j", fs.j.is_some()),
                ("stiffness", fs.stiffness.is_some()),
                ("damping", fs.damping.is_some()),
                ("stiffness_matrix", fs.stiffness_matrix.is_some()),
                ("damping_matrix", fs.damping_matrix.is_some()),
                ("free_length", fs.free_length.is_some()),
                ("neutral", fs.neutral.is_some()),
            ] {
                no_key(p, &item, k, &fs.kind)?;
            }
            let m = fs
                .marker
                .as_ref()
                .ok_or_else(|| invalid(&item, "needs `marker`"))?;
            let marker = b.marker_in(m, &ctx)?;
            let dir = unit_dir(
                fs.direction
                    .ok_or_else(|| invalid(&item, "needs `direction`"))?,
                &item,
                "direction",
            )?;
            let frame = match fs.frame.as_deref().unwrap_or("world") {
                "world" => LoadFrame::World,
                "marker" => LoadFrame::Marker,
                o => {
                    return Err(invalid(
                        &item,
                        format!("frame must be `world` or `marker`, got `{o}`"),
                    ));
                }
            };
            let sig = signal(
                fs.signal
                    .as_ref()
                    .ok_or_else(|| invalid(&item, "needs `signal`"))?,
                &item,
            )?;
            ForceElement::Load(PointLoad {
                name: fs.name.clone(),
                marker,
                direction: dir,
                torque: fs.kind == "torque",
                frame,
                signal: sig,
            })
        }
        other => {
            return Err(invalid(
                item,
                format!("unknown force type `{other}` (spring_damper, bushing, force, torque)"),
            ));
        }
    };
    b.add_force(el)?;
    Ok(())
}

/// Adds one contact of a shape with the handle cylinder.
fn add_contact_spec(b: &mut SystemBuilder, cs: &ContactSpec) -> Result<()> {
    let item = format!("contact `{}`", cs.name);
    let ctx = format!(" in contact `{}`", cs.name);
    let shape = match cs.shape.as_str() {
        "sphere" => {
            no_key(cs.length.is_some(), &item, "length", "sphere")?;
            ContactShape::Sphere { radius: cs.radius }
        }
        "cylinder" => ContactShape::Cylinder {
            radius: cs.radius,
            length: cs
                .length
                .ok_or_else(|| invalid(&item, "a cylinder needs `length`"))?,
        },
        o => {
            return Err(invalid(
                item,
                format!("unknown contact shape `{o}` (sphere, cylinder)"),
            ));
        }
    };
    b.add_contact(Contact {
        name: cs.name.clone(),
        handle: b.marker_in(&cs.handle, &ctx)?,
        handle_radius: cs.handle_radius,
        handle_length: cs.handle_length,
        other: b.marker_in(&cs.other, &ctx)?,
        shape,
        law: ContactLaw {
            stiffness: cs.stiffness,
            exponent: cs.exponent,
            damping: cs.damping,
            penetration_depth: cs.penetration_depth,
        },
    })?;
    Ok(())
}

fn shape(s: &ShapeSpec, item: &str) -> Result<Shape> {
    let need = |v: Option<f64>, k: &str| {
        v.ok_or_else(|| invalid(item, format!("shape `{}` needs `{k}`", s.kind)))
    };
    Ok(match s.kind.as_str() {
        "cylinder" => Shape::Cylinder {
            radius: need(s.radius, "radius")?,
            length: need(s.length, "length")?,
        },
        "tube" => Shape::Tube {
            outer_radius: need(s.outer_radius, "outer_radius")?,
            inner_radius: need(s.inner_radius, "inner_radius")?,
            length: need(s.length, "length")?,
        },
        "box" => Shape::Box {
            size: s
                .size
                .ok_or_else(|| invalid(item, "shape `box` needs `size`"))?,
        },
        "sphere" => Shape::Sphere {
            radius: need(s.radius, "radius")?,
        },
        o => {
            return Err(invalid(
                item,
                format!("unknown shape `{o}` (cylinder, tube, box, sphere)"),
            ));
        }
    })
}
