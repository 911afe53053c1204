//! Bad input to `compare` and the hand's reductions, named before any long work: fit
//! parameters (unknown, non-fittable, repeated, reversed or invalid bounds, without effect on
//! a variant), study cutoffs (repeated, below the first mode, extreme numbers), and the
//! in-memory meshes of the reductions. Each case ran long or answered wrong before.

use std::path::Path;
use std::process::Command;
use std::time::Instant;

use modalflex::hand::HandParams;
use modalflex::hand::build::{FileLayout, Rig, Variant, build_rig};

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_modalflex")
}

fn run(args: &[&str]) -> (bool, String, String) {
    let o = Command::new(bin()).args(args).output().unwrap();
    (
        o.status.success(),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// The defaults on an 8 mm mesh (a few seconds cold) written to `dir`.
fn coarse_params(dir: &Path) -> std::path::PathBuf {
    let defaults = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/models/hand/default.toml"
    ))
    .unwrap();
    let coarse = defaults
        .replace("element_size = 0.003 ", "element_size = 0.008 ")
        .replace("f_step = 1.0 ", "f_step = 10.0 ");
    let f = dir.join("coarse.toml");
    std::fs::write(&f, coarse).unwrap();
    f
}

/// No reduction ran and nothing was reduced into the cache.
fn nothing_reduced(out: &Path, stderr: &str) {
    assert!(!stderr.contains("reduced ("), "a reduction ran: {stderr}");
    let cache = out.join("cache");
    let mfbs = std::fs::read_dir(&cache)
        .map(|d| {
            d.filter(|e| {
                e.as_ref()
                    .is_ok_and(|e| e.path().extension().is_some_and(|x| x == "mfb"))
            })
            .count()
        })
        .unwrap_or(0);
    assert_eq!(mfbs, 0, "bodies in {}", cache.display());
}

#[test]
fn fit_parameters_are_checked_before_any_reduction() {
    let dir = tempfile::tempdir().unwrap();
    let params = coarse_params(dir.path());
    let data = dir.path().join("d.csv");
    std::fs::write(
        &data,
        "freq_hz,mag,phase_deg\n20,10,-60\n50,5,0\n100,8,30\n300,15,50\n",
    )
    .unwrap();
    for (fit_params, needle) in [
        (
            "middle.mcp.k_flexon",
            "unknown hand parameter `middle.mcp.k_flexon`",
        ),
        ("middle.proximal.length", "cannot be fitted"),
        (
            "middle.mcp.k_flexion,middle.mcp.k_flexion",
            "`middle.mcp.k_flexion` given twice",
        ),
        ("middle.mcp.k_flexion=5:1", "must lie inside its bounds"),
        // A negative stiffness is no valid value of the parameter.
        ("middle.mcp.k_flexion=-1:10", "lower bound -1"),
        ("tissue.damping_ratio=0:1.5", "upper bound 1.5"),
        // Keys without effect: the tissue modulus on the rigid variant, another finger.
        ("tissue.youngs_modulus", "no effect on the rigid variant"),
        ("index.mcp.k_flexion", "no effect on the middle-finger rig"),
    ] {
        let out = dir.path().join("out");
        let t = Instant::now();
        let (ok, _, stderr) = run(&[
            "compare",
            "--params",
            params.to_str().unwrap(),
            "--data",
            data.to_str().unwrap(),
            "--fit",
            "--fit-params",
            fit_params,
            "-o",
            out.to_str().unwrap(),
        ]);
        assert!(!ok, "{fit_params}: accepted");
        assert!(stderr.contains(needle), "{fit_params}: {stderr}");
        nothing_reduced(&out, &stderr);
        // Before: both variants were built, reduced and swept first (about 24 s cold on the
        // defaults); now the check costs milliseconds of rigid-rig evaluations.
        assert!(
            t.elapsed().as_secs_f64() < 20.0,
            "{fit_params}: {:?}",
            t.elapsed()
        );
    }
}

#[test]
fn the_rigid_variant_accepts_only_keys_it_depends_on() {
    let p = HandParams::defaults();
    let keys = |k: &[&str]| k.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    use modalflex::hand::compare::{check_fit_params, default_fit_params};
    // The defaults are fittable on both variants.
    for v in [Variant::Rigid, Variant::Flexible] {
        assert_eq!(
            check_fit_params(&p, Rig::Middle, v, &default_fit_params(Rig::Middle))
                .unwrap()
                .len(),
            14
        );
    }
    // The tissue modulus and damping ratio only on the flexible one.
    for k in ["tissue.youngs_modulus", "tissue.damping_ratio"] {
        assert!(
            check_fit_params(&p, Rig::Middle, Variant::Rigid, &keys(&[k])).is_err(),
            "{k}"
        );
        assert!(
            check_fit_params(&p, Rig::Middle, Variant::Flexible, &keys(&[k])).is_ok(),
            "{k}"
        );
    }
    // The density of the tissue moves the rigid wobbling masses: accepted.
    assert!(check_fit_params(&p, Rig::Middle, Variant::Rigid, &keys(&["tissue.density"])).is_ok());
    // The thumb's and the ring finger's joints are not in the middle-finger rig.
    for k in ["thumb.ip.k_flexion", "ring.pip.c_flexion"] {
        let e = check_fit_params(&p, Rig::Middle, Variant::Rigid, &keys(&[k])).unwrap_err();
        assert!(e.to_string().contains("no effect"), "{k}: {e}");
    }
}

#[test]
fn study_cutoffs_are_counted_after_deduplication_and_checked_first() {
    let dir = tempfile::tempdir().unwrap();
    let params = coarse_params(dir.path());
    let out = dir.path().join("out");
    let p = params.to_str().unwrap();
    let o = out.to_str().unwrap();
    // One distinct cutoff is no study.
    let (ok, _, stderr) = run(&["compare", "--params", p, "-o", o, "--cutoffs", "600,600"]);
    assert!(
        !ok && stderr.contains("at least two different cutoffs"),
        "{stderr}"
    );
    // A cutoff below every wobbling mass's first mode (the band reaches 500 Hz) is named as
    // the study's, before the two variants run; extreme numbers print as written.
    for (cutoffs, shown) in [
        ("5,600", "--cutoffs = 5 Hz"),
        ("1e-300,600", "--cutoffs: 1e-300 Hz"),
    ] {
        let (ok, _, stderr) = run(&["compare", "--params", p, "-o", o, "--cutoffs", cutoffs]);
        assert!(!ok, "{cutoffs}: accepted");
        assert!(stderr.contains(shown), "{cutoffs}: {stderr}");
        assert!(!stderr.contains("variant: building"), "{cutoffs}: {stderr}");
        assert!(!out.join("impedance.csv").exists());
    }
    // Orders and targets without a study, bad orders, bad targets.
    for (args, needle) in [
        (vec!["--residual-vectors", "1"], "only used with --cutoffs"),
        (
            vec!["--cutoffs", "750,1500", "--residual-vectors", "3"],
            "order 3",
        ),
        (
            vec!["--cutoffs", "750,1500", "--residual-vectors", "0,0"],
            "given twice",
        ),
        (
            vec!["--cutoffs", "750,1500", "--target-error", "0"],
            "--target-error",
        ),
        (
            vec!["--cutoffs", "750,1500", "--target-error", "-1"],
            "--target-error",
        ),
    ] {
        let mut all = vec!["compare", "--params", p, "-o", o];
        all.extend(args.iter());
        let (ok, _, stderr) = run(&all);
        assert!(!ok && stderr.contains(needle), "{args:?}: {stderr}");
        assert!(!stderr.contains("variant: building"), "{args:?}: {stderr}");
    }
}

#[test]
fn the_hand_reduces_its_meshes_in_memory_and_keeps_the_file_keys() {
    // A rig on a coarse mesh: its generated meshes, their written files and keys.
    let dir = tempfile::tempdir().unwrap();
    let mut p = HandParams::defaults();
    p.set("mesh.element_size", 0.008).unwrap();
    p.set("reduction.cutoff", 800.0).unwrap();
    let files = FileLayout {
        mesh_dir: dir.path().join("meshes"),
        cache_dir: dir.path().join("cache"),
    };
    let model = build_rig(&p, Variant::Flexible, &files).unwrap();
    let meshes = model.generate_meshes().unwrap();
    assert_eq!(meshes.len(), 3);
    let eigen = modalflex::modal::EigenOptions::default();
    for (w, g) in model.wobbling_masses.iter().zip(&meshes) {
        // The in-memory key equals the key of the written file (a model file reducing from
        // it shares the cache).
        assert_eq!(
            w.spec.key_for(&g.mesh, &g.sha256).unwrap(),
            w.spec.key().unwrap()
        );
    }
    // Another run overwrites a mesh file with other geometry: this run's reduction still
    // reduces its own mesh (the file is never read back).
    let (w, g) = (&model.wobbling_masses[2], &meshes[2]);
    let mut other = p.clone();
    other.set("mesh.element_size", 0.006).unwrap();
    let other_model = build_rig(&other, Variant::Flexible, &files).unwrap();
    let other_meshes = other_model.generate_meshes().unwrap();
    assert_ne!(other_meshes[2].mesh.n_nodes(), g.mesh.n_nodes());
    let cache = dir.path().join("cache").join("x.mfb");
    std::fs::create_dir_all(cache.parent().unwrap()).unwrap();
    let (body, cached) = w
        .spec
        .reduce_cached_in_memory(&g.mesh, &g.sha256, &cache, &eigen)
        .unwrap();
    assert!(!cached);
    assert_eq!(body.nodes().len(), g.mesh.n_nodes());
    assert_eq!(body.provenance().mesh_sha256, g.sha256);
    // The cache answers for this mesh, not for the file now on disk.
    let (_, cached) = w
        .spec
        .reduce_cached_in_memory(&g.mesh, &g.sha256, &cache, &eigen)
        .unwrap();
    assert!(cached);
    assert_ne!(
        w.spec.key().unwrap(),
        w.spec.key_for(&g.mesh, &g.sha256).unwrap()
    );
}

/// `compare --rig`: the rigs are listed, an unknown one is refused before any work, and a
/// rig other than the middle finger's runs both variants with its own bodies and contacts.
#[test]
fn compare_runs_the_named_finger_rig() {
    let (ok, out, _) = run(&["compare", "--list-rigs"]);
    assert!(ok);
    let names: Vec<&str> = out
        .lines()
        .filter_map(|l| l.split_whitespace().next())
        .collect();
    assert_eq!(
        names,
        ["index", "middle", "ring", "little", "thumb", "grip"]
    );
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("out");
    let (ok, _, err) = run(&["compare", "--rig", "wrist", "-o", out_dir.to_str().unwrap()]);
    assert!(
        !ok && err.contains("--rig") && err.contains("wrist"),
        "{err}"
    );
    assert!(!out_dir.exists(), "nothing may be written for a bad rig");
    let params = coarse_params(dir.path());
    let (ok, _, err) = run(&[
        "compare",
        "--rig",
        "ring",
        "--params",
        params.to_str().unwrap(),
        "-o",
        out_dir.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("summary.json")).unwrap())
            .unwrap();
    assert_eq!(s["rig"], "ring");
    let bodies: Vec<&str> = s["wobbling_masses"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| w["body"].as_str().unwrap())
        .collect();
    assert!(bodies.iter().all(|b| b.starts_with("ring_")), "{bodies:?}");
    for v in ["rigid", "flexible"] {
        let contacts = s["statics"][v]["contacts"].as_array().unwrap();
        assert_eq!(contacts.len(), 2);
        for c in contacts {
            assert!(c["name"].as_str().unwrap().starts_with("ring_"));
            assert!(c["force_n"].as_f64().unwrap() > 0.0, "{v}: {c}");
        }
    }
    let csv = std::fs::read_to_string(out_dir.join("impedance.csv")).unwrap();
    assert_eq!(
        csv.lines().next().unwrap(),
        "freq_hz,rigid_mag,rigid_phase_deg,flexible_mag,flexible_phase_deg"
    );
}

/// `compare --percentiles`: every member runs both variants; the table and the summary hold
/// each member, the larger hand has the heavier finger; bad percentiles are refused first.
#[test]
fn compare_writes_the_population_band() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("out");
    let (ok, _, err) = run(&[
        "compare",
        "--percentiles",
        "5,101",
        "-o",
        out_dir.to_str().unwrap(),
    ]);
    assert!(!ok && err.contains("--percentiles"), "{err}");
    assert!(!out_dir.exists());
    let params = coarse_params(dir.path());
    let (ok, out, err) = run(&[
        "compare",
        "--percentiles",
        "5,95",
        "--params",
        params.to_str().unwrap(),
        "-o",
        out_dir.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    assert!(
        out.contains("member P5") && out.contains("member P95"),
        "{out}"
    );
    let csv = std::fs::read_to_string(out_dir.join("population.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next().unwrap(),
        "member,freq_hz,rigid_mag,rigid_phase_deg,flexible_mag,flexible_phase_deg"
    );
    let members: std::collections::BTreeSet<&str> =
        lines.map(|l| l.split(',').next().unwrap()).collect();
    assert_eq!(members.into_iter().collect::<Vec<_>>(), ["P5", "P95"]);
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("summary.json")).unwrap())
            .unwrap();
    let pop = s["population"].as_array().unwrap();
    assert_eq!(pop.len(), 2);
    let m = |i: usize| pop[i]["finger_mass_kg"].as_f64().unwrap();
    assert!(m(1) > m(0), "{pop:?}");
    for p in pop {
        for v in ["rigid", "flexible"] {
            let f = p["resonance_hz"][v].as_f64().unwrap();
            assert!(f > 10.0 && f < 500.0, "{p}");
        }
    }
    assert!(out_dir.join("population.png").exists());
}

/// A measured file with a bad number: the library's error names the file once (the reader's
/// `PATH:LINE:COL` is not prefixed by the path again).
#[test]
fn a_data_error_names_its_file_once() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("d.csv");
    std::fs::write(&f, "freq_hz,mag,phase_deg\n10,1,2\n20,x,3\n").unwrap();
    let e = modalflex::hand::compare::read_measured(&f, 10.0, 500.0)
        .unwrap_err()
        .to_string();
    assert_eq!(e.matches("d.csv").count(), 1, "{e}");
    assert!(e.contains("d.csv:3:2"), "{e}");
}
