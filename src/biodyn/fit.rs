//! Bounded Nelder–Mead fitting of any parametric frequency-response model to measured data,
//! with the error function of the finger paper (eqs. 22–23), R², and the sequential
//! 1 → 2 → 3 phalanx procedure (section 4 of the paper).
//!
//! Bounds are enforced by a smooth transformation (as in `fminsearchbnd`): the simplex moves in
//! an unbounded variable z and the parameter is x = T(z) with
//! `T(z) = lo + (hi − lo)(sin z + 1)/2`, applied to ln x when 0 < lo (the bounds of eqs. 27–29
//! span up to five decades, so a step in z is a relative change of the parameter). Every
//! evaluated point therefore lies inside [lo, hi] by construction.

use super::phalanx::{Bounds, PhalanxCount, PhalanxFit, PhalanxParams};
use super::response::{FrequencyResponse, ResponseKind};
use super::{BiodynError, Result, c64};

/// A model that maps a parameter vector to a complex frequency response (e.g. the apparent mass
/// in kg). The fitting core only sees this trait, so hand models can reuse it.
pub trait ResponseModel {
    /// Names of the parameters, in the order of the parameter vector.
    fn parameter_names(&self) -> Vec<String>;
    /// The response at each frequency (Hz) for the parameter vector `params` (SI units).
    fn response(&self, params: &[f64], freqs_hz: &[f64]) -> Result<Vec<c64>>;
}

/// Closed interval [lo, hi] (SI units of its parameter) for one fitted parameter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bound {
    /// Lower bound.
    pub lo: f64,
    /// Upper bound (> lo).
    pub hi: f64,
}

impl Bound {
    /// A checked bound: finite and lo < hi.
    pub fn new(lo: f64, hi: f64) -> Result<Self> {
        if lo.is_finite() && hi.is_finite() && lo < hi {
            Ok(Self { lo, hi })
        } else {
            Err(BiodynError::InvalidInput(format!(
                "invalid bound [{lo}, {hi}]"
            )))
        }
    }
    fn log(&self) -> bool {
        self.lo > 0.0
    }
    fn ends(&self) -> (f64, f64) {
        if self.log() {
            (self.lo.ln(), self.hi.ln())
        } else {
            (self.lo, self.hi)
        }
    }
    /// The bounded parameter for an unbounded z (smooth, periodic, always inside [lo, hi]).
    pub fn to_external(&self, z: f64) -> f64 {
        let (a, b) = self.ends();
        let u = a + (b - a) * (z.sin() + 1.0) / 2.0;
        let x = if self.log() { u.exp() } else { u };
        // exp/ln round-off must not step outside the bounds.
        x.clamp(self.lo, self.hi)
    }
    /// An unbounded z with `to_external(z) ≈ x`, for x inside the bound.
    pub fn to_internal(&self, x: f64) -> f64 {
        let (a, b) = self.ends();
        let u = if self.log() { x.ln() } else { x };
        let t = ((u - a) / (b - a)).clamp(0.0, 1.0);
        (2.0 * t - 1.0).asin()
    }
}

/// Error function of eqs. 22–23: sqrt of the mean over frequencies of
/// (ΔRe)² + (ΔIm)² = |meas − model|², in the unit of the response (kg for AM).
pub fn error_eq23(measured: &[c64], modelled: &[c64]) -> f64 {
    let n = measured.len().min(modelled.len());
    if n == 0 {
        return f64::NAN;
    }
    let s: f64 = measured
        .iter()
        .zip(modelled)
        .map(|(a, b)| (a - b).norm_sqr())
        .sum();
    (s / n as f64).sqrt()
}

/// Coefficient of determination on complex values:
/// R² = 1 − Σ|meas − model|² / Σ|meas − mean(meas)|², the complex mean taken over the band.
/// (The paper does not define its R²; this is the natural complex extension of the real one.)
pub fn r_squared(measured: &[c64], modelled: &[c64]) -> f64 {
    let n = measured.len().min(modelled.len());
    if n == 0 {
        return f64::NAN;
    }
    let mean = measured[..n].iter().sum::<c64>() / n as f64;
    let ss_res: f64 = measured
        .iter()
        .zip(modelled)
        .map(|(a, b)| (a - b).norm_sqr())
        .sum();
    let ss_tot: f64 = measured[..n].iter().map(|a| (a - mean).norm_sqr()).sum();
    1.0 - ss_res / ss_tot
}

/// Stopping and restart settings of the Nelder–Mead search.
#[derive(Clone, Debug)]
pub struct NelderMeadOptions {
    /// Maximum number of function evaluations over all restarts (the last simplex step
    /// may exceed it by at most n + 1; no run starts without room for its initial simplex).
    pub max_evals: usize,
    /// Convergence when all vertices are within `xtol` of the best one (∞-norm, in z).
    pub xtol: f64,
    /// ... and all values within `ftol_rel·|f_best| + 1e-300` of the best one.
    pub ftol_rel: f64,
    /// Edge length of the initial simplex in z (radians of the sine transform; π spans a whole
    /// bound interval).
    pub initial_step: f64,
    /// Restarts from the best point with a fresh simplex after convergence (stops early when a
    /// restart improves the value by less than `ftol_rel` relative).
    pub restarts: usize,
    /// Called every `progress_every` evaluations with (evaluations so far, best value so far).
    pub progress: Option<FitProgress>,
    /// Evaluations between two progress calls.
    pub progress_every: usize,
}

/// A progress callback of the fit: (evaluations so far, best objective value so far).
#[derive(Clone)]
pub struct FitProgress(pub std::sync::Arc<dyn Fn(usize, f64) + Send + Sync>);

impl std::fmt::Debug for FitProgress {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("FitProgress(..)")
    }
}

impl Default for NelderMeadOptions {
    fn default() -> Self {
        Self {
            max_evals: 40_000,
            xtol: 1e-7,
            ftol_rel: 1e-9,
            initial_step: 0.2,
            restarts: 4,
            progress: None,
            progress_every: 2000,
        }
    }
}

/// Outcome of [`nelder_mead`].
#[derive(Clone, Debug)]
pub struct NelderMeadResult {
    /// Best point found.
    pub x: Vec<f64>,
    /// Its function value.
    pub fx: f64,
    /// Simplex iterations over all restarts.
    pub iterations: usize,
    /// Function evaluations over all restarts.
    pub evaluations: usize,
    /// Restarts performed.
    pub restarts: usize,
    /// True if the last run met the tolerances (false: evaluation budget exhausted).
    pub converged: bool,
}

/// Unconstrained Nelder–Mead (Lagarias et al. 1998, the fminsearch variant: reflection 1,
/// expansion 2, contraction ½, shrink ½) with restarts from the best point.
pub fn nelder_mead(
    f: &mut dyn FnMut(&[f64]) -> f64,
    x0: &[f64],
    opts: &NelderMeadOptions,
) -> NelderMeadResult {
    let n = x0.len();
    let mut evals = 0usize;
    let mut lowest = f64::INFINITY;
    let every = opts.progress_every.max(1);
    let mut eval = |x: &[f64], evals: &mut usize| {
        *evals += 1;
        let v = f(x);
        let v = if v.is_nan() { f64::INFINITY } else { v };
        lowest = lowest.min(v);
        if let Some(p) = &opts.progress
            && (*evals).is_multiple_of(every)
        {
            (p.0)(*evals, lowest);
        }
        v
    };
    let mut best_x = x0.to_vec();
    let mut best_f = eval(x0, &mut evals);
    let mut iterations = 0;
    let mut restarts = 0;
    let mut converged = false;
    if n == 0 {
        return NelderMeadResult {
            x: best_x,
            fx: best_f,
            iterations,
            evaluations: evals,
            restarts,
            converged: true,
        };
    }
    for run in 0..=opts.restarts {
        // A run needs n evaluations for its initial simplex; do not start one beyond the budget.
        if evals + n > opts.max_evals {
            break;
        }
        if run > 0 {
            restarts += 1;
        }
        let start_f = best_f;
        let mut pts: Vec<Vec<f64>> = vec![best_x.clone()];
        let mut vals = vec![best_f];
        for i in 0..n {
            let mut p = best_x.clone();
            p[i] += opts.initial_step;
            vals.push(eval(&p, &mut evals));
            pts.push(p);
        }
        converged = false;
        while evals < opts.max_evals {
            // Order vertices by value.
            let mut idx: Vec<usize> = (0..=n).collect();
            idx.sort_by(|&a, &b| vals[a].total_cmp(&vals[b]));
            pts = idx.iter().map(|&i| pts[i].clone()).collect();
            vals = idx.iter().map(|&i| vals[i]).collect();
            let xspread = pts[1..]
                .iter()
                .flat_map(|p| p.iter().zip(&pts[0]).map(|(a, b)| (a - b).abs()))
                .fold(0.0, f64::max);
            let fspread = vals[1..]
                .iter()
                .map(|v| (v - vals[0]).abs())
                .fold(0.0, f64::max);
            if xspread <= opts.xtol && fspread <= opts.ftol_rel * vals[0].abs() + 1e-300 {
                converged = true;
                break;
            }
            iterations += 1;
            let mut cen = vec![0.0; n];
            for p in &pts[..n] {
                for (c, x) in cen.iter_mut().zip(p) {
                    *c += x / n as f64;
                }
            }
            let along = |t: f64| -> Vec<f64> {
                cen.iter()
                    .zip(&pts[n])
                    .map(|(c, w)| c + t * (c - w))
                    .collect()
            };
            let xr = along(1.0);
            let fr = eval(&xr, &mut evals);
            if fr < vals[0] {
                let xe = along(2.0);
                let fe = eval(&xe, &mut evals);
                if fe < fr {
                    pts[n] = xe;
                    vals[n] = fe;
                } else {
                    pts[n] = xr;
                    vals[n] = fr;
                }
            } else if fr < vals[n - 1] {
                pts[n] = xr;
                vals[n] = fr;
            } else {
                let (xc, fc, ok) = if fr < vals[n] {
                    let xc = along(0.5);
                    let fc = eval(&xc, &mut evals);
                    let ok = fc <= fr;
                    (xc, fc, ok)
                } else {
                    let xc = along(-0.5);
                    let fc = eval(&xc, &mut evals);
                    let ok = fc < vals[n];
                    (xc, fc, ok)
                };
                if ok {
                    pts[n] = xc;
                    vals[n] = fc;
                } else {
                    for i in 1..=n {
                        let p: Vec<f64> = pts[0]
                            .iter()
                            .zip(&pts[i])
                            .map(|(b, x)| b + 0.5 * (x - b))
                            .collect();
                        vals[i] = eval(&p, &mut evals);
                        pts[i] = p;
                    }
                }
            }
        }
        let (ib, fb) = vals
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1))
            .map(|(i, v)| (i, *v))
            .unwrap_or((0, best_f));
        if fb < best_f {
            best_f = fb;
            best_x = pts[ib].clone();
        }
        if evals >= opts.max_evals {
            break;
        }
        if run > 0 && start_f - best_f <= opts.ftol_rel * best_f.abs() {
            break;
        }
    }
    NelderMeadResult {
        x: best_x,
        fx: best_f,
        iterations,
        evaluations: evals,
        restarts,
        converged,
    }
}

/// Settings of a bounded fit.
#[derive(Clone, Debug, Default)]
pub struct FitOptions {
    /// Nelder–Mead settings.
    pub nm: NelderMeadOptions,
    /// Frequency band (Hz, inclusive) of the data used; `None` uses all points.
    pub band_hz: Option<(f64, f64)>,
}

/// Outcome of a bounded fit.
#[derive(Clone, Debug)]
pub struct FitResult {
    /// Parameter names (from [`ResponseModel::parameter_names`]).
    pub names: Vec<String>,
    /// Fitted parameters, SI, each inside its bound.
    pub params: Vec<f64>,
    /// Error of eq. 23 over the band at the fitted parameters (unit of the response).
    pub err: f64,
    /// Error of eq. 23 at the start.
    pub err_start: f64,
    /// Complex R² over the band (see [`r_squared`]).
    pub r2: f64,
    /// Simplex iterations.
    pub iterations: usize,
    /// Model evaluations.
    pub evaluations: usize,
    /// Restarts performed.
    pub restarts: usize,
    /// Whether the last Nelder–Mead run met its tolerances.
    pub converged: bool,
    /// Frequencies (Hz) of the band used.
    pub freqs_hz: Vec<f64>,
    /// Model response at the fitted parameters on `freqs_hz`.
    pub fitted: Vec<c64>,
}

/// Fits `model` to `data` by minimising eq. 23 over the band with bounded Nelder–Mead, from
/// `start` (inside `bounds`, one bound per parameter).
pub fn fit_response(
    model: &dyn ResponseModel,
    data: &FrequencyResponse,
    start: &[f64],
    bounds: &[Bound],
    opts: &FitOptions,
) -> Result<FitResult> {
    let names = model.parameter_names();
    if start.len() != names.len() || bounds.len() != names.len() {
        return Err(BiodynError::InvalidInput(format!(
            "{} parameters but {} start values and {} bounds",
            names.len(),
            start.len(),
            bounds.len()
        )));
    }
    for ((n, x), b) in names.iter().zip(start).zip(bounds) {
        if !(x.is_finite() && *x >= b.lo && *x <= b.hi) {
            return Err(BiodynError::InvalidParameter {
                name: n.clone(),
                value: *x,
                reason: format!("start value outside its bounds [{}, {}]", b.lo, b.hi),
            });
        }
    }
    let d = match opts.band_hz {
        Some((lo, hi)) => data.band(lo, hi),
        None => data.clone(),
    };
    if d.is_empty() {
        return Err(BiodynError::InvalidInput(
            "no data points inside the fitting band".into(),
        ));
    }
    let freqs = d.freqs_hz().to_vec();
    let meas = d.values().to_vec();
    let to_x = |z: &[f64]| -> Vec<f64> {
        z.iter()
            .zip(bounds)
            .map(|(z, b)| b.to_external(*z))
            .collect()
    };
    let err_start = error_eq23(&meas, &model.response(start, &freqs)?);
    if !err_start.is_finite() {
        return Err(BiodynError::Numerical(
            "model response is not finite at the start point".into(),
        ));
    }
    let z0: Vec<f64> = start
        .iter()
        .zip(bounds)
        .map(|(x, b)| b.to_internal(*x))
        .collect();
    let mut cost = |z: &[f64]| match model.response(&to_x(z), &freqs) {
        Ok(r) => error_eq23(&meas, &r),
        Err(_) => f64::INFINITY,
    };
    let res = nelder_mead(&mut cost, &z0, &opts.nm);
    // The transformed start may not reproduce `start` bit for bit; keep the better one.
    let (params, _) = if res.fx <= err_start {
        (to_x(&res.x), res.fx)
    } else {
        (start.to_vec(), err_start)
    };
    let fitted = model.response(&params, &freqs)?;
    Ok(FitResult {
        names,
        err: error_eq23(&meas, &fitted),
        err_start,
        r2: r_squared(&meas, &fitted),
        params,
        iterations: res.iterations,
        evaluations: res.evaluations,
        restarts: res.restarts,
        converged: res.converged,
        freqs_hz: freqs,
        fitted,
    })
}

/// Fits a phalanx parameter set: the free parameters are the keys present in both `start` and
/// `bounds`; all others stay fixed. Returns the fitted set and the fit details. The data may
/// be of any kind (converted to apparent mass).
pub fn fit_phalanx(
    start: &PhalanxParams,
    data: &FrequencyResponse,
    bounds: &Bounds,
    opts: &FitOptions,
) -> Result<(PhalanxParams, FitResult)> {
    let data = data.to_kind(ResponseKind::ApparentMass)?;
    let free: Vec<String> = start
        .model()
        .parameter_names()
        .into_iter()
        .filter(|k| bounds.map.contains_key(k))
        .collect();
    let b: Vec<Bound> = free
        .iter()
        .map(|k| {
            let (lo, hi) = bounds.map[k];
            Bound::new(lo, hi)
        })
        .collect::<Result<_>>()?;
    let model = PhalanxFit::new(start.clone(), free)?;
    let res = fit_response(&model, &data, &model.start(), &b, opts)?;
    Ok((model.with_values(&res.params)?, res))
}

/// One stage of the sequential procedure: the start set of a model and its measured data.
#[derive(Clone, Debug)]
pub struct SequentialStage {
    /// Start parameters (their model size defines the stage); values of keys shared with the
    /// previous stage are replaced by that stage's fitted values before fitting.
    pub start: PhalanxParams,
    /// Measured response of this stage (one-, two-, three-phalanx measurement).
    pub data: FrequencyResponse,
}

/// The sequential procedure of section 4: fits the stages in order (e.g. 1 → 2 → 3 phalanx),
/// each fitted set providing the start of the keys it shares with the next model
/// (e.g. `m_d`, `k_dm`, … of eq. 24 into the 2-phalanx start of eq. 25).
pub fn fit_sequential(
    stages: &[SequentialStage],
    bounds: &Bounds,
    opts: &FitOptions,
) -> Result<Vec<(PhalanxParams, FitResult)>> {
    let mut out: Vec<(PhalanxParams, FitResult)> = Vec::new();
    let mut prev_model: Option<PhalanxCount> = None;
    for st in stages {
        if let Some(pm) = prev_model
            && st.start.model() <= pm
        {
            return Err(BiodynError::InvalidInput(format!(
                "sequential stages must grow: {}-phalanx after {}-phalanx",
                st.start.model().number(),
                pm.number()
            )));
        }
        let mut start = st.start.clone();
        if let Some((prev, _)) = out.last() {
            for (k, v) in prev.values() {
                if start.values().contains_key(k) {
                    start.set(k, *v)?;
                }
            }
        }
        let r = fit_phalanx(&start, &st.data, bounds, opts)?;
        prev_model = Some(st.start.model());
        out.push(r);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bound_transform_stays_inside_and_inverts() {
        for b in [
            Bound::new(1e-3, 500.0).unwrap(),
            Bound::new(-2.0, 3.0).unwrap(),
        ] {
            for i in -400..400 {
                let z = i as f64 * 0.05;
                let x = b.to_external(z);
                assert!(x >= b.lo && x <= b.hi);
            }
            for x in [b.lo, b.hi, 0.5 * (b.lo + b.hi), b.lo + 1e-3 * (b.hi - b.lo)] {
                let back = b.to_external(b.to_internal(x));
                assert!((back - x).abs() <= 1e-9 * x.abs().max(1.0), "{x} {back}");
            }
        }
    }

    #[test]
    fn nelder_mead_finds_rosenbrock_minimum() {
        let mut f = |x: &[f64]| (1.0 - x[0]).powi(2) + 100.0 * (x[1] - x[0] * x[0]).powi(2);
        let r = nelder_mead(&mut f, &[-1.2, 1.0], &NelderMeadOptions::default());
        assert!(
            (r.x[0] - 1.0).abs() < 1e-5 && (r.x[1] - 1.0).abs() < 1e-5,
            "{:?}",
            r.x
        );
        assert!(r.converged);
    }

    #[test]
    fn error_and_r2_definitions() {
        let m = [c64::new(1.0, 0.0), c64::new(0.0, 1.0)];
        let p = [c64::new(1.0, 3.0), c64::new(4.0, 1.0)];
        // Δ = 9 and 16 -> sqrt(12.5)
        assert!((error_eq23(&m, &p) - 12.5f64.sqrt()).abs() < 1e-15);
        assert_eq!(r_squared(&m, &m), 1.0);
        // mean = (0.5, 0.5); SS_tot = 2*0.5 = 1; SS_res = 25 -> R² = -24
        assert!((r_squared(&m, &p) + 24.0).abs() < 1e-12);
    }
}
