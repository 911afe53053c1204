//! `modalflex run`: reads a model file, builds the system and runs its analyses, writing
//! (the file names, columns and keys are a contract):
//! - `DIR/frf.csv` — columns `freq_hz,re,im` of the requested quantity (SI), and `DIR/frf.svg`
//!   (magnitude and phase);
//! - `DIR/transient.csv` — `t_s` and one column per requested output, named in the model;
//! - `DIR/summary.json` — DOFs, analyses, timings, the static residual, contact forces and
//!   joint coordinates at the equilibrium, modes.
//!
//! Every file is written atomically; the summary comes last, so its presence means the run
//! finished.

use std::path::Path;
use std::time::Instant;

use nalgebra::Vector3;
use serde_json::{Value, json};

use super::frf::{FrfOptions, FrfQuantity, Probe, frf, frf_dense};
use super::integrate::{FlexInertia, IntegratorOptions, OutputKind, TransientOutput, integrate};
use super::joints::Axis;
use super::linearise::{LinearModel, linearise};
use super::model::{
    FileFlexSource, FlexSource, ModalSpec, ModelFile, OutputSpec, ProbeSpec, read_model,
};
use super::modes::modes;
use super::statics::{StaticOptions, StaticResult, solve_statics};
use super::system::{State, System};
use super::{MbsError, Result, invalid};

fn probe(sys: &System, p: &ProbeSpec, what: &str) -> Result<Probe> {
    let d = Vector3::from(p.direction);
    if !(d.norm() > 0.0) {
        return Err(invalid(
            format!("frf.{what}"),
            "`direction` must be non-zero",
        ));
    }
    let marker = sys.marker_in(&p.marker, &format!(" in frf.{what}"))?;
    if matches!(
        sys.bodies[sys.markers[marker.0].body].kind,
        super::bodies::BodyKind::Ground
    ) {
        // A force on ground moves nothing, and ground's response is identically zero: every
        // quantity would be 0, ∞ or NaN.
        return Err(invalid(
            format!("frf.{what}"),
            format!(
                "marker `{}` is on ground, which does not move; choose a marker on a moving body",
                p.marker
            ),
        ));
    }
    Ok(Probe {
        marker,
        direction: d,
        rotational: p.rotational,
    })
}

/// Translates output specs into output kinds (names checked).
pub fn outputs(sys: &System, specs: &[OutputSpec]) -> Result<Vec<TransientOutput>> {
    let mut out = Vec::new();
    for o in specs {
        let item = format!("transient output `{}`", o.name);
        if o.name.is_empty() || o.name == "t_s" || o.name.contains(',') {
            return Err(invalid(
                &item,
                "column names must be non-empty, not `t_s`, without commas",
            ));
        }
        if out.iter().any(|x: &TransientOutput| x.name == o.name) {
            return Err(MbsError::DuplicateName {
                what: "transient output",
                name: o.name.clone(),
            });
        }
        let chosen = [
            o.joint.is_some(),
            o.marker.is_some(),
            o.load.is_some(),
            o.contact.is_some(),
            o.energy == Some(true),
        ]
        .iter()
        .filter(|b| **b)
        .count();
        if chosen != 1 {
            return Err(invalid(
                &item,
                "give exactly one of `joint`, `marker`, `load`, `contact`, `energy = true`",
            ));
        }
        let kind = if let Some(j) = &o.joint {
            let ax = o
                .axis
                .as_deref()
                .ok_or_else(|| invalid(&item, "a joint output needs `axis`"))?;
            let axis = Axis::from_name(ax)
                .ok_or_else(|| invalid(&item, format!("unknown axis `{ax}`")))?;
            OutputKind::Joint {
                joint: sys.joint_index(j)?,
                axis,
            }
        } else if let Some(m) = &o.marker {
            let mk = sys.marker_in(m, &format!(" in {item}"))?;
            let d = Vector3::from(
                o.direction
                    .ok_or_else(|| invalid(&item, "a marker output needs `direction`"))?,
            );
            if !(d.norm() > 0.0) {
                return Err(invalid(&item, "`direction` must be non-zero"));
            }
            let d = d.normalize();
            match o.quantity.as_deref().unwrap_or("displacement") {
                "position" => OutputKind::Position(mk, d),
                "displacement" => OutputKind::Displacement(mk, d),
                "velocity" => OutputKind::Velocity(mk, d),
                "acceleration" => OutputKind::Acceleration(mk, d),
                "angular_velocity" => OutputKind::AngularVelocity(mk, d),
                "deformation" => {
                    if sys.markers[mk.0].interface.is_none() {
                        return Err(invalid(
                            &item,
                            format!(
                                "quantity `deformation` needs an interface marker of a flexible body, `{m}` is not one"
                            ),
                        ));
                    }
                    OutputKind::Deformation(mk, d)
                }
                q => {
                    return Err(invalid(
                        &item,
                        format!(
                            "unknown quantity `{q}` (position, displacement, velocity, acceleration, angular_velocity, deformation)"
                        ),
                    ));
                }
            }
        } else if let Some(l) = &o.load {
            let i = sys
                .forces
                .iter()
                .position(|f| f.name() == l && matches!(f, super::forces::ForceElement::Load(_)))
                .ok_or_else(|| MbsError::UnknownName {
                    what: "load",
                    name: l.clone(),
                    context: format!(" in {item}"),
                })?;
            OutputKind::Load(i)
        } else if let Some(c) = &o.contact {
            let i = sys
                .contacts
                .iter()
                .position(|x| &x.name == c)
                .ok_or_else(|| MbsError::UnknownName {
                    what: "contact",
                    name: c.clone(),
                    context: format!(" in {item}"),
                })?;
            OutputKind::Contact(i)
        } else {
            OutputKind::Energy
        };
        out.push(TransientOutput {
            name: o.name.clone(),
            kind,
        });
    }
    Ok(out)
}

/// Runs a model file with the default flexible-body source; returns the summary JSON.
pub fn run_file(path: &Path, out_dir: &Path) -> Result<Value> {
    run_file_with(path, out_dir, &mut FileFlexSource::default())
}

/// Runs a model file, taking flexible bodies from `flex`.
pub fn run_file_with(path: &Path, out_dir: &Path, flex: &mut dyn FlexSource) -> Result<Value> {
    let t0 = Instant::now();
    let model = read_model(path)?;
    let t_read = t0.elapsed().as_secs_f64();
    let base = path.parent().unwrap_or(Path::new("."));
    run_model(&model, base, out_dir, flex, t_read)
}

/// Runs an in-memory model (`base_dir` resolves relative file names).
pub fn run_model(
    model: &ModelFile,
    base_dir: &Path,
    out_dir: &Path,
    flex: &mut dyn FlexSource,
    t_read: f64,
) -> Result<Value> {
    let mut timings = serde_json::Map::new();
    timings.insert("read".into(), json!(t_read));
    let t = Instant::now();
    let sys = model.build(base_dir, flex)?;
    timings.insert("build".into(), json!(t.elapsed().as_secs_f64()));
    // Validate everything that names things before any long computation.
    let frf_spec = frf_request(&sys, model)?;
    let tr_spec = transient_request(&sys, model)?;
    std::fs::create_dir_all(out_dir).map_err(|source| MbsError::Io {
        path: out_dir.to_path_buf(),
        source,
    })?;
    let mut analyses = Vec::new();
    let mut summary = serde_json::Map::new();
    summary.insert("model".into(), json!(model.model.name));
    summary.insert("bodies".into(), json!(sys.bodies.len() - 1));
    summary.insert("dofs".into(), json!(sys.n_dofs()));
    summary.insert("coordinates".into(), json!(sys.n_coordinates()));
    summary.insert("modal_coordinates".into(), json!(sys.n_modal()));
    summary.insert("constraints".into(), json!(sys.n_constraints()));
    summary.insert("redundant_constraints".into(), json!(sys.redundant));
    let need_statics = model.statics.is_some()
        || frf_spec.is_some()
        || model.modal.is_some()
        || tr_spec.as_ref().is_some_and(|t| t.1);
    let mut eq: Option<StaticResult> = None;
    if need_statics {
        let (r, v) = run_statics(&sys, model, &mut timings)?;
        summary.insert("statics".into(), v);
        analyses.push("statics");
        eq = Some(r);
    }
    let lin = if frf_spec.is_some() || model.modal.is_some() {
        let t = Instant::now();
        let l = linearise(&sys, eq.as_ref().expect("statics ran"))?;
        timings.insert("linearise".into(), json!(t.elapsed().as_secs_f64()));
        Some(l)
    } else {
        None
    };
    if let Some(ms) = &model.modal {
        let lin = lin.as_ref().expect("linearised");
        summary.insert("modes".into(), run_modal(&sys, lin, ms, &mut timings)?);
        analyses.push("modal");
    }
    if let Some((q, opts, dense)) = &frf_spec {
        let lin = lin.as_ref().expect("linearised");
        let v = run_frf(
            &sys,
            lin,
            (*q, opts, *dense),
            &model.model.name,
            out_dir,
            &mut timings,
        )?;
        summary.insert("frf".into(), v);
        analyses.push("frf");
    }
    if let Some((outs, start_eq, opts)) = &tr_spec {
        let start = if *start_eq {
            eq.as_ref().expect("statics ran").state.clone()
        } else {
            sys.initial_state()
        };
        let v = run_transient(&sys, &start, outs, opts, out_dir, &mut timings)?;
        summary.insert("transient".into(), v);
        analyses.push("transient");
    }
    summary.insert("analysis".into(), json!(analyses));
    summary.insert("timings_s".into(), Value::Object(timings));
    let v = Value::Object(summary);
    let text = serde_json::to_string_pretty(&v).expect("json");
    crate::io::write_string_atomic(&out_dir.join("summary.json"), &(text + "\n"))?;
    Ok(v)
}

/// Stage times of a run (s), by stage name.
type Timings = serde_json::Map<String, Value>;

/// What `[frf]` asks for: the quantity, the probes and frequencies, and whether by the dense
/// solve; checked against the system before any analysis runs.
fn frf_request(sys: &System, model: &ModelFile) -> Result<Option<(FrfQuantity, FrfOptions, bool)>> {
    Ok(match &model.frf {
        Some(f) => {
            let q = FrfQuantity::from_name(&f.quantity).ok_or_else(|| {
                invalid("frf", format!("unknown quantity `{}` (receptance, mobility, accelerance, impedance, apparent_mass, apparent_stiffness)", f.quantity))
            })?;
            let input = probe(sys, &f.input, "input")?;
            let output = match &f.output {
                Some(o) => probe(sys, o, "output")?,
                None => input.clone(),
            };
            let dense = match f.method.as_deref().unwrap_or("condensed") {
                "condensed" => false,
                "dense" => true,
                m => {
                    return Err(invalid(
                        "frf",
                        format!("method must be `condensed` or `dense`, got `{m}`"),
                    ));
                }
            };
            Some((
                q,
                FrfOptions {
                    input,
                    output,
                    freqs_hz: f.freq_hz.values()?,
                },
                dense,
            ))
        }
        None => None,
    })
}

/// What `[transient]` asks for: the outputs, whether to start from the equilibrium, and the
/// integrator's options; checked before any analysis runs.
fn transient_request(
    sys: &System,
    model: &ModelFile,
) -> Result<Option<(Vec<TransientOutput>, bool, IntegratorOptions)>> {
    Ok(match &model.transient {
        Some(tr) => {
            let outs = outputs(sys, &tr.outputs)?;
            let start_eq = match tr.start.as_deref().unwrap_or("initial") {
                "initial" => false,
                "equilibrium" => true,
                s => {
                    return Err(invalid(
                        "transient",
                        format!("start must be `initial` or `equilibrium`, got `{s}`"),
                    ));
                }
            };
            let flexible_inertia = match tr.flexible_inertia.as_deref().unwrap_or("full") {
                "full" => FlexInertia::Full,
                "partial" => FlexInertia::Partial,
                s => {
                    return Err(invalid(
                        "transient",
                        format!("flexible_inertia must be `full` or `partial`, got `{s}`"),
                    ));
                }
            };
            let opts = IntegratorOptions {
                duration_s: tr.duration_s,
                step_s: tr.step_s,
                rho_inf: tr.rho_inf.unwrap_or(0.9),
                tolerance: tr.tolerance.unwrap_or(1e-9),
                output_every: tr.output_every.unwrap_or(1),
                flexible_inertia,
                ..Default::default()
            };
            Some((outs, start_eq, opts))
        }
        None => None,
    })
}

/// Static equilibrium and its summary: residual, iterations, contacts, joint coordinates.
fn run_statics(
    sys: &System,
    model: &ModelFile,
    timings: &mut Timings,
) -> Result<(StaticResult, Value)> {
    let so = match &model.statics {
        Some(s) => StaticOptions {
            tolerance: s.tolerance,
            max_iterations: s.max_iterations,
        },
        None => StaticOptions::default(),
    };
    let t = Instant::now();
    let r = solve_statics(sys, &so)?;
    timings.insert("statics".into(), json!(t.elapsed().as_secs_f64()));
    let contacts: Vec<Value> = sys
        .contact_states(&r.state)
        .iter()
        .zip(&sys.contacts)
        .map(|(s, c)| json!({"name": c.name, "penetration_m": s.penetration, "force_n": s.force}))
        .collect();
    // The six relative coordinates of every joint at the equilibrium (m, rad): where the
    // preload has put the joints, e.g. the finger's flexion angles.
    let joints: serde_json::Map<String, Value> = sys
        .joints
        .iter()
        .enumerate()
        .map(|(ji, j)| {
            let s = sys.joint_relative(&r.state, ji).s;
            let axes: serde_json::Map<String, Value> = Axis::ALL
                .iter()
                .map(|a| (a.name().to_string(), json!(s[a.index()])))
                .collect();
            (j.name.clone(), Value::Object(axes))
        })
        .collect();
    let v = json!({
        "residual": r.residual,
        "iterations": r.iterations,
        "constraint_violation": r.constraint_violation,
        "contacts": contacts,
        "joint_coordinates": joints,
    });
    Ok((r, v))
}

/// Undamped (and, where defined, damped) modes and their summary.
fn run_modal(
    sys: &System,
    lin: &LinearModel,
    ms: &ModalSpec,
    timings: &mut Timings,
) -> Result<Value> {
    let t = Instant::now();
    let md = modes(sys, lin)?;
    timings.insert("modal".into(), json!(t.elapsed().as_secs_f64()));
    let n = ms.count.unwrap_or(usize::MAX).min(md.frequencies_hz.len());
    let mut m = json!({
        "frequencies_hz": &md.frequencies_hz[..n],
        "massless_directions": md.massless,
    });
    if let Some(d) = &md.damped {
        let k = n.min(d.len());
        m["damped_frequencies_hz"] =
            json!(d[..k].iter().map(|x| x.frequency_hz).collect::<Vec<_>>());
        m["damping_ratios"] = json!(d[..k].iter().map(|x| x.damping_ratio).collect::<Vec<_>>());
    }
    Ok(m)
}

/// The frequency response: `frf.csv`, `frf.svg` and its summary; never writes a non-finite row.
fn run_frf(
    sys: &System,
    lin: &LinearModel,
    (q, opts, dense): (FrfQuantity, &FrfOptions, bool),
    model_name: &str,
    out_dir: &Path,
    timings: &mut Timings,
) -> Result<Value> {
    let t = Instant::now();
    let r = if dense {
        frf_dense(sys, lin, opts)?
    } else {
        frf(sys, lin, opts)?
    };
    timings.insert("frf".into(), json!(t.elapsed().as_secs_f64()));
    let vals = r.quantity(q);
    // Never write NaN or ∞ rows: a singular response (e.g. an impedance at a point that
    // cannot move) is an error naming the first frequency where it happens.
    if let Some((f, v)) = r
        .freqs_hz
        .iter()
        .zip(&vals)
        .find(|(_, v)| !(v.re.is_finite() && v.im.is_finite()))
    {
        return Err(MbsError::Numerical(format!(
            "frf: the {} at {f} Hz is not finite ({} + {}i); nothing written",
            q.name(),
            v.re,
            v.im
        )));
    }
    let csv = out_dir.join("frf.csv");
    crate::io::write_atomic(&csv, |w| {
        writeln!(w, "freq_hz,re,im")?;
        for (f, v) in r.freqs_hz.iter().zip(&vals) {
            writeln!(w, "{f},{},{}", v.re, v.im)?;
        }
        Ok(())
    })?;
    let title = format!("{} — {}", model_name, q.name());
    crate::biodyn::plot::plot_complex_svg(
        &out_dir.join("frf.svg"),
        &title,
        q.unit(),
        &[(q.name(), &r.freqs_hz, &vals)],
    )
    .map_err(|e| MbsError::InvalidInput(e.to_string()))?;
    Ok(json!({
        "quantity": q.name(),
        "unit": q.unit(),
        "points": r.freqs_hz.len(),
        "method": if dense { "dense" } else { "condensed" },
        "files": ["frf.csv", "frf.svg"],
    }))
}

/// Time integration from `start`: `transient.csv` and its summary.
fn run_transient(
    sys: &System,
    start: &State,
    outs: &[TransientOutput],
    opts: &IntegratorOptions,
    out_dir: &Path,
    timings: &mut Timings,
) -> Result<Value> {
    let tr = integrate(sys, start, opts, outs)?;
    timings.insert("transient".into(), json!(tr.wall_s));
    let mut names = vec!["t_s"];
    names.extend(tr.names.iter().map(|s| s.as_str()));
    let mut cols: Vec<&[f64]> = vec![&tr.t];
    cols.extend(tr.columns.iter().map(|c| c.as_slice()));
    crate::biodyn::csvio::write_signals_csv(&out_dir.join("transient.csv"), &names, &cols)
        .map_err(|e| MbsError::InvalidInput(e.to_string()))?;
    let loss = sys
        .flex
        .iter()
        .any(|f| f.data.loss_factor.is_some_and(|e| e > 0.0));
    Ok(json!({
        "steps": tr.steps,
        "step_s": opts.step_s,
        "flexible_inertia": match opts.flexible_inertia {
            FlexInertia::Full => "full",
            FlexInertia::Partial => "partial",
        },
        "notes": tr.notes,
        "newton_iterations": tr.newton_iterations,
        "max_constraint_violation": tr.max_constraint_violation,
        "real_time_factor": tr.wall_s / opts.duration_s,
        "loss_factor_ignored": loss,
        "file": "transient.csv",
    }))
}
