//! Population bands: the rig for hands of other sizes. A member is a hand length and a hand
//! breadth (m); its parameter set scales the default geometry by the length ratio along the
//! digits and the palm and by the breadth ratio across them, and everything else (materials,
//! joint torques, bushings, contact, handle, rig) stays as in the parameter file. Masses follow
//! from the scaled volumes and the densities.
//!
//! Percentile members take the same percentile of length and breadth from normal distributions
//! with the file's `population.*` mean and standard deviation (ANSUR II men by default): a P5
//! member is a small hand in both directions, the usual scaled-manikin assumption (length and
//! breadth are correlated, not identical, in real hands).

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use super::build::{HandError, Rig, Variant};
use super::compare::{VariantRun, run_variant, write_impedance_rows};
use super::params::HandParams;

/// One member of a population: a named hand size.
#[derive(Clone, Debug, PartialEq)]
pub struct Member {
    /// Name (`P5`, or the population file's `member` column).
    pub name: String,
    /// Hand length, wrist crease to the tip of the middle finger (m).
    pub hand_length_m: f64,
    /// Hand breadth across the metacarpals (m).
    pub hand_breadth_m: f64,
}

/// Both variants of the rig for one member.
#[derive(Clone, Debug)]
pub struct MemberRun {
    /// The member.
    pub member: Member,
    /// The rigid variant's run.
    pub rigid: VariantRun,
    /// The flexible variant's run.
    pub flexible: VariantRun,
}

/// Keys scaled by the length ratio (every digit segment's `length` and `tip_length` are
/// matched by suffix).
const LENGTH_KEYS: [&str; 3] = ["palm.length", "palm.bone_length", "thumb.cmc.position_x"];

/// Keys scaled by the breadth ratio (every `outer_diameter`, `bone_diameter` and MCP
/// `position_y` are matched by suffix).
const BREADTH_KEYS: [&str; 6] = [
    "palm.width",
    "palm.thickness",
    "palm.bone_width",
    "palm.bone_thickness",
    "thumb.cmc.position_y",
    "thumb.cmc.position_z",
];

/// How a key scales: 'L' with the hand length, 'B' with the breadth, None not at all. Digit
/// keys are `DIGIT.PART.LEAF` (three parts; the bushings' keys have four).
fn scaling_of(key: &str) -> Option<char> {
    let parts: Vec<&str> = key.split('.').collect();
    let digit =
        parts.len() == 3 && (parts[0] == "thumb" || super::params::FINGERS.contains(&parts[0]));
    let leaf = parts[parts.len() - 1];
    if LENGTH_KEYS.contains(&key) || (digit && matches!(leaf, "length" | "tip_length")) {
        Some('L')
    } else if BREADTH_KEYS.contains(&key)
        || (digit
            && (matches!(leaf, "outer_diameter" | "bone_diameter")
                || (parts[1] == "mcp" && leaf == "position_y")))
    {
        Some('B')
    } else {
        None
    }
}

/// The parameter set of `member`: the file's geometry scaled by hand length / reference
/// length and hand breadth / reference breadth (`population.reference_hand_length`,
/// `population.reference_hand_breadth`: the hand the file's geometry describes).
pub fn member_params(p: &HandParams, member: &Member) -> Result<HandParams, HandError> {
    let sl = member.hand_length_m / p.v("population.reference_hand_length");
    let sb = member.hand_breadth_m / p.v("population.reference_hand_breadth");
    let mut q = p.clone();
    let scaled: Vec<(String, f64)> = p
        .values()
        .iter()
        .filter_map(|(k, v)| match scaling_of(k) {
            Some('L') => Some((k.clone(), v * sl)),
            Some('B') => Some((k.clone(), v * sb)),
            _ => None,
        })
        .collect();
    // All together: one key at a time would pass through states where a bone sticks out of
    // its wobbling mass.
    q.set_many(&scaled).map_err(|e| {
        HandError::Option(format!(
            "population member `{}` (hand length {} m, breadth {} m): {e}",
            member.name, member.hand_length_m, member.hand_breadth_m
        ))
    })?;
    Ok(q)
}

/// The inverse of the standard normal distribution function (Acklam's rational
/// approximation, relative error below 1.2e-9; exactly 0 at p = 0.5).
pub fn normal_quantile(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969683028665376e1,
        2.209460984245205e2,
        -2.759285104469687e2,
        1.38357751867269e2,
        -3.066479806614716e1,
        2.506628277459239,
    ];
    const B: [f64; 5] = [
        -5.447609879822406e1,
        1.615858368580409e2,
        -1.556989798598866e2,
        6.680131188771972e1,
        -1.328068155288572e1,
    ];
    const C: [f64; 6] = [
        -7.784894002430293e-3,
        -3.223964580411365e-1,
        -2.400758277161838,
        -2.549732539343734,
        4.374664141464968,
        2.938163982698783,
    ];
    const D: [f64; 4] = [
        7.784695709041462e-3,
        3.224671290700398e-1,
        2.445134137142996,
        3.754408661907416,
    ];
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p == 0.5 {
        0.0
    } else if p < 0.02425 {
        tail((-2.0 * p.ln()).sqrt())
    } else if p > 1.0 - 0.02425 {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

/// Members at the given percentiles (0–100, exclusive) of the file's population.
pub fn percentile_members(p: &HandParams, percentiles: &[f64]) -> Result<Vec<Member>, HandError> {
    if percentiles.is_empty() {
        return Err(HandError::Option("--percentiles: give at least one".into()));
    }
    let mut seen = Vec::new();
    let mut out = Vec::new();
    for &pc in percentiles {
        if !(pc.is_finite() && pc > 0.0 && pc < 100.0) {
            return Err(HandError::Option(format!(
                "--percentiles: {pc} is not a percentile between 0 and 100 (exclusive)"
            )));
        }
        if seen.contains(&pc) {
            return Err(HandError::Option(format!(
                "--percentiles: {pc} is given twice"
            )));
        }
        seen.push(pc);
        let z = normal_quantile(pc / 100.0);
        out.push(Member {
            name: format!("P{pc}"),
            hand_length_m: p.v("population.hand_length_mean")
                + z * p.v("population.hand_length_sd"),
            hand_breadth_m: p.v("population.hand_breadth_mean")
                + z * p.v("population.hand_breadth_sd"),
        });
    }
    Ok(out)
}

/// Reads a population file: CSV with the header `member,hand_length_m,hand_breadth_m` (extra
/// columns ignored), one member per row, names unique, sizes positive (m).
pub fn read_population(path: &Path) -> Result<Vec<Member>, HandError> {
    let err = |message: String| HandError::Data {
        path: path.to_path_buf(),
        message,
    };
    let text = std::fs::read_to_string(path).map_err(|e| err(format!("cannot read it: {e}")))?;
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty() && !l.trim_start().starts_with('#'));
    let Some((_, header)) = lines.next() else {
        return Err(err(
            "empty file (expected the header member,hand_length_m,hand_breadth_m)".into(),
        ));
    };
    let cols: Vec<&str> = header.split(',').map(str::trim).collect();
    let col = |name: &str| {
        cols.iter().position(|c| *c == name).ok_or_else(|| {
            err(format!(
                "line 1: no column `{name}` (the header must name member,hand_length_m,hand_breadth_m)"
            ))
        })
    };
    let (im, il, ib) = (
        col("member")?,
        col("hand_length_m")?,
        col("hand_breadth_m")?,
    );
    let mut names = BTreeSet::new();
    let mut out = Vec::new();
    for (i, line) in lines {
        let n = i + 1;
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        let get = |j: usize, what: &str| {
            f.get(j)
                .copied()
                .ok_or_else(|| err(format!("line {n}: no `{what}` value")))
        };
        let name = get(im, "member")?.to_string();
        if name.is_empty() {
            return Err(err(format!("line {n}: empty member name")));
        }
        let num = |j: usize, what: &str| -> Result<f64, HandError> {
            let s = get(j, what)?;
            let x: f64 = s
                .parse()
                .map_err(|_| err(format!("line {n}: `{what}` = `{s}` is not a number")))?;
            if !(x.is_finite() && x > 0.0) {
                return Err(err(format!(
                    "line {n}: `{what}` must be a positive length in m, got {s}"
                )));
            }
            Ok(x)
        };
        let (l, b) = (num(il, "hand_length_m")?, num(ib, "hand_breadth_m")?);
        if !names.insert(name.clone()) {
            return Err(err(format!("line {n}: member `{name}` is given twice")));
        }
        out.push(Member {
            name,
            hand_length_m: l,
            hand_breadth_m: b,
        });
    }
    if out.is_empty() {
        return Err(err("no members (rows after the header)".into()));
    }
    Ok(out)
}

/// The cache folder of a member's bodies: `CACHE/population/NAME`.
pub fn member_cache(cache: &Path, member: &Member) -> PathBuf {
    let safe: String = member
        .name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.' {
                c
            } else {
                '_'
            }
        })
        .collect();
    cache.join("population").join(safe)
}

/// Checks every member's parameter set (the scaled geometry must stay valid) before any work.
pub fn check_members(p: &HandParams, members: &[Member]) -> Result<(), HandError> {
    for m in members {
        member_params(p, m)?;
    }
    Ok(())
}

/// Runs both variants of the rig for every member (each member's wobbling masses meshed,
/// reduced and cached in its own folder `CACHE/population/NAME`; a member of the file's own
/// size uses `CACHE`).
pub fn run_population(
    p: &HandParams,
    rig: Rig,
    members: &[Member],
    cache: &Path,
    progress: &(dyn Fn(&str) + Sync),
) -> Result<Vec<MemberRun>, HandError> {
    let mut out = Vec::with_capacity(members.len());
    for m in members {
        progress(&format!(
            "population member {}: hand length {:.1} mm, breadth {:.1} mm",
            m.name,
            1e3 * m.hand_length_m,
            1e3 * m.hand_breadth_m
        ));
        let q = member_params(p, m)?;
        // A member of the file's own size (P50 of a population centred on it) reuses the
        // main comparison's bodies; every other member has its own folder.
        let dir = if q.values() == p.values() {
            cache.to_path_buf()
        } else {
            member_cache(cache, m)
        };
        let rigid = run_variant(&q, rig, Variant::Rigid, &dir, progress)?;
        let flexible = run_variant(&q, rig, Variant::Flexible, &dir, progress)?;
        out.push(MemberRun {
            member: m.clone(),
            rigid,
            flexible,
        });
    }
    Ok(out)
}

/// Writes `population.csv` (`member,freq_hz,rigid_mag,rigid_phase_deg,flexible_mag,flexible_phase_deg`)
/// and `population.svg`/`.png` (each variant's population band — pointwise min–max of |Z|
/// and phase over the members, shaded, with the mean as a line — beside the measured band
/// when given); returns the files written.
pub fn write_population(
    dir: &Path,
    runs: &[MemberRun],
    title: &str,
    band: Option<&crate::biodyn::plot::MeasuredBand>,
) -> Result<Vec<PathBuf>, HandError> {
    let csv = dir.join("population.csv");
    crate::io::write_atomic(&csv, |w| {
        writeln!(
            w,
            "member,freq_hz,rigid_mag,rigid_phase_deg,flexible_mag,flexible_phase_deg"
        )?;
        for r in runs {
            let prefix = format!("{},", r.member.name);
            write_impedance_rows(
                w,
                &prefix,
                Some(&r.rigid.impedance),
                Some(&r.flexible.impedance),
            )?;
        }
        Ok(())
    })?;
    use crate::biodyn::plot::Band;
    let rigid: Vec<_> = runs.iter().map(|r| &r.rigid.impedance).collect();
    let flexible: Vec<_> = runs.iter().map(|r| &r.flexible.impedance).collect();
    let (rigid_band, flexible_band) = (members_band(&rigid), members_band(&flexible));
    let unit = rigid.first().map_or("", |z| z.kind().unit());
    let mut bands = Vec::new();
    if let Some(b) = band {
        bands.push(Band {
            label: "measured",
            band: b,
            shade: (150, 150, 150),
            line: (0, 0, 0),
            unit,
        });
    }
    let (svg, png) = (dir.join("population.svg"), dir.join("population.png"));
    match (&rigid_band, &flexible_band) {
        (Some(r), Some(f)) => {
            bands.push(Band {
                label: "rigid",
                band: r,
                shade: (0, 0, 255),
                line: (0, 0, 255),
                unit,
            });
            bands.push(Band {
                label: "flexible",
                band: f,
                shade: (255, 0, 0),
                line: (255, 0, 0),
                unit,
            });
            crate::biodyn::plot::plot_bands(Some(&svg), Some(&png), title, &[], &bands)
        }
        // Members on different frequency grids (never from `run_population`): one curve each.
        _ => {
            let names: Vec<(String, &crate::biodyn::FrequencyResponse)> = runs
                .iter()
                .flat_map(|r| {
                    [
                        (format!("rigid {}", r.member.name), &r.rigid.impedance),
                        (format!("flexible {}", r.member.name), &r.flexible.impedance),
                    ]
                })
                .collect();
            let curves: Vec<(&str, &crate::biodyn::FrequencyResponse)> =
                names.iter().map(|(n, z)| (n.as_str(), *z)).collect();
            crate::biodyn::plot::plot_bands(Some(&svg), Some(&png), title, &curves, &bands)
        }
    }
    .map_err(|e| HandError::Option(e.to_string()))?;
    Ok(vec![csv, svg, png])
}

/// The pointwise minimum, mean and maximum of |Z| and of its phase over the members' responses
/// (the population band of one variant); `None` when there is none or their frequency grids
/// differ.
pub fn members_band(
    responses: &[&crate::biodyn::FrequencyResponse],
) -> Option<crate::biodyn::plot::MeasuredBand> {
    let first = responses.first()?;
    let f = first.freqs_hz().to_vec();
    if f.is_empty() || responses.iter().any(|r| r.freqs_hz() != f.as_slice()) {
        return None;
    }
    let stats = |columns: Vec<Vec<f64>>| -> [Vec<f64>; 3] {
        let n = columns.len() as f64;
        let at = |i: usize| columns.iter().map(move |c| c[i]);
        [
            (0..f.len())
                .map(|i| at(i).fold(f64::INFINITY, f64::min))
                .collect(),
            (0..f.len()).map(|i| at(i).sum::<f64>() / n).collect(),
            (0..f.len())
                .map(|i| at(i).fold(f64::NEG_INFINITY, f64::max))
                .collect(),
        ]
    };
    let mag = stats(responses.iter().map(|r| r.magnitude()).collect());
    let phase_deg = stats(responses.iter().map(|r| r.phase_deg()).collect());
    Some(crate::biodyn::plot::MeasuredBand {
        freqs_hz: f,
        mag,
        phase_deg,
    })
}

/// The `population` entry of `summary.json`: per member its size, finger mass and each
/// variant's resonance (Hz) and contact forces (N).
pub fn summary(runs: &[MemberRun]) -> serde_json::Value {
    let contacts = |v: &VariantRun| {
        v.contact_forces
            .iter()
            .map(|(n, d, f)| serde_json::json!({"name": n, "penetration_m": d, "force_n": f}))
            .collect::<Vec<_>>()
    };
    serde_json::Value::Array(
        runs.iter()
            .map(|r| {
                serde_json::json!({
                    "member": r.member.name,
                    "hand_length_m": r.member.hand_length_m,
                    "hand_breadth_m": r.member.hand_breadth_m,
                    "finger_mass_kg": r.rigid.finger_mass_kg,
                    "resonance_hz": {"rigid": r.rigid.resonance_hz, "flexible": r.flexible.resonance_hz},
                    "contacts": {"rigid": contacts(&r.rigid), "flexible": contacts(&r.flexible)},
                })
            })
            .collect(),
    )
}
