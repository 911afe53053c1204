//! `modalflex compare`: the main job on the shipped defaults, measured data, fitting, and bad
//! input.

use modalflex::hand::HandParams;
use modalflex::hand::build::{Rig, Variant};
use modalflex::hand::compare::{FitRequest, Measured, fit_variant, read_measured, run_variant};
use std::path::{Path, PathBuf};
use std::process::Command;

fn bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_modalflex"))
}

fn run(args: &[&str]) -> (bool, String, String) {
    let o = Command::new(bin()).args(args).output().unwrap();
    (
        o.status.success(),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// Writes `freq_hz,mag,phase_deg` (+ a ±10 % band) at every `step`-th point of a response.
fn write_data(path: &Path, z: &modalflex::biodyn::FrequencyResponse, every: usize) {
    let (m, p) = (z.magnitude(), z.phase_deg());
    let mut s = String::from("freq_hz,mag,phase_deg,mag_min,mag_max,phase_min_deg,phase_max_deg\n");
    for i in (0..z.len()).step_by(every) {
        s += &format!(
            "{},{},{},{},{},{},{}\n",
            z.freqs_hz()[i],
            m[i],
            p[i],
            0.9 * m[i],
            1.1 * m[i],
            p[i] - 10.0,
            p[i] + 10.0
        );
    }
    std::fs::write(path, s).unwrap();
}

fn png_size(path: &Path) -> (u32, u32) {
    let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
    let r = dec.read_info().unwrap();
    (r.info().width, r.info().height)
}

#[test]
fn compare_on_the_defaults_writes_every_file_and_reuses_its_cache() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("compare-out");
    let (ok, stdout, stderr) = run(&["compare", "-o", out.to_str().unwrap()]);
    assert!(ok, "{stderr}");
    for f in [
        "impedance.csv",
        "impedance.svg",
        "impedance.png",
        "summary.json",
    ] {
        assert!(out.join(f).is_file(), "{f} missing; {stdout}");
    }
    // CSV contract.
    let csv = std::fs::read_to_string(out.join("impedance.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("freq_hz,rigid_mag,rigid_phase_deg,flexible_mag,flexible_phase_deg")
    );
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 491);
    assert_eq!((rows[0][0], rows[490][0]), (10.0, 500.0));
    // Summary contract and the physics it must show.
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    for v in ["rigid", "flexible"] {
        assert_eq!(s["bodies"][v], 8, "{s}");
        assert!(s["dofs"][v].as_u64().unwrap() > 0);
        let f = s["resonance_hz"][v].as_f64().unwrap();
        assert!((40.0..=60.0).contains(&f), "{v} resonance {f} Hz");
        for stage in ["meshing", "reduction", "build", "statics", "sweep"] {
            assert!(s["timing_s"][stage][v].as_f64().unwrap() >= 0.0);
        }
        assert!(s["statics"][v]["residual"].as_f64().unwrap() < 1e-9);
    }
    let modes = s["modes_kept"].as_object().unwrap();
    assert_eq!(modes.len(), 3);
    assert!(
        modes.values().all(|m| m.as_u64().unwrap() > 50),
        "{modes:?}"
    );
    let mass = s["finger_mass_kg"].as_f64().unwrap();
    assert!(mass > 0.02 && mass < 0.06, "finger mass {mass} kg");
    assert!(
        s["damping"]
            .as_str()
            .unwrap()
            .contains("constant modal damping ratio")
    );
    // Valid images.
    let svg = std::fs::read_to_string(out.join("impedance.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
    assert_eq!(png_size(&out.join("impedance.png")), (1000, 800));
    // Second run with measured data: the reductions come from the cache.
    let data = dir.path().join("measured.csv");
    let rows_z: Vec<modalflex::biodyn::c64> = rows
        .iter()
        .map(|r| {
            let (m, p) = (r[1], r[2].to_radians());
            modalflex::biodyn::c64::new(m * p.cos(), m * p.sin())
        })
        .collect();
    let z = modalflex::biodyn::FrequencyResponse::new(
        modalflex::biodyn::ResponseKind::Impedance,
        rows.iter().map(|r| r[0]).collect(),
        rows_z,
    )
    .unwrap();
    write_data(&data, &z, 5);
    let (ok, _, stderr) = run(&[
        "compare",
        "-o",
        out.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    assert_eq!(stderr.matches("from the cache").count(), 3, "{stderr}");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    // The data are the rigid model itself: error 0, R² 1; the flexible one differs.
    assert!(
        s["errors"]["rigid"]["error_eq23"].as_f64().unwrap() < 1e-9,
        "{s}"
    );
    assert!((s["errors"]["rigid"]["r_squared"].as_f64().unwrap() - 1.0).abs() < 1e-12);
    assert!(s["errors"]["flexible"]["error_eq23"].as_f64().unwrap() > 0.1);
    assert!(
        s["wobbling_masses"]
            .as_array()
            .unwrap()
            .iter()
            .all(|w| w["from_cache"] == true)
    );
}

#[test]
fn bad_input_is_named_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let defaults = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/models/hand/default.toml"
    ))
    .unwrap();
    let cases: Vec<(&str, String, &str)> = vec![
        (
            "missing",
            defaults.replace("youngs_modulus = 2.0e5", ""),
            "tissue.youngs_modulus",
        ),
        (
            "unknown",
            defaults.replace("[handle]\n", "[handle]\nradius = 0.02\n"),
            "handle.radius",
        ),
        (
            "bore",
            defaults.replacen("bone_diameter = 0.009 ", "bone_diameter = 0.03 ", 1),
            "bone_diameter",
        ),
        (
            "length",
            defaults.replacen("length = 0.04463", "length = 0.0", 1),
            "middle.proximal.length",
        ),
    ];
    for (name, text, needle) in cases {
        assert_ne!(text, defaults, "case {name} did not change the file");
        let f = dir.path().join(format!("{name}.toml"));
        std::fs::write(&f, text).unwrap();
        let out = dir.path().join(format!("out-{name}"));
        let (ok, _, stderr) = run(&[
            "compare",
            "--params",
            f.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
        ]);
        assert!(!ok && stderr.contains(needle), "{name}: {stderr}");
        assert!(!out.exists(), "{name}: output written");
    }
    // Data outside the analysed band.
    let data = dir.path().join("wide.csv");
    std::fs::write(&data, "freq_hz,mag,phase_deg\n5,10,0\n600,20,10\n").unwrap();
    let out = dir.path().join("out-data");
    let (ok, _, stderr) = run(&[
        "compare",
        "-o",
        out.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
    ]);
    assert!(
        !ok && stderr.contains("wide.csv") && stderr.contains("analysed band"),
        "{stderr}"
    );
    assert!(!out.exists());
    // A cutoff below the first mode of the wobbling masses.
    let f = dir.path().join("cutoff.toml");
    std::fs::write(&f, defaults.replace("cutoff = 1500.0", "cutoff = 20.0")).unwrap();
    let out = dir.path().join("out-cutoff");
    let (ok, _, stderr) = run(&[
        "compare",
        "--params",
        f.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(
        !ok && stderr.contains("reduction.cutoff") && stderr.contains("first fixed-interface mode"),
        "{stderr}"
    );
    assert!(!out.join("summary.json").exists() && !out.join("impedance.csv").exists());
    // --fit without data.
    let (ok, _, stderr) = run(&[
        "compare",
        "--fit",
        "-o",
        dir.path().join("o").to_str().unwrap(),
    ]);
    assert!(!ok && stderr.contains("--data"), "{stderr}");
}

/// A coarse, fast parameter set for the fitting tests (same physics, 8 mm elements).
fn coarse() -> HandParams {
    let mut p = HandParams::defaults();
    p.set("mesh.element_size", 0.008).unwrap();
    p.set("rig.f_step", 5.0).unwrap();
    p
}

fn synthetic(p: &HandParams, variant: Variant, cache: &Path, dir: &Path) -> Measured {
    let run = run_variant(p, Rig::Middle, variant, cache, &|_| {}).unwrap();
    let f = dir.join(format!("target-{}.csv", variant.name()));
    write_data(&f, &run.impedance, 1);
    read_measured(&f, 10.0, 500.0).unwrap()
}

#[test]
fn fitting_recovers_a_synthetic_target_rigid() {
    let base = coarse();
    let dir = tempfile::tempdir().unwrap();
    let cache = dir.path().join("cache");
    let mut truth = base.clone();
    truth.set("middle.mcp.k_flexion", 3.1).unwrap();
    truth.set("rig.coupling_k_x", 3600.0).unwrap();
    let data = synthetic(&truth, Variant::Rigid, &cache, dir.path());
    let keys = vec![
        "middle.mcp.k_flexion".to_string(),
        "rig.coupling_k_x".to_string(),
    ];
    let fit = fit_variant(
        &base,
        Rig::Middle,
        Variant::Rigid,
        &cache,
        &data,
        FitRequest {
            keys: Some(&keys),
            max_evals: 400,
        },
        &|_| {},
    )
    .unwrap();
    for (k, want) in [("middle.mcp.k_flexion", 3.1), ("rig.coupling_k_x", 3600.0)] {
        let got = fit.fitted.get(k).unwrap();
        assert!((got - want).abs() < 1e-3 * want, "{k}: {got} vs {want}");
    }
    assert!(
        fit.err < 1e-3 * fit.err_start,
        "{} -> {}",
        fit.err_start,
        fit.err
    );
}

#[test]
fn fitting_recovers_a_synthetic_target_flexible_by_rescaling_the_reductions() {
    let base = coarse();
    let dir = tempfile::tempdir().unwrap();
    let cache = dir.path().join("cache");
    let mut truth = base.clone();
    truth.set("tissue.youngs_modulus", 1.4e5).unwrap();
    truth.set("middle.mcp.k_flexion", 3.1).unwrap();
    // The target's bodies are reduced at the target modulus (an independent reduction).
    let data = synthetic(&truth, Variant::Flexible, &cache, dir.path());
    let keys = vec![
        "tissue.youngs_modulus".to_string(),
        "middle.mcp.k_flexion".to_string(),
    ];
    let fit = fit_variant(
        &base,
        Rig::Middle,
        Variant::Flexible,
        &cache,
        &data,
        FitRequest {
            keys: Some(&keys),
            max_evals: 300,
        },
        &|_| {},
    )
    .unwrap();
    for (k, want) in [
        ("tissue.youngs_modulus", 1.4e5),
        ("middle.mcp.k_flexion", 3.1),
    ] {
        let got = fit.fitted.get(k).unwrap();
        assert!((got - want).abs() < 2e-3 * want, "{k}: {got} vs {want}");
    }
    // The loop only rescaled the base reductions (E = 0.2 MPa, reduced once at the start of the
    // fit): the cached bodies still hold the base modulus, not the fitted one.
    for w in ["middle_proximal_wm", "middle_middle_wm", "middle_distal_wm"] {
        let h = modalflex::modal::mfb::read_header(&cache.join(format!("{w}.mfb"))).unwrap();
        assert_eq!(h.material.unwrap().youngs_modulus, 2.0e5, "{w}");
    }
}

#[test]
fn truncation_study_on_the_finger_writes_its_table() {
    let dir = tempfile::tempdir().unwrap();
    let defaults = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/models/hand/default.toml"
    ))
    .unwrap();
    let coarse = defaults
        .replace("element_size = 0.003 ", "element_size = 0.008 ")
        .replace("f_step = 1.0 ", "f_step = 5.0 ");
    let f = dir.path().join("coarse.toml");
    std::fs::write(&f, coarse).unwrap();
    let out = dir.path().join("out");
    let (ok, _, stderr) = run(&[
        "compare",
        "--params",
        f.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--cutoffs",
        "750,1500",
        "--residual-vectors",
        "0,1",
        "--target-error",
        "0.5",
    ]);
    assert!(ok, "{stderr}");
    let csv = std::fs::read_to_string(out.join("truncation.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some(
            "cutoff_hz,residual_vectors,modes_kept,reduction_s,sweep_s,max_rel_dev,rms_rel_dev,resonance_hz,reduced_dofs,max_rel_dev_same_order"
        )
    );
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    // Two cutoffs × orders 0 and 1, by cutoff then order.
    assert_eq!(rows.len(), 4);
    assert_eq!(
        rows.iter().map(|r| (r[0], r[1])).collect::<Vec<_>>(),
        [(750.0, 0.0), (750.0, 1.0), (1500.0, 0.0), (1500.0, 1.0)]
    );
    // Fewer modes at the lower cutoff; residual vectors add 12 coordinates per body (3 bodies);
    // the reference (1500 Hz, order 1) has zero deviation, and each order's 1500 Hz row none
    // from itself.
    assert!(rows[0][2] < rows[2][2], "{rows:?}");
    assert_eq!(rows[1][8], rows[0][8] + 36.0);
    assert_eq!(rows[3][5], 0.0);
    assert_eq!(rows[2][9], 0.0);
    assert!(rows[0][5] > 0.0 && rows[0][6] <= rows[0][5]);
    // Order 1 at 750 Hz deviates less from the reference than plain CB at 750 Hz.
    assert!(rows[1][5] < rows[0][5], "{rows:?}");
    for f in [
        "truncation.svg",
        "truncation.png",
        "truncation-impedance.svg",
        "truncation-impedance.png",
    ] {
        assert!(out.join(f).is_file(), "{f}");
    }
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s["truncation"].as_array().unwrap().len(), 4);
    // The recommended row: the cheapest non-reference row within the target (a brute-force
    // pick from the table: fewest reduced DOFs).
    let pick = rows[..3]
        .iter()
        .filter(|r| r[5] <= 0.5)
        .min_by(|a, b| a[8].total_cmp(&b[8]))
        .unwrap();
    assert_eq!(s["recommended"]["cutoff_hz"].as_f64(), Some(pick[0]));
    assert_eq!(s["recommended"]["residual_vectors"].as_f64(), Some(pick[1]));
    assert_eq!(s["recommended"]["reduced_dofs"].as_f64(), Some(pick[8]));
}
