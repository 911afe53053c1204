//! Lumped 1-, 2- and 3-phalanx index-finger models (finger paper, Figs. 1–4, eqs. 9–20).
//!
//! # Physics (derived here; the printed equations are checked against it)
//! The chain runs along +x: ground — additional body `a` — [proximal `p`] — [middle `m`] —
//! distal `d`. Every body has a transverse displacement y (m) and a small rotation φ (rad) of
//! its centre; a point at distance s from the centre moves by y + s·φ. Each phalanx carries a
//! skin mass (y only) pressed on the plate. The potential energy is
//!
//! * ground joint at the far end of `a` (s = −l_a/2): ½ k_a (y_a − φ_a l_a/2)² + ½ kr_a φ_a²;
//! * joint between neighbours i → j, at the distal end of i (s = +l_i/2) and the proximal end of
//!   j (s = −l_j/2): ½ k_ij (y_i + φ_i l_i/2 − y_j + φ_j l_j/2)² + ½ kr_ij (φ_j − φ_i)²;
//! * skin tissue of phalanx x: ½ k_x (y_x − y_xs)²;
//!
//! and the Rayleigh function has the same form with the dampers. K and C are the Hessians of
//! these quadratic forms. For the 1-phalanx chain this reproduces eq. 10 term by term,
//! including the signs of all l/2 terms (the printed K and C of eq. 10 agree with this
//! geometry: `a` joined to ground at its −l/2 end and to `d` at its +l/2 end, `d` joined at
//! its −l/2 end).
//!
//! Joint names follow the paper: the joint proximal to `d` is `dm`, to `m` is `mp`, to `p` is
//! `pi`; the ground joint of the additional body of the n-phalanx model is `a<n>`.
//!
//! # Rotational inertia (not given in the paper)
//! J = m l²/12, a slender rod of the phalanx length about its centre: the bones are long and
//! thin compared to their cross-section, and the paper supplies only m and l. A solid cylinder
//! of radius r about a transverse axis adds m r²/4, i.e. about +10 % on J for r = 8 mm,
//! l = 25 mm, which lowers the rotation-dominated frequencies by about 5 %.
//!
//! # Apparent mass at the plate (replaces eqs. 17–20)
//! All skin masses are pressed on a rigid plate with prescribed motion Y e^{jωt}. With the
//! dynamic stiffness D = K + jωC − ω²M partitioned into skin (s) and bone (b) DOFs, the bone
//! DOFs follow from D_bb Q_b = −D_bs 1 Y and the force the plate exerts on the finger is
//! F = 1ᵀ(D_ss 1 Y + D_sb Q_b); AM = F/(−ω² Y). For one skin mass this is exactly eq. 18 with
//! the typos corrected: the damping term is (k_d + jω c_d) instead of (k_d + c_d j), and the
//! tissue stretch is (Y_Dev − Y_d) (bone) instead of (Y_Dev − Y_ds) (skin, which equals Y_Dev
//! and would give zero). Eqs. 19–20 are the same sum over all skin masses, and eq. 17's
//! "(1/i)·F" force split is irrelevant for prescribed plate motion: the plate imposes the
//! motion, the force follows, whatever its distribution over the skin masses.
//!
//! # Natural frequencies and Table 1 of the paper
//! [`PhalanxModel::natural_frequencies_hz`] gives the undamped natural frequencies of the eq. 9
//! system (free finger, skin masses free, no plate), the eigenvalues of K x = ω² M x. The
//! frequencies with the skin clamped to a fixed plate are
//! [`PhalanxModel::clamped_natural_frequencies_hz`].
//!
//! With the Table 2 parameters and Table 1 lengths (`models/index-finger/*.toml`) the lowest
//! three free frequencies are, in Hz and as ω = 2πf in rad/s:
//!
//! | model     | ours f1, f2, f3 \[Hz\] | ours ω1, ω2, ω3 \[rad/s\] | Table 1 "Hz"  |
//! |-----------|------------------------|--------------------------|---------------|
//! | 1-Phalanx | 7.915, 57.19, 170.66   | 49.73, 359.33, 1072.27   | 49, 359, 1072 |
//! | 2-Phalanx | 6.435, 65.51, 112.55   | 40.43, 411.61, 707.16    | 40, 425, 591  |
//! | 3-Phalanx | 4.889, 33.27, 69.60    | 30.72, 209.02, 437.28    | 30, 209, 437  |
//!
//! Seven of the nine printed values equal our ω in rad/s truncated to an integer, so the paper
//! evidently printed √λ (rad/s) under the unit Hz; the true natural frequencies in Hz are 2π
//! times smaller. That the match is exact to truncation also confirms J = m l²/12 (which the
//! paper does not state) and the geometry of eq. 10. The 2-Phalanx f2 and f3 are not
//! reproduced (411.6 and 707.2 rad/s against 425 and 591). We searched for a misprint:
//! rescaling any single parameter of the 2-Phalanx column (lengths included) by factors
//! 0.01–100 (801 steps of 10^(1/200)) never reproduces all three values to ±1 rad/s, and of
//! all exchanges of two parameters of the same unit the closest, k_d ↔ k_m, gives 40.43,
//! 413.6, 589.8 rad/s. We found no simple
//! correction and keep the parameters as printed. The tests in `tests/biodyn_phalanx.rs`
//! check these numbers.
//!
//! # Units
//! The paper writes the rotational damping (cr, eqs. 27 and 29 and Table 2) as "Ns m rad⁻¹";
//! the unit of a rotational damper is N·m·s/rad, which is what the keys `cr_*` hold.

use super::fit::ResponseModel;
use super::{BiodynError, Result, c64};
use faer::{Mat, Side};
use std::collections::BTreeMap;
use std::f64::consts::PI;
use std::path::{Path, PathBuf};

/// Number of phalanges of a chain model: 1 (distal), 2 (distal + middle), 3 (whole finger).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum PhalanxCount {
    /// 1-Phalanx model (Fig. 2): d with skin, additional body a1.
    One,
    /// 2-Phalanx model (Fig. 3): m and d with skin, additional body a2.
    Two,
    /// 3-Phalanx model (Fig. 4): p, m and d with skin, additional body a3.
    Three,
}

impl PhalanxCount {
    /// The model for `n` phalanges (1, 2 or 3).
    pub fn from_number(n: i64) -> Option<Self> {
        match n {
            1 => Some(Self::One),
            2 => Some(Self::Two),
            3 => Some(Self::Three),
            _ => None,
        }
    }
    /// Number of phalanges.
    pub fn number(self) -> usize {
        match self {
            Self::One => 1,
            Self::Two => 2,
            Self::Three => 3,
        }
    }
    /// Phalanx letters from proximal to distal (e.g. `["m", "d"]`).
    pub fn phalanges(self) -> &'static [&'static str] {
        match self {
            Self::One => &["d"],
            Self::Two => &["m", "d"],
            Self::Three => &["p", "m", "d"],
        }
    }
    /// Name of the additional body (`a1`, `a2`, `a3`).
    pub fn additional(self) -> &'static str {
        match self {
            Self::One => "a1",
            Self::Two => "a2",
            Self::Three => "a3",
        }
    }

    /// Parameter keys of this model in the order of eqs. 24–26, then the lengths (m): for the
    /// 1-phalanx model exactly eq. 24; for the 2-phalanx model the distal entries of eq. 24
    /// (without the `a1` ones) followed by eq. 25; for the 3-phalanx model the distal and
    /// middle entries followed by eq. 26.
    pub fn parameter_names(self) -> Vec<String> {
        let mut v = Vec::new();
        let a = self.additional();
        let ph = self.phalanges();
        for (i, x) in ph.iter().rev().enumerate() {
            let j = joint_name(x);
            // The last (most proximal) phalanx block carries the additional body, eqs. 24–26.
            let with_a = i + 1 == ph.len();
            let mut push = |keys: &[String]| v.extend_from_slice(keys);
            push(&[format!("m_{x}"), format!("m_{x}s")]);
            if with_a {
                push(&[format!("m_{a}")]);
            }
            push(&[format!("k_{x}"), format!("kr_{j}"), format!("k_{j}")]);
            if with_a {
                push(&[format!("kr_{a}"), format!("k_{a}")]);
            }
            push(&[format!("c_{x}"), format!("cr_{j}"), format!("c_{j}")]);
            if with_a {
                push(&[format!("cr_{a}"), format!("c_{a}")]);
            }
        }
        for x in ph.iter().rev() {
            v.push(format!("l_{x}"));
        }
        v.push(format!("l_{a}"));
        v
    }
}

/// Name of the joint proximal to phalanx `x` (`d` → `dm`, `m` → `mp`, `p` → `pi`).
fn joint_name(x: &str) -> &'static str {
    match x {
        "d" => "dm",
        "m" => "mp",
        _ => "pi",
    }
}

/// Optional keys accepted but not used: skin lengths of Table 1 (skin has no rotation DOF).
const OPTIONAL_KEYS: [&str; 3] = ["l_ds", "l_ms", "l_ps"];

/// Unit of a parameter key, for messages and written files.
pub fn unit_of(key: &str) -> &'static str {
    if key.starts_with("m_") {
        "kg"
    } else if key.starts_with("kr_") {
        "N*m/rad"
    } else if key.starts_with("cr_") {
        "N*m*s/rad"
    } else if key.starts_with("k_") {
        "N/m"
    } else if key.starts_with("c_") {
        "N*s/m"
    } else if key.starts_with("l_") {
        "m"
    } else {
        ""
    }
}

/// Every key any chain model knows (for "unknown key" messages).
fn all_known_keys() -> Vec<String> {
    let mut v = Vec::new();
    for m in [PhalanxCount::One, PhalanxCount::Two, PhalanxCount::Three] {
        for k in m.parameter_names() {
            if !v.contains(&k) {
                v.push(k);
            }
        }
    }
    v
}

/// Checks one parameter value against its physical range: masses and lengths > 0, stiffness
/// and damping ≥ 0, all finite. Returns the reason if rejected.
fn check_value(key: &str, value: f64) -> Option<String> {
    if !value.is_finite() {
        return Some("must be a finite number".into());
    }
    if key.starts_with("m_") && value <= 0.0 {
        return Some("masses must be positive (kg)".into());
    }
    if key.starts_with("l_") && value <= 0.0 {
        return Some("lengths must be positive (m)".into());
    }
    if value < 0.0 {
        return Some(format!(
            "stiffness and damping must be non-negative ({})",
            unit_of(key)
        ));
    }
    None
}

/// 1-based (line, column) of a byte offset in `text`.
fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let col = before
        .rfind('\n')
        .map_or(before.len(), |i| before.len() - i - 1)
        + 1;
    (line, col)
}

/// 1-based line of the (flat) key `key` in a TOML text, 0 if not found.
fn line_of_key(text: &str, key: &str) -> usize {
    for (i, l) in text.lines().enumerate() {
        let t = l.trim_start();
        if let Some(rest) = t.strip_prefix(key)
            && rest.trim_start().starts_with('=')
        {
            return i + 1;
        }
    }
    0
}

/// Parses TOML text into a table, turning syntax errors into [`BiodynError::Parse`].
fn parse_toml(text: &str, path: &Path) -> Result<toml::Table> {
    toml::from_str::<toml::Table>(text).map_err(|e| {
        let (line, column) = e.span().map_or((1, 1), |s| line_col(text, s.start));
        BiodynError::Parse {
            path: path.to_path_buf(),
            line,
            column,
            message: e.message().trim().to_string(),
        }
    })
}

fn key_err(path: &Path, text: &str, key: &str, message: String) -> BiodynError {
    BiodynError::Parse {
        path: path.to_path_buf(),
        line: line_of_key(text, key).max(1),
        column: 1,
        message,
    }
}

/// A parameter set of a chain model: the model size and SI values keyed by the paper's symbols
/// (`m_d` kg, `k_d` N/m, `c_d` N·s/m, `kr_dm` N·m/rad, `cr_dm` N·m·s/rad, `l_d` m, …).
#[derive(Clone, Debug, PartialEq)]
pub struct PhalanxParams {
    model: PhalanxCount,
    values: BTreeMap<String, f64>,
}

impl PhalanxParams {
    /// Builds a parameter set, checking that exactly the model's keys are present (skin lengths
    /// `l_ds`, `l_ms`, `l_ps` are optional) and that every value is physical.
    pub fn new(model: PhalanxCount, values: BTreeMap<String, f64>) -> Result<Self> {
        let names = model.parameter_names();
        for k in values.keys() {
            if !names.contains(k) && !OPTIONAL_KEYS.contains(&k.as_str()) {
                return Err(BiodynError::UnknownParameter {
                    path: PathBuf::new(),
                    line: 0,
                    key: k.clone(),
                    hint: unknown_hint(k, model),
                });
            }
        }
        for k in &names {
            let Some(v) = values.get(k) else {
                return Err(BiodynError::MissingParameter {
                    path: PathBuf::new(),
                    key: k.clone(),
                    model: model.number(),
                });
            };
            if let Some(reason) = check_value(k, *v) {
                return Err(BiodynError::InvalidParameter {
                    name: k.clone(),
                    value: *v,
                    reason,
                });
            }
        }
        Ok(Self { model, values })
    }

    /// Parses a parameter TOML text (`model = 1|2|3` plus one `key = value` per parameter, SI
    /// units); `path` is used in messages, which name the line of the offending key.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Self> {
        let table = parse_toml(text, path)?;
        let model = match table.get("model") {
            None => {
                return Err(BiodynError::Parse {
                    path: path.to_path_buf(),
                    line: 1,
                    column: 1,
                    message: "missing key `model = 1|2|3` (number of phalanges)".into(),
                });
            }
            Some(toml::Value::Integer(n)) => PhalanxCount::from_number(*n).ok_or_else(|| {
                key_err(
                    path,
                    text,
                    "model",
                    format!("`model` must be 1, 2 or 3, not {n}"),
                )
            })?,
            Some(v) => {
                return Err(key_err(
                    path,
                    text,
                    "model",
                    format!("`model` must be the integer 1, 2 or 3, not {v}"),
                ));
            }
        };
        let names = model.parameter_names();
        let mut values = BTreeMap::new();
        for (k, v) in &table {
            if k == "model" {
                continue;
            }
            if !names.contains(k) && !OPTIONAL_KEYS.contains(&k.as_str()) {
                return Err(BiodynError::UnknownParameter {
                    path: path.to_path_buf(),
                    line: line_of_key(text, k),
                    key: k.clone(),
                    hint: unknown_hint(k, model),
                });
            }
            let x = match v {
                toml::Value::Float(x) => *x,
                toml::Value::Integer(i) => *i as f64,
                other => {
                    return Err(key_err(
                        path,
                        text,
                        k,
                        format!(
                            "parameter `{k}` must be a number, found {}",
                            other.type_str()
                        ),
                    ));
                }
            };
            if let Some(reason) = check_value(k, x) {
                return Err(key_err(
                    path,
                    text,
                    k,
                    format!("parameter `{k}` = {x} {}: {reason}", unit_of(k)),
                ));
            }
            values.insert(k.clone(), x);
        }
        for k in &names {
            if !values.contains_key(k) {
                return Err(BiodynError::MissingParameter {
                    path: path.to_path_buf(),
                    key: k.clone(),
                    model: model.number(),
                });
            }
        }
        Ok(Self { model, values })
    }

    /// Reads a parameter TOML file (see [`Self::from_toml_str`]).
    pub fn from_toml_file(path: &Path) -> Result<Self> {
        Self::from_toml_str(&super::csvio::read_text(path)?, path)
    }

    /// Formats as TOML with units in comments, keys in the order of
    /// [`PhalanxCount::parameter_names`]; reading it back gives identical values.
    pub fn to_toml_string(&self, header: &str) -> String {
        let mut s = String::new();
        for l in header.lines() {
            s.push_str(&format!("# {l}\n"));
        }
        s.push_str(&format!("model = {}\n", self.model.number()));
        let mut keys = self.model.parameter_names();
        keys.extend(
            OPTIONAL_KEYS
                .iter()
                .filter(|k| self.values.contains_key(**k))
                .map(|k| k.to_string()),
        );
        for k in keys {
            // `{:?}` prints the shortest round-trip repr with a decimal point or exponent,
            // which TOML reads as a float.
            s.push_str(&format!("{k} = {:?}  # {}\n", self.values[&k], unit_of(&k)));
        }
        s
    }

    /// Model size.
    pub fn model(&self) -> PhalanxCount {
        self.model
    }
    /// All values by key (SI).
    pub fn values(&self) -> &BTreeMap<String, f64> {
        &self.values
    }
    /// The value of `key`, or [`BiodynError::MissingParameter`].
    pub fn get(&self, key: &str) -> Result<f64> {
        self.values
            .get(key)
            .copied()
            .ok_or_else(|| BiodynError::MissingParameter {
                path: PathBuf::new(),
                key: key.into(),
                model: self.model.number(),
            })
    }
    /// Sets an existing key to a physical value (checked), else an error naming the key.
    pub fn set(&mut self, key: &str, value: f64) -> Result<()> {
        if !self.values.contains_key(key) {
            return Err(BiodynError::UnknownParameter {
                path: PathBuf::new(),
                line: 0,
                key: key.into(),
                hint: unknown_hint(key, self.model),
            });
        }
        if let Some(reason) = check_value(key, value) {
            return Err(BiodynError::InvalidParameter {
                name: key.into(),
                value,
                reason,
            });
        }
        self.values.insert(key.into(), value);
        Ok(())
    }
}

fn unknown_hint(key: &str, model: PhalanxCount) -> String {
    let n = model.number();
    for m in [PhalanxCount::One, PhalanxCount::Two, PhalanxCount::Three] {
        if m.parameter_names().iter().any(|k| k == key) {
            return format!(
                " (it belongs to the {}-phalanx model, this file declares model = {n})",
                m.number()
            );
        }
    }
    format!(" (not a parameter of the {n}-phalanx model)")
}

/// The paper's parameter bounds (eqs. 27–29) or any user bounds: `key → (lo, hi)` in SI.
#[derive(Clone, Debug, PartialEq)]
pub struct Bounds {
    /// Bounds by parameter key, SI units, lo < hi.
    pub map: BTreeMap<String, (f64, f64)>,
}

impl Bounds {
    /// The bounds of eqs. 27–29 converted to SI (grams → kg) for all keys of all three models.
    pub fn paper() -> Self {
        let mut map = BTreeMap::new();
        let mut put = |keys: &[&str], lo: f64, hi: f64| {
            for k in keys {
                map.insert(k.to_string(), (lo, hi));
            }
        };
        // eq. 27: bones and joints
        put(&["m_d", "m_m", "m_p"], 8e-3, 32e-3);
        put(&["cr_dm", "cr_mp", "cr_pi"], 1.0, 1000.0);
        put(&["kr_dm", "kr_mp", "kr_pi"], 1.0, 1e4);
        // eq. 28: joints (translational), skin and tissue
        put(&["c_dm", "c_mp", "c_pi"], 0.1, 500.0);
        put(&["k_dm", "k_mp", "k_pi"], 1.0, 5e4);
        put(&["m_ds", "m_ms", "m_ps"], 1e-5, 5e-3);
        put(&["c_d", "c_m", "c_p"], 0.1, 500.0);
        put(&["k_d", "k_m", "k_p"], 1.0, 5e4);
        // eq. 29: additional bodies
        put(&["m_a1", "m_a2", "m_a3"], 5e-3, 0.25);
        put(&["cr_a1", "cr_a2", "cr_a3"], 1e-3, 500.0);
        put(&["kr_a1", "kr_a2", "kr_a3"], 1.0, 5e4);
        put(&["c_a1", "c_a2", "c_a3"], 0.1, 500.0);
        put(&["k_a1", "k_a2", "k_a3"], 0.1, 5e4);
        Self { map }
    }

    /// Parses a bounds TOML (`key = [lo, hi]`, SI units); keys must be known parameters of a
    /// chain model and satisfy lo < hi.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Self> {
        let table = parse_toml(text, path)?;
        let known = all_known_keys();
        let mut map = BTreeMap::new();
        for (k, v) in &table {
            if !known.contains(k) {
                return Err(BiodynError::UnknownParameter {
                    path: path.to_path_buf(),
                    line: line_of_key(text, k),
                    key: k.clone(),
                    hint: " (not a parameter of any phalanx model)".into(),
                });
            }
            let pair = match v {
                toml::Value::Array(a) if a.len() == 2 => {
                    let num = |x: &toml::Value| match x {
                        toml::Value::Float(f) => Some(*f),
                        toml::Value::Integer(i) => Some(*i as f64),
                        _ => None,
                    };
                    num(&a[0]).zip(num(&a[1]))
                }
                _ => None,
            };
            let Some((lo, hi)) = pair else {
                return Err(key_err(
                    path,
                    text,
                    k,
                    format!("bounds of `{k}` must be an array [lo, hi] of two numbers"),
                ));
            };
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(key_err(
                    path,
                    text,
                    k,
                    format!("bounds of `{k}` must be finite with lo < hi, found [{lo}, {hi}]"),
                ));
            }
            map.insert(k.clone(), (lo, hi));
        }
        Ok(Self { map })
    }

    /// Reads a bounds TOML file (see [`Self::from_toml_str`]).
    pub fn from_toml_file(path: &Path) -> Result<Self> {
        Self::from_toml_str(&super::csvio::read_text(path)?, path)
    }
}

/// Assembled chain: mass, damping and stiffness matrices in the DOF order of eqs. 14–16
/// ([y_a, φ_a, then y, φ, y_s of each phalanx from proximal to distal]).
#[derive(Clone, Debug)]
pub struct PhalanxModel {
    params: PhalanxParams,
    dof_names: Vec<String>,
    skin: Vec<usize>,
    bone: Vec<usize>,
    m: Mat<f64>,
    c: Mat<f64>,
    k: Mat<f64>,
}

/// A linear "stretch" δ = Σ g_i q_i of a spring; K += k g gᵀ is its energy Hessian.
fn add_spring(mat: &mut Mat<f64>, value: f64, g: &[(usize, f64)]) {
    for &(i, gi) in g {
        for &(j, gj) in g {
            mat[(i, j)] += value * gi * gj;
        }
    }
}

impl PhalanxModel {
    /// Assembles M, C, K from a parameter set (J = m l²/12 for every body, see module docs).
    pub fn new(params: &PhalanxParams) -> Result<Self> {
        let p = |k: &str| params.get(k);
        let model = params.model;
        let a = model.additional();
        let ph = model.phalanges();
        let n = 2 + 3 * ph.len();
        let mut names = vec![format!("y_{a}"), format!("phi_{a}")];
        let (mut m, mut c, mut k) = (Mat::zeros(n, n), Mat::zeros(n, n), Mat::zeros(n, n));
        let (mut skin, mut bone) = (Vec::new(), vec![0, 1]);
        let (m_a, l_a) = (p(&format!("m_{a}"))?, p(&format!("l_{a}"))?);
        m[(0, 0)] = m_a;
        m[(1, 1)] = m_a * l_a * l_a / 12.0;
        // Ground joint at the far end of the additional body (s = −l_a/2).
        let g = [(0, 1.0), (1, -l_a / 2.0)];
        add_spring(&mut k, p(&format!("k_{a}"))?, &g);
        add_spring(&mut c, p(&format!("c_{a}"))?, &g);
        add_spring(&mut k, p(&format!("kr_{a}"))?, &[(1, 1.0)]);
        add_spring(&mut c, p(&format!("cr_{a}"))?, &[(1, 1.0)]);
        // Previous body: (y index, φ index, length).
        let mut prev = (0usize, 1usize, l_a);
        for (i, x) in ph.iter().enumerate() {
            let (iy, ip, is) = (2 + 3 * i, 3 + 3 * i, 4 + 3 * i);
            names.extend([format!("y_{x}"), format!("phi_{x}"), format!("y_{x}s")]);
            bone.extend([iy, ip]);
            skin.push(is);
            let (mx, lx) = (p(&format!("m_{x}"))?, p(&format!("l_{x}"))?);
            m[(iy, iy)] = mx;
            m[(ip, ip)] = mx * lx * lx / 12.0;
            m[(is, is)] = p(&format!("m_{x}s"))?;
            let j = joint_name(x);
            // Translational joint between the distal end of prev and the proximal end of x.
            let g = [
                (prev.0, 1.0),
                (prev.1, prev.2 / 2.0),
                (iy, -1.0),
                (ip, lx / 2.0),
            ];
            add_spring(&mut k, p(&format!("k_{j}"))?, &g);
            add_spring(&mut c, p(&format!("c_{j}"))?, &g);
            // Rotational joint on the relative angle.
            let g = [(prev.1, -1.0), (ip, 1.0)];
            add_spring(&mut k, p(&format!("kr_{j}"))?, &g);
            add_spring(&mut c, p(&format!("cr_{j}"))?, &g);
            // Tissue between bone and skin.
            let g = [(iy, 1.0), (is, -1.0)];
            add_spring(&mut k, p(&format!("k_{x}"))?, &g);
            add_spring(&mut c, p(&format!("c_{x}"))?, &g);
            prev = (iy, ip, lx);
        }
        Ok(Self {
            params: params.clone(),
            dof_names: names,
            skin,
            bone,
            m,
            c,
            k,
        })
    }

    /// The parameter set the model was built from.
    pub fn params(&self) -> &PhalanxParams {
        &self.params
    }
    /// DOF names in matrix order (`y_a1`, `phi_a1`, `y_d`, `phi_d`, `y_ds`, …); y in m, φ in rad.
    pub fn dof_names(&self) -> &[String] {
        &self.dof_names
    }
    /// Indices of the skin DOFs (in contact with the plate).
    pub fn skin_dofs(&self) -> &[usize] {
        &self.skin
    }
    /// Mass matrix (kg, kg·m² on rotations).
    pub fn mass(&self) -> &Mat<f64> {
        &self.m
    }
    /// Damping matrix (N·s/m, N·m·s/rad on rotations, mixed N·s on couplings).
    pub fn damping(&self) -> &Mat<f64> {
        &self.c
    }
    /// Stiffness matrix (N/m, N·m/rad on rotations, mixed N on couplings).
    pub fn stiffness(&self) -> &Mat<f64> {
        &self.k
    }

    /// Undamped natural frequencies (Hz, ascending) of K x = ω² M x restricted to `dofs`.
    fn frequencies_of(&self, dofs: &[usize]) -> Result<Vec<f64>> {
        let n = dofs.len();
        // M is diagonal and positive: the symmetric-definite problem reduces exactly to the
        // standard symmetric one M^{-1/2} K M^{-1/2} (the Cholesky reduction of notes §3 with
        // a diagonal factor).
        let s: Vec<f64> = dofs.iter().map(|&i| 1.0 / self.m[(i, i)].sqrt()).collect();
        let a = Mat::<f64>::from_fn(n, n, |i, j| s[i] * self.k[(dofs[i], dofs[j])] * s[j]);
        let lam = a
            .self_adjoint_eigenvalues(Side::Lower)
            .map_err(|e| BiodynError::Numerical(format!("eigenvalues: {e:?}")))?;
        Ok(lam
            .into_iter()
            .map(|l| l.max(0.0).sqrt() / (2.0 * PI))
            .collect())
    }

    /// Undamped natural frequencies (Hz, ascending) of the free finger of eq. 9: all DOFs,
    /// skin masses free, no plate. Rigid-body modes cannot occur because the additional body is
    /// grounded (a zero stiffness parameter can still produce 0 Hz). Table 1 of the paper
    /// prints 2π times these values (rad/s) as "Hz"; see the module docs.
    pub fn natural_frequencies_hz(&self) -> Result<Vec<f64>> {
        let all: Vec<usize> = (0..self.m.nrows()).collect();
        self.frequencies_of(&all)
    }

    /// Undamped natural frequencies (Hz, ascending) with all skin masses clamped to a fixed
    /// plate (bone DOFs only): the resonances seen in the driving-point apparent mass.
    pub fn clamped_natural_frequencies_hz(&self) -> Result<Vec<f64>> {
        self.frequencies_of(&self.bone)
    }

    /// Driving-point apparent mass (kg) with all skin masses moving with a rigid plate, at each
    /// frequency (Hz, > 0). See the module docs for the condensation used.
    pub fn apparent_mass(&self, freqs_hz: &[f64]) -> Result<Vec<c64>> {
        let nb = self.bone.len();
        // Work arrays reused over frequencies: D_bb (row-major) and the right-hand side.
        let mut dbb = vec![c64::new(0.0, 0.0); nb * nb];
        let mut rhs = vec![c64::new(0.0, 0.0); nb];
        let mut out = Vec::with_capacity(freqs_hz.len());
        for &f in freqs_hz {
            if !(f.is_finite() && f > 0.0) {
                return Err(BiodynError::InvalidInput(format!(
                    "apparent mass needs frequencies > 0 Hz, got {f}"
                )));
            }
            let omega = 2.0 * PI * f;
            let d = |i: usize, j: usize| {
                c64::new(
                    self.k[(i, j)] - omega * omega * self.m[(i, j)],
                    omega * self.c[(i, j)],
                )
            };
            for (i, &bi) in self.bone.iter().enumerate() {
                for (j, &bj) in self.bone.iter().enumerate() {
                    dbb[i * nb + j] = d(bi, bj);
                }
                // Right-hand side −D_bs·1 for a unit plate displacement.
                rhs[i] = -self.skin.iter().map(|&s| d(bi, s)).sum::<c64>();
            }
            if !solve_in_place(&mut dbb, &mut rhs, nb) {
                return Err(BiodynError::Numerical(format!(
                    "singular bone dynamic stiffness at {f} Hz"
                )));
            }
            let mut force = c64::new(0.0, 0.0);
            for &s in &self.skin {
                for &s2 in &self.skin {
                    force += d(s, s2);
                }
                for (i, &b) in self.bone.iter().enumerate() {
                    force += d(s, b) * rhs[i];
                }
            }
            let am = force / (-omega * omega);
            if !(am.re.is_finite() && am.im.is_finite()) {
                return Err(BiodynError::Numerical(format!(
                    "non-finite apparent mass at {f} Hz"
                )));
            }
            out.push(am);
        }
        Ok(out)
    }
}

/// Solves the dense complex system A x = b in place (A row-major n×n, overwritten; b becomes
/// x) by Gaussian elimination with partial pivoting. Returns false if A is singular. The bone
/// blocks have at most 8 rows, where this is several times faster than a general LU with
/// allocations; the tests check the result against an independent nalgebra LU.
fn solve_in_place(a: &mut [c64], b: &mut [c64], n: usize) -> bool {
    for col in 0..n {
        let (mut piv, mut best) = (col, 0.0);
        for r in col..n {
            let v = a[r * n + col].norm();
            if v > best {
                best = v;
                piv = r;
            }
        }
        if !(best > 0.0 && best.is_finite()) {
            return false;
        }
        if piv != col {
            for j in 0..n {
                a.swap(piv * n + j, col * n + j);
            }
            b.swap(piv, col);
        }
        let inv = c64::new(1.0, 0.0) / a[col * n + col];
        for r in col + 1..n {
            let factor = a[r * n + col] * inv;
            if factor == c64::new(0.0, 0.0) {
                continue;
            }
            for j in col + 1..n {
                let u = a[col * n + j];
                a[r * n + j] -= factor * u;
            }
            let bc = b[col];
            b[r] -= factor * bc;
        }
    }
    for col in (0..n).rev() {
        let mut s = b[col];
        for j in col + 1..n {
            s -= a[col * n + j] * b[j];
        }
        b[col] = s / a[col * n + col];
    }
    true
}

/// A phalanx model as a [`ResponseModel`] for fitting: `free` parameters are varied, all other
/// parameters of `base` stay fixed. The response is the apparent mass (kg).
#[derive(Clone, Debug)]
pub struct PhalanxFit {
    /// Parameter set holding the fixed values (and the start of the free ones).
    pub base: PhalanxParams,
    /// Keys of the varied parameters, in the order of the parameter vector.
    pub free: Vec<String>,
}

impl PhalanxFit {
    /// Builds a fitting model; every `free` key must be a parameter of `base`.
    pub fn new(base: PhalanxParams, free: Vec<String>) -> Result<Self> {
        for k in &free {
            base.get(k)?;
        }
        Ok(Self { base, free })
    }

    /// Start vector: the current values of the free parameters in `base`.
    pub fn start(&self) -> Vec<f64> {
        self.free.iter().map(|k| self.base.values[k]).collect()
    }

    /// `base` with the free parameters set to `x`.
    pub fn with_values(&self, x: &[f64]) -> Result<PhalanxParams> {
        if x.len() != self.free.len() {
            return Err(BiodynError::InvalidInput(format!(
                "{} values for {} free parameters",
                x.len(),
                self.free.len()
            )));
        }
        let mut p = self.base.clone();
        for (k, v) in self.free.iter().zip(x) {
            p.set(k, *v)?;
        }
        Ok(p)
    }
}

impl ResponseModel for PhalanxFit {
    fn parameter_names(&self) -> Vec<String> {
        self.free.clone()
    }
    fn response(&self, params: &[f64], freqs_hz: &[f64]) -> Result<Vec<c64>> {
        PhalanxModel::new(&self.with_values(params)?)?.apparent_mass(freqs_hz)
    }
}
