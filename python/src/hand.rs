//! The hand model: its parameter table and the rigid-versus-flexible comparison on a
//! single-finger impedance rig (what `modalflex hand params` and `modalflex compare` do).

use std::path::PathBuf;
use std::time::Instant;

use modalflex::hand::HandParams;
use modalflex::hand::build::{Rig, Variant};
use modalflex::hand::compare::{CompareReport, read_measured, run_variant, truncation_study};
use pyo3::prelude::*;
use pyo3::types::PyBytes;

use crate::util::{Callback, c64_bytes, err, f64_bytes, input, kind_of};

/// The parameters of file `path` (the shipped defaults without one), then `overrides`
/// (key → value, SI) on top; errors name the file, line or key.
fn read_params(path: Option<&PathBuf>, overrides: &[(String, f64)]) -> PyResult<HandParams> {
    let mut p = match path {
        Some(f) => HandParams::from_file(f).map_err(|e| err(kind_of(f), e))?,
        None => HandParams::defaults(),
    };
    if !overrides.is_empty() {
        p.set_many(overrides).map_err(input)?;
    }
    Ok(p)
}

/// The hand's parameters: (key, value, unit, description) in file order, from `path` or
/// the built-in defaults.
#[pyfunction]
#[pyo3(signature = (path=None))]
pub fn hand_params(path: Option<PathBuf>) -> PyResult<Vec<(String, f64, String, String)>> {
    let p = read_params(path.as_ref(), &[])?;
    Ok(modalflex::hand::schema()
        .into_iter()
        .map(|s| {
            let v = p.get(&s.key).unwrap_or(f64::NAN);
            (s.key, v, s.unit.to_string(), s.doc)
        })
        .collect())
}

/// One variant's impedance: (variant, frequencies in Hz as f64 bytes, impedance in N·s/m as
/// complex bytes).
type Curve<'py> = (String, Bound<'py, PyBytes>, Bound<'py, PyBytes>);

/// The comparison: runs `variants` (`rigid`, `flexible`) on `rig`, the measured data's
/// error metrics when `data` is given, the truncation study of the flexible variant at
/// `cutoffs` (Hz) and `orders`. Returns the summary JSON (the keys of `compare`'s
/// summary.json), the variants' impedances and the truncation rows' impedances (in the
/// summary's row order). The options were checked by the Python layer.
#[pyfunction]
#[pyo3(signature = (params, overrides, data, cutoffs, orders, target_error, rig, variants, cache, progress=None))]
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
pub fn hand_compare<'py>(
    py: Python<'py>,
    params: Option<PathBuf>,
    overrides: Vec<(String, f64)>,
    data: Option<PathBuf>,
    cutoffs: Option<Vec<f64>>,
    orders: Vec<usize>,
    target_error: Option<f64>,
    rig: String,
    variants: Vec<String>,
    cache: PathBuf,
    progress: Option<Py<PyAny>>,
) -> PyResult<(String, Vec<Curve<'py>>, Vec<Curve<'py>>)> {
    let t0 = Instant::now();
    let p = read_params(params.as_ref(), &overrides)?;
    let rig = Rig::parse(&rig).map_err(|e| input(format!("rig: {e}")))?;
    if rig == Rig::Grip {
        // The grip's handle directions, 3×3 impedance and grip calibration are the CLI's
        // (`modalflex compare --rig grip`) only so far.
        return Err(input(
            "rig: the grip rig is not available from Python yet; run `modalflex compare --rig grip`",
        ));
    }
    let variants = variants
        .iter()
        .map(|v| match v.as_str() {
            "rigid" => Ok(Variant::Rigid),
            "flexible" => Ok(Variant::Flexible),
            other => Err(input(format!(
                "variants: `{other}` is not a variant (rigid, flexible)"
            ))),
        })
        .collect::<PyResult<Vec<_>>>()?;
    let measured = match &data {
        Some(d) => {
            let band = |k: &str| p.get(k).map_err(input);
            Some(
                read_measured(d, band("rig.f_min")?, band("rig.f_max")?)
                    .map_err(|e| err(kind_of(d), e))?,
            )
        }
        None => None,
    };
    let cb = Callback::new(progress);
    let say = |s: &str| cb.say(s);
    let result = py.detach(|| -> PyResult<_> {
        std::fs::create_dir_all(&cache).map_err(|e| {
            err(
                "file",
                format!("cannot create the cache folder {}: {e}", cache.display()),
            )
        })?;
        if let Some(c) = &cutoffs {
            modalflex::hand::compare::check_study_cutoffs(&p, rig, &cache, c, &orders, &say)
                .map_err(input)?;
        }
        let mut report = CompareReport::new(&p);
        report.rig = rig;
        for &variant in &variants {
            say(&format!(
                "{} variant: building the {}-finger rig",
                variant.name(),
                rig.name()
            ));
            report.add(run_variant(&p, rig, variant, &cache, &say).map_err(input)?);
        }
        if let Some(m) = &measured {
            report.set_measured(m).map_err(input)?;
        }
        if let Some(c) = &cutoffs {
            say("truncation study of the flexible variant");
            let study = truncation_study(&p, rig, &cache, c, &orders, &say).map_err(input)?;
            report.set_truncation(study, target_error);
        }
        report.total_s = t0.elapsed().as_secs_f64();
        Ok(report)
    });
    let report = cb.finish(result)?;
    let curve = |name: String, z: &modalflex::biodyn::FrequencyResponse| {
        (
            name,
            f64_bytes(py, z.freqs_hz().iter().copied()),
            c64_bytes(py, z.values()),
        )
    };
    let runs = report
        .runs
        .iter()
        .map(|r| curve(r.variant.name().to_string(), &r.impedance))
        .collect();
    let rows = report
        .truncation
        .iter()
        .flatten()
        .map(|r| {
            curve(
                format!("{} Hz, order {}", r.cutoff_hz, r.residual_vectors),
                &r.impedance,
            )
        })
        .collect();
    Ok((report.summary().to_string(), runs, rows))
}
