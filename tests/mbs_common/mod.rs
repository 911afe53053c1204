//! Shared helpers of the multibody time-vs-frequency tests: steady-state amplitudes and the
//! H1 comparison of a swept-sine transient with the linearised frequency response.
#![allow(dead_code)]

use std::f64::consts::PI;

use faer::c64;
use modalflex::mbs::frf::{FrfOptions, Probe, frf};
use modalflex::mbs::integrate::Transient;
use modalflex::mbs::linearise::LinearModel;
use modalflex::mbs::{FrfQuantity, System};

/// Complex amplitude X of y ≈ Re{X e^{iωt}} + mean over the last `periods` whole periods of
/// frequency f (least squares on sin, cos and a constant).
pub fn amplitude(t: &[f64], y: &[f64], f: f64, periods: f64) -> c64 {
    let t0 = t[t.len() - 1] - periods / f;
    let mut a = nalgebra::Matrix3::<f64>::zeros();
    let mut b = nalgebra::Vector3::<f64>::zeros();
    for (ti, yi) in t.iter().zip(y) {
        if *ti < t0 {
            continue;
        }
        let (s, c) = (2.0 * PI * f * ti).sin_cos();
        let r = nalgebra::Vector3::new(s, c, 1.0);
        a += r * r.transpose();
        b += r * *yi;
    }
    let x = a.lu().solve(&b).unwrap();
    // y = A sin + B cos = Re{(B − iA) e^{iωt}}.
    c64::new(x[1], -x[0])
}

/// Largest relative difference, over the Welch bins in `band_hz`, between the H1 apparent mass
/// of the transient's columns `f` (force) and `a` (acceleration) and the linearised apparent
/// mass at `probe`; also returns the number of bins. Welch: Hann segments of `segment`
/// samples with 75 % overlap (Σ w² is then constant in time: every instant of a sweep weighs
/// the same).
pub fn h1_worst(
    sys: &System,
    lin: &LinearModel,
    probe: &Probe,
    tr: &Transient,
    fs_hz: f64,
    segment: usize,
    band_hz: (f64, f64),
) -> (f64, usize) {
    let est = modalflex::biodyn::h1_estimate(
        tr.column("f").unwrap(),
        tr.column("a").unwrap(),
        fs_hz,
        &modalflex::biodyn::WelchOptions {
            segment_len: segment,
            overlap: 0.75,
        },
        Some(band_hz),
    )
    .unwrap();
    let am = est.apparent_mass;
    let r = frf(
        sys,
        lin,
        &FrfOptions {
            input: probe.clone(),
            output: probe.clone(),
            freqs_hz: am.freqs_hz().to_vec(),
        },
    )
    .unwrap();
    let amref = r.quantity(FrfQuantity::ApparentMass);
    let worst = am
        .values()
        .iter()
        .zip(&amref)
        .map(|(a, b)| (a - b).norm() / b.norm())
        .fold(0.0, f64::max);
    (worst, am.len())
}
