//! `modalflex phalanx | fit | h1`: the biodynamics commands (lumped finger models, fitting,
//! H1 estimation), thin wrappers over
//! `modalflex::biodyn`. All values SI, frequencies in Hz.

use anyhow::{Context, Result, bail};
use clap::Args;
use modalflex::biodyn::csvio::{self, CsvLayout};
use modalflex::biodyn::fit::{FitOptions, FitProgress, NelderMeadOptions, fit_phalanx};
use modalflex::biodyn::phalanx::unit_of;
use modalflex::biodyn::plot::plot_responses_svg;
use modalflex::biodyn::{
    Bounds, FrequencyResponse, PhalanxModel, PhalanxParams, ResponseKind, WelchOptions, h1_estimate,
};
use std::path::PathBuf;

/// Arguments of `modalflex phalanx`.
#[derive(Args)]
pub struct PhalanxArgs {
    /// Parameter file (TOML, `model = 1|2|3` and the paper's symbols as keys, SI units).
    pub params: PathBuf,
    /// Frequency grid `start:stop:step` in Hz (start > 0).
    #[arg(long, default_value = "5:500:1")]
    pub freq: String,
    /// Write the apparent mass as CSV (`freq_hz,re,im`, kg).
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Write frequencies and apparent mass as JSON (`natural_frequencies_hz`, `apparent_mass`).
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write the CSV as `freq_hz,mag,phase_deg` instead of `freq_hz,re,im`.
    #[arg(long)]
    pub mag_phase: bool,
}

/// Arguments of `modalflex fit`.
#[derive(Args)]
pub struct FitArgs {
    /// Start parameter file (TOML); parameters that also appear in the bounds are fitted.
    pub params: PathBuf,
    /// Measured apparent mass (CSV `freq_hz,re,im` or `freq_hz,mag,phase_deg`).
    #[arg(long)]
    pub data: PathBuf,
    /// Fitted parameters of the previous, smaller model (sequential procedure of the paper,
    /// section 4): their values replace the start values of the keys both models share.
    #[arg(long)]
    pub from: Option<PathBuf>,
    /// Bounds file (`key = [lo, hi]`, SI); default: the paper's eqs. 27–29.
    #[arg(long)]
    pub bounds: Option<PathBuf>,
    /// Frequency band `lo:hi` in Hz used by the error function.
    #[arg(long, default_value = "5:500")]
    pub band: String,
    /// Fitted parameter file to write (TOML).
    #[arg(short = 'o', long = "output")]
    pub output: PathBuf,
    /// SVG plot of data vs fit (default: the output path with extension `.svg`).
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Maximum number of model evaluations.
    #[arg(long, default_value_t = 40_000)]
    pub max_evals: usize,
    /// Nelder–Mead restarts from the best point.
    #[arg(long, default_value_t = 4)]
    pub restarts: usize,
}

/// Arguments of `modalflex h1`.
#[derive(Args)]
pub struct H1Args {
    /// Signals CSV with a header row; a time column `t` or `time_s` gives the sample rate.
    pub signals: PathBuf,
    /// Name of the force column (N).
    #[arg(long)]
    pub force: String,
    /// Name of the acceleration column (m/s²).
    #[arg(long)]
    pub accel: String,
    /// Apparent mass of the empty device (CSV) to subtract (finger paper eq. 4).
    #[arg(long)]
    pub device: Option<PathBuf>,
    /// Output apparent mass CSV (`freq_hz,re,im,coherence`).
    #[arg(short = 'o', long = "output")]
    pub output: PathBuf,
    /// Sample rate in Hz (required without a time column; overrides it otherwise).
    #[arg(long)]
    pub fs: Option<f64>,
    /// Welch segment length in samples (resolution fs/segment Hz).
    #[arg(long, default_value_t = 4096)]
    pub segment: usize,
    /// Welch overlap fraction.
    #[arg(long, default_value_t = 0.5)]
    pub overlap: f64,
    /// Frequency band `lo:hi` in Hz to keep.
    #[arg(long)]
    pub band: Option<String>,
}

fn parse_numbers(s: &str, what: &str, n: usize) -> Result<Vec<f64>> {
    let v: Vec<f64> = s
        .split(':')
        .map(|t| t.trim().parse::<f64>())
        .collect::<std::result::Result<_, _>>()
        .with_context(|| format!("{what} `{s}`: expected numbers separated by `:`"))?;
    if v.len() != n || v.iter().any(|x| !x.is_finite()) {
        bail!("{what} `{s}`: expected {n} finite numbers separated by `:`");
    }
    Ok(v)
}

/// Parses `lo:hi` (Hz, lo < hi).
fn parse_band(s: &str) -> Result<(f64, f64)> {
    let v = parse_numbers(s, "--band", 2)?;
    if !(v[0] >= 0.0 && v[0] < v[1]) {
        bail!("--band `{s}`: need 0 <= lo < hi");
    }
    Ok((v[0], v[1]))
}

/// Parses `start:stop:step` (Hz) into a grid.
fn parse_grid(s: &str) -> Result<Vec<f64>> {
    let v = parse_numbers(s, "--freq", 3)?;
    let (a, b, d) = (v[0], v[1], v[2]);
    if !(a > 0.0 && b >= a && d > 0.0) {
        bail!("--freq `{s}`: need 0 < start <= stop and step > 0");
    }
    // Count in floating point first: a tiny step makes (b − a)/d overflow usize.
    let n = ((b - a) / d + 1e-9).floor() + 1.0;
    if !(n.is_finite() && n <= 1_000_000.0) {
        bail!("--freq `{s}`: {n:e} points is too many (at most 1000000; raise the step)");
    }
    let n = n as usize;
    Ok((0..n).map(|i| a + i as f64 * d).collect())
}

/// `modalflex phalanx`: natural frequencies and apparent mass of a chain model.
pub fn run_phalanx(a: PhalanxArgs) -> Result<()> {
    let params = PhalanxParams::from_toml_file(&a.params)?;
    let freqs = parse_grid(&a.freq)?;
    let model = PhalanxModel::new(&params)?;
    let free = model.natural_frequencies_hz()?;
    let clamped = model.clamped_natural_frequencies_hz()?;
    let am = FrequencyResponse::new(
        ResponseKind::ApparentMass,
        freqs.clone(),
        model.apparent_mass(&freqs)?,
    )?;
    println!(
        "{}-phalanx model from {}",
        params.model().number(),
        a.params.display()
    );
    println!("undamped natural frequencies, free finger (eq. 9 system) [Hz]:");
    for (i, f) in free.iter().enumerate() {
        println!("  f{} = {:.3}", i + 1, f);
    }
    // Table 1 of the paper matches 2π·f (rad/s) printed as "Hz": show both for comparison.
    let omegas: Vec<String> = free
        .iter()
        .map(|f| format!("{:.1}", 2.0 * std::f64::consts::PI * f))
        .collect();
    println!(
        "  as angular frequencies 2*pi*f [rad/s] (compare Table 1): {}",
        omegas.join(", ")
    );
    println!("undamped natural frequencies, skin clamped to the plate [Hz]:");
    for (i, f) in clamped.iter().enumerate() {
        println!("  f{} = {:.3}", i + 1, f);
    }
    let layout = if a.mag_phase {
        CsvLayout::MagPhase
    } else {
        CsvLayout::ReIm
    };
    if let Some(p) = &a.csv {
        csvio::write_response_csv(p, &am, layout, &[])?;
        println!("apparent mass written to {}", p.display());
    }
    if let Some(p) = &a.json {
        let v = serde_json::json!({
            "model": params.model().number(),
            "params_file": a.params.display().to_string(),
            "units": {"freq_hz": "Hz", "apparent_mass": "kg", "natural_frequencies_hz": "Hz"},
            "natural_frequencies_hz": free,
            "clamped_natural_frequencies_hz": clamped,
            "apparent_mass": {
                "freq_hz": am.freqs_hz(),
                "re": am.values().iter().map(|v| v.re).collect::<Vec<_>>(),
                "im": am.values().iter().map(|v| v.im).collect::<Vec<_>>(),
            },
        });
        let text = serde_json::to_string_pretty(&v)?;
        modalflex::io::write_string_atomic(p, &(text + "\n"))?;
        println!("JSON written to {}", p.display());
    }
    if a.csv.is_none() && a.json.is_none() {
        print!("{}", csvio::format_response_csv(&am, layout, &[])?);
    }
    Ok(())
}

/// `modalflex fit`: bounded Nelder–Mead fit of a chain model to a measured apparent mass.
pub fn run_fit(a: FitArgs) -> Result<()> {
    let mut start = PhalanxParams::from_toml_file(&a.params)?;
    if let Some(prev_path) = &a.from {
        let prev = PhalanxParams::from_toml_file(prev_path)?;
        if prev.model() >= start.model() {
            bail!(
                "--from {}: the previous model ({}-phalanx) must be smaller than the one fitted \
                 ({}-phalanx)",
                prev_path.display(),
                prev.model().number(),
                start.model().number()
            );
        }
        let mut shared = Vec::new();
        for (k, v) in prev.values() {
            if start.values().contains_key(k) {
                start.set(k, *v)?;
                shared.push(k.as_str());
            }
        }
        println!(
            "start values of {} taken from {}",
            shared.join(", "),
            prev_path.display()
        );
    }
    let data = csvio::read_response_csv(&a.data, ResponseKind::ApparentMass)?;
    let bounds = match &a.bounds {
        Some(p) => Bounds::from_toml_file(p)?,
        None => Bounds::paper(),
    };
    let band = parse_band(&a.band)?;
    for (k, v) in start.values() {
        if let Some((lo, hi)) = bounds.map.get(k)
            && !(*v >= *lo && *v <= *hi)
        {
            bail!(
                "{}: start value {k} = {v} {} lies outside its bounds [{lo}, {hi}]",
                a.params.display(),
                unit_of(k)
            );
        }
    }
    let opts = FitOptions {
        nm: NelderMeadOptions {
            max_evals: a.max_evals,
            restarts: a.restarts,
            progress: Some(FitProgress(std::sync::Arc::new(|evals, best| {
                eprintln!("  {evals} evaluations, best err so far {best:.6e} kg");
            }))),
            ..Default::default()
        },
        band_hz: Some(band),
    };
    eprintln!(
        "fitting {} to {} (at most {} evaluations, {} restarts)",
        a.params.display(),
        a.data.display(),
        a.max_evals,
        a.restarts
    );
    let (fitted, res) = fit_phalanx(&start, &data, &bounds, &opts)
        .with_context(|| format!("fitting {} to {}", a.params.display(), a.data.display()))?;
    println!(
        "{}-phalanx fit to {} over {}–{} Hz ({} points)",
        start.model().number(),
        a.data.display(),
        band.0,
        band.1,
        res.freqs_hz.len()
    );
    println!(
        "err (eq. 23) = {:.6e} kg (start {:.6e} kg)",
        res.err, res.err_start
    );
    println!("R^2 = {:.6}", res.r2);
    println!(
        "iterations = {}, evaluations = {}, restarts = {}, converged = {}",
        res.iterations, res.evaluations, res.restarts, res.converged
    );
    println!(
        "{:<8} {:>14} {:>14} {:>14}  unit",
        "param", "fitted", "lo", "hi"
    );
    for k in start.model().parameter_names() {
        let v = fitted.values()[&k];
        match bounds.map.get(&k) {
            Some((lo, hi)) => {
                println!("{k:<8} {v:>14.6e} {lo:>14.6e} {hi:>14.6e}  {}", unit_of(&k))
            }
            None => println!(
                "{k:<8} {v:>14.6e} {:>14} {:>14}  {}",
                "(fixed)",
                "",
                unit_of(&k)
            ),
        }
    }
    let header = format!(
        "Fitted by `modalflex fit` from {} to {} over {}–{} Hz\nerr (eq. 23) = {:e} kg, R^2 = {}, iterations = {}",
        a.params.display(),
        a.data.display(),
        band.0,
        band.1,
        res.err,
        res.r2,
        res.iterations
    );
    modalflex::io::write_string_atomic(&a.output, &fitted.to_toml_string(&header))?;
    println!("fitted parameters written to {}", a.output.display());
    let plot = a
        .plot
        .clone()
        .unwrap_or_else(|| a.output.with_extension("svg"));
    let model_resp = FrequencyResponse::new(
        ResponseKind::ApparentMass,
        res.freqs_hz.clone(),
        res.fitted.clone(),
    )?;
    let measured = data
        .to_kind(ResponseKind::ApparentMass)?
        .band(band.0, band.1);
    plot_responses_svg(
        &plot,
        &format!(
            "{}-phalanx fit: err = {:.3e} kg, R² = {:.4}",
            start.model().number(),
            res.err,
            res.r2
        ),
        &[("measured", &measured), ("fitted model", &model_resp)],
    )?;
    println!("plot written to {}", plot.display());
    Ok(())
}

/// `modalflex h1`: H1 apparent mass with coherence from force and acceleration signals.
pub fn run_h1(a: H1Args) -> Result<()> {
    let sig = csvio::read_signals_csv(&a.signals)?;
    // --fs takes precedence; the time column is only consulted (and checked) without it.
    let fs = match a.fs {
        Some(fs) if fs.is_finite() && fs > 0.0 => fs,
        Some(fs) => bail!("--fs {fs}: the sample rate must be a positive number of Hz"),
        None => match sig.sample_rate_hz()? {
            Some(fs) => fs,
            None => bail!(
                "{}: no time column `t` or `time_s`; give the sample rate with --fs",
                a.signals.display()
            ),
        },
    };
    let band = a.band.as_deref().map(parse_band).transpose()?;
    let est = h1_estimate(
        sig.column(&a.force)?,
        sig.column(&a.accel)?,
        fs,
        &WelchOptions {
            segment_len: a.segment,
            overlap: a.overlap,
        },
        band,
    )
    .with_context(|| format!("H1 estimate from {}", a.signals.display()))?;
    let mut am = est.apparent_mass.clone();
    if let Some(dev) = &a.device {
        let d = csvio::read_response_csv(dev, ResponseKind::ApparentMass)?;
        am = am
            .subtract(&d)
            .with_context(|| format!("subtracting the device apparent mass {}", dev.display()))?;
    }
    csvio::write_response_csv(
        &a.output,
        &am,
        CsvLayout::ReIm,
        &[("coherence", &est.coherence)],
    )?;
    let mean_coh = est.coherence.iter().sum::<f64>() / est.coherence.len() as f64;
    println!(
        "H1 from {} at fs = {} Hz: {} segments of {} samples, {} bins, mean coherence {:.4}",
        a.signals.display(),
        fs,
        est.segments,
        a.segment,
        am.len(),
        mean_coh
    );
    println!("apparent mass written to {}", a.output.display());
    Ok(())
}
