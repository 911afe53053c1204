//! Fitting tests: synthetic data from known parameters + 2 % noise, perturbed start, bounded
//! Nelder–Mead (every evaluated point checked against the bounds), the sequential
//! 1 → 2 → 3 phalanx procedure, a non-phalanx model through the generic trait, and errors.

use modalflex::biodyn::fit::{
    Bound, FitOptions, NelderMeadOptions, ResponseModel, SequentialStage, fit_phalanx,
    fit_response, fit_sequential,
};
use modalflex::biodyn::{
    Bounds, FrequencyResponse, PhalanxFit, PhalanxModel, PhalanxParams, ResponseKind, c64,
    error_eq23,
};
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use std::cell::RefCell;
use std::path::Path;

fn load(name: &str) -> PhalanxParams {
    PhalanxParams::from_toml_file(Path::new(&format!("models/index-finger/{name}.toml"))).unwrap()
}

/// The paper's grid: 5–500 Hz in 1 Hz steps.
fn grid() -> Vec<f64> {
    (5..=500).map(|f| f as f64).collect()
}

/// How the 2 % noise scales.
#[derive(Clone, Copy, Debug)]
enum Noise {
    /// Complex Gaussian noise of RMS 2 % of the RMS |AM| over the band (a sensor noise floor).
    OfRms,
    /// Complex Gaussian noise of RMS 2 % of |AM| at each frequency.
    Relative,
}

/// Synthetic measurement of `p` with 2 % noise, and the noise floor: the error of eq. 23 of
/// the noisy data against the noise-free model at the true parameters.
fn noisy_data(p: &PhalanxParams, noise: Noise, seed: u64) -> (FrequencyResponse, f64) {
    let f = grid();
    let clean = PhalanxModel::new(p).unwrap().apparent_mass(&f).unwrap();
    let rms = (clean.iter().map(|v| v.norm_sqr()).sum::<f64>() / f.len() as f64).sqrt();
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let noisy: Vec<c64> = clean
        .iter()
        .map(|v| {
            let (a, b): (f64, f64) = (rng.sample(StandardNormal), rng.sample(StandardNormal));
            let scale = match noise {
                Noise::OfRms => rms,
                Noise::Relative => v.norm(),
            };
            v + scale * 0.02 / 2f64.sqrt() * c64::new(a, b)
        })
        .collect();
    let floor = error_eq23(&noisy, &clean);
    (
        FrequencyResponse::new(ResponseKind::ApparentMass, f, noisy).unwrap(),
        floor,
    )
}

/// Multiplies every bounded parameter by a random factor in [1/1.25, 1.25], clamped inside.
fn perturb(p: &PhalanxParams, b: &Bounds, seed: u64) -> PhalanxParams {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let mut q = p.clone();
    for (k, v) in p.values() {
        if let Some((lo, hi)) = b.map.get(k) {
            let s: f64 = rng.random_range(-1.0..1.0);
            let x = (v * 1.25f64.powf(s)).clamp(*lo, *hi);
            q.set(k, x).unwrap();
        }
    }
    q
}

fn inside(p: &PhalanxParams, b: &Bounds) {
    for (k, v) in p.values() {
        if let Some((lo, hi)) = b.map.get(k) {
            assert!(v >= lo && v <= hi, "{k} = {v} outside [{lo}, {hi}]");
        }
    }
}

/// A phalanx model that records every parameter vector the optimiser asks for.
struct Recording {
    inner: PhalanxFit,
    seen: RefCell<Vec<Vec<f64>>>,
}

impl ResponseModel for Recording {
    fn parameter_names(&self) -> Vec<String> {
        self.inner.parameter_names()
    }
    fn response(&self, params: &[f64], freqs_hz: &[f64]) -> modalflex::biodyn::Result<Vec<c64>> {
        self.seen.borrow_mut().push(params.to_vec());
        self.inner.response(params, freqs_hz)
    }
}

fn opts(max_evals: usize) -> FitOptions {
    FitOptions {
        nm: NelderMeadOptions {
            max_evals,
            ..Default::default()
        },
        band_hz: Some((5.0, 500.0)),
    }
}

#[test]
fn one_phalanx_fit_reaches_noise_floor_and_never_leaves_the_bounds() {
    let truth = load("1-phalanx");
    let bounds = Bounds::paper();
    let start = perturb(&truth, &bounds, 5);
    let free = truth.model().parameter_names()[..13].to_vec();
    let b: Vec<Bound> = free
        .iter()
        .map(|k| Bound::new(bounds.map[k].0, bounds.map[k].1).unwrap())
        .collect();
    for noise in [Noise::OfRms, Noise::Relative] {
        let (data, floor) = noisy_data(&truth, noise, 11);
        let model = Recording {
            inner: PhalanxFit::new(start.clone(), free.clone()).unwrap(),
            seen: RefCell::new(Vec::new()),
        };
        let x0 = model.inner.start();
        let res = fit_response(&model, &data, &x0, &b, &opts(4000)).unwrap();
        println!(
            "1-phalanx, noise {noise:?}: start err {:.4e} kg, fitted err {:.4e} kg, floor {:.4e} kg \
             (err/floor {:.4}), R2 {:.5}, iterations {}, evaluations {}, restarts {}",
            res.err_start,
            res.err,
            floor,
            res.err / floor,
            res.r2,
            res.iterations,
            res.evaluations,
            res.restarts
        );
        assert!(
            res.err_start > 3.0 * floor,
            "the start must be a real perturbation"
        );
        assert!(res.r2 > 0.99, "R2 = {}", res.r2);
        // Reaches the noise floor (err at the true parameters) within 10 %.
        assert!(res.err <= 1.1 * floor, "err {} vs floor {}", res.err, floor);
        match noise {
            // 992 real data, 13 parameters: fitting the noise can lower err² by only about
            // 13/992, so err must stay within 10 % of the floor from below as well.
            Noise::OfRms => assert!(res.err >= 0.9 * floor, "err {} floor {floor}", res.err),
            // Relative noise: the residual is dominated by the largest |AM| values at the
            // lowest frequencies; the effective number of data, (Σ|AM|²)²/Σ|AM|⁴, is only
            // about 10, below the 13 parameters, so the fit absorbs part of the noise (err
            // ≈ 0.86 floor). Far below would mean a wrong error function.
            Noise::Relative => assert!(res.err >= 0.7 * floor, "err {} floor {floor}", res.err),
        }
        // Every point the optimiser evaluated lies inside the bounds, not just the result.
        let seen = model.seen.borrow();
        assert!(seen.len() >= res.evaluations);
        for x in seen.iter() {
            for ((v, bd), k) in x.iter().zip(&b).zip(&free) {
                assert!(*v >= bd.lo && *v <= bd.hi, "{k} = {v} evaluated outside");
            }
        }
        let fitted = model.inner.with_values(&res.params).unwrap();
        inside(&fitted, &bounds);
    }
}

#[test]
fn bounds_hold_when_the_optimum_lies_outside() {
    // Data made with m_a1 = 0.056 kg, but the bounds force m_a1 <= 0.03 kg: the fit must press
    // against the bound without crossing it.
    let truth = load("1-phalanx");
    let mut bounds = Bounds::paper();
    bounds.map.insert("m_a1".into(), (0.005, 0.03));
    let (data, _) = noisy_data(&truth, Noise::OfRms, 3);
    let mut start = truth.clone();
    start.set("m_a1", 0.02).unwrap();
    let (fitted, _) = fit_phalanx(&start, &data, &bounds, &opts(3000)).unwrap();
    inside(&fitted, &bounds);
    assert!(
        fitted.values()["m_a1"] > 0.025,
        "m_a1 = {}",
        fitted.values()["m_a1"]
    );
}

#[test]
fn sequential_one_two_three_phalanx() {
    // Synthetic one-, two- and three-phalanx measurements from the Table 2 sets; each stage
    // starts from a perturbed set whose keys shared with the previous model (m_d, k_dm, …)
    // are replaced by that model's fitted values, as in section 4 of the paper.
    let bounds = Bounds::paper();
    let names = ["1-phalanx", "2-phalanx", "3-phalanx"];
    let mut stages = Vec::new();
    let mut floors = Vec::new();
    for (i, n) in names.iter().enumerate() {
        let t = load(n);
        let (d, floor) = noisy_data(&t, Noise::OfRms, 30 + i as u64);
        stages.push(SequentialStage {
            start: perturb(&t, &bounds, i as u64),
            data: d,
        });
        floors.push(floor);
    }
    let out = fit_sequential(&stages, &bounds, &opts(4000)).unwrap();
    assert_eq!(out.len(), 3);
    for (i, (p, r)) in out.iter().enumerate() {
        println!(
            "stage {}: {} free parameters, start err/floor {:.2}, err/floor {:.4}, R2 {:.5}, \
             iterations {}",
            i + 1,
            r.params.len(),
            r.err_start / floors[i],
            r.err / floors[i],
            r.r2,
            r.iterations
        );
        assert_eq!(p.model().number(), i + 1);
        assert!(r.r2 > 0.99, "stage {}: R2 {}", i + 1, r.r2);
        assert!(
            r.err <= 1.1 * floors[i] && r.err >= 0.9 * floors[i],
            "stage {}: err {} floor {}",
            i + 1,
            r.err,
            floors[i]
        );
        inside(p, &bounds);
    }
    assert_eq!(out[0].1.params.len(), 13);
    assert_eq!(out[1].1.params.len(), 21);
    assert_eq!(out[2].1.params.len(), 29);
    // The start of stage 2 carried the stage-1 results: its start error is that of the
    // perturbed 2-phalanx set with the shared keys overwritten.
    let mut s2 = stages[1].start.clone();
    for (k, v) in out[0].0.values() {
        if s2.values().contains_key(k) {
            s2.set(k, *v).unwrap();
        }
    }
    let am = PhalanxModel::new(&s2)
        .unwrap()
        .apparent_mass(&grid())
        .unwrap();
    let e = error_eq23(stages[1].data.values(), &am);
    assert!(
        (e - out[1].1.err_start).abs() <= 1e-12 * e,
        "{e} vs {}",
        out[1].1.err_start
    );
    // Stages must grow.
    let e = fit_sequential(&[stages[1].clone(), stages[0].clone()], &bounds, &opts(10))
        .unwrap_err()
        .to_string();
    assert!(e.contains("must grow"), "{e}");
}

/// A model that is not a phalanx chain: a single mass m on a spring k and damper c on the
/// plate, plus a rigid mass m0 moving with the plate. AM = m0 + m (k + jωc)/(k + jωc − ω²m).
struct Sdof;

impl ResponseModel for Sdof {
    fn parameter_names(&self) -> Vec<String> {
        ["m0", "m", "k", "c"].map(String::from).to_vec()
    }
    fn response(&self, p: &[f64], freqs_hz: &[f64]) -> modalflex::biodyn::Result<Vec<c64>> {
        Ok(freqs_hz
            .iter()
            .map(|f| {
                let w = 2.0 * std::f64::consts::PI * f;
                let kc = c64::new(p[2], w * p[3]);
                p[0] + p[1] * kc / (kc - w * w * p[1])
            })
            .collect())
    }
}

#[test]
fn generic_model_fit_recovers_parameters_without_noise() {
    let truth = [0.004, 0.03, 2.0e4, 3.0];
    let f = grid();
    let data = FrequencyResponse::new(
        ResponseKind::ApparentMass,
        f.clone(),
        Sdof.response(&truth, &f).unwrap(),
    )
    .unwrap();
    let b = [
        Bound::new(1e-4, 0.1).unwrap(),
        Bound::new(1e-3, 0.2).unwrap(),
        Bound::new(10.0, 1e5).unwrap(),
        Bound::new(0.01, 100.0).unwrap(),
    ];
    let res = fit_response(&Sdof, &data, &[0.01, 0.05, 5e3, 10.0], &b, &opts(20_000)).unwrap();
    println!(
        "SDOF: err {:.3e} R2 {} iterations {}",
        res.err, res.r2, res.iterations
    );
    for (x, t) in res.params.iter().zip(&truth) {
        assert!((x / t - 1.0).abs() < 1e-5, "{x} vs {t}");
    }
    assert!(res.r2 > 1.0 - 1e-9);
    assert_eq!(res.names, ["m0", "m", "k", "c"]);
    assert_eq!(res.freqs_hz, f);
    // Bad calls: start outside its bounds, wrong lengths, empty band.
    let e = fit_response(&Sdof, &data, &[0.5, 0.05, 5e3, 10.0], &b, &opts(10))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("`m0`") && e.contains("outside its bounds"),
        "{e}"
    );
    let e = fit_response(&Sdof, &data, &[0.01, 0.05], &b, &opts(10))
        .unwrap_err()
        .to_string();
    assert!(e.contains("4 parameters but 2 start values"), "{e}");
    let mut o = opts(10);
    o.band_hz = Some((600.0, 700.0));
    let e = fit_response(&Sdof, &data, &[0.01, 0.05, 5e3, 10.0], &b, &o)
        .unwrap_err()
        .to_string();
    assert!(e.contains("no data points inside the fitting band"), "{e}");
    assert!(Bound::new(1.0, 1.0).is_err());
    assert!(Bound::new(f64::NAN, 1.0).is_err());
}
