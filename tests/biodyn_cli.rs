//! The `modalflex fit` and `modalflex h1` commands end to end (the `phalanx` command is tested
//! in `biodyn_phalanx.rs`): printed results, written files, and bad input that fails with a
//! clear message and writes nothing.

use modalflex::biodyn::csvio::{
    CsvLayout, read_response_csv, read_signals_csv, write_response_csv, write_signals_csv,
};
use modalflex::biodyn::excitation::band_limited_random;
use modalflex::biodyn::{
    Bounds, FrequencyResponse, PhalanxModel, PhalanxParams, ResponseKind, WelchOptions, c64,
    error_eq23, h1_estimate,
};
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use std::path::Path;
use std::process::{Command, Output};

fn modalflex(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_modalflex"))
        .args(args)
        .output()
        .unwrap()
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Files in `dir`, sorted (to check that nothing, not even a temporary, was left behind).
fn listing(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

/// Writes synthetic 1-phalanx data (Table 2 set, 5–500 Hz, 2 % of RMS noise) and a start
/// file with every parameter 20 % off; returns (data path, start path, truth).
fn fit_inputs(dir: &Path) -> (std::path::PathBuf, std::path::PathBuf, PhalanxParams) {
    let truth =
        PhalanxParams::from_toml_file(Path::new("models/index-finger/1-phalanx.toml")).unwrap();
    let f: Vec<f64> = (5..=500).map(|x| x as f64).collect();
    let clean = PhalanxModel::new(&truth)
        .unwrap()
        .apparent_mass(&f)
        .unwrap();
    let rms = (clean.iter().map(|v| v.norm_sqr()).sum::<f64>() / f.len() as f64).sqrt();
    let mut rng = rand::rngs::StdRng::seed_from_u64(9);
    let noisy = clean
        .iter()
        .map(|v| {
            let (a, b): (f64, f64) = (rng.sample(StandardNormal), rng.sample(StandardNormal));
            v + 0.02 * rms / 2f64.sqrt() * c64::new(a, b)
        })
        .collect();
    let data = FrequencyResponse::new(ResponseKind::ApparentMass, f, noisy).unwrap();
    let dpath = dir.join("measured.csv");
    write_response_csv(&dpath, &data, CsvLayout::MagPhase, &[]).unwrap();
    let mut start = truth.clone();
    let bounds = Bounds::paper();
    for (i, (k, v)) in truth.values().iter().enumerate() {
        if let Some((lo, hi)) = bounds.map.get(k) {
            let fac = if i % 2 == 0 { 1.2 } else { 1.0 / 1.2 };
            start.set(k, (v * fac).clamp(*lo, *hi)).unwrap();
        }
    }
    let spath = dir.join("start.toml");
    std::fs::write(&spath, start.to_toml_string("perturbed start")).unwrap();
    (dpath, spath, truth)
}

#[test]
fn fit_cli_prints_results_and_writes_parameters_and_plot() {
    let dir = tempfile::tempdir().unwrap();
    let (data, start, _) = fit_inputs(dir.path());
    let out = dir.path().join("fitted.toml");
    let o = modalflex(&[
        "fit",
        s(&start),
        "--data",
        s(&data),
        "--band",
        "5:500",
        "--max-evals",
        "3000",
        "-o",
        s(&out),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    println!("{text}");
    for needle in [
        "err (eq. 23) =",
        "R^2 =",
        "iterations =",
        "param",
        "lo",
        "hi",
    ] {
        assert!(text.contains(needle), "missing `{needle}` in\n{text}");
    }
    // Every fitted parameter is printed with its bounds (the paper's eqs. 27–29).
    let line_of = |k: &str| {
        text.lines()
            .find(|l| l.split_whitespace().next() == Some(k))
            .unwrap_or_else(|| panic!("no line for {k}"))
            .to_string()
    };
    let kd = line_of("k_d");
    assert!(
        kd.contains("1.000000e0") && kd.contains("5.000000e4"),
        "{kd}"
    );
    assert!(line_of("l_d").contains("(fixed)"));
    // The fitted file reads back, reaches R² > 0.99, and its err is the printed one.
    let fitted = PhalanxParams::from_toml_file(&out).unwrap();
    let measured = read_response_csv(&data, ResponseKind::ApparentMass).unwrap();
    let am = PhalanxModel::new(&fitted)
        .unwrap()
        .apparent_mass(measured.freqs_hz())
        .unwrap();
    let err = error_eq23(measured.values(), &am);
    let printed: f64 = text
        .lines()
        .find_map(|l| l.strip_prefix("err (eq. 23) = "))
        .and_then(|r| r.split_whitespace().next())
        .unwrap()
        .parse()
        .unwrap();
    assert!((printed / err - 1.0).abs() < 1e-5, "{printed} vs {err}");
    let r2: f64 = text
        .lines()
        .find_map(|l| l.strip_prefix("R^2 = "))
        .unwrap()
        .trim()
        .parse()
        .unwrap();
    assert!(r2 > 0.99, "R2 {r2}");
    assert!(std::fs::read_to_string(&out).unwrap().contains("R^2 ="));
    // The SVG plot of data vs fit.
    let svg = std::fs::read_to_string(dir.path().join("fitted.svg")).unwrap();
    assert!(
        svg.starts_with("<svg") || svg.contains("<svg"),
        "not an SVG"
    );
    assert!(svg.contains("measured") && svg.contains("fitted model"));
    assert!(svg.contains("phase [deg]") && svg.contains("frequency [Hz]"));
    // The fitted file is a valid input of `modalflex phalanx`.
    let o = modalflex(&["phalanx", s(&out), "--freq", "10:20:5"]);
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn fit_cli_with_a_bounds_file_keeps_unbounded_parameters_fixed() {
    let dir = tempfile::tempdir().unwrap();
    let (data, start, _) = fit_inputs(dir.path());
    let bounds = dir.path().join("b.toml");
    std::fs::write(&bounds, "m_a1 = [0.005, 0.25]\nk_a1 = [0.1, 5.0e4]\n").unwrap();
    let out = dir.path().join("f.toml");
    let plot = dir.path().join("p.svg");
    let o = modalflex(&[
        "fit",
        s(&start),
        "--data",
        s(&data),
        "--bounds",
        s(&bounds),
        "--max-evals",
        "400",
        "--plot",
        s(&plot),
        "-o",
        s(&out),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(plot.exists());
    let (a, b) = (
        PhalanxParams::from_toml_file(&start).unwrap(),
        PhalanxParams::from_toml_file(&out).unwrap(),
    );
    for (k, v) in a.values() {
        if k != "m_a1" && k != "k_a1" {
            assert_eq!(b.values()[k], *v, "{k} changed");
        }
    }
    assert!(stdout(&o).contains("(fixed)"));
}

#[test]
fn fit_cli_bad_input_fails_clearly_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let (data, start, _) = fit_inputs(dir.path());
    let out = dir.path().join("out.toml");
    let before = listing(dir.path());
    let run = |extra: &[&str], data: &Path, start: &Path| {
        let mut args = vec!["fit", s(start), "--data", s(data), "-o", s(&out)];
        args.extend_from_slice(extra);
        modalflex(&args)
    };
    let check = |o: Output, needles: &[&str]| {
        assert!(!o.status.success());
        let e = stderr(&o);
        for n in needles {
            assert!(e.contains(n), "missing `{n}` in: {e}");
        }
        assert_eq!(listing(dir.path()), before, "something was written");
    };
    // Duplicate and non-monotonic frequencies, NaN in the data file.
    let text = std::fs::read_to_string(&data).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let bad = |name: &str, content: String| {
        let p = dir.path().join(name);
        std::fs::write(&p, content).unwrap();
        p
    };
    let mut dup = lines.clone();
    dup[4] = lines[3];
    let dup_p = bad("dup.csv", dup.join("\n"));
    let mut swap = lines.clone();
    swap.swap(3, 4);
    let swap_p = bad("swap.csv", swap.join("\n"));
    let mut nan = lines.clone();
    nan[4] = "7,NaN,0";
    let nan_p = bad("nan.csv", nan.join("\n"));
    let before_runs = listing(dir.path());
    let check2 = |o: Output, needles: &[&str]| {
        assert!(!o.status.success());
        let e = stderr(&o);
        for n in needles {
            assert!(e.contains(n), "missing `{n}` in: {e}");
        }
        assert_eq!(listing(dir.path()), before_runs, "something was written");
    };
    check2(
        run(&[], &dup_p, &start),
        &["dup.csv:5:1:", "duplicate frequency"],
    );
    check2(run(&[], &swap_p, &start), &["swap.csv:5:1:", "increase"]);
    check2(run(&[], &nan_p, &start), &["nan.csv:5:2:", "non-finite"]);
    for p in [&dup_p, &swap_p, &nan_p] {
        std::fs::remove_file(p).unwrap();
    }
    // Parameter files: unknown key, missing key, negative mass.
    let st = std::fs::read_to_string(&start).unwrap();
    let put = |content: String| {
        let p = dir.path().join("s.toml");
        std::fs::write(&p, content).unwrap();
        p
    };
    let p = put(format!("{st}kr_xy = 1.0\n"));
    let o = run(&[], &data, &p);
    std::fs::remove_file(&p).unwrap();
    check(o, &["s.toml:", "unknown parameter `kr_xy`"]);
    let p = put(st
        .lines()
        .filter(|l| !l.starts_with("c_dm "))
        .collect::<Vec<_>>()
        .join("\n"));
    let o = run(&[], &data, &p);
    std::fs::remove_file(&p).unwrap();
    check(o, &["missing parameter `c_dm`"]);
    let p = put(st.replacen("m_ds = ", "m_ds = -", 1));
    let o = run(&[], &data, &p);
    std::fs::remove_file(&p).unwrap();
    check(o, &["`m_ds`", "positive"]);
    // Bounds: unknown key, start outside, reversed.
    let b = dir.path().join("b.toml");
    std::fs::write(&b, "m_zz = [0.0, 1.0]\n").unwrap();
    let o = run(&["--bounds", s(&b)], &data, &start);
    std::fs::remove_file(&b).unwrap();
    check(o, &["b.toml:1:", "unknown parameter `m_zz`"]);
    std::fs::write(&b, "m_d = [0.02, 0.03]\n").unwrap();
    let o = run(&["--bounds", s(&b)], &data, &start);
    std::fs::remove_file(&b).unwrap();
    check(o, &["m_d", "outside its bounds"]);
    // A malformed band and a band without data.
    check(run(&["--band", "5-500"], &data, &start), &["--band"]);
    check(
        run(&["--band", "600:700"], &data, &start),
        &["no data points"],
    );
    // A missing data file.
    check(
        run(&[], &dir.path().join("nope.csv"), &start),
        &["nope.csv"],
    );
}

#[test]
fn h1_cli_estimates_apparent_mass_with_device_cancellation() {
    let dir = tempfile::tempdir().unwrap();
    let fs = 2048.0;
    let a = band_limited_random(&|_| 10.0, 5.0, 500.0, 16.0, fs, 4).unwrap();
    // A finger of 8 g plus a 31.5 g device plate, plus a small lagged term so that the H1
    // output is not trivially constant.
    let (m_f, m_dev) = (0.008, 0.0315);
    let force: Vec<f64> = (0..a.len())
        .map(|i| (m_f + m_dev) * a[i] + 1e-3 * a[(i + a.len() - 1) % a.len()])
        .collect();
    let t: Vec<f64> = (0..a.len()).map(|i| i as f64 / fs).collect();
    let sig = dir.path().join("signals.csv");
    write_signals_csv(&sig, &["time_s", "F_plate", "acc"], &[&t, &force, &a]).unwrap();
    // Device: an empty-plate measurement, pure mass, on a coarse grid covering the band.
    let dev = FrequencyResponse::new(
        ResponseKind::ApparentMass,
        vec![1.0, 600.0],
        vec![c64::new(m_dev, 0.0); 2],
    )
    .unwrap();
    let dev_p = dir.path().join("device.csv");
    write_response_csv(&dev_p, &dev, CsvLayout::ReIm, &[]).unwrap();
    let out = dir.path().join("am.csv");
    let o = modalflex(&[
        "h1",
        s(&sig),
        "--force",
        "F_plate",
        "--accel",
        "acc",
        "--device",
        s(&dev_p),
        "--segment",
        "2048",
        "--band",
        "5:500",
        "-o",
        s(&out),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("coherence"), "{}", stdout(&o));
    let got = read_response_csv(&out, ResponseKind::Impedance).unwrap();
    assert_eq!(got.kind(), ResponseKind::ApparentMass);
    assert_eq!(got.len(), 496);
    // Same as the library on the same signals, minus the device mass.
    let sg = read_signals_csv(&sig).unwrap();
    let lib = h1_estimate(
        sg.column("F_plate").unwrap(),
        sg.column("acc").unwrap(),
        fs,
        &WelchOptions {
            segment_len: 2048,
            overlap: 0.5,
        },
        Some((5.0, 500.0)),
    )
    .unwrap();
    let mut worst: f64 = 0.0;
    for (i, (g, l)) in got
        .values()
        .iter()
        .zip(lib.apparent_mass.values())
        .enumerate()
    {
        assert!((g - (l - m_dev)).norm() < 1e-15, "bin {i}: {g} vs {l}");
        // The finger part: 8 g plus the one-sample lag term 1e-3 e^{−jωΔt} (recovered up to
        // the window leakage of a delay, a small fraction of the 1 g term).
        let w = 2.0 * std::f64::consts::PI * got.freqs_hz()[i] / fs;
        let expect = c64::new(m_f, 0.0) + 1e-3 * c64::from_polar(1.0, -w);
        worst = worst.max((g - expect).norm());
    }
    println!("h1 CLI: max |AM - expected| = {worst:.3e} kg");
    assert!(worst < 2e-5, "{worst}");
    // Coherence column present and ≈ 1 (noise-free linear relation).
    let text = std::fs::read_to_string(&out).unwrap();
    assert!(text.lines().nth(1).unwrap().ends_with(",coherence"));
    let coh: Vec<f64> = text
        .lines()
        .skip(2)
        .map(|l| l.rsplit(',').next().unwrap().parse().unwrap())
        .collect();
    let cmin = coh.iter().cloned().fold(1.0, f64::min);
    println!("h1 CLI: min coherence {cmin}");
    assert!(cmin > 0.999, "coherence {cmin}");
}

#[test]
fn h1_cli_bad_input_fails_clearly_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("am.csv");
    let good = "time_s,force,accel\n0,1,2\n0.001,2,3\n0.002,3,1\n0.003,1,0\n";
    let cases: Vec<(&str, String, Vec<&str>, Vec<&str>)> = vec![
        (
            "nan",
            good.replace("0.002,3,1", "0.002,NaN,1"),
            vec!["force"],
            vec!["nan.csv:4:2:", "non-finite"],
        ),
        (
            "column",
            good.to_string(),
            vec!["Fz"],
            vec!["no column `Fz`", "time_s, force, accel"],
        ),
        (
            "nonuniform",
            good.replace("0.002,", "0.0025,"),
            vec![],
            vec!["not uniformly sampled"],
        ),
        (
            "notime",
            "force,accel\n1,2\n2,3\n".to_string(),
            vec![],
            vec!["--fs"],
        ),
        (
            "ragged",
            good.replace("0.002,3,1", "0.002,3"),
            vec![],
            vec!["ragged.csv:4:", "expected 3 fields"],
        ),
        (
            "badfs",
            good.to_string(),
            vec!["force", "--fs", "0"],
            vec!["--fs 0", "positive"],
        ),
        (
            "short",
            good.to_string(),
            vec!["force", "--segment", "4096"],
            vec!["segment length"],
        ),
    ];
    for (name, content, extra, needles) in cases {
        let p = dir.path().join(format!("{name}.csv"));
        std::fs::write(&p, content).unwrap();
        let before = listing(dir.path());
        let force = extra.first().copied().unwrap_or("force");
        let mut args = vec![
            "h1",
            s(&p),
            "--force",
            force,
            "--accel",
            "accel",
            "-o",
            s(&out),
        ];
        args.extend_from_slice(extra.get(1..).unwrap_or(&[]));
        let o = modalflex(&args);
        assert!(!o.status.success(), "{name} succeeded");
        let e = stderr(&o);
        for n in needles {
            assert!(e.contains(n), "{name}: missing `{n}` in: {e}");
        }
        assert_eq!(listing(dir.path()), before, "{name}: something was written");
    }
}

#[test]
fn fit_cli_sequential_from_previous_model() {
    let dir = tempfile::tempdir().unwrap();
    // A "previous" 1-phalanx result: the Table 2 set with k_dm changed.
    let mut prev =
        PhalanxParams::from_toml_file(Path::new("models/index-finger/1-phalanx.toml")).unwrap();
    prev.set("k_dm", 2000.0).unwrap();
    let prev_p = dir.path().join("fit1.toml");
    std::fs::write(&prev_p, prev.to_toml_string("stage 1")).unwrap();
    // Two-phalanx data (noise-free) from the Table 2 set.
    let t2 =
        PhalanxParams::from_toml_file(Path::new("models/index-finger/2-phalanx.toml")).unwrap();
    let f: Vec<f64> = (5..=500).map(|x| x as f64).collect();
    let am = PhalanxModel::new(&t2).unwrap().apparent_mass(&f).unwrap();
    let data = dir.path().join("two.csv");
    write_response_csv(
        &data,
        &FrequencyResponse::new(ResponseKind::ApparentMass, f.clone(), am).unwrap(),
        CsvLayout::ReIm,
        &[],
    )
    .unwrap();
    let out = dir.path().join("fit2.toml");
    // With no evaluations left for the simplex the result is the start: the 2-phalanx file
    // with the keys shared with the 1-phalanx result replaced.
    let o = modalflex(&[
        "fit",
        "models/index-finger/2-phalanx.toml",
        "--from",
        s(&prev_p),
        "--data",
        s(&data),
        "--max-evals",
        "1",
        "-o",
        s(&out),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    assert!(
        text.contains(
            "start values of c_d, c_dm, cr_dm, k_d, k_dm, kr_dm, l_d, l_ds, m_d, m_ds taken from"
        ),
        "{text}"
    );
    let got = PhalanxParams::from_toml_file(&out).unwrap();
    for (k, v) in got.values() {
        let expect = prev.values().get(k).unwrap_or(&t2.values()[k]);
        // Up to the round-off of the bound transformation x → z → x.
        assert!((v / expect - 1.0).abs() < 1e-12, "{k}: {v} vs {expect}");
    }
    // The previous model must be smaller.
    let o = modalflex(&[
        "fit",
        "models/index-finger/1-phalanx.toml",
        "--from",
        "models/index-finger/2-phalanx.toml",
        "--data",
        s(&data),
        "-o",
        s(&out),
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("must be smaller"), "{}", stderr(&o));
}

/// A tiny step overflowed the point count, and release builds exited 0 with
/// a header-only CSV; the grid is now refused with a named error.
#[test]
fn a_frequency_grid_with_too_many_points_is_refused() {
    let params = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/models/index-finger/1-phalanx.toml"
    );
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("am.csv");
    let o = modalflex(&[
        "phalanx",
        params,
        "--freq",
        "5:500:1e-300",
        "--csv",
        out.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "exit 0: {err}");
    assert!(err.contains("--freq") && err.contains("too many"), "{err}");
    assert!(!out.exists(), "no output may be written");
}
