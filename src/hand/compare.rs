//! The rigid-versus-flexible comparison on the middle-finger rig (hand paper, Figs. 5–6): both
//! variants from one parameter file, the driving-point impedance at the handle 10–500 Hz, the
//! resonance (impedance-magnitude minimum), optional measured data with the error metrics of the
//! finger paper (eqs. 22–23, R²), automated fitting, and the modal-truncation study on the
//! finger.
//!
//! Stages and their timings: meshing (generate and write the wobbling-mass meshes), reduction
//! (Craig–Bampton of each flexible wobbling mass, or a provenance-checked `.mfb` from the cache),
//! model build, statics (the preloaded equilibrium), sweep (linearisation and the frequency
//! response).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use nalgebra::Vector3;

use super::build::{FileLayout, HandError, HandModel, Variant, build_rig};
use super::params::HandParams;
use crate::biodyn::{FrequencyResponse, ResponseKind};
use crate::mbs::bodies::FlexBody;
use crate::mbs::frf::{FrfOptions, Probe, frf};
use crate::mbs::linearise::linearise;
use crate::mbs::model::{BodySpec, FlexSource};
use crate::mbs::statics::{StaticOptions, solve_statics};
use crate::mbs::{MbsError, System};
use crate::modal::reduced::ReducedBody;

/// Seconds spent in each stage of one variant.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct StageTimes {
    /// Generating and writing the wobbling-mass meshes.
    pub meshing: f64,
    /// Reducing the flexible wobbling masses (or reading them from the cache).
    pub reduction: f64,
    /// Building the multibody system.
    pub build: f64,
    /// Static equilibrium under the preload.
    pub statics: f64,
    /// Linearisation and the frequency sweep.
    pub sweep: f64,
}

/// One reduced wobbling mass as used by a run.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ReducedInfo {
    /// Body name.
    pub body: String,
    /// Fixed-interface modes kept.
    pub modes_kept: usize,
    /// Free DOFs of its FE mesh.
    pub fe_dofs: usize,
    /// Taken from the cache (no reduction run).
    pub from_cache: bool,
    /// Seconds of the reduction that made it (as recorded in the body).
    pub reduction_s: f64,
    /// Mass (kg).
    pub mass_kg: f64,
}

/// The result of one variant on the rig.
#[derive(Clone, Debug)]
pub struct VariantRun {
    /// Which variant.
    pub variant: Variant,
    /// Driving-point impedance at the handle (N·s/m).
    pub impedance: FrequencyResponse,
    /// Bodies of the multibody model (ground not counted).
    pub bodies: usize,
    /// Degrees of freedom of the linearised model (independent coordinates, modal ones included).
    pub dofs: usize,
    /// Reduced wobbling masses (flexible variant).
    pub reduced: Vec<ReducedInfo>,
    /// Resonance: frequency of the impedance-magnitude minimum (Hz).
    pub resonance_hz: f64,
    /// Mass of the finger (bones and wobbling masses) from the geometry (kg).
    pub finger_mass_kg: f64,
    /// Static residual norm (N, N·m) and Newton iterations.
    pub statics_residual: f64,
    /// Newton iterations of the statics.
    pub statics_iterations: usize,
    /// Force transmitted by the handle's prismatic joint along the pull direction at the
    /// equilibrium, and the contact forces (N).
    pub contact_forces: Vec<(String, f64, f64)>,
    /// Stage times.
    pub timing: StageTimes,
}

/// Reduced bodies held in memory by body name, handed to the model builder.
#[derive(Default)]
pub struct MemoryFlexSource {
    bodies: BTreeMap<String, Arc<FlexBody>>,
}

impl MemoryFlexSource {
    /// Adds a reduced body under a model body name.
    pub fn insert(&mut self, name: &str, rb: &ReducedBody, source: &str) -> Result<(), MbsError> {
        let fb = crate::mbs::flexible::from_reduced(name, rb, source)?;
        self.bodies.insert(name.to_string(), Arc::new(fb));
        Ok(())
    }
}

impl FlexSource for MemoryFlexSource {
    fn flexible(&mut self, spec: &BodySpec, _base: &Path) -> Result<Arc<FlexBody>, MbsError> {
        self.bodies
            .get(&spec.name)
            .cloned()
            .ok_or_else(|| MbsError::Flexible {
                body: spec.name.clone(),
                message: "no reduced body was prepared for it".into(),
            })
    }
}

/// Reduced wobbling masses of a rig or hand, keyed by body name: the base bodies (at the
/// reduction's material) that evaluations rescale with [`ReducedBody::with_material`].
#[derive(Clone, Default)]
pub struct ReducedSet {
    /// Body name → reduced body and its info.
    pub bodies: BTreeMap<String, (Arc<ReducedBody>, ReducedInfo)>,
}

/// Meshes and reduces (or takes from the cache) every flexible wobbling mass of `model`.
/// Returns the set and the seconds spent meshing and reducing.
pub fn reduce_all(
    model: &HandModel,
    progress: &dyn Fn(&str),
) -> Result<(ReducedSet, f64, f64), HandError> {
    let t = Instant::now();
    model.write_meshes()?;
    let meshing = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let mut set = ReducedSet::default();
    for w in &model.wobbling_masses {
        if let Some(d) = w.cache.parent()
            && !d.as_os_str().is_empty()
        {
            std::fs::create_dir_all(d).map_err(|source| HandError::Io {
                path: d.to_path_buf(),
                source,
            })?;
        }
        let t1 = Instant::now();
        let (rb, cached) = w
            .spec
            .reduce_cached(&w.cache, &crate::modal::EigenOptions::default())
            .map_err(|e| HandError::Reduction {
                body: w.body.clone(),
                message: e.to_string(),
            })?;
        let info = ReducedInfo {
            body: w.body.clone(),
            modes_kept: rb.n_modes(),
            fe_dofs: 3 * rb.nodes().len(),
            from_cache: cached,
            reduction_s: {
                let t = rb.timing();
                t.transform + t.constraint_modes + t.eigen + t.reduced
            },
            mass_kg: rb.mass_kg(),
        };
        progress(&format!(
            "  {}: {} modes below {} Hz, {} FE DOFs, {} ({:.2} s)",
            w.body,
            info.modes_kept,
            w.spec.max_freq_hz,
            info.fe_dofs,
            if cached { "from the cache" } else { "reduced" },
            t1.elapsed().as_secs_f64()
        ));
        set.bodies.insert(w.body.clone(), (Arc::new(rb), info));
    }
    Ok((set, meshing, t.elapsed().as_secs_f64()))
}

/// The flexible bodies of an evaluation: the base reductions rescaled to the parameters'
/// tissue modulus and density (exact for a homogeneous body with the same ν, no re-solve), with
/// the parameters' damping ratio.
fn flex_source(p: &HandParams, model: &HandModel, set: &ReducedSet) -> Result<MemoryFlexSource, HandError> {
    let mut src = MemoryFlexSource::default();
    for w in &model.wobbling_masses {
        let (rb, _) = set.bodies.get(&w.body).ok_or_else(|| HandError::Reduction {
            body: w.body.clone(),
            message: "not reduced".into(),
        })?;
        let (e, rho) = (p.v("tissue.youngs_modulus"), p.v("tissue.density"));
        let m = rb.material().ok_or_else(|| HandError::Reduction {
            body: w.body.clone(),
            message: "the reduced body has no material".into(),
        })?;
        if (m.poisson_ratio - p.v("tissue.poisson_ratio")).abs() > 0.0 {
            return Err(HandError::Reduction {
                body: w.body.clone(),
                message: "the reduced body's Poisson ratio differs from the parameters' (re-reduce)".into(),
            });
        }
        let scaled = if m.youngs_modulus == e && m.density == rho {
            (**rb).clone()
        } else {
            rb.with_material(e, rho).map_err(|err| HandError::Reduction {
                body: w.body.clone(),
                message: err.to_string(),
            })?
        };
        let body = scaled
            .with_damping(w.spec.damping.clone())
            .map_err(|err| HandError::Reduction {
                body: w.body.clone(),
                message: err.to_string(),
            })?;
        src.insert(&w.body, &body, "hand model")?;
    }
    Ok(src)
}

/// Runs one variant of the rig: build, statics, sweep. `set` holds the reduced wobbling masses
/// (flexible variant; see [`reduce_all`]).
pub fn run_rig(
    p: &HandParams,
    model: &HandModel,
    set: &ReducedSet,
) -> Result<VariantRun, HandError> {
    let mut timing = StageTimes::default();
    let t = Instant::now();
    let sys: System = match model.variant {
        Variant::Rigid => model.model.build(Path::new("."), &mut MemoryFlexSource::default())?,
        Variant::Flexible => {
            let mut src = flex_source(p, model, set)?;
            model.model.build(Path::new("."), &mut src)?
        }
    };
    timing.build = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let eq = solve_statics(
        &sys,
        &StaticOptions {
            tolerance: 1e-10,
            max_iterations: 100,
        },
    )?;
    timing.statics = t.elapsed().as_secs_f64();
    let contact_forces = sys
        .contact_states(&eq.state)
        .iter()
        .zip(&sys.contacts)
        .map(|(s, c)| (c.name.clone(), s.penetration, s.force))
        .collect();
    let t = Instant::now();
    let lin = linearise(&sys, &eq)?;
    let rig = model.rig.as_ref().ok_or_else(|| HandError::Geometry("not a rig model".into()))?;
    let probe = Probe {
        marker: sys.marker("handle.slide")?,
        direction: Vector3::from(rig.pull),
        rotational: false,
    };
    let freqs = crate::mbs::model::FreqRange {
        start: p.v("rig.f_min"),
        stop: p.v("rig.f_max"),
        step: p.v("rig.f_step"),
    }
    .values()?;
    let r = frf(
        &sys,
        &lin,
        &FrfOptions {
            input: probe.clone(),
            output: probe,
            freqs_hz: freqs,
        },
    )?;
    let impedance = r.response(ResponseKind::Impedance)?;
    timing.sweep = t.elapsed().as_secs_f64();
    let mags = impedance.magnitude();
    let imin = mags
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))
        .map_or(0, |x| x.0);
    Ok(VariantRun {
        variant: model.variant,
        resonance_hz: impedance.freqs_hz()[imin],
        impedance,
        bodies: sys.bodies.len() - 1,
        dofs: sys.n_dofs(),
        reduced: set.bodies.values().map(|(_, i)| i.clone()).collect(),
        finger_mass_kg: model.mass_kg,
        statics_residual: eq.residual,
        statics_iterations: eq.iterations,
        contact_forces,
        timing,
    })
}

/// Where a comparison keeps its cache and meshes: `cache` (default `DIR/cache`).
pub fn layout(cache: &Path) -> FileLayout {
    FileLayout {
        mesh_dir: cache.join("meshes"),
        cache_dir: cache.to_path_buf(),
    }
}

/// Builds, reduces and runs one variant from scratch (cache permitting).
pub fn run_variant(
    p: &HandParams,
    variant: Variant,
    cache: &Path,
    progress: &dyn Fn(&str),
) -> Result<VariantRun, HandError> {
    let files = layout(cache);
    let model = build_rig(p, variant, &files)?;
    let (set, meshing, reduction) = match variant {
        Variant::Rigid => (ReducedSet::default(), 0.0, 0.0),
        Variant::Flexible => reduce_all(&model, progress)?,
    };
    let mut run = run_rig(p, &model, &set)?;
    run.timing.meshing = meshing;
    run.timing.reduction = reduction;
    Ok(run)
}

/// The default cache folder of a comparison written to `out_dir`.
pub fn default_cache(out_dir: &Path) -> PathBuf {
    out_dir.join("cache")
}

/// Measured impedance of the finger: the mean (complex) and, when the file has the columns
/// `mag_min,mag_max,phase_min_deg,phase_max_deg`, the min/max band of the repeats.
#[derive(Clone, Debug)]
pub struct Measured {
    /// The data file.
    pub path: PathBuf,
    /// Mean impedance (N·s/m).
    pub response: FrequencyResponse,
    /// Min/mean/max band for the plot, if given.
    pub band: Option<crate::biodyn::plot::MeasuredBand>,
}

/// Reads measured data (a response CSV of `modalflex` form: `freq_hz,re,im` or
/// `freq_hz,mag,phase_deg`, impedance in N·s/m or, with a `kind=` comment or units, apparent
/// mass or stiffness, converted) and checks it lies inside the analysed band [f_min, f_max].
pub fn read_measured(path: &Path, f_min: f64, f_max: f64) -> Result<Measured, HandError> {
    let data_err = |message: String| HandError::Data {
        path: path.to_path_buf(),
        message,
    };
    let r = crate::biodyn::csvio::read_response_csv(path, ResponseKind::Impedance)
        .map_err(|e| data_err(e.to_string()))?;
    let r = r
        .to_kind(ResponseKind::Impedance)
        .map_err(|e| data_err(e.to_string()))?;
    let (Some(&lo), Some(&hi)) = (r.freqs_hz().first(), r.freqs_hz().last()) else {
        return Err(data_err("no data rows".into()));
    };
    if lo < f_min - 1e-9 || hi > f_max + 1e-9 {
        return Err(data_err(format!(
            "data span {lo}–{hi} Hz but the analysed band is {f_min}–{f_max} Hz (rig.f_min, rig.f_max): give data inside the band or widen it"
        )));
    }
    let band = read_band(path, &r).map_err(data_err)?;
    Ok(Measured {
        path: path.to_path_buf(),
        response: r,
        band,
    })
}

/// The optional band columns of a measured file (same rows as the response).
fn read_band(
    path: &Path,
    r: &FrequencyResponse,
) -> Result<Option<crate::biodyn::plot::MeasuredBand>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| e.to_string())?;
    let mut rows = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty() && !l.trim_start().starts_with('#'));
    let Some((_, header)) = rows.next() else {
        return Ok(None);
    };
    let names: Vec<String> = header
        .split(',')
        .map(|t| t.split('[').next().unwrap_or("").trim().to_ascii_lowercase())
        .collect();
    let col = |n: &str| names.iter().position(|x| x == n);
    let (Some(a), Some(b), Some(c), Some(d)) = (
        col("mag_min"),
        col("mag_max"),
        col("phase_min_deg"),
        col("phase_max_deg"),
    ) else {
        return Ok(None);
    };
    let mut v: [Vec<f64>; 4] = Default::default();
    for (line, row) in rows {
        let cells: Vec<&str> = row.split(',').collect();
        for (k, &ci) in [a, b, c, d].iter().enumerate() {
            let x: f64 = cells
                .get(ci)
                .and_then(|s| s.trim().parse().ok())
                .ok_or_else(|| format!("line {}: column `{}` is not a number", line + 1, names[ci]))?;
            v[k].push(x);
        }
    }
    if v[0].len() != r.len() {
        return Err("band columns and response rows differ in number".into());
    }
    let [mn, mx, pn, px] = v;
    Ok(Some(crate::biodyn::plot::MeasuredBand {
        freqs_hz: r.freqs_hz().to_vec(),
        mag: [mn, r.magnitude(), mx],
        phase_deg: [pn, r.phase_deg(), px],
    }))
}

/// The error of the finger paper (eqs. 22–23, N·s/m) and R² of a modelled impedance against the
/// measured one, the model interpolated onto the data frequencies.
pub fn metrics(model: &FrequencyResponse, measured: &Measured) -> Result<(f64, f64), HandError> {
    let m = model
        .interpolate(measured.response.freqs_hz())
        .map_err(|e| HandError::Data {
            path: measured.path.clone(),
            message: e.to_string(),
        })?;
    Ok((
        crate::biodyn::fit::error_eq23(measured.response.values(), m.values()),
        crate::biodyn::fit::r_squared(measured.response.values(), m.values()),
    ))
}
