//! Excitation signals for apparent-mass measurements: Schroeder-phased multisines and
//! band-limited Gaussian random acceleration with a prescribed PSD.

use super::{BiodynError, Result};
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rustfft::FftPlanner;
use rustfft::num_complex::Complex;
use std::f64::consts::PI;

fn check_timing(duration_s: f64, sample_rate_hz: f64) -> Result<usize> {
    if !(duration_s.is_finite()
        && duration_s > 0.0
        && sample_rate_hz.is_finite()
        && sample_rate_hz > 0.0)
    {
        return Err(BiodynError::InvalidInput(format!(
            "duration ({duration_s} s) and sample rate ({sample_rate_hz} Hz) must be positive"
        )));
    }
    let n = (duration_s * sample_rate_hz).round() as usize;
    if !(2..=1 << 28).contains(&n) {
        return Err(BiodynError::InvalidInput(format!(
            "{n} samples is out of range"
        )));
    }
    Ok(n)
}

fn check_band(f_lo: f64, f_hi: f64, fs: f64) -> Result<()> {
    if !(f_lo.is_finite() && f_hi.is_finite() && 0.0 <= f_lo && f_lo <= f_hi && f_hi < fs / 2.0) {
        return Err(BiodynError::InvalidInput(format!(
            "band {f_lo}–{f_hi} Hz must satisfy 0 ≤ lo ≤ hi < fs/2 = {} Hz",
            fs / 2.0
        )));
    }
    Ok(())
}

/// Largest number of multisine lines accepted.
pub const MAX_LINES: usize = 1_000_000;

/// Multisine a(t) = A Σ_k cos(2π f_k t + φ_k) with f_k = `f_start_hz` + k·`f_step_hz` up to
/// `f_stop_hz`, Schroeder phases φ_k = −π k(k+1)/N (k = 0…N−1, low crest factor), scaled to
/// the RMS `rms` (unit of the signal, e.g. m/s²). Leakage-free when the duration is a multiple
/// of 1/`f_step_hz` and the lines lie on multiples of 1/duration.
pub fn multisine(
    f_start_hz: f64,
    f_stop_hz: f64,
    f_step_hz: f64,
    duration_s: f64,
    sample_rate_hz: f64,
    rms: f64,
) -> Result<Vec<f64>> {
    let n = check_timing(duration_s, sample_rate_hz)?;
    check_band(f_start_hz, f_stop_hz, sample_rate_hz)?;
    if !(f_step_hz.is_finite() && f_step_hz > 0.0 && rms.is_finite() && rms >= 0.0) {
        return Err(BiodynError::InvalidInput(format!(
            "frequency step ({f_step_hz} Hz) must be positive and rms ({rms}) non-negative"
        )));
    }
    // Count in floating point first: a tiny step makes the ratio overflow usize.
    let lines = ((f_stop_hz - f_start_hz) / f_step_hz + 1e-9).floor() + 1.0;
    if !(lines.is_finite() && lines <= MAX_LINES as f64) {
        return Err(BiodynError::InvalidInput(format!(
            "frequency step ({f_step_hz} Hz) gives {lines:e} lines from {f_start_hz} to {f_stop_hz} Hz; at most {MAX_LINES}"
        )));
    }
    let lines = lines as usize;
    // Each unit cosine contributes 1/2 to the mean square.
    let amp = rms / (lines as f64 / 2.0).sqrt();
    let mut x = vec![0.0; n];
    for k in 0..lines {
        let f = f_start_hz + k as f64 * f_step_hz;
        let phi = -PI * (k * (k + 1)) as f64 / lines as f64;
        for (i, xi) in x.iter_mut().enumerate() {
            *xi += amp * (2.0 * PI * f * i as f64 / sample_rate_hz + phi).cos();
        }
    }
    Ok(x)
}

/// Band-limited Gaussian random signal whose one-sided PSD is `psd(f)` (unit²/Hz, e.g.
/// (m/s²)²/Hz) for `f_lo_hz` ≤ f ≤ `f_hi_hz` and zero elsewhere, synthesised in the frequency
/// domain (independent complex Gaussian lines of variance matching the PSD, inverse FFT). The
/// record is periodic with period `duration_s`; `seed` makes it reproducible.
pub fn band_limited_random(
    psd: &dyn Fn(f64) -> f64,
    f_lo_hz: f64,
    f_hi_hz: f64,
    duration_s: f64,
    sample_rate_hz: f64,
    seed: u64,
) -> Result<Vec<f64>> {
    let n = check_timing(duration_s, sample_rate_hz)?;
    check_band(f_lo_hz, f_hi_hz, sample_rate_hz)?;
    let df = sample_rate_hz / n as f64;
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let mut spec = vec![Complex::new(0.0, 0.0); n];
    for (k, s) in spec.iter_mut().enumerate().take(n.div_ceil(2)).skip(1) {
        let f = k as f64 * df;
        if f < f_lo_hz || f > f_hi_hz {
            continue;
        }
        let g = psd(f);
        if !(g.is_finite() && g >= 0.0) {
            return Err(BiodynError::InvalidInput(format!(
                "PSD {g} at {f} Hz is invalid"
            )));
        }
        // x = (1/n) Σ X_k e^{...}: a line pair ±k has mean square 2|X_k|²/n², which must equal
        // G(f)·df, so E|X_k|² = G df n²/2 and each of re, im has variance G df n²/4.
        let sigma = (g * df).sqrt() * n as f64 / 2.0;
        let re: f64 = StandardNormal.sample(&mut rng);
        let im: f64 = StandardNormal.sample(&mut rng);
        *s = Complex::new(sigma * re, sigma * im);
    }
    for k in 1..n.div_ceil(2) {
        spec[n - k] = spec[k].conj();
    }
    FftPlanner::<f64>::new()
        .plan_fft_inverse(n)
        .process(&mut spec);
    Ok(spec.iter().map(|c| c.re / n as f64).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn multisine_rms_and_lines() {
        let x = multisine(10.0, 500.0, 5.0, 1.0, 4000.0, 2.0).unwrap();
        let rms = (x.iter().map(|v| v * v).sum::<f64>() / x.len() as f64).sqrt();
        assert!((rms - 2.0).abs() < 1e-9, "{rms}");
        // Schroeder phases keep the crest factor well below that of zero phases (√(2N) ≈ 14).
        let peak = x.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(peak / rms < 2.5, "crest {}", peak / rms);
    }

    #[test]
    fn random_has_requested_variance() {
        // Variance = ∫ G df = 10 (m/s²)²/Hz · 495 Hz.
        let x = band_limited_random(&|_| 10.0, 5.0, 500.0, 64.0, 2048.0, 7).unwrap();
        let var = x.iter().map(|v| v * v).sum::<f64>() / x.len() as f64;
        assert!((var / 4950.0 - 1.0).abs() < 0.03, "{var}");
    }
}
