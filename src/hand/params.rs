//! The hand-model parameter file: one TOML file holding every parameter of the hand with its
//! unit (and, in comments, its source).
//!
//! The file is validated against a schema built in code ([`schema`]): every key the model needs
//! must be present (a missing key is an error naming it), no other key may appear (an unknown
//! key is an error naming it and its line), every value must be a number inside its physical
//! range (an error naming the key, its line, its value and unit). Parameters are then addressed
//! by their dotted path, e.g. `tissue.youngs_modulus` (Pa) or `middle.mcp.k_flexion`
//! (N·m/rad), which is also how a fit names the parameters it varies.
//!
//! Every key is a scalar, so the number of keys is the number of parameters — the figure to
//! compare with the 217 parameters of the hand paper's model.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The four long fingers, radial to ulnar.
pub const FINGERS: [&str; 4] = ["index", "middle", "ring", "little"];
/// The segments (bones) of a long finger, proximal to distal.
pub const FINGER_SEGMENTS: [&str; 3] = ["proximal", "middle", "distal"];
/// The segments (bones) of the thumb, proximal to distal.
pub const THUMB_SEGMENTS: [&str; 3] = ["metacarpal", "proximal", "distal"];
/// Keys of each 6D bushing between a bone and its wobbling mass, with units: axial = along
/// the bone (segment x axis), radial = the two axes across it.
pub const BUSHING_KEYS: [(&str, &str); 8] = [
    ("k_axial", "N/m"),
    ("k_radial", "N/m"),
    ("kr_axial", "N*m/rad"),
    ("kr_radial", "N*m/rad"),
    ("c_axial", "N*s/m"),
    ("c_radial", "N*s/m"),
    ("cr_axial", "N*m*s/rad"),
    ("cr_radial", "N*m*s/rad"),
];

/// The embedded default parameter file (`models/hand/default.toml`).
pub const DEFAULT_TOML: &str = include_str!("../../models/hand/default.toml");

/// Errors of reading or using a hand parameter file. Every message names the file and the key.
#[derive(Debug, thiserror::Error)]
pub enum ParamError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Underlying error.
        source: std::io::Error,
    },
    /// TOML syntax error.
    #[error("{path}:{line}:{column}: {message}")]
    Syntax {
        /// The file.
        path: String,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// Parser message.
        message: String,
    },
    /// A key the hand model does not know.
    #[error("{path}:{line}: unknown parameter `{key}`{hint}")]
    Unknown {
        /// The file.
        path: String,
        /// 1-based line (0 if not found).
        line: usize,
        /// Dotted key path.
        key: String,
        /// A suggestion (the closest known key), possibly empty.
        hint: String,
    },
    /// A key the hand model needs is absent.
    #[error("{path}: missing parameter `{key}` ({unit}): {doc}")]
    Missing {
        /// The file.
        path: String,
        /// Dotted key path.
        key: String,
        /// Its unit.
        unit: &'static str,
        /// What it is.
        doc: String,
    },
    /// A value is not a number or out of its range.
    #[error("{path}:{line}: parameter `{key}` = {value} {unit}: {reason}")]
    Invalid {
        /// The file.
        path: String,
        /// 1-based line (0 if not found).
        line: usize,
        /// Dotted key path.
        key: String,
        /// The value as written.
        value: String,
        /// Its unit.
        unit: &'static str,
        /// Why it is rejected.
        reason: String,
    },
    /// A set of parameters is inconsistent (e.g. a bore wider than its tube).
    #[error("{path}: {message}")]
    Inconsistent {
        /// The file.
        path: String,
        /// What is wrong, naming the keys.
        message: String,
    },
    /// A parameter name given by a caller (e.g. a fit list) is not in the schema.
    #[error("unknown hand parameter `{key}`{hint}")]
    UnknownName {
        /// The name given.
        key: String,
        /// A suggestion.
        hint: String,
    },
}

/// The admissible range of a parameter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Range {
    /// Strictly positive.
    Positive,
    /// Zero or positive.
    NonNegative,
    /// Any finite value.
    Any,
    /// Inside the open interval (lo, hi).
    Open(f64, f64),
    /// Inside the half-open interval [lo, hi).
    ClosedOpen(f64, f64),
    /// Inside the closed interval [lo, hi].
    Closed(f64, f64),
    /// One of the integers given.
    OneOf(&'static [i64]),
}

impl Range {
    fn check(&self, x: f64) -> Option<String> {
        if !x.is_finite() {
            return Some("must be finite".into());
        }
        match *self {
            Range::Positive if x <= 0.0 => Some("must be positive".into()),
            Range::NonNegative if x < 0.0 => Some("must not be negative".into()),
            Range::Open(lo, hi) if !(x > lo && x < hi) => {
                Some(format!("must lie strictly between {lo} and {hi}"))
            }
            Range::ClosedOpen(lo, hi) if !(x >= lo && x < hi) => {
                Some(format!("must lie in [{lo}, {hi})"))
            }
            Range::Closed(lo, hi) if !(x >= lo && x <= hi) => {
                Some(format!("must lie in [{lo}, {hi}]"))
            }
            Range::OneOf(set) if !set.iter().any(|&v| v as f64 == x) => {
                Some(format!("must be one of {set:?}"))
            }
            _ => None,
        }
    }
}

/// One parameter of the schema: dotted key, unit, range and a one-line description.
#[derive(Clone, Debug, PartialEq)]
pub struct ParamSpec {
    /// Dotted key path, e.g. `middle.mcp.k_flexion`.
    pub key: String,
    /// SI unit (or `deg` for posture angles, `1` for dimensionless).
    pub unit: &'static str,
    /// Admissible values.
    pub range: Range,
    /// What the parameter is.
    pub doc: String,
}

fn add(s: &mut Vec<ParamSpec>, key: &str, unit: &'static str, range: Range, doc: &str) {
    s.push(spec(key.to_string(), unit, range, doc));
}

fn spec(key: String, unit: &'static str, range: Range, doc: &str) -> ParamSpec {
    ParamSpec {
        key,
        unit,
        range,
        doc: doc.to_string(),
    }
}

/// Every parameter of the hand model, in file order.
pub fn schema() -> Vec<ParamSpec> {
    let mut s = Vec::new();
    add_table(&mut s, MATERIAL_MESH_REDUCTION);
    palm(&mut s);
    add_table(&mut s, CONTACT_HANDLE_DUMMY_RIG);
    rig_coupling(&mut s);
    add_table(&mut s, GRIP);
    add_table(&mut s, POPULATION);
    thumb(&mut s);
    for f in FINGERS {
        finger(&mut s, f);
    }
    s
}

/// One parameter of a table: key, unit, admissible range, description.
type Entry = (&'static str, &'static str, Range, &'static str);

/// The tissue and bone materials, the meshes and the reduction.
const MATERIAL_MESH_REDUCTION: &[Entry] = &[
    (
        "bone.density",
        "kg/m^3",
        Range::Positive,
        "density of the bones",
    ),
    (
        "tissue.youngs_modulus",
        "Pa",
        Range::Positive,
        "Young's modulus of the soft tissue (wobbling masses)",
    ),
    (
        "tissue.poisson_ratio",
        "1",
        Range::Open(-1.0, 0.5),
        "Poisson ratio of the soft tissue",
    ),
    (
        "tissue.density",
        "kg/m^3",
        Range::Positive,
        "density of the soft tissue (wobbling masses)",
    ),
    (
        "tissue.damping_ratio",
        "1",
        Range::ClosedOpen(0.0, 1.0),
        "modal damping ratio of each free-free orthonormal elastic mode of a flexible wobbling mass (constant; the ADAMS/Flex convention, not the damping of the assembled hand's modes)",
    ),
    (
        "mesh.element_size",
        "m",
        Range::Positive,
        "target element size of the wobbling-mass meshes",
    ),
    (
        "mesh.order",
        "1",
        Range::OneOf(&[1, 2]),
        "element order: 1 = Tet4, 2 = Tet10",
    ),
    (
        "reduction.cutoff",
        "Hz",
        Range::Positive,
        "keep every fixed-interface mode below this frequency",
    ),
    (
        "reduction.residual_vectors",
        "1",
        Range::OneOf(&[0, 1, 2]),
        "residual-vector order of the flexible wobbling masses: 0 = plain Craig-Bampton, 1 or 2 blocks of residual vectors",
    ),
];

/// The contact law, the handle, the interaction-dummy patches and the rig's load and band.
const CONTACT_HANDLE_DUMMY_RIG: &[Entry] = &[
    (
        "contact.stiffness",
        "N/m^e",
        Range::Positive,
        "penalty stiffness k of the contact force k*delta^e",
    ),
    (
        "contact.exponent",
        "1",
        Range::Closed(1.0, 3.0),
        "exponent e of the contact force k*delta^e",
    ),
    (
        "contact.damping",
        "N*s/m",
        Range::NonNegative,
        "maximum contact damping, reached at the penetration depth",
    ),
    (
        "contact.penetration_depth",
        "m",
        Range::Positive,
        "penetration over which the contact damping ramps up",
    ),
    (
        "handle.diameter",
        "m",
        Range::Positive,
        "diameter of the cylindrical handle",
    ),
    (
        "dummy.angle_deg",
        "deg",
        Range::Open(0.0, 180.0),
        "angular width of each interaction-dummy patch on the palmar side of a wobbling mass",
    ),
    (
        "dummy.length_fraction",
        "1",
        Range::Closed(0.05, 1.0),
        "axial length of each interaction-dummy patch as a fraction of the wobbling-mass length",
    ),
    (
        "rig.preload",
        "N",
        Range::Positive,
        "static pull on the handle towards the finger",
    ),
    (
        "rig.amplitude",
        "N",
        Range::Positive,
        "amplitude of the harmonic force on the handle",
    ),
    (
        "rig.f_min",
        "Hz",
        Range::Positive,
        "lowest frequency of the impedance sweep",
    ),
    (
        "rig.f_max",
        "Hz",
        Range::Positive,
        "highest frequency of the impedance sweep",
    ),
    (
        "rig.f_step",
        "Hz",
        Range::Positive,
        "frequency step of the impedance sweep",
    ),
];

/// The grip rig (`compare --rig grip`): forces, handle placement, the instrumented handle and
/// the pads' shear on it.
const GRIP: &[Entry] = &[
    (
        "rig.grip_force",
        "N",
        Range::Positive,
        "grip rig: grip force, the squeeze across the instrumented handle's halves that the digits' activation is set to",
    ),
    (
        "rig.push_force",
        "N",
        Range::NonNegative,
        "grip rig: push of the hand on the handle along the forearm axis (palm x), carried by the coupling springs",
    ),
    (
        "rig.grip_handle_x",
        "m",
        Range::Any,
        "grip rig: position of the handle axis along the palm (palm x) from the palm bone's centre",
    ),
    (
        "rig.grip_penetration",
        "m",
        Range::Positive,
        "grip rig: how far the palm and every pad press into the handle in the closed posture (the digits' flexion is solved for it)",
    ),
    (
        "rig.grip_middle_clearance",
        "m",
        Range::NonNegative,
        "grip rig: gap between each long finger's middle phalanx and the handle in the closed posture (it bridges the handle between the proximal and distal pads)",
    ),
    (
        "rig.grip_thumb_share",
        "1",
        Range::NonNegative,
        "grip rig: the thumb's flexor torques per newton of activation as a fraction of the fingers' (the force they hold on each thumb pad)",
    ),
    (
        "rig.grip_thumb_cmc_flexion_deg",
        "deg",
        Range::Closed(-90.0, 85.0),
        "grip rig: thumb CMC flexion in the grip (its MCP and IP flexion are solved to close the thumb's pads on the handle)",
    ),
    (
        "rig.grip_thumb_cmc_abduction_deg",
        "deg",
        Range::Closed(-90.0, 90.0),
        "grip rig: thumb CMC abduction in the grip",
    ),
    (
        "rig.handle_split_stiffness",
        "N/m",
        Range::Positive,
        "grip rig: stiffness of the grip-force sensor between the handle's palm and finger halves",
    ),
    (
        "rig.palm_shear_stiffness",
        "N/m",
        Range::Positive,
        "grip rig: shear stiffness of the palm on the handle along the forearm axis and the handle axis (the skin does not slide)",
    ),
    (
        "rig.palm_shear_damping",
        "N*s/m",
        Range::NonNegative,
        "grip rig: shear damping of the palm on the handle",
    ),
    (
        "rig.pad_shear_stiffness",
        "N/m",
        Range::NonNegative,
        "grip rig: shear stiffness of each pad on the handle along the handle axis (the skin does not slide)",
    ),
    (
        "rig.pad_shear_damping",
        "N*s/m",
        Range::NonNegative,
        "grip rig: shear damping of each pad on the handle along the handle axis",
    ),
];

/// The hand the file's geometry describes and the population its sizes are drawn from
/// (`compare --percentiles`, `--population`).
const POPULATION: &[Entry] = &[
    (
        "population.reference_hand_length",
        "m",
        Range::Positive,
        "hand length (wrist crease to the middle fingertip) that the file's geometry describes",
    ),
    (
        "population.reference_hand_breadth",
        "m",
        Range::Positive,
        "hand breadth (across the metacarpals) that the file's geometry describes",
    ),
    (
        "population.hand_length_mean",
        "m",
        Range::Positive,
        "mean hand length of the population of percentile members",
    ),
    (
        "population.hand_length_sd",
        "m",
        Range::NonNegative,
        "standard deviation of the hand length of that population",
    ),
    (
        "population.hand_breadth_mean",
        "m",
        Range::Positive,
        "mean hand breadth of that population",
    ),
    (
        "population.hand_breadth_sd",
        "m",
        Range::NonNegative,
        "standard deviation of the hand breadth of that population",
    ),
];

fn add_table(s: &mut Vec<ParamSpec>, table: &[Entry]) {
    for &(key, unit, range, doc) in table {
        add(s, key, unit, range, doc);
    }
}

/// The palm block: its wobbling mass, its bone and their bushing.
fn palm(s: &mut Vec<ParamSpec>) {
    for (k, d) in [
        (
            "length",
            "palm wobbling mass: length along the hand axis (x)",
        ),
        ("width", "palm wobbling mass: width (y, radial)"),
        (
            "thickness",
            "palm wobbling mass: thickness (z, palmar-dorsal)",
        ),
        (
            "bone_length",
            "palm bone block (carpals and metacarpals II-V): length (x)",
        ),
        ("bone_width", "palm bone block: width (y)"),
        ("bone_thickness", "palm bone block: thickness (z)"),
    ] {
        add(s, &format!("palm.{k}"), "m", Range::Positive, d);
    }
    add(
        s,
        "palm.element_size",
        "m",
        Range::Positive,
        "target element size of the palm wobbling mass's mesh (its own: the block is about twenty finger segments' volume)",
    );
    add(
        s,
        "palm.cutoff",
        "Hz",
        Range::Positive,
        "keep every fixed-interface mode of the palm wobbling mass below this frequency (its own cutoff; the residual vectors follow reduction.residual_vectors)",
    );
    bushing(s, "palm");
}

/// The coupling dummy's spring-damper to ground (the rest of the hand and the arm).
fn rig_coupling(s: &mut Vec<ParamSpec>) {
    for ax in ["x", "y", "z"] {
        add(
            s,
            &format!("rig.coupling_k_{ax}"),
            "N/m",
            Range::Positive,
            "stiffness of the coupling dummy's spring to ground (rest of hand and arm)",
        );
    }
    for ax in ["x", "y", "z"] {
        add(
            s,
            &format!("rig.coupling_c_{ax}"),
            "N*s/m",
            Range::NonNegative,
            "damping of the coupling dummy's spring to ground",
        );
    }
}

/// The thumb: CMC position, CMC and MCP cardans, IP hinge, its segments.
fn thumb(s: &mut Vec<ParamSpec>) {
    for (k, d) in [
        (
            "position_x",
            "CMC joint centre in the palm frame, x (distal)",
        ),
        (
            "position_y",
            "CMC joint centre in the palm frame, y (radial)",
        ),
        (
            "position_z",
            "CMC joint centre in the palm frame, z (dorsal)",
        ),
    ] {
        s.push(spec(format!("thumb.cmc.{k}"), "m", Range::Any, d));
    }
    cardan(s, "thumb.cmc");
    cardan(s, "thumb.mcp");
    hinge(s, "thumb.ip");
    for seg in THUMB_SEGMENTS {
        segment(s, &format!("thumb.{seg}"), seg == "distal");
    }
}

/// A long finger: MCP position and cardan, PIP and DIP hinges, its three segments.
fn finger(s: &mut Vec<ParamSpec>, f: &str) {
    s.push(spec(
        format!("{f}.mcp.position_y"),
        "m",
        Range::Any,
        "MCP joint centre on the distal edge of the palm bone, y (radial)",
    ));
    cardan(s, &format!("{f}.mcp"));
    hinge(s, &format!("{f}.pip"));
    hinge(s, &format!("{f}.dip"));
    for seg in FINGER_SEGMENTS {
        segment(s, &format!("{f}.{seg}"), seg == "distal");
    }
}

fn bushing(s: &mut Vec<ParamSpec>, owner: &str) {
    for (k, u) in BUSHING_KEYS {
        let what = match &k[..2] {
            "k_" => "translational stiffness",
            "kr" => "rotational stiffness",
            "c_" => "translational damping",
            _ => "rotational damping",
        };
        let dir = if k.ends_with("axial") && !k.ends_with("radial") {
            "along the bone"
        } else {
            "across the bone (both radial axes)"
        };
        s.push(spec(
            format!("{owner}.bushing.{k}"),
            u,
            if k.starts_with('k') {
                Range::Positive
            } else {
                Range::NonNegative
            },
            &format!("bone-wobbling-mass 6D bushing: {what} {dir}"),
        ));
    }
}

fn joint_axis(s: &mut Vec<ParamSpec>, joint: &str, axis: &str, range: Range) {
    s.push(spec(
        format!("{joint}.k_{axis}"),
        "N*m/rad",
        Range::Positive,
        &format!("joint torque: rotational stiffness about the {axis} axis"),
    ));
    s.push(spec(
        format!("{joint}.c_{axis}"),
        "N*m*s/rad",
        Range::NonNegative,
        &format!("joint torque: rotational damping about the {axis} axis"),
    ));
    s.push(spec(
        format!("{joint}.{axis}_deg"),
        "deg",
        range,
        &format!("posture: {axis} angle (also the neutral angle of the joint torque)"),
    ));
}

fn hinge(s: &mut Vec<ParamSpec>, joint: &str) {
    joint_axis(s, joint, "flexion", Range::Closed(-90.0, 150.0));
}

fn cardan(s: &mut Vec<ParamSpec>, joint: &str) {
    joint_axis(s, joint, "flexion", Range::Closed(-90.0, 150.0));
    joint_axis(s, joint, "abduction", Range::Closed(-90.0, 90.0));
}

fn segment(s: &mut Vec<ParamSpec>, seg: &str, distal: bool) {
    s.push(spec(
        format!("{seg}.length"),
        "m",
        Range::Positive,
        "bone length, joint to joint (interarticular)",
    ));
    s.push(spec(
        format!("{seg}.bone_diameter"),
        "m",
        Range::Positive,
        "bone diameter (= bore of the wobbling-mass tube)",
    ));
    s.push(spec(
        format!("{seg}.outer_diameter"),
        "m",
        Range::Positive,
        "outer diameter of the wobbling-mass tube",
    ));
    if distal {
        s.push(spec(
            format!("{seg}.tip_length"),
            "m",
            Range::NonNegative,
            "soft tissue beyond the distal bone (the wobbling-mass tube is this much longer)",
        ));
    }
    bushing(s, seg);
}

/// A validated set of hand parameters: every key of [`schema`], SI values (angles in degrees).
#[derive(Clone, Debug, PartialEq)]
pub struct HandParams {
    values: BTreeMap<String, f64>,
    /// Where the parameters came from (file path or `<built-in defaults>`), for messages.
    source: String,
    /// The TOML text the parameters were read from (kept to write changed values back with
    /// every comment and source citation in place).
    text: String,
}

impl HandParams {
    /// The shipped defaults (`models/hand/default.toml`, embedded in the binary).
    pub fn defaults() -> Self {
        // The embedded file is checked by the tests; failing here would be a build defect.
        Self::from_toml_str(
            DEFAULT_TOML,
            "<built-in defaults: models/hand/default.toml>",
        )
        .unwrap_or_else(|e| panic!("the embedded default hand parameters are invalid: {e}"))
    }

    /// Reads and validates a parameter file.
    pub fn from_file(path: &Path) -> Result<Self, ParamError> {
        let text = std::fs::read_to_string(path).map_err(|source| ParamError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// Parses and validates TOML text; `origin` names the file in messages.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ParamError> {
        let table: toml::Table = toml::from_str(text).map_err(|e| {
            let (line, column) = e.span().map_or((1, 1), |s| line_col(text, s.start));
            ParamError::Syntax {
                path: origin.to_string(),
                line,
                column,
                message: e.message().trim().to_string(),
            }
        })?;
        let lines = key_lines(text);
        let schema = schema();
        let by_key: BTreeMap<&str, &ParamSpec> =
            schema.iter().map(|p| (p.key.as_str(), p)).collect();
        let mut leaves = Vec::new();
        flatten("", &table, &mut leaves);
        let mut values = BTreeMap::new();
        for (key, v) in leaves {
            let line = lines.get(&key).copied().unwrap_or(0);
            let Some(p) = by_key.get(key.as_str()) else {
                return Err(ParamError::Unknown {
                    path: origin.to_string(),
                    line,
                    hint: hint(&key, &schema),
                    key,
                });
            };
            let x = match v {
                toml::Value::Float(x) => *x,
                toml::Value::Integer(i) => *i as f64,
                other => {
                    return Err(ParamError::Invalid {
                        path: origin.to_string(),
                        line,
                        key,
                        value: other.to_string(),
                        unit: p.unit,
                        reason: format!("must be a number, found a {}", other.type_str()),
                    });
                }
            };
            if let Some(reason) = p.range.check(x) {
                return Err(ParamError::Invalid {
                    path: origin.to_string(),
                    line,
                    key,
                    value: x.to_string(),
                    unit: p.unit,
                    reason,
                });
            }
            values.insert(key, x);
        }
        for p in &schema {
            if !values.contains_key(&p.key) {
                return Err(ParamError::Missing {
                    path: origin.to_string(),
                    key: p.key.clone(),
                    unit: p.unit,
                    doc: p.doc.clone(),
                });
            }
        }
        let params = HandParams {
            values,
            source: origin.to_string(),
            text: text.to_string(),
        };
        params.check_consistency()?;
        Ok(params)
    }

    /// Where the parameters came from.
    pub fn source(&self) -> &str {
        &self.source
    }

    /// The parameter file text with the current values: the text the parameters were read
    /// from, each changed value rewritten on its own line (comments and citations kept), with
    /// `header` (comment lines) prepended. Reading it back gives these parameters exactly.
    pub fn to_toml(&self, header: &str) -> String {
        let original = HandParams::from_toml_str(&self.text, &self.source).ok();
        let lines = key_lines(&self.text);
        let mut changed: BTreeMap<usize, (&str, f64)> = BTreeMap::new();
        for (k, v) in &self.values {
            let same = original
                .as_ref()
                .and_then(|o| o.values.get(k))
                .is_some_and(|o| o.to_bits() == v.to_bits());
            if !same && let Some(&l) = lines.get(k) {
                changed.insert(l, (k.rsplit('.').next().unwrap_or(k), *v));
            }
        }
        let mut out = String::new();
        for l in header.lines() {
            out.push_str(&format!("# {l}\n"));
        }
        for (i, line) in self.text.lines().enumerate() {
            match changed.get(&(i + 1)) {
                Some((leaf, v)) => {
                    let comment = line.find('#').map(|c| &line[c..]).unwrap_or("");
                    // `{:?}` prints the shortest representation that reads back exactly.
                    out.push_str(format!("{leaf} = {v:?}    {comment}").trim_end());
                }
                None => out.push_str(line),
            }
            out.push('\n');
        }
        out
    }

    /// The value of a parameter (SI; angles in degrees).
    pub fn get(&self, key: &str) -> Result<f64, ParamError> {
        self.values
            .get(key)
            .copied()
            .ok_or_else(|| ParamError::UnknownName {
                key: key.to_string(),
                hint: hint(key, &schema()),
            })
    }

    /// The value of a parameter the schema is known to hold (internal use by the builders,
    /// which only ask for keys of [`schema`]; an absent key reads as NaN, which every
    /// downstream check rejects rather than a panic).
    pub(crate) fn v(&self, key: &str) -> f64 {
        self.values.get(key).copied().unwrap_or(f64::NAN)
    }

    /// Sets a parameter (checked against its range and the consistency rules).
    pub fn set(&mut self, key: &str, value: f64) -> Result<(), ParamError> {
        self.check_value(key, value)?;
        let old = self.values.insert(key.to_string(), value);
        if let Err(e) = self.check_consistency() {
            if let Some(o) = old {
                self.values.insert(key.to_string(), o);
            }
            return Err(e);
        }
        Ok(())
    }

    /// Sets several parameters together, like [`Self::set`] for each (names and ranges
    /// checked one by one) but with the geometric consistency checked once, on the whole new
    /// set: scaling a wobbling mass and its bone one key at a time passes through states
    /// where the bone sticks out. On an error nothing is changed.
    pub fn set_many(&mut self, values: &[(String, f64)]) -> Result<(), ParamError> {
        for (key, value) in values {
            self.check_value(key, *value)?;
        }
        let before = self.values.clone();
        for (key, value) in values {
            self.values.insert(key.to_string(), *value);
        }
        if let Err(e) = self.check_consistency() {
            self.values = before;
            return Err(e);
        }
        Ok(())
    }

    /// Refuses an unknown key or a value outside the key's range.
    fn check_value(&self, key: &str, value: f64) -> Result<(), ParamError> {
        let schema = schema();
        let Some(p) = schema.iter().find(|p| p.key == key) else {
            return Err(ParamError::UnknownName {
                key: key.to_string(),
                hint: hint(key, &schema),
            });
        };
        match p.range.check(value) {
            Some(reason) => Err(ParamError::Invalid {
                path: self.source.clone(),
                line: 0,
                key: key.to_string(),
                value: value.to_string(),
                unit: p.unit,
                reason,
            }),
            None => Ok(()),
        }
    }

    /// All parameters as (key, value), in key order.
    pub fn values(&self) -> &BTreeMap<String, f64> {
        &self.values
    }

    /// Number of parameters.
    pub fn len(&self) -> usize {
        self.values.len()
    }

    /// True when there are no parameters (never for a validated set).
    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }

    fn inconsistent(&self, message: String) -> ParamError {
        ParamError::Inconsistent {
            path: self.source.clone(),
            message,
        }
    }

    /// Geometric rules no single range can express.
    fn check_consistency(&self) -> Result<(), ParamError> {
        let mut segs: Vec<String> = THUMB_SEGMENTS
            .iter()
            .map(|s| format!("thumb.{s}"))
            .collect();
        for f in FINGERS {
            segs.extend(FINGER_SEGMENTS.iter().map(|s| format!("{f}.{s}")));
        }
        for s in &segs {
            let (d, od) = (
                self.v(&format!("{s}.bone_diameter")),
                self.v(&format!("{s}.outer_diameter")),
            );
            if d >= od {
                return Err(self.inconsistent(format!(
                    "`{s}.bone_diameter` = {d} m is not smaller than `{s}.outer_diameter` = {od} m: the bore must fit inside the wobbling-mass tube"
                )));
            }
            let h = self.v("mesh.element_size");
            if h > 0.5 * (od - d) * 4.0 {
                return Err(self.inconsistent(format!(
                    "`mesh.element_size` = {h} m is more than twice the wall thickness of `{s}` ({} m): the tube wall would not be meshed",
                    0.5 * (od - d)
                )));
            }
        }
        for (b, o) in [
            ("bone_length", "length"),
            ("bone_width", "width"),
            ("bone_thickness", "thickness"),
        ] {
            let (vb, vo) = (self.v(&format!("palm.{b}")), self.v(&format!("palm.{o}")));
            if vb >= vo {
                return Err(self.inconsistent(format!(
                    "`palm.{b}` = {vb} m is not smaller than `palm.{o}` = {vo} m: the palm bone must lie inside its wobbling mass"
                )));
            }
        }
        let wall = [
            ("length", "bone_length"),
            ("width", "bone_width"),
            ("thickness", "bone_thickness"),
        ]
        .iter()
        .map(|(o, b)| 0.5 * (self.v(&format!("palm.{o}")) - self.v(&format!("palm.{b}"))))
        .fold(f64::INFINITY, f64::min);
        let h = self.v("palm.element_size");
        if h > 2.0 * wall {
            return Err(self.inconsistent(format!(
                "`palm.element_size` = {h} m is more than twice the thinnest wall of the palm wobbling mass around its bone ({wall} m): the wall would not be meshed"
            )));
        }
        let (f0, f1, df) = (
            self.v("rig.f_min"),
            self.v("rig.f_max"),
            self.v("rig.f_step"),
        );
        if f1 <= f0 {
            return Err(self.inconsistent(format!(
                "`rig.f_max` = {f1} Hz must be above `rig.f_min` = {f0} Hz"
            )));
        }
        let n = (f1 - f0) / df;
        if n > 1e6 {
            return Err(self.inconsistent(format!(
                "`rig.f_step` = {df} Hz gives {n:.3e} frequencies between `rig.f_min` and `rig.f_max` (at most 1e6)"
            )));
        }
        Ok(())
    }

    /// The parameter listing printed by `modalflex hand params`: one line per key with value,
    /// unit and description, then the count.
    pub fn listing(&self) -> String {
        let mut out = String::new();
        let schema = schema();
        let width = schema.iter().map(|p| p.key.len()).max().unwrap_or(0);
        let mut section = String::new();
        for p in &schema {
            let sec = p.key.rsplit_once('.').map_or("", |(a, _)| a).to_string();
            if sec != section {
                out.push_str(&format!("[{sec}]\n"));
                section = sec;
            }
            out.push_str(&format!(
                "  {:<width$}  {:>12}  {:<10} {}\n",
                p.key,
                fmt_value(self.v(&p.key)),
                p.unit,
                p.doc
            ));
        }
        out.push_str(&format!(
            "{} parameters (the hand paper's ADAMS model has 217)\n",
            self.len()
        ));
        out
    }
}

fn fmt_value(x: f64) -> String {
    if x != 0.0 && (x.abs() >= 1e5 || x.abs() < 1e-3) {
        format!("{x:.4e}")
    } else {
        format!("{x}")
    }
}

/// Flattens nested tables into (dotted key, leaf value).
fn flatten<'a>(prefix: &str, t: &'a toml::Table, out: &mut Vec<(String, &'a toml::Value)>) {
    for (k, v) in t {
        let key = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match v {
            toml::Value::Table(sub) => flatten(&key, sub, out),
            _ => out.push((key, v)),
        }
    }
}

/// Line (1-based) of each `key = value` line under its `[section]` header. Dotted keys on a
/// line are joined to the section; inline tables are not looked into (their keys report line 0).
fn key_lines(text: &str) -> BTreeMap<String, usize> {
    let mut out = BTreeMap::new();
    let mut section = String::new();
    for (i, raw) in text.lines().enumerate() {
        let l = raw.split('#').next().unwrap_or("").trim();
        if let Some(h) = l.strip_prefix('[').and_then(|r| r.strip_suffix(']')) {
            section = h.trim().replace(' ', "");
        } else if let Some((k, _)) = l.split_once('=') {
            let k = k.trim().replace(' ', "");
            let key = if section.is_empty() {
                k
            } else {
                format!("{section}.{k}")
            };
            out.entry(key).or_insert(i + 1);
        }
    }
    out
}

fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, column)
}

/// " (did you mean `x`?)" for the closest schema key by edit distance, if reasonably close.
fn hint(key: &str, schema: &[ParamSpec]) -> String {
    let best = schema
        .iter()
        .map(|p| (levenshtein(key, &p.key), &p.key))
        .min_by_key(|(d, _)| *d);
    match best {
        Some((d, k)) if d <= key.len().max(4) / 3 + 1 => format!(" (did you mean `{k}`?)"),
        _ => String::new(),
    }
}

fn levenshtein(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut cur = vec![i + 1; b.len() + 1];
        for (j, &cb) in b.iter().enumerate() {
            cur[j + 1] = (prev[j] + usize::from(ca != cb))
                .min(prev[j + 1] + 1)
                .min(cur[j] + 1);
        }
        prev = cur;
    }
    prev[b.len()]
}
