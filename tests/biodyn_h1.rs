//! H1 estimation against a known 2-DOF system simulated in the time domain, coherence, device
//! cancellation, and the excitation generators (band-limited random with a PSD, multisine).

use modalflex::biodyn::excitation::{band_limited_random, multisine};
use modalflex::biodyn::spectra::welch;
use modalflex::biodyn::{FrequencyResponse, ResponseKind, WelchOptions, c64, h1_estimate};
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use std::f64::consts::PI;

/// Two masses in series on the plate: plate —(k1, c1)— m1 —(k2, c2)— m2 (SI units).
/// Undamped modes at about 75 Hz and 260 Hz, damping ratios of a few per cent.
struct TwoDof {
    m1: f64,
    m2: f64,
    k1: f64,
    k2: f64,
    c1: f64,
    c2: f64,
}

const SYS: TwoDof = TwoDof {
    m1: 0.02,
    m2: 0.05,
    k1: 3.0e4,
    k2: 2.0e4,
    c1: 6.0,
    c2: 4.0,
};

impl TwoDof {
    /// Exact apparent mass F/a (kg) for a plate displacement Y e^{jωt}: solve the 2×2 dynamic
    /// stiffness of the free masses for the plate motion, then F = (k1 + jωc1)(Y − Y1).
    fn apparent_mass(&self, f_hz: f64) -> c64 {
        let w = 2.0 * PI * f_hz;
        let d11 = c64::new(self.k1 + self.k2 - w * w * self.m1, w * (self.c1 + self.c2));
        let d12 = c64::new(-self.k2, -w * self.c2);
        let d22 = c64::new(self.k2 - w * w * self.m2, w * self.c2);
        let b1 = c64::new(self.k1, w * self.c1); // plate drives m1 through (k1, c1), Y = 1
        // Cramer's rule for [d11 d12; d12 d22] [y1 y2]ᵀ = [b1 0]ᵀ.
        let y1 = b1 * d22 / (d11 * d22 - d12 * d12);
        let force = b1 * (1.0 - y1);
        force / (-w * w)
    }

    /// Relative coordinates z_i = y_i − y_plate with velocities: state [z1, z2, z1', z2'].
    /// Returns the state derivative for plate acceleration `a` and the plate force.
    fn rhs(&self, s: [f64; 4], a: f64) -> ([f64; 4], f64) {
        let [z1, z2, v1, v2] = s;
        let f1 = self.k1 * z1 + self.c1 * v1; // force of the first spring on the plate side
        let f12 = self.k2 * (z2 - z1) + self.c2 * (v2 - v1);
        let acc1 = (-f1 + f12) / self.m1 - a;
        let acc2 = -f12 / self.m2 - a;
        // Force of the plate on the finger: −(k1 z1 + c1 z1').
        ([v1, v2, acc1, acc2], -f1)
    }

    /// Time simulation with classical RK4 at step 1/fs. `a_fine` holds the plate acceleration
    /// at twice the sample rate (exact samples of the same band-limited signal), so the RK4
    /// midpoint stages use exact input values. Returns (acceleration, force) at fs.
    fn simulate(&self, a_fine: &[f64], fs: f64) -> (Vec<f64>, Vec<f64>) {
        let h = 1.0 / fs;
        let n = a_fine.len() / 2;
        let mut s = [0.0; 4];
        let (mut acc, mut force) = (Vec::with_capacity(n), Vec::with_capacity(n));
        for i in 0..n {
            let (a0, am, a1) = (
                a_fine[2 * i],
                a_fine[2 * i + 1],
                a_fine[(2 * i + 2) % a_fine.len()],
            );
            let (k1, f) = self.rhs(s, a0);
            acc.push(a0);
            force.push(f);
            let add = |s: [f64; 4], k: [f64; 4], t: f64| std::array::from_fn(|j| s[j] + t * k[j]);
            let (k2, _) = self.rhs(add(s, k1, h / 2.0), am);
            let (k3, _) = self.rhs(add(s, k2, h / 2.0), am);
            let (k4, _) = self.rhs(add(s, k3, h), a1);
            s = std::array::from_fn(|j| {
                s[j] + h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
            });
        }
        (acc, force)
    }
}

const FS: f64 = 8192.0;
// 0.25 Hz resolution (4 s segments, 63 of them in 128 s). At 1 Hz resolution the Hann-window
// bias at the 75 Hz resonance alone exceeds 2 %; at 0.25 Hz the worst bin is below 0.8 % for
// the seeds tried (1, 2, 42).
const SEG: usize = 32768;
const BAND: (f64, f64) = (10.0, 500.0);

/// Random plate acceleration, PSD 10 (m/s²)²/Hz on 10–500 Hz (as in the finger paper's
/// 5–500 Hz test), simulated response; the first second (start-up transient) is dropped.
fn random_run(duration_s: f64, seed: u64) -> (Vec<f64>, Vec<f64>) {
    let fine = band_limited_random(&|_| 10.0, BAND.0, BAND.1, duration_s, 2.0 * FS, seed).unwrap();
    let (a, f) = SYS.simulate(&fine, FS);
    let skip = FS as usize;
    (a[skip..].to_vec(), f[skip..].to_vec())
}

fn max_mag_error(est: &FrequencyResponse, lo: f64, hi: f64) -> (f64, f64) {
    let mut worst = (0.0, 0.0);
    for (f, v) in est.freqs_hz().iter().zip(est.values()) {
        if *f < lo || *f > hi {
            continue;
        }
        let e = (v.norm() / SYS.apparent_mass(*f).norm() - 1.0).abs();
        if e > worst.0 {
            worst = (e, *f);
        }
    }
    worst
}

#[test]
fn h1_recovers_two_dof_apparent_mass_under_random_excitation() {
    let (a, f) = random_run(128.0, 42);
    let opts = WelchOptions {
        segment_len: SEG,
        overlap: 0.5,
    };
    let est = h1_estimate(&f, &a, FS, &opts, Some(BAND)).unwrap();
    assert!(est.segments >= 60, "{} segments", est.segments);
    let am = &est.apparent_mass;
    assert_eq!(am.kind(), ResponseKind::ApparentMass);
    assert_eq!(am.freqs_hz()[0], BAND.0);
    assert_eq!(*am.freqs_hz().last().unwrap(), BAND.1);
    assert_eq!(am.len(), 1961);
    let (err, at) = max_mag_error(am, BAND.0, BAND.1);
    // Phase as well, in degrees.
    let dphi = am
        .freqs_hz()
        .iter()
        .zip(am.values())
        .map(|(fr, v)| (v / SYS.apparent_mass(*fr)).arg().to_degrees().abs())
        .fold(0.0, f64::max);
    let cmin = est.coherence.iter().cloned().fold(1.0, f64::min);
    println!(
        "H1 max magnitude error {:.3} % at {at} Hz, max phase error {dphi:.3} deg, min coherence {cmin:.6}",
        100.0 * err
    );
    assert!(err < 0.02, "max error {:.2} % at {at} Hz", 100.0 * err);
    assert!(dphi < 1.0, "phase error {dphi} deg");
    // Without noise the only loss of coherence is window leakage: near 1 everywhere.
    assert!(cmin > 0.99, "min coherence {cmin}");
    // The system really has two resonances in the band (the test is not trivial).
    let mag = am.magnitude();
    let peaks = (1..mag.len() - 1)
        .filter(|&i| mag[i] > mag[i - 1] && mag[i] > mag[i + 1])
        .count();
    assert!(peaks >= 2, "{peaks} peaks");
}

#[test]
fn h1_with_force_noise_and_device_mass() {
    let (a, f) = random_run(128.0, 7);
    let opts = WelchOptions {
        segment_len: SEG,
        overlap: 0.5,
    };
    // Device cancellation (eq. 4) is linear: adding a rigid device mass to the force adds it
    // to H1, and subtracting the device AM restores the finger's.
    let m_dev = 0.0315;
    let total: Vec<f64> = f.iter().zip(&a).map(|(fi, ai)| fi + m_dev * ai).collect();
    let finger = h1_estimate(&f, &a, FS, &opts, Some(BAND)).unwrap();
    let tot = h1_estimate(&total, &a, FS, &opts, Some(BAND)).unwrap();
    let dev = FrequencyResponse::new(
        ResponseKind::ApparentMass,
        vec![1.0, 1000.0],
        vec![c64::new(m_dev, 0.0); 2],
    )
    .unwrap();
    let cancelled = tot.apparent_mass.subtract(&dev).unwrap();
    for (x, y) in cancelled.values().iter().zip(finger.apparent_mass.values()) {
        assert!((x - y).norm() < 1e-9 * m_dev, "{x} vs {y}");
    }
    // Noise on the force only: H1 = G_fa/G_aa stays unbiased, the coherence drops.
    let frms = (f.iter().map(|x| x * x).sum::<f64>() / f.len() as f64).sqrt();
    let mut rng = rand::rngs::StdRng::seed_from_u64(3);
    let noisy: Vec<f64> = f
        .iter()
        .map(|x| {
            let n: f64 = StandardNormal.sample(&mut rng);
            x + 0.05 * frms * n
        })
        .collect();
    let est = h1_estimate(&noisy, &a, FS, &opts, Some(BAND)).unwrap();
    let mean_coh = est.coherence.iter().sum::<f64>() / est.coherence.len() as f64;
    let clean_coh = finger.coherence.iter().sum::<f64>() / finger.coherence.len() as f64;
    assert!(mean_coh < clean_coh - 1e-3, "{mean_coh} vs {clean_coh}");
    let mut checked = 0;
    // Where the coherence stays above 0.99 the random error of H1 has a standard deviation
    // below √(1 − γ²)/(γ √(2·63)) ≈ 0.9 %: the estimate is still within 5 %.
    for ((fr, v), c) in est
        .apparent_mass
        .freqs_hz()
        .iter()
        .zip(est.apparent_mass.values())
        .zip(&est.coherence)
    {
        if *c > 0.99 {
            let e = (v.norm() / SYS.apparent_mass(*fr).norm() - 1.0).abs();
            assert!(e < 0.05, "{fr} Hz: {e}");
            checked += 1;
        }
    }
    println!(
        "noisy H1: {checked} of {} bins with coherence > 0.99",
        est.coherence.len()
    );
    assert!(checked > 200, "only {checked} bins with coherence > 0.99");
}

#[test]
fn band_limited_random_has_the_requested_psd() {
    // The Welch PSD of the generated signal matches 10 (m/s²)²/Hz inside the band on average
    // and is negligible outside.
    let fs = 2048.0;
    let a = band_limited_random(&|f| 10.0 * (1.0 + f / 500.0), 20.0, 400.0, 64.0, fs, 1).unwrap();
    let s = welch(
        &a,
        &a,
        fs,
        &WelchOptions {
            segment_len: 2048,
            overlap: 0.5,
        },
    )
    .unwrap();
    let mut ratio = Vec::new();
    for (f, g) in s.freqs_hz.iter().zip(&s.gxx) {
        if (30.0..=390.0).contains(f) {
            ratio.push(g / (10.0 * (1.0 + f / 500.0)));
        } else if *f > 420.0 || *f < 10.0 {
            assert!(*g < 1e-3, "{f} Hz: {g}");
        }
    }
    let mean = ratio.iter().sum::<f64>() / ratio.len() as f64;
    assert!((mean - 1.0).abs() < 0.02, "mean PSD ratio {mean}");
    // Reproducible from the seed, different for another seed.
    let b = band_limited_random(&|f| 10.0 * (1.0 + f / 500.0), 20.0, 400.0, 64.0, fs, 1).unwrap();
    assert_eq!(a, b);
    let c = band_limited_random(&|f| 10.0 * (1.0 + f / 500.0), 20.0, 400.0, 64.0, fs, 2).unwrap();
    assert_ne!(a, c);
    // Bad arguments are refused.
    assert!(band_limited_random(&|_| 1.0, 20.0, 2000.0, 1.0, fs, 1).is_err());
    assert!(band_limited_random(&|_| -1.0, 20.0, 400.0, 1.0, fs, 1).is_err());
    assert!(band_limited_random(&|_| 1.0, 20.0, 400.0, -1.0, fs, 1).is_err());
}

#[test]
fn multisine_lines_schroeder_phases_and_h1() {
    // 10–500 Hz in 5 Hz steps, 2 s at 4096 Hz: 99 lines on exact FFT bins of a 1 s segment.
    let fs = 4096.0;
    let x = multisine(10.0, 500.0, 5.0, 2.0, fs, 3.0).unwrap();
    assert_eq!(x.len(), 8192);
    let rms = (x.iter().map(|v| v * v).sum::<f64>() / x.len() as f64).sqrt();
    assert!((rms - 3.0).abs() < 1e-9 * 3.0, "rms {rms}");
    let crest = x.iter().fold(0.0f64, |m, v| m.max(v.abs())) / rms;
    assert!(crest < 2.5, "crest factor {crest}");
    // Line amplitudes and Schroeder phases φ_k = −π k(k+1)/N from a plain DFT of one period.
    let period = 4096; // 1 s: a whole number of periods of every line (1 Hz DFT bins)
    let lines = 99;
    let amp = 3.0 / (lines as f64 / 2.0).sqrt();
    for k in [0usize, 1, 17, 98] {
        let f = 10.0 + 5.0 * k as f64;
        let bin = f as usize; // 1 Hz bins
        let (mut re, mut im) = (0.0, 0.0);
        for (i, v) in x[..period].iter().enumerate() {
            let th = 2.0 * PI * (bin * i) as f64 / period as f64;
            re += v * th.cos();
            im -= v * th.sin();
        }
        let c = c64::new(re, im) * (2.0 / period as f64);
        assert!((c.norm() - amp).abs() < 1e-9, "line {k}: {}", c.norm());
        let phi = -PI * (k * (k + 1)) as f64 / lines as f64;
        let d = (c / c64::from_polar(1.0, phi)).arg();
        assert!(d.abs() < 1e-9, "line {k}: phase off by {d}");
    }
    // Steady-state force of the 2-DOF system line by line; H1 at the lines is exact.
    let mut force = vec![0.0; x.len()];
    for k in 0..lines {
        let f = 10.0 + 5.0 * k as f64;
        let h = SYS.apparent_mass(f);
        let phi = -PI * (k * (k + 1)) as f64 / lines as f64;
        for (i, fi) in force.iter_mut().enumerate() {
            let th = 2.0 * PI * f * i as f64 / fs + phi;
            *fi += amp * (h.re * th.cos() - h.im * th.sin());
        }
    }
    let est = h1_estimate(
        &force,
        &x,
        fs,
        &WelchOptions {
            segment_len: 4096,
            overlap: 0.5,
        },
        Some((10.0, 500.0)),
    )
    .unwrap();
    let mut checked = 0;
    for (f, v) in est
        .apparent_mass
        .freqs_hz()
        .iter()
        .zip(est.apparent_mass.values())
    {
        if (f - 10.0) % 5.0 == 0.0 {
            let h = SYS.apparent_mass(*f);
            assert!((v - h).norm() < 1e-6 * h.norm(), "{f} Hz: {v} vs {h}");
            checked += 1;
        }
    }
    assert_eq!(checked, lines);
    assert!(multisine(10.0, 500.0, 0.0, 1.0, fs, 1.0).is_err());
    assert!(multisine(10.0, 3000.0, 5.0, 1.0, fs, 1.0).is_err());
    // A tiny step overflowed the line count (usize) instead of failing.
    let e = multisine(10.0, 500.0, 1e-300, 1.0, fs, 1.0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("lines"), "{e}");
}

#[test]
fn h1_rejects_bad_signals() {
    let opts = WelchOptions {
        segment_len: 64,
        overlap: 0.5,
    };
    let a: Vec<f64> = (0..256).map(|i| (i as f64 * 0.3).sin()).collect();
    let mut f = a.clone();
    let e = h1_estimate(&f[..200], &a, 1000.0, &opts, None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("differ in length"), "{e}");
    f[100] = f64::NAN;
    let e = h1_estimate(&f, &a, 1000.0, &opts, None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("non-finite sample #100"), "{e}");
    let e = h1_estimate(&a, &a, 0.0, &opts, None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("sample rate"), "{e}");
    let long = WelchOptions {
        segment_len: 1024,
        overlap: 0.5,
    };
    let e = h1_estimate(&a, &a, 1000.0, &long, None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("segment length"), "{e}");
    let zero = vec![0.0; 256];
    let e = h1_estimate(&a, &zero, 1000.0, &opts, None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("no excited frequency"), "{e}");
}
