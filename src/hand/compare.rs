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

use super::build::{FileLayout, HandError, HandModel, Rig, Variant};
use super::params::HandParams;
use crate::biodyn::{FrequencyResponse, ResponseKind};
use crate::mbs::bodies::FlexBody;
use crate::mbs::frf::{FrfOptions, Probe, frf};
use crate::mbs::linearise::linearise;
use crate::mbs::model::{BodySpec, FlexSource};
use crate::mbs::statics::{StaticOptions, StaticResult, solve_statics};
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
    /// Residual vectors kept (reduced coordinates after the modes).
    pub residual_vectors: usize,
    /// Reduced coordinates of the body (interface DOFs, modes, residual vectors).
    pub reduced_dofs: usize,
    /// The frequency below which its modes are complete at the reduction's material (Hz).
    pub effective_cutoff_hz: f64,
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
    /// Grip rig only: the grip statics and the impedance per direction.
    pub grip: Option<super::grip::GripRun>,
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
    progress: &(dyn Fn(&str) + Sync),
) -> Result<(ReducedSet, f64, f64), HandError> {
    let (mut sets, meshing, reducing) = reduce_all_orders(std::slice::from_ref(model), progress)?;
    Ok((sets.remove(0), meshing, reducing))
}

/// [`reduce_all`] for builds of one model that differ only in the residual-vector order of
/// their reductions (and their cache files): each wobbling mass is meshed once and its
/// constraint modes and eigen solution are shared by the orders whose cache misses. Returns
/// one set per model, the seconds of meshing and of reducing.
pub fn reduce_all_orders(
    models: &[HandModel],
    progress: &(dyn Fn(&str) + Sync),
) -> Result<(Vec<ReducedSet>, f64, f64), HandError> {
    let Some(model) = models.first() else {
        return Ok((Vec::new(), 0.0, 0.0));
    };
    let t = Instant::now();
    let meshes = model.generate_meshes()?;
    let meshing = t.elapsed().as_secs_f64();
    for m in models {
        check_memory(m, &meshes)?;
        for w in &m.wobbling_masses {
            if let Some(d) = w.cache.parent()
                && !d.as_os_str().is_empty()
            {
                std::fs::create_dir_all(d).map_err(|source| HandError::Io {
                    path: d.to_path_buf(),
                    source,
                })?;
            }
        }
    }
    let t = Instant::now();
    // The bodies are independent: reduce them in parallel (each eigen solution is itself
    // parallel inside, rayon shares the cores), largest first so the long one starts at once.
    let mut by_size: Vec<usize> = (0..model.wobbling_masses.len()).collect();
    by_size.sort_by_key(|&i| std::cmp::Reverse(recipe_size(&model.wobbling_masses[i].recipe)));
    use rayon::prelude::*;
    type Reduced = Vec<(ReducedBody, ReducedInfo)>;
    let results: Vec<Result<(usize, Reduced), HandError>> = by_size
        .par_iter()
        .map(|&i| {
            let t1 = Instant::now();
            let (w, g) = (&model.wobbling_masses[i], &meshes[i]);
            let targets: Vec<(usize, PathBuf)> = models
                .iter()
                .map(|m| {
                    let wm = &m.wobbling_masses[i];
                    (wm.spec.residual_vectors, wm.cache.clone())
                })
                .collect();
            let bodies = w
                .spec
                .reduce_cached_orders(
                    &g.mesh,
                    &g.sha256,
                    &targets,
                    &crate::modal::EigenOptions::default(),
                )
                .map_err(|e| HandError::Reduction {
                    body: w.body.clone(),
                    message: e.to_string(),
                })?;
            let mut out = Vec::with_capacity(bodies.len());
            for (rb, cached) in bodies {
                let info = ReducedInfo {
                    body: w.body.clone(),
                    modes_kept: rb.n_modes(),
                    residual_vectors: rb.n_residual_vectors(),
                    reduced_dofs: rb.n_coordinates(),
                    effective_cutoff_hz: rb.effective_cutoff_hz(),
                    fe_dofs: 3 * rb.nodes().len(),
                    from_cache: cached,
                    reduction_s: {
                        let t = rb.timing();
                        t.transform + t.constraint_modes + t.eigen + t.residual_vectors + t.reduced
                    },
                    mass_kg: rb.mass_kg(),
                };
                progress(&format!(
                    "  {}: {} modes below {} Hz + {} residual vectors, {} FE DOFs, {} ({:.2} s)",
                    w.body,
                    info.modes_kept,
                    crate::modal::truncation::fmt_num(w.spec.max_freq_hz),
                    info.residual_vectors,
                    info.fe_dofs,
                    if cached { "from the cache" } else { "reduced" },
                    t1.elapsed().as_secs_f64()
                ));
                out.push((rb, info));
            }
            Ok((i, out))
        })
        .collect();
    let mut sets: Vec<ReducedSet> = models.iter().map(|_| ReducedSet::default()).collect();
    for r in results {
        let (i, bodies) = r?;
        for (set, (rb, info)) in sets.iter_mut().zip(bodies) {
            set.bodies
                .insert(model.wobbling_masses[i].body.clone(), (Arc::new(rb), info));
        }
    }
    Ok((sets, meshing, t.elapsed().as_secs_f64()))
}

/// Weyl's estimate of the number of elastic modes below `f_hz` of a body of volume `v` (m³):
/// N ≈ (4π/3)·V·f³·(2/c_s³ + 1/c_p³), c_s and c_p the shear and pressure wave speeds (the
/// leading term of the elastic Weyl law; the boundary conditions enter only at the next order).
/// On the defaults' middle proximal wobbling mass it gives 793 against the 746 found.
pub fn weyl_modes(v: f64, m: &crate::fe::Material, f_hz: f64) -> f64 {
    let (e, nu, rho) = (m.youngs_modulus, m.poisson_ratio, m.density);
    let cs = (e / (2.0 * (1.0 + nu)) / rho).sqrt();
    let cp = (e * (1.0 - nu) / ((1.0 + nu) * (1.0 - 2.0 * nu)) / rho).sqrt();
    4.0 * std::f64::consts::PI / 3.0 * v * f_hz.powi(3) * (2.0 / cs.powi(3) + 1.0 / cp.powi(3))
}

/// Volume of a wobbling mass's mesh recipe (m³).
fn recipe_volume(r: &super::build::MeshRecipe) -> f64 {
    match r {
        super::build::MeshRecipe::Tube(t) => {
            std::f64::consts::FRAC_PI_4
                * (t.outer_diameter.powi(2) - t.inner_diameter.powi(2))
                * t.length
        }
        super::build::MeshRecipe::Block(b) => {
            let c: f64 = (0..3).map(|i| b.cavity_max[i] - b.cavity_min[i]).product();
            b.outer.lx * b.outer.ly * b.outer.lz - c
        }
    }
}

/// Available memory (bytes) from `/proc/meminfo`, if the system says.
fn available_memory() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024.0)
}

/// Refuses, before any reduction, a wobbling mass whose mode shapes alone cannot fit in the
/// available memory: the Craig–Bampton basis holds every kept mode at every FE DOF, and the
/// solver a second copy while it refines them (2 × 8 bytes × DOFs × modes). Soft tissue makes
/// this real: the defaults' palm block (about 3·10⁵ DOFs) has some 10⁴ modes below 1500 Hz.
/// Bodies already in the cache are not checked.
fn check_memory(
    model: &HandModel,
    meshes: &[super::build::GeneratedMesh],
) -> Result<(), HandError> {
    let Some(avail) = available_memory() else {
        return Ok(());
    };
    for (w, g) in model.wobbling_masses.iter().zip(meshes) {
        let cached = w
            .spec
            .key_for(&g.mesh, &g.sha256)
            .is_ok_and(|k| crate::modal::build::cache_holds(&w.cache, &k));
        if cached {
            continue;
        }
        let dofs = 3.0 * g.mesh.n_nodes() as f64;
        let modes = weyl_modes(
            recipe_volume(&w.recipe),
            &w.spec.material,
            w.spec.max_freq_hz,
        );
        let need = 2.0 * 8.0 * dofs * modes;
        if need > avail {
            // The palm has its own mesh size and cutoff keys.
            let (size_key, cutoff_key) = if w.body == "palm_wm" {
                ("palm.element_size", "palm.cutoff")
            } else {
                ("mesh.element_size", "reduction.cutoff")
            };
            return Err(HandError::Reduction {
                body: w.body.clone(),
                message: format!(
                    "about {modes:.0} modes below {} Hz (Weyl's estimate) on {dofs:.0} FE DOFs need \
                     about {:.1} GB for the mode shapes, more than the {:.1} GB available; raise \
                     {size_key}, lower {cutoff_key} (modes grow as cutoff^3) or use a \
                     stiffer tissue.youngs_modulus (modes fall as E^-1.5)",
                    w.spec.max_freq_hz,
                    need / 1e9,
                    avail / 1e9
                ),
            });
        }
    }
    Ok(())
}

/// The flexible bodies of an evaluation: the base reductions rescaled to the parameters'
/// tissue modulus and density (exact for a homogeneous body with the same ν, no re-solve), with
/// the parameters' damping ratio.
fn flex_source(
    p: &HandParams,
    model: &HandModel,
    set: &ReducedSet,
) -> Result<MemoryFlexSource, HandError> {
    let mut src = MemoryFlexSource::default();
    for w in &model.wobbling_masses {
        let (rb, _) = set
            .bodies
            .get(&w.body)
            .ok_or_else(|| HandError::Reduction {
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
                message:
                    "the reduced body's Poisson ratio differs from the parameters' (re-reduce)"
                        .into(),
            });
        }
        let scaled = if m.youngs_modulus == e && m.density == rho {
            (**rb).clone()
        } else {
            rb.with_material(e, rho)
                .map_err(|err| HandError::Reduction {
                    body: w.body.clone(),
                    message: err.to_string(),
                })?
        };
        let body =
            scaled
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
    let freqs = crate::mbs::model::FreqRange {
        start: p.v("rig.f_min"),
        stop: p.v("rig.f_max"),
        step: p.v("rig.f_step"),
    }
    .values()?;
    run_rig_at(p, model, set, &freqs)
}

/// The multibody system of a built model, its flexible wobbling masses taken from `set`
/// (rescaled to the parameters' material and damping).
pub fn build_system(
    p: &HandParams,
    model: &HandModel,
    set: &ReducedSet,
) -> Result<System, HandError> {
    Ok(match model.variant {
        Variant::Rigid => model
            .model
            .build(Path::new("."), &mut MemoryFlexSource::default())?,
        Variant::Flexible => {
            let mut src = flex_source(p, model, set)?;
            model.model.build(Path::new("."), &mut src)?
        }
    })
}

/// Builds the rig's system and brings it to static equilibrium under the preload: what
/// [`run_rig`] sweeps, for a caller who wants more of the linearised rig (its modes, say).
/// Returns the system, the equilibrium and the build and statics times (s).
pub fn settle_rig(
    p: &HandParams,
    model: &HandModel,
    set: &ReducedSet,
) -> Result<(System, StaticResult, StageTimes), HandError> {
    let mut timing = StageTimes::default();
    let t = Instant::now();
    let sys = build_system(p, model, set)?;
    timing.build = t.elapsed().as_secs_f64();
    let t = Instant::now();
    // 1e-9 N: far below the 10 N preload and the contact forces, and reachable in double
    // precision when stiff bushings (1e8 N/m) carry them.
    let eq = solve_statics(
        &sys,
        &StaticOptions {
            tolerance: 1e-9,
            max_iterations: 100,
        },
    )?;
    timing.statics = t.elapsed().as_secs_f64();
    Ok((sys, eq, timing))
}

/// [`run_rig`] at the given frequencies (Hz).
pub fn run_rig_at(
    p: &HandParams,
    model: &HandModel,
    set: &ReducedSet,
    freqs: &[f64],
) -> Result<VariantRun, HandError> {
    let (sys, eq, mut timing) = settle_rig(p, model, set)?;
    let contact_forces = sys
        .contact_states(&eq.state)
        .iter()
        .zip(&sys.contacts)
        .map(|(s, c)| (c.name.clone(), s.penetration, s.force))
        .collect();
    let t = Instant::now();
    let lin = linearise(&sys, &eq)?;
    let rig = model
        .rig
        .as_ref()
        .ok_or_else(|| HandError::Geometry("not a rig model".into()))?;
    let probe = Probe {
        marker: sys.marker("handle.slide")?,
        direction: Vector3::from(rig.pull),
        rotational: false,
    };
    let r = frf(
        &sys,
        &lin,
        &FrfOptions::driving_point(probe, freqs.to_vec()),
    )?;
    let impedance = r.response(ResponseKind::Impedance)?;
    timing.sweep = t.elapsed().as_secs_f64();
    Ok(VariantRun {
        variant: model.variant,
        resonance_hz: resonance_hz(&impedance),
        impedance,
        bodies: sys.bodies.len() - 1,
        dofs: sys.n_dofs(),
        reduced: set.bodies.values().map(|(_, i)| i.clone()).collect(),
        finger_mass_kg: model.mass_kg,
        statics_residual: eq.residual,
        statics_iterations: eq.iterations,
        contact_forces,
        timing,
        grip: None,
    })
}

/// The resonance of an impedance: the frequency of its magnitude's minimum (Hz).
pub fn resonance_hz(z: &FrequencyResponse) -> f64 {
    let imin = z
        .magnitude()
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))
        .map_or(0, |x| x.0);
    z.freqs_hz()[imin]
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
    rig: Rig,
    variant: Variant,
    cache: &Path,
    progress: &(dyn Fn(&str) + Sync),
) -> Result<VariantRun, HandError> {
    run_variant_named(p, rig, variant, cache, progress, "`reduction.cutoff`")
}

/// [`run_variant`] whose cutoff check names the cutoff as `cutoff_name` (e.g. `--cutoffs`
/// when a study set it).
fn run_variant_named(
    p: &HandParams,
    rig: Rig,
    variant: Variant,
    cache: &Path,
    progress: &(dyn Fn(&str) + Sync),
    cutoff_name: &str,
) -> Result<VariantRun, HandError> {
    let files = layout(cache);
    let model = rig.build(p, variant, &files)?;
    let (set, meshing, reduction) = match variant {
        Variant::Rigid => (ReducedSet::default(), 0.0, 0.0),
        Variant::Flexible => reduce_all(&model, progress)?,
    };
    check_cutoff(p, &set, cutoff_name)?;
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
        .map(|t| {
            t.split('[')
                .next()
                .unwrap_or("")
                .trim()
                .to_ascii_lowercase()
        })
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
                .ok_or_else(|| {
                    format!("line {}: column `{}` is not a number", line + 1, names[ci])
                })?;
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

/// Which parameters a fit may vary: stiffness, damping and density parameters (the flexible
/// variant rescales its reductions for the tissue modulus and density; nothing that would change
/// a mesh, an interface or the cutoff).
pub fn fittable(key: &str) -> bool {
    let leaf = key.rsplit('.').next().unwrap_or(key);
    let stiff_damp = ["k_", "c_", "kr_", "cr_", "coupling_k_", "coupling_c_"]
        .iter()
        .any(|p| leaf.starts_with(p));
    stiff_damp
        || matches!(
            key,
            "contact.stiffness"
                | "contact.damping"
                | "tissue.youngs_modulus"
                | "tissue.density"
                | "tissue.damping_ratio"
                | "bone.density"
        )
}

/// The parameters fitted by default (14): the rig finger's joint torques (flexion stiffness
/// and damping of MCP, PIP, DIP), its three bushings (radial stiffness and damping) and the
/// coupling spring-damper along x.
pub fn default_fit_params(rig: Rig) -> Vec<String> {
    let f = rig.name();
    let (segments, joints) = rig
        .digit()
        .unwrap_or((super::params::FINGER_SEGMENTS, ["mcp", "pip", "dip"]));
    let mut v: Vec<String> = joints
        .iter()
        .flat_map(|j| [format!("{f}.{j}.k_flexion"), format!("{f}.{j}.c_flexion")])
        .collect();
    for s in segments {
        v.push(format!("{f}.{s}.bushing.k_radial"));
        v.push(format!("{f}.{s}.bushing.c_radial"));
    }
    v.extend(["rig.coupling_k_x", "rig.coupling_c_x"].map(String::from));
    v
}

/// A fitted parameter: `KEY` (default bounds) or `KEY=LO:HI` (SI).
#[derive(Clone, Debug, PartialEq)]
pub struct FitParam {
    /// Parameter key.
    pub key: String,
    /// Bounds.
    pub lo: f64,
    /// Upper bound.
    pub hi: f64,
}

/// Parses fit parameters; default bounds are start/10 … start·10 (densities ×0.5 … ×2, the
/// damping ratio 0 … 0.9, the tissue modulus the in-vivo range 0.05–0.5 MPa).
pub fn parse_fit_params(p: &HandParams, items: &[String]) -> Result<Vec<FitParam>, HandError> {
    let mut out: Vec<FitParam> = Vec::new();
    for it in items {
        let (key, range) = match it.split_once('=') {
            Some((k, r)) => (k.trim(), Some(r.trim())),
            None => (it.trim(), None),
        };
        let x = p.get(key)?;
        if !fittable(key) {
            return Err(HandError::Option(format!(
                "--fit-params: `{key}` cannot be fitted (only stiffness, damping and density parameters and the tissue modulus; geometry, mesh and cutoff change the reduced bodies)"
            )));
        }
        if out.iter().any(|f| f.key == key) {
            return Err(HandError::Option(format!(
                "--fit-params: `{key}` given twice"
            )));
        }
        let (lo, hi) = match range {
            Some(r) => {
                let (a, b) = r.split_once(':').ok_or_else(|| {
                    HandError::Option(format!("--fit-params: `{it}`: bounds must be LO:HI"))
                })?;
                let num = |s: &str| {
                    s.trim().parse::<f64>().map_err(|_| {
                        HandError::Option(format!("--fit-params: `{it}`: `{s}` is not a number"))
                    })
                };
                (num(a)?, num(b)?)
            }
            None => match key {
                "tissue.youngs_modulus" => (5e4, 5e5),
                "tissue.damping_ratio" => (0.0, 0.9),
                "tissue.density" | "bone.density" => (0.5 * x, 2.0 * x),
                _ if x > 0.0 => (0.1 * x, 10.0 * x),
                _ => (0.0, 1.0),
            },
        };
        if !(lo.is_finite() && hi.is_finite() && lo < hi && x >= lo && x <= hi) {
            return Err(HandError::Option(format!(
                "--fit-params: `{key}` = {x} must lie inside its bounds [{lo}, {hi}]"
            )));
        }
        out.push(FitParam {
            key: key.to_string(),
            lo,
            hi,
        });
    }
    if out.is_empty() {
        return Err(HandError::Option("--fit-params: no parameters".into()));
    }
    Ok(out)
}

/// Parameters that only the flexible variant depends on (the rigid wobbling masses have no
/// modulus and no modal damping).
const FLEXIBLE_ONLY: [&str; 2] = ["tissue.youngs_modulus", "tissue.damping_ratio"];

/// Parses and checks the fit parameters of `variant` before any long work: each key known
/// and fittable, given once, its bounds valid values of the parameter (its range and the
/// consistency rules of the file) around the current value, and with an effect on the
/// variant's rig — a key that changes nothing (another finger's joint, the tissue modulus of
/// the rigid variant) would only wander inside its bounds and be written as "fitted". The
/// effect is checked on the rigid rig (milliseconds): a perturbation of 1 % must change its
/// impedance; the flexible-only tissue keys are refused for the rigid variant and accepted
/// for the flexible one.
pub fn check_fit_params(
    p: &HandParams,
    rig: Rig,
    variant: Variant,
    items: &[String],
) -> Result<Vec<FitParam>, HandError> {
    let fps = parse_fit_params(p, items)?;
    let name = variant.name();
    let rig_name = rig.name();
    for f in &fps {
        for (what, b) in [("lower", f.lo), ("upper", f.hi)] {
            let mut q = p.clone();
            q.set(&f.key, b).map_err(|e| {
                HandError::Option(format!(
                    "--fit-params: the {what} bound {} of `{}` is not a valid value of it: {e}",
                    crate::modal::truncation::fmt_num(b),
                    f.key
                ))
            })?;
        }
    }
    let flexible_only: Vec<&FitParam> = fps
        .iter()
        .filter(|f| FLEXIBLE_ONLY.contains(&f.key.as_str()))
        .collect();
    if variant == Variant::Rigid
        && let Some(f) = flexible_only.first()
    {
        return Err(HandError::Option(format!(
            "--fit-params: `{}` has no effect on the rigid variant (its wobbling masses are rigid bodies); fit it on the flexible variant only",
            f.key
        )));
    }
    // The effect on the rig, on a few frequencies of the band.
    let files = layout(&std::env::temp_dir().join("modalflex-fit-check"));
    let (f0, f1) = (p.v("rig.f_min"), p.v("rig.f_max"));
    let freqs: Vec<f64> = (0..8).map(|i| f0 + (f1 - f0) * i as f64 / 7.0).collect();
    let z = |q: &HandParams| -> Result<Vec<crate::biodyn::c64>, HandError> {
        let model = rig.build(q, Variant::Rigid, &files)?;
        Ok(run_rig_at(q, &model, &ReducedSet::default(), &freqs)?
            .impedance
            .values()
            .to_vec())
    };
    let base = z(p)?;
    for f in fps
        .iter()
        .filter(|f| !FLEXIBLE_ONLY.contains(&f.key.as_str()))
    {
        let x = p.v(&f.key);
        let trial = [1.01 * x, 0.99 * x, f.lo + 0.5 * (f.hi - f.lo)];
        let mut moved = None;
        for t in trial {
            let mut q = p.clone();
            if t != x && q.set(&f.key, t).is_ok() {
                moved = Some(z(&q)? != base);
                break;
            }
        }
        if moved == Some(false) {
            return Err(HandError::Option(format!(
                "--fit-params: `{}` has no effect on the {rig_name}-finger rig ({name} variant): the rig is built from the {rig_name} finger, the coupling, the contact and the handle",
                f.key
            )));
        }
    }
    Ok(fps)
}

/// The rig as a [`crate::biodyn::fit::ResponseModel`] of the fitted parameters.
struct RigModel<'a> {
    base: HandParams,
    rig: Rig,
    variant: Variant,
    files: FileLayout,
    set: &'a ReducedSet,
    keys: Vec<String>,
}

impl crate::biodyn::fit::ResponseModel for RigModel<'_> {
    fn parameter_names(&self) -> Vec<String> {
        self.keys.clone()
    }
    fn response(
        &self,
        x: &[f64],
        freqs_hz: &[f64],
    ) -> crate::biodyn::Result<Vec<crate::biodyn::c64>> {
        let err = |e: HandError| crate::biodyn::BiodynError::Numerical(e.to_string());
        let mut p = self.base.clone();
        for (k, v) in self.keys.iter().zip(x) {
            p.set(k, *v).map_err(|e| err(e.into()))?;
        }
        let model = self.rig.build(&p, self.variant, &self.files).map_err(err)?;
        let run = run_rig_at(&p, &model, self.set, freqs_hz).map_err(err)?;
        Ok(run.impedance.values().to_vec())
    }
}

/// Outcome of fitting one variant.
#[derive(Clone, Debug)]
pub struct FitOutcome {
    /// Which variant.
    pub variant: Variant,
    /// The fitted parameters (start, fitted, bounds).
    pub params: Vec<(FitParam, f64, f64)>,
    /// Error of eqs. 22–23 at the start and at the end (N·s/m).
    pub err_start: f64,
    /// Error at the end.
    pub err: f64,
    /// R² at the end.
    pub r2: f64,
    /// Model evaluations.
    pub evaluations: usize,
    /// Whether Nelder–Mead met its tolerances.
    pub converged: bool,
    /// Seconds.
    pub seconds: f64,
    /// The whole fitted parameter set.
    pub fitted: HandParams,
    /// The impedance with the fitted parameters over the rig's sweep.
    pub impedance: FrequencyResponse,
    /// Flexible variant: the frequency below which the rescaled wobbling masses' modes are
    /// complete at the fitted tissue (Hz).
    pub effective_cutoff_hz: Option<f64>,
    /// What the fit warns about (an effective cutoff below twice the top of the band).
    pub warnings: Vec<String>,
}

/// What a fit varies and how long it may run.
#[derive(Clone, Copy, Debug)]
pub struct FitRequest<'a> {
    /// Keys to fit (`KEY` or `KEY=LO:HI`); `None`: [`default_fit_params`] of the rig.
    pub keys: Option<&'a [String]>,
    /// Maximum model evaluations of the fit.
    pub max_evals: usize,
}

/// Fits one variant's parameters to measured data (bounded Nelder–Mead of the finger paper's
/// procedure on eq. 23). The flexible variant reduces its wobbling masses once (or takes them
/// from the cache) and rescales them for the tissue modulus and density in the loop.
pub fn fit_variant(
    p: &HandParams,
    rig: Rig,
    variant: Variant,
    cache: &Path,
    measured: &Measured,
    request: FitRequest<'_>,
    progress: &(dyn Fn(&str) + Sync),
) -> Result<FitOutcome, HandError> {
    let t0 = Instant::now();
    let FitRequest { keys, max_evals } = request;
    let items = keys
        .map(|k| k.to_vec())
        .unwrap_or_else(|| default_fit_params(rig));
    let fps = check_fit_params(p, rig, variant, &items)?;
    let files = layout(cache);
    let template = rig.build(p, variant, &files)?;
    let set = match variant {
        Variant::Rigid => ReducedSet::default(),
        Variant::Flexible => reduce_all(&template, progress)?.0,
    };
    let model = RigModel {
        base: p.clone(),
        rig,
        variant,
        files,
        set: &set,
        keys: fps.iter().map(|f| f.key.clone()).collect(),
    };
    let start: Vec<f64> = fps.iter().map(|f| p.v(&f.key)).collect();
    let bounds: Vec<crate::biodyn::fit::Bound> = fps
        .iter()
        .map(|f| crate::biodyn::fit::Bound::new(f.lo, f.hi))
        .collect::<Result<_, _>>()
        .map_err(|e| HandError::Option(e.to_string()))?;
    let name = variant.name();
    // The fit's progress callback must be 'static: it sends its lines over a channel, and
    // this thread hands them to `progress` while the fit runs in a scoped thread.
    let (tx, rx) = std::sync::mpsc::channel::<String>();
    let opts = crate::biodyn::fit::FitOptions {
        nm: crate::biodyn::fit::NelderMeadOptions {
            max_evals,
            restarts: 2,
            progress_every: 100,
            progress: Some(crate::biodyn::fit::FitProgress(Arc::new(move |n, f| {
                let _ = tx.send(format!("  {name}: {n} evaluations, error {f:.4} N*s/m"));
            }))),
            ..Default::default()
        },
        band_hz: None,
    };
    let r = std::thread::scope(|sc| {
        let fit = sc.spawn(|| {
            let opts = opts;
            crate::biodyn::fit::fit_response(&model, &measured.response, &start, &bounds, &opts)
        });
        for line in rx {
            progress(&line);
        }
        fit.join()
    })
    .map_err(|_| {
        HandError::Option(format!(
            "fit of the {name} variant: the fit thread panicked"
        ))
    })?
    .map_err(|e| HandError::Option(format!("fit of the {name} variant: {e}")))?;
    let mut fitted = p.clone();
    for (k, v) in fps.iter().zip(&r.params) {
        fitted.set(&k.key, *v)?;
    }
    let final_model = rig.build(&fitted, variant, &model.files)?;
    let impedance = run_rig(&fitted, &final_model, &set)?.impedance;
    // A fitted softer or heavier tissue moves every kept mode down: the rescaled bodies are
    // complete only below cutoff·√((E′/E)/(ρ′/ρ)).
    let effective_cutoff_hz = set
        .bodies
        .values()
        .filter_map(|(rb, _)| {
            let m = rb.material()?;
            let s = (fitted.v("tissue.youngs_modulus") / m.youngs_modulus)
                / (fitted.v("tissue.density") / m.density);
            Some(rb.effective_cutoff_hz() * s.sqrt())
        })
        .reduce(f64::min);
    let mut warnings = Vec::new();
    if let Some(fc) = effective_cutoff_hz {
        let need = 2.0 * p.v("rig.f_max");
        progress(&format!(
            "  {name}: the fitted tissue keeps the wobbling masses' modes complete below {fc:.0} Hz"
        ));
        if fc < need {
            let w = format!(
                "the fitted tissue (E = {} Pa, rho = {} kg/m^3) leaves the rescaled wobbling masses complete only below {fc:.0} Hz, under twice the top of the band ({need:.0} Hz): the fitted impedance carries more truncation error than the reduction's cutoff says; raise reduction.cutoff and fit again",
                crate::modal::truncation::fmt_num(fitted.v("tissue.youngs_modulus")),
                crate::modal::truncation::fmt_num(fitted.v("tissue.density"))
            );
            progress(&format!("  warning: {w}"));
            warnings.push(w);
        }
    }
    Ok(FitOutcome {
        variant,
        params: fps
            .into_iter()
            .zip(start)
            .zip(r.params.iter().copied())
            .map(|((f, s), x)| (f, s, x))
            .collect(),
        err_start: r.err_start,
        err: r.err,
        r2: r.r2,
        evaluations: r.evaluations,
        converged: r.converged,
        seconds: t0.elapsed().as_secs_f64(),
        fitted,
        impedance,
        effective_cutoff_hz,
        warnings,
    })
}

/// One row of the truncation study: the flexible rig at one (cutoff, residual-vector order).
#[derive(Clone, Debug)]
pub struct TruncationRow {
    /// Cutoff (Hz).
    pub cutoff_hz: f64,
    /// Residual-vector order of the wobbling masses (0 = plain Craig–Bampton).
    pub residual_vectors: usize,
    /// Fixed-interface modes kept, summed over the wobbling masses.
    pub modes_kept: usize,
    /// Per wobbling mass.
    pub modes_per_body: Vec<(String, usize)>,
    /// Reduced coordinates, summed over the wobbling masses.
    pub reduced_dofs: usize,
    /// Seconds of the reductions at this cutoff (as recorded in the bodies, cached or not).
    pub reduction_s: f64,
    /// Seconds of the sweep (linearisation and FRF).
    pub sweep_s: f64,
    /// Largest relative deviation |Z − Z_ref| / |Z_ref| over the band from the reference:
    /// the highest cutoff at the highest order run.
    pub max_rel_dev: f64,
    /// RMS of the relative deviation over the band.
    pub rms_rel_dev: f64,
    /// Largest relative deviation from the same order at the highest cutoff.
    pub max_rel_dev_same_order: f64,
    /// Resonance (impedance-magnitude minimum, Hz).
    pub resonance_hz: f64,
    /// The impedance.
    pub impedance: FrequencyResponse,
}

/// Largest and RMS relative deviation of `z` from `z_ref` over the band.
fn deviation(z: &FrequencyResponse, z_ref: &FrequencyResponse) -> (f64, f64) {
    let devs: Vec<f64> = z
        .values()
        .iter()
        .zip(z_ref.values())
        .map(|(a, b)| (a - b).norm() / b.norm())
        .collect();
    (
        devs.iter().cloned().fold(0.0, f64::max),
        (devs.iter().map(|d| d * d).sum::<f64>() / devs.len().max(1) as f64).sqrt(),
    )
}

/// The modal-truncation study on the finger: the flexible rig at each cutoff and
/// residual-vector order (each an independent reduction, cached), compared with the
/// reference — the highest cutoff at the highest order — and with the same order's highest
/// cutoff. `orders` empty = the parameter file's `reduction.residual_vectors`.
pub fn truncation_study(
    p: &HandParams,
    rig: Rig,
    cache: &Path,
    cutoffs: &[f64],
    orders: &[usize],
    progress: &(dyn Fn(&str) + Sync),
) -> Result<Vec<TruncationRow>, HandError> {
    let mut cs = cutoffs.to_vec();
    cs.sort_by(|a, b| a.total_cmp(b));
    cs.dedup();
    let mut os = if orders.is_empty() {
        vec![p.v("reduction.residual_vectors") as usize]
    } else {
        orders.to_vec()
    };
    os.sort_unstable();
    os.dedup();
    let mut rows = Vec::new();
    for &c in &cs {
        progress(&format!(
            "  cutoff {} Hz, residual-vector orders {os:?}",
            crate::modal::truncation::fmt_num(c)
        ));
        // One build per order, each with its own cache folder (so a study never overwrites
        // the main comparison's bodies and a rerun finds all of its own); the orders share
        // each wobbling mass's eigen solution.
        let mut qs = Vec::with_capacity(os.len());
        let mut models = Vec::with_capacity(os.len());
        for &o in &os {
            let mut q = p.clone();
            q.set("reduction.cutoff", c)?;
            q.set("reduction.residual_vectors", o as f64)?;
            let dir = study_cache(cache, c, o);
            models.push(rig.build(&q, Variant::Flexible, &layout(&dir))?);
            qs.push(q);
        }
        let (sets, _, _) = reduce_all_orders(&models, progress)?;
        for ((q, model), (set, &o)) in qs.iter().zip(&models).zip(sets.iter().zip(&os)) {
            check_cutoff(q, set, "--cutoffs")?;
            let run = run_rig(q, model, set)?;
            let reduced: Vec<&ReducedInfo> = set.bodies.values().map(|(_, i)| i).collect();
            let modes: Vec<(String, usize)> = reduced
                .iter()
                .map(|r| (r.body.clone(), r.modes_kept))
                .collect();
            rows.push(TruncationRow {
                cutoff_hz: c,
                residual_vectors: o,
                modes_kept: modes.iter().map(|m| m.1).sum(),
                modes_per_body: modes,
                reduced_dofs: reduced.iter().map(|r| r.reduced_dofs).sum(),
                reduction_s: reduced.iter().map(|r| r.reduction_s).sum(),
                sweep_s: run.timing.sweep,
                max_rel_dev: 0.0,
                rms_rel_dev: 0.0,
                max_rel_dev_same_order: 0.0,
                resonance_hz: run.resonance_hz,
                impedance: run.impedance,
            });
        }
    }
    let top = cs.last().copied().unwrap_or(0.0);
    let reference = rows
        .iter()
        .rfind(|r| r.cutoff_hz == top)
        .map(|r| r.impedance.clone());
    let same: BTreeMap<usize, FrequencyResponse> = rows
        .iter()
        .filter(|r| r.cutoff_hz == top)
        .map(|r| (r.residual_vectors, r.impedance.clone()))
        .collect();
    if let Some(z_ref) = reference {
        for r in &mut rows {
            (r.max_rel_dev, r.rms_rel_dev) = deviation(&r.impedance, &z_ref);
            r.max_rel_dev_same_order = same
                .get(&r.residual_vectors)
                .map_or(0.0, |z| deviation(&r.impedance, z).0);
        }
    }
    Ok(rows)
}

/// The cache folder of a study's bodies at one (cutoff, order): `CACHE/study/cutoff-C-rvK`.
fn study_cache(cache: &Path, cutoff: f64, order: usize) -> PathBuf {
    cache.join("study").join(format!(
        "cutoff-{}-rv{order}",
        crate::modal::truncation::fmt_num(cutoff)
    ))
}

/// The cheapest row of a study whose `max_rel_dev` ≤ `target`: the fewest reduced DOFs
/// (ties: lower cutoff, then lower order). The reference row (the highest cutoff at the
/// highest order) is no candidate: its deviation is zero by definition.
pub fn recommend(rows: &[TruncationRow], target: f64) -> Option<&TruncationRow> {
    let n = rows.len();
    rows.iter()
        .take(n.saturating_sub(1))
        .filter(|r| r.max_rel_dev <= target)
        .min_by(|a, b| {
            a.reduced_dofs
                .cmp(&b.reduced_dofs)
                .then(a.cutoff_hz.total_cmp(&b.cutoff_hz))
                .then(a.residual_vectors.cmp(&b.residual_vectors))
        })
}

/// A variant's error against measured data: (variant, error of eq. 23 in N·s/m, R²).
pub type VariantError = (Variant, f64, f64);

/// Everything a comparison produced, written by [`write_report`].
pub struct CompareReport {
    /// Parameter file and its key count.
    pub params_source: String,
    /// Number of parameters.
    pub parameter_count: usize,
    /// Damping statement of the flexible wobbling masses.
    pub damping: String,
    /// The variant runs (rigid, flexible).
    pub runs: Vec<VariantRun>,
    /// Measured data and each variant's (error, R²).
    pub measured: Option<(Measured, Vec<VariantError>)>,
    /// Fits.
    pub fits: Vec<FitOutcome>,
    /// Truncation study.
    pub truncation: Option<Vec<TruncationRow>>,
    /// The target deviation of the truncation study, if any.
    pub target_error: Option<f64>,
    /// Wall time of the whole command (s).
    pub total_s: f64,
    /// The rig the variants ran on.
    pub rig: Rig,
    /// Diameter of the handle (m), for the plot's title.
    pub handle_diameter_m: f64,
    /// Population members' runs (`--percentiles`, `--population`).
    pub population: Option<Vec<super::population::MemberRun>>,
    /// Grip rig: the handle direction(s) of the impedance.
    pub direction: Option<super::grip::Direction>,
}

impl CompareReport {
    /// An empty report for a parameter set.
    pub fn new(p: &HandParams) -> Self {
        CompareReport {
            params_source: p.source().to_string(),
            parameter_count: p.len(),
            damping: format!(
                "flexible wobbling masses: constant modal damping ratio {} on every elastic mode (tissue.damping_ratio); both variants: the same bushings, joint torques, coupling and contact damping",
                p.v("tissue.damping_ratio")
            ),
            runs: Vec::new(),
            measured: None,
            fits: Vec::new(),
            truncation: None,
            target_error: None,
            total_s: 0.0,
            rig: Rig::default(),
            handle_diameter_m: p.v("handle.diameter"),
            population: None,
            direction: None,
        }
    }

    /// Adds a variant run.
    pub fn add(&mut self, run: VariantRun) {
        self.runs.push(run);
    }

    /// Sets the measured data and computes each run's error metrics.
    pub fn set_measured(&mut self, m: &Measured) -> Result<(), HandError> {
        let mut e = Vec::new();
        for r in &self.runs {
            let (err, r2) = metrics(&r.impedance, m)?;
            e.push((r.variant, err, r2));
        }
        self.measured = Some((m.clone(), e));
        Ok(())
    }

    /// Adds a fit.
    pub fn add_fit(&mut self, f: FitOutcome) {
        self.fits.push(f);
    }

    /// Sets the truncation study and its target deviation (for the recommended row).
    pub fn set_truncation(&mut self, rows: Vec<TruncationRow>, target_error: Option<f64>) {
        self.truncation = Some(rows);
        self.target_error = target_error;
    }

    fn run(&self, v: Variant) -> Option<&VariantRun> {
        self.runs.iter().find(|r| r.variant == v)
    }

    /// One line: the resonances and the finger mass.
    pub fn headline(&self) -> String {
        let res: Vec<String> = self
            .runs
            .iter()
            .map(|r| format!("{} {} Hz", r.variant.name(), r.resonance_hz))
            .collect();
        let mass = self.runs.first().map_or(String::new(), |r| {
            format!("; finger mass {:.1} g", 1e3 * r.finger_mass_kg)
        });
        format!("resonance (impedance minimum): {}{mass}", res.join(", "))
    }

    /// The summary JSON.
    pub fn summary(&self) -> serde_json::Value {
        use serde_json::{Map, Value, json};
        let per = |f: &dyn Fn(&VariantRun) -> Value| -> Value {
            let mut m = Map::new();
            for r in &self.runs {
                m.insert(r.variant.name().into(), f(r));
            }
            Value::Object(m)
        };
        let mut modes = Map::new();
        let mut wms = Vec::new();
        if let Some(r) = self.run(Variant::Flexible) {
            for w in &r.reduced {
                modes.insert(w.body.clone(), json!(w.modes_kept));
                wms.push(json!(w));
            }
        }
        let stage = |f: &dyn Fn(&StageTimes) -> f64| per(&|r| json!(f(&r.timing)));
        let mut s = json!({
            "rig": self.rig.name(),
            "params": self.params_source,
            "parameter_count": self.parameter_count,
            "bodies": per(&|r| json!(r.bodies)),
            "dofs": per(&|r| json!(r.dofs)),
            "modes_kept": Value::Object(modes),
            "wobbling_masses": wms,
            "resonance_hz": per(&|r| json!(r.resonance_hz)),
            "finger_mass_kg": self.runs.first().map(|r| r.finger_mass_kg),
            "damping": self.damping,
            "statics": per(&|r| json!({
                "residual": r.statics_residual,
                "iterations": r.statics_iterations,
                "contacts": r.contact_forces.iter().map(|(n, d, f)| json!({"name": n, "penetration_m": d, "force_n": f})).collect::<Vec<_>>(),
            })),
            "timing_s": {
                "meshing": stage(&|t| t.meshing),
                "reduction": stage(&|t| t.reduction),
                "build": stage(&|t| t.build),
                "statics": stage(&|t| t.statics),
                "sweep": stage(&|t| t.sweep),
                "total": self.total_s,
            },
        });
        if let Some((m, e)) = &self.measured {
            let mut errs = Map::new();
            for (v, err, r2) in e {
                errs.insert(v.name().into(), json!({"error_eq23": err, "r_squared": r2}));
            }
            s["data"] = json!(m.path.display().to_string());
            s["errors"] = Value::Object(errs);
        }
        if !self.fits.is_empty() {
            let mut f = Map::new();
            for fit in &self.fits {
                f.insert(
                    fit.variant.name().into(),
                    json!({
                        "parameters": fit.params.iter().map(|(p, s, x)| json!({"key": p.key, "start": s, "fitted": x, "bounds": [p.lo, p.hi]})).collect::<Vec<_>>(),
                        "error_start": fit.err_start,
                        "error": fit.err,
                        "r_squared": fit.r2,
                        "evaluations": fit.evaluations,
                        "converged": fit.converged,
                        "seconds": fit.seconds,
                        "effective_cutoff_hz": fit.effective_cutoff_hz,
                        "warnings": fit.warnings,
                        "file": format!("fitted-{}.toml", fit.variant.name()),
                    }),
                );
            }
            s["fit"] = Value::Object(f);
        }
        if let Some(pop) = &self.population {
            s["population"] = super::population::summary(pop);
        }
        if let Some(d) = self.direction {
            s["direction"] = json!(d.name());
            s["grip"] = super::grip::summary(&self.runs);
            if let Some(m) = super::grip::impedance_matrix_json(&self.runs) {
                s["impedance_matrix"] = m;
            }
        }
        if let Some(rows) = &self.truncation {
            s["truncation"] = json!(rows.iter().map(|r| json!({
                "cutoff_hz": r.cutoff_hz,
                "residual_vectors": r.residual_vectors,
                "modes_kept": r.modes_kept,
                "modes_per_body": r.modes_per_body.iter().map(|(b, n)| json!({"body": b, "modes": n})).collect::<Vec<_>>(),
                "reduced_dofs": r.reduced_dofs,
                "reduction_s": r.reduction_s,
                "sweep_s": r.sweep_s,
                "max_rel_dev": r.max_rel_dev,
                "rms_rel_dev": r.rms_rel_dev,
                "max_rel_dev_same_order": r.max_rel_dev_same_order,
                "resonance_hz": r.resonance_hz,
            })).collect::<Vec<_>>());
            if let Some(t) = self.target_error {
                s["target_error"] = json!(t);
                s["recommended"] = match recommend(rows, t) {
                    Some(r) => json!({
                        "cutoff_hz": r.cutoff_hz,
                        "residual_vectors": r.residual_vectors,
                        "modes_kept": r.modes_kept,
                        "reduced_dofs": r.reduced_dofs,
                        "reduction_s": r.reduction_s,
                        "max_rel_error": r.max_rel_dev,
                    }),
                    None => Value::Null,
                };
            }
        }
        s
    }
}

/// One CSV row per frequency, `PREFIXfreq_hz,rigid_mag,rigid_phase_deg,flexible_mag,flexible_phase_deg`
/// (N·s/m and degrees), of the rigid and flexible impedances on the same frequencies; a
/// variant that was not run leaves its two cells empty.
pub(crate) fn write_impedance_rows(
    w: &mut dyn std::io::Write,
    prefix: &str,
    zr: Option<&FrequencyResponse>,
    zf: Option<&FrequencyResponse>,
) -> std::io::Result<()> {
    let cells = |z: Option<&FrequencyResponse>| z.map(|z| (z.magnitude(), z.phase_deg()));
    let (r, f) = (cells(zr), cells(zf));
    let freqs = zr.or(zf).map_or(&[][..], |z| z.freqs_hz());
    let pair = |c: &Option<(Vec<f64>, Vec<f64>)>, i: usize| match c {
        Some((m, p)) => format!("{},{}", m[i], p[i]),
        None => ",".to_string(),
    };
    for (i, fr) in freqs.iter().enumerate() {
        writeln!(w, "{prefix}{fr},{},{}", pair(&r, i), pair(&f, i))?;
    }
    Ok(())
}

/// Writes `impedance.csv`, `impedance.svg`, `impedance.png`, `summary.json` (last) and, when
/// present, `fitted-<variant>.toml`, `truncation.csv`, `truncation.svg`, `truncation.png`
/// (deviation against cutoff and reduced DOFs), `truncation-impedance.svg`,
/// `truncation-impedance.png` (the impedance curves) into `dir` (atomically each). A variant
/// that was not run has empty cells in the CSV files and no curve. Returns the files written.
pub fn write_report(dir: &Path, r: &CompareReport) -> Result<Vec<PathBuf>, HandError> {
    let mut files = Vec::new();
    let (rigid, flex) = (r.run(Variant::Rigid), r.run(Variant::Flexible));
    if rigid.is_none() && flex.is_none() {
        return Err(HandError::Option("the report needs a variant".into()));
    }
    let (zr, zf) = (rigid.map(|v| &v.impedance), flex.map(|v| &v.impedance));
    if let (Some(a), Some(b)) = (zr, zf)
        && a.freqs_hz() != b.freqs_hz()
    {
        return Err(HandError::Option(
            "the variants were swept on different frequencies".into(),
        ));
    }
    // The grip with `--direction all`: one CSV per handle direction, `impedance_x.csv` …
    type PerDirection<'a> = (
        usize,
        Option<&'a FrequencyResponse>,
        Option<&'a FrequencyResponse>,
    );
    fn grip_of(v: Option<&VariantRun>) -> Option<&super::grip::GripRun> {
        v.and_then(|v| v.grip.as_ref())
    }
    fn find(g: Option<&super::grip::GripRun>, d: usize) -> Option<&FrequencyResponse> {
        g.and_then(|g| g.impedances.iter().find(|(e, _)| *e == d).map(|(_, z)| z))
    }
    let per_direction: Vec<PerDirection<'_>> = match r.direction {
        Some(super::grip::Direction::All) => {
            let (gr, gf) = (grip_of(rigid), grip_of(flex));
            let dirs: Vec<usize> = gr.or(gf).map_or(Vec::new(), |g| {
                g.impedances.iter().map(|(d, _)| *d).collect()
            });
            dirs.iter()
                .map(|&d| (d, find(gr, d), find(gf, d)))
                .collect()
        }
        _ => Vec::new(),
    };
    let tables: Vec<(
        PathBuf,
        Option<&FrequencyResponse>,
        Option<&FrequencyResponse>,
    )> = if per_direction.is_empty() {
        vec![(dir.join("impedance.csv"), zr, zf)]
    } else {
        per_direction
            .iter()
            .map(|(d, a, b)| {
                (
                    dir.join(format!("impedance_{}.csv", super::grip::axis_name(*d))),
                    *a,
                    *b,
                )
            })
            .collect()
    };
    for (csv, a, b) in &tables {
        crate::io::write_atomic(csv, |w| {
            writeln!(
                w,
                "freq_hz,rigid_mag,rigid_phase_deg,flexible_mag,flexible_phase_deg"
            )?;
            write_impedance_rows(w, "", *a, *b)
        })?;
        files.push(csv.clone());
    }
    let mut curves: Vec<(String, &FrequencyResponse)> = Vec::new();
    if per_direction.is_empty() {
        for v in [rigid, flex].into_iter().flatten() {
            curves.push((
                format!("{} (resonance {} Hz)", v.variant.name(), v.resonance_hz),
                &v.impedance,
            ));
        }
    } else {
        for (d, a, b) in &per_direction {
            let n = super::grip::axis_name(*d);
            for (name, z) in [("rigid", a), ("flexible", b)] {
                if let Some(z) = z {
                    curves.push((format!("{name} {n}"), *z));
                }
            }
        }
    }
    for fit in &r.fits {
        curves.push((format!("{} fitted", fit.variant.name()), &fit.impedance));
    }
    let named: Vec<(&str, &FrequencyResponse)> =
        curves.iter().map(|(n, z)| (n.as_str(), *z)).collect();
    let band = r.measured.as_ref().and_then(|(m, _)| {
        m.band.clone().or_else(|| {
            Some(crate::biodyn::plot::MeasuredBand {
                freqs_hz: m.response.freqs_hz().to_vec(),
                mag: [
                    m.response.magnitude(),
                    m.response.magnitude(),
                    m.response.magnitude(),
                ],
                phase_deg: [
                    m.response.phase_deg(),
                    m.response.phase_deg(),
                    m.response.phase_deg(),
                ],
            })
        })
    });
    let (svg, png) = (dir.join("impedance.svg"), dir.join("impedance.png"));
    crate::biodyn::plot::plot_comparison(
        Some(&svg),
        Some(&png),
        &format!(
            "{} on the {} mm handle: mechanical impedance at the handle{}",
            match r.rig {
                Rig::Grip => "whole hand (grip)".to_string(),
                Rig::Thumb => "thumb".to_string(),
                rig => format!("{} finger", rig.name()),
            },
            crate::modal::truncation::fmt_num(1e3 * r.handle_diameter_m),
            match r.direction {
                Some(super::grip::Direction::All) | None => String::new(),
                Some(d) => format!(" along {}", d.name()),
            }
        ),
        &named,
        band.as_ref(),
    )
    .map_err(|e| HandError::Option(e.to_string()))?;
    files.push(svg);
    files.push(png);
    if let Some(pop) = &r.population {
        files.extend(super::population::write_population(
            dir,
            pop,
            &format!(
                "{} finger, population members: mechanical impedance at the handle",
                r.rig.name()
            ),
            band.as_ref(),
        )?);
    }
    for fit in &r.fits {
        let path = dir.join(format!("fitted-{}.toml", fit.variant.name()));
        let header = format!(
            "Fitted by `modalflex compare --fit` ({} variant) to {}: error {:.4} -> {:.4} N*s/m (eq. 23), R^2 {:.4}, {} evaluations.",
            fit.variant.name(),
            r.measured
                .as_ref()
                .map_or(String::new(), |(m, _)| m.path.display().to_string()),
            fit.err_start,
            fit.err,
            fit.r2,
            fit.evaluations
        );
        crate::io::write_string_atomic(&path, &fit.fitted.to_toml(&header))?;
        files.push(path);
    }
    if let Some(rows) = &r.truncation {
        let path = dir.join("truncation.csv");
        crate::io::write_atomic(&path, |w| {
            writeln!(
                w,
                "cutoff_hz,residual_vectors,modes_kept,reduction_s,sweep_s,max_rel_dev,rms_rel_dev,resonance_hz,reduced_dofs,max_rel_dev_same_order"
            )?;
            for t in rows {
                writeln!(
                    w,
                    "{},{},{},{},{},{},{},{},{},{}",
                    t.cutoff_hz,
                    t.residual_vectors,
                    t.modes_kept,
                    t.reduction_s,
                    t.sweep_s,
                    t.max_rel_dev,
                    t.rms_rel_dev,
                    t.resonance_hz,
                    t.reduced_dofs,
                    t.max_rel_dev_same_order
                )?;
            }
            Ok(())
        })?;
        files.push(path);
        // The deviation against the cutoff and the reduced DOFs, one line per order.
        let plot = crate::modal::truncation::StudyPlot {
            title: format!(
                "flexible {} finger: |Z| deviation from the highest cutoff and order",
                r.rig.name()
            ),
            error_label: "relative deviation of Z".into(),
            error_names: ["max over the band".into(), "rms".into()],
            points: rows
                .iter()
                .map(|t| crate::modal::truncation::StudyPoint {
                    cutoff_hz: t.cutoff_hz,
                    order: t.residual_vectors,
                    reduced_dofs: t.reduced_dofs,
                    error: t.max_rel_dev,
                    strict_error: Some(t.rms_rel_dev),
                    reduction_s: t.reduction_s,
                    modes: t.modes_kept,
                })
                .collect(),
            target: r.target_error,
            recommended: r.target_error.and_then(|e| {
                let pick = recommend(rows, e)?;
                rows.iter().position(|t| std::ptr::eq(t, pick))
            }),
        };
        let (svg, png) = (dir.join("truncation.svg"), dir.join("truncation.png"));
        plot.write(&svg, Some(&png))
            .map_err(|e| HandError::Option(e.to_string()))?;
        files.push(svg);
        files.push(png);
        let names: Vec<String> = rows
            .iter()
            .map(|t| {
                format!(
                    "{} Hz {} ({} modes, max dev {:.2} %)",
                    t.cutoff_hz,
                    if t.residual_vectors == 0 {
                        "cb".to_string()
                    } else {
                        format!("cb+rv{}", t.residual_vectors)
                    },
                    t.modes_kept,
                    100.0 * t.max_rel_dev
                )
            })
            .collect();
        let curves: Vec<(&str, &FrequencyResponse)> = names
            .iter()
            .zip(rows)
            .map(|(n, t)| (n.as_str(), &t.impedance))
            .collect();
        let (svg, png) = (
            dir.join("truncation-impedance.svg"),
            dir.join("truncation-impedance.png"),
        );
        crate::biodyn::plot::plot_comparison(
            Some(&svg),
            Some(&png),
            &format!(
                "flexible {} finger: impedance at each mode cutoff and residual-vector order",
                r.rig.name()
            ),
            &curves,
            None,
        )
        .map_err(|e| HandError::Option(e.to_string()))?;
        files.push(svg);
        files.push(png);
    }
    let summary = dir.join("summary.json");
    let text =
        serde_json::to_string_pretty(&r.summary()).map_err(|e| HandError::Option(e.to_string()))?;
    crate::io::write_string_atomic(&summary, &(text + "\n"))?;
    files.push(summary);
    Ok(files)
}

/// A size measure of a mesh recipe (bigger = longer reduction), to start the big ones first.
fn recipe_size(r: &super::build::MeshRecipe) -> u64 {
    match r {
        super::build::MeshRecipe::Tube(t) => {
            ((t.outer_diameter * t.outer_diameter - t.inner_diameter * t.inner_diameter) * t.length
                / t.size.powi(3)
                * 1e3) as u64
        }
        super::build::MeshRecipe::Block(b) => {
            (b.outer.lx * b.outer.ly * b.outer.lz / b.outer.size.powi(3) * 1e3) as u64
        }
    }
}

/// Refuses a cutoff below a wobbling mass's first fixed-interface mode when the sweep reaches
/// above the cutoff: the body would keep no mode at all (a static Guyan body) in a band where it
/// may resonate. (A body whose first mode lies above both the cutoff and the band — very stiff
/// tissue — is rightly static.)
pub fn check_cutoff(p: &HandParams, set: &ReducedSet, cutoff_name: &str) -> Result<(), HandError> {
    let (cut, f_max) = (p.v("reduction.cutoff"), p.v("rig.f_max"));
    for (name, (_, info)) in &set.bodies {
        if info.modes_kept == 0 && cut < f_max {
            return Err(HandError::Option(format!(
                "{cutoff_name} = {} Hz lies below the first fixed-interface mode of wobbling mass `{name}`, which would keep no mode at all, while the sweep reaches `rig.f_max` = {} Hz: raise the cutoff to at least the top of the band",
                crate::modal::truncation::fmt_num(cut),
                crate::modal::truncation::fmt_num(f_max)
            )));
        }
    }
    Ok(())
}

/// Checks the cutoffs of a truncation study before the long work: the lowest one, if below
/// the top of the band, must leave every wobbling mass at least one mode. Its reductions are
/// the cheapest of the study and land in the cache, so the study reuses them.
pub fn check_study_cutoffs(
    p: &HandParams,
    rig: Rig,
    cache: &Path,
    cutoffs: &[f64],
    orders: &[usize],
    progress: &(dyn Fn(&str) + Sync),
) -> Result<(), HandError> {
    let Some(low) = cutoffs.iter().cloned().reduce(f64::min) else {
        return Ok(());
    };
    if low >= p.v("rig.f_max") {
        return Ok(());
    }
    let mut q = p.clone();
    q.set("reduction.cutoff", low).map_err(|e| {
        HandError::Option(format!(
            "--cutoffs: {} Hz is not a valid cutoff: {e}",
            crate::modal::truncation::fmt_num(low)
        ))
    })?;
    progress(&format!(
        "checking the lowest cutoff of the study ({} Hz)",
        crate::modal::truncation::fmt_num(low)
    ));
    // The study's own cache folder for this cutoff and its first order, so the study reuses it.
    let o = orders
        .iter()
        .copied()
        .min()
        .unwrap_or(p.v("reduction.residual_vectors") as usize);
    q.set("reduction.residual_vectors", o as f64)?;
    let dir = study_cache(cache, low, o);
    let model = rig.build(&q, Variant::Flexible, &layout(&dir))?;
    let (set, _, _) = reduce_all(&model, progress).map_err(|e| {
        HandError::Option(format!(
            "--cutoffs: {} Hz: {e}",
            crate::modal::truncation::fmt_num(low)
        ))
    })?;
    check_cutoff(&q, &set, "--cutoffs")
}
