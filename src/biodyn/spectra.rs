//! Welch-averaged spectra and the H1 estimator (finger paper eq. 2): AM = G_fa / G_aa with the
//! ordinary coherence γ² = |G_fa|² / (G_aa G_ff).
//!
//! Conventions: for segments with FFTs A_k and F_k (Hann window w, 50 % overlap by default),
//! the one-sided cross spectrum is G_fa = 2/(fs Σw²) · mean(conj(A_k) F_k) (units
//! N·(m/s²)/Hz), doubled except at DC and Nyquist; G_aa and G_ff likewise. H1 = G_fa/G_aa is
//! unbiased by noise on the force.

use super::response::{FrequencyResponse, ResponseKind};
use super::{BiodynError, Result, c64};
use rustfft::FftPlanner;
use std::f64::consts::PI;

/// Welch settings: segment length (samples) and overlap fraction.
#[derive(Clone, Debug)]
pub struct WelchOptions {
    /// Samples per segment (frequency resolution fs/segment_len Hz).
    pub segment_len: usize,
    /// Overlap fraction of consecutive segments in [0, 1) (0.5 = 50 %).
    pub overlap: f64,
}

impl Default for WelchOptions {
    fn default() -> Self {
        Self {
            segment_len: 4096,
            overlap: 0.5,
        }
    }
}

/// Periodic Hann window of length n (the Welch/FFT convention: `w[k] = sin²(πk/n)`).
pub fn hann(n: usize) -> Vec<f64> {
    (0..n)
        .map(|k| (PI * k as f64 / n as f64).sin().powi(2))
        .collect()
}

/// One-sided auto and cross spectra of two signals by Welch averaging.
#[derive(Clone, Debug)]
pub struct CrossSpectra {
    /// Frequencies, Hz (0 … fs/2, step fs/segment_len).
    pub freqs_hz: Vec<f64>,
    /// Auto spectrum of x, unit x²/Hz.
    pub gxx: Vec<f64>,
    /// Auto spectrum of y, unit y²/Hz.
    pub gyy: Vec<f64>,
    /// Cross spectrum G_xy = E[conj(X) Y], unit x·y/Hz.
    pub gxy: Vec<c64>,
    /// Number of averaged segments.
    pub segments: usize,
}

/// Welch estimate of the spectra of `x` and `y` sampled at `fs_hz`.
pub fn welch(x: &[f64], y: &[f64], fs_hz: f64, opts: &WelchOptions) -> Result<CrossSpectra> {
    let n = opts.segment_len;
    if x.len() != y.len() {
        return Err(BiodynError::InvalidInput(format!(
            "signals differ in length: {} and {} samples",
            x.len(),
            y.len()
        )));
    }
    if !(fs_hz.is_finite() && fs_hz > 0.0) {
        return Err(BiodynError::InvalidInput(format!(
            "sample rate must be positive, got {fs_hz} Hz"
        )));
    }
    if n < 8 || n > x.len() {
        return Err(BiodynError::InvalidInput(format!(
            "segment length {n} must be between 8 and the signal length {}",
            x.len()
        )));
    }
    if !(0.0..0.95).contains(&opts.overlap) {
        return Err(BiodynError::InvalidInput(format!(
            "overlap {} must be in [0, 0.95)",
            opts.overlap
        )));
    }
    if let Some(i) = x.iter().chain(y).position(|v| !v.is_finite()) {
        return Err(BiodynError::InvalidInput(format!(
            "non-finite sample #{} in the signals",
            i % x.len()
        )));
    }
    let step = ((n as f64 * (1.0 - opts.overlap)).round() as usize).max(1);
    let w = hann(n);
    let s2: f64 = w.iter().map(|v| v * v).sum();
    let fft = FftPlanner::<f64>::new().plan_fft_forward(n);
    let nf = n / 2 + 1;
    let (mut gxx, mut gyy, mut gxy) = (vec![0.0; nf], vec![0.0; nf], vec![c64::new(0.0, 0.0); nf]);
    let mut segs = 0;
    let mut bx = vec![rustfft::num_complex::Complex::new(0.0, 0.0); n];
    let mut by = bx.clone();
    let mut start = 0;
    while start + n <= x.len() {
        // Remove the segment mean? No: the Hann window already suppresses DC leakage, and the
        // estimator must stay linear for H1.
        for k in 0..n {
            bx[k] = rustfft::num_complex::Complex::new(x[start + k] * w[k], 0.0);
            by[k] = rustfft::num_complex::Complex::new(y[start + k] * w[k], 0.0);
        }
        fft.process(&mut bx);
        fft.process(&mut by);
        for k in 0..nf {
            let (a, b) = (c64::new(bx[k].re, bx[k].im), c64::new(by[k].re, by[k].im));
            gxx[k] += a.norm_sqr();
            gyy[k] += b.norm_sqr();
            gxy[k] += a.conj() * b;
        }
        segs += 1;
        start += step;
    }
    for k in 0..nf {
        // One-sided density: double all bins except DC and (even n) Nyquist.
        let one_sided = if k == 0 || (n.is_multiple_of(2) && k == n / 2) {
            1.0
        } else {
            2.0
        };
        let scale = one_sided / (fs_hz * s2 * segs as f64);
        gxx[k] *= scale;
        gyy[k] *= scale;
        gxy[k] *= scale;
    }
    Ok(CrossSpectra {
        freqs_hz: (0..nf).map(|k| k as f64 * fs_hz / n as f64).collect(),
        gxx,
        gyy,
        gxy,
        segments: segs,
    })
}

/// H1 estimate of the apparent mass with its coherence.
#[derive(Clone, Debug)]
pub struct H1Estimate {
    /// AM = G_fa/G_aa (kg), at the Welch frequencies inside the requested band.
    pub apparent_mass: FrequencyResponse,
    /// Ordinary coherence γ² ∈ [0, 1] at the same frequencies.
    pub coherence: Vec<f64>,
    /// Number of averaged segments.
    pub segments: usize,
}

/// H1 estimate AM = G_fa/G_aa from force (N) and acceleration (m/s²) signals at `fs_hz`,
/// restricted to `band_hz` (inclusive; `None`: all bins above 0 Hz with G_aa > 0).
pub fn h1_estimate(
    force: &[f64],
    accel: &[f64],
    fs_hz: f64,
    opts: &WelchOptions,
    band_hz: Option<(f64, f64)>,
) -> Result<H1Estimate> {
    let sp = welch(accel, force, fs_hz, opts)?;
    let (mut f, mut v, mut coh) = (Vec::new(), Vec::new(), Vec::new());
    let gmax = sp.gxx.iter().cloned().fold(0.0, f64::max);
    for k in 1..sp.freqs_hz.len() {
        let fk = sp.freqs_hz[k];
        if let Some((lo, hi)) = band_hz
            && (fk < lo || fk > hi)
        {
            continue;
        }
        // Bins without excitation carry no information (0/0).
        if !(sp.gxx[k] > 1e-300 && sp.gxx[k] > 1e-14 * gmax) {
            continue;
        }
        f.push(fk);
        v.push(sp.gxy[k] / sp.gxx[k]);
        let denom = sp.gxx[k] * sp.gyy[k];
        coh.push(if denom > 0.0 {
            (sp.gxy[k].norm_sqr() / denom).min(1.0)
        } else {
            0.0
        });
    }
    if f.is_empty() {
        return Err(BiodynError::InvalidInput(
            "no excited frequency bins in the band".into(),
        ));
    }
    Ok(H1Estimate {
        apparent_mass: FrequencyResponse::new(ResponseKind::ApparentMass, f, v)?,
        coherence: coh,
        segments: sp.segments,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn psd_of_sine_integrates_to_its_mean_square() {
        // A sine on a bin centre: the integral of G_xx over frequency equals A²/2 (Parseval).
        let fs = 1000.0;
        let n = 1 << 14;
        let x: Vec<f64> = (0..n)
            .map(|i| 3.0 * (2.0 * PI * 125.0 * i as f64 / fs).sin())
            .collect();
        let s = welch(
            &x,
            &x,
            fs,
            &WelchOptions {
                segment_len: 1000,
                overlap: 0.5,
            },
        )
        .unwrap();
        let df = fs / 1000.0;
        let total: f64 = s.gxx.iter().sum::<f64>() * df;
        assert!((total - 4.5).abs() < 1e-3 * 4.5, "{total}");
    }
}
