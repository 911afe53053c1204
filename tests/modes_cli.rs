//! `modalflex modes` end to end: the JSON contract, the exported matrices and mode shapes,
//! and bad input — each a clear error that names its cause, with no output file written.

use modalflex::mesh::generate::{TubeSpec, tube};
use modalflex::mesh::{ElementOrder, gmsh};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn modalflex(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_modalflex"))
        .args(args)
        .output()
        .expect("run modalflex")
}

fn small_tube(dir: &Path, order: ElementOrder) -> PathBuf {
    let mesh = tube(&TubeSpec {
        outer_diameter: 0.018,
        inner_diameter: 0.008,
        length: 0.025,
        size: 0.005,
        order,
    })
    .unwrap();
    let path = dir.join(if order == ElementOrder::Tet10 {
        "tube10.msh"
    } else {
        "tube4.msh"
    });
    gmsh::write_msh41(&mesh, &path).unwrap();
    path
}

fn listing(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn modes_writes_the_json_contract_matrices_and_mode_shapes() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = small_tube(dir.path(), ElementOrder::Tet10);
    let json = dir.path().join("out.json");
    let mats = dir.path().join("mats");
    let vtu = dir.path().join("modes.vtu");
    let o = modalflex(&[
        "modes",
        mesh.to_str().unwrap(),
        "--youngs",
        "1e6",
        "--poisson",
        "0.45",
        "--density",
        "1050",
        "--fix",
        "bore",
        "--max-freq",
        "3000",
        "--json",
        json.to_str().unwrap(),
        "--export-matrices",
        mats.to_str().unwrap(),
        "--vtu",
        vtu.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(stderr.contains("LDLT"), "progress on stderr: {stderr}");
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    for key in [
        "nodes",
        "elements",
        "dofs",
        "frequencies_hz",
        "sturm_count",
        "timing_s",
    ] {
        assert!(doc.get(key).is_some(), "JSON key {key} missing: {doc}");
    }
    for key in ["read", "assemble", "eigen"] {
        assert!(doc["timing_s"][key].as_f64().unwrap() >= 0.0);
    }
    let f: Vec<f64> = doc["frequencies_hz"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    assert!(!f.is_empty());
    assert!(f.windows(2).all(|w| w[0] <= w[1]), "ascending: {f:?}");
    assert!(*f.last().unwrap() < 3000.0);
    assert_eq!(doc["sturm_count"].as_u64().unwrap() as usize, f.len());
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains(&format!(
            "found {} of {} modes below 3000 Hz",
            f.len(),
            f.len()
        )),
        "{stdout}"
    );
    // Effective masses: one per mode and direction, non-negative, summing to what the JSON
    // reports as captured, which cannot exceed the mass moving with the clamped bore.
    for c in ["x", "y", "z"] {
        let per_mode: Vec<f64> = doc["effective_mass_kg"][c]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        assert_eq!(per_mode.len(), f.len());
        assert_eq!(
            doc["participation_factors"][c].as_array().unwrap().len(),
            f.len()
        );
        assert!(per_mode.iter().all(|&m| m >= 0.0));
        let sum: f64 = per_mode.iter().sum();
        let captured = doc["effective_mass_captured_kg"][c].as_f64().unwrap();
        let moving = doc["moving_mass_kg"][c].as_f64().unwrap();
        let total = doc["mass_kg"].as_f64().unwrap();
        assert!(
            (sum - captured).abs() <= 1e-12 * moving,
            "{c}: {sum} vs {captured}"
        );
        assert!(
            captured > 0.0 && captured < moving && moving < total,
            "{c}: {captured} {moving} {total}"
        );
    }
    assert!(stdout.contains("effective mass of these modes"), "{stdout}");
    // Rotations about the mean of the bore nodes: on the tube's axis, at mid-length.
    let about: Vec<f64> = doc["rotation_point_m"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    assert!(
        about[0].abs() < 1e-12 && about[1].abs() < 1e-12,
        "{about:?}"
    );
    for c in ["x", "y", "z"] {
        let n = doc["effective_inertia_kg_m2"][c].as_array().unwrap().len();
        assert_eq!(n, f.len());
        let captured = doc["effective_inertia_captured_kg_m2"][c].as_f64().unwrap();
        let moving = doc["moving_inertia_kg_m2"][c].as_f64().unwrap();
        assert!(
            captured > 0.0 && captured < moving,
            "{c}: {captured} {moving}"
        );
    }
    assert!(
        stdout.contains("effective inertia (base rotation about"),
        "{stdout}"
    );
    // The exported matrices are the free-DOF pencil, with the size the JSON reports.
    let dofs = doc["dofs"].as_u64().unwrap() as usize;
    for name in ["K.mtx", "M.mtx"] {
        let text = std::fs::read_to_string(mats.join(name)).unwrap();
        let mut lines = text.lines().filter(|l| !l.starts_with('%'));
        let head: Vec<usize> = lines
            .next()
            .unwrap()
            .split_whitespace()
            .map(|t| t.parse().unwrap())
            .collect();
        assert_eq!(&head[..2], &[dofs, dofs]);
        assert_eq!(lines.count(), head[2]);
    }
    assert!(mats.join("dofs.csv").exists());
    let vtu_text = std::fs::read_to_string(&vtu).unwrap();
    assert!(vtu_text.contains("mode 1 ("), "mode shapes in the VTU");
}

#[test]
fn free_free_count_starts_with_six_rigid_modes() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = small_tube(dir.path(), ElementOrder::Tet10);
    let json = dir.path().join("ff.json");
    let o = modalflex(&[
        "modes",
        mesh.to_str().unwrap(),
        "--count",
        "10",
        "--json",
        json.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let f: Vec<f64> = doc["frequencies_hz"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    assert_eq!(f.len(), 10);
    assert!(f[..6].iter().all(|&x| x < 1e-3 * f[6]), "{f:?}");
    assert!(doc["sturm_count"].is_null());
}

/// Runs `modes` expecting failure: non-zero exit, stderr containing every needle, and no
/// new file in the directory (not even a temporary one).
fn assert_fails(dir: &Path, mesh: &Path, extra: &[&str], needles: &[&str]) {
    let before = listing(dir);
    let json = dir.join("never.json");
    let mut args = vec![
        "modes",
        mesh.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let o = modalflex(&args);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "should fail: {args:?}");
    assert_eq!(
        o.status.code(),
        Some(1),
        "clean error exit, not a panic: {stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    for n in needles {
        assert!(stderr.contains(n), "`{n}` missing in: {stderr}");
    }
    assert_eq!(listing(dir), before, "no output may be written");
}

#[test]
fn bad_material_and_options_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = small_tube(dir.path(), ElementOrder::Tet4);
    assert_fails(dir.path(), &mesh, &["--youngs", "0"], &["youngs"]);
    assert_fails(dir.path(), &mesh, &["--youngs", "-2e6"], &["youngs"]);
    assert_fails(dir.path(), &mesh, &["--density", "0"], &["density"]);
    assert_fails(dir.path(), &mesh, &["--density", "-1050"], &["density"]);
    assert_fails(dir.path(), &mesh, &["--poisson", "0.5"], &["poisson"]);
    assert_fails(dir.path(), &mesh, &["--poisson", "0.7"], &["poisson"]);
    assert_fails(dir.path(), &mesh, &["--max-freq", "-5"], &["--max-freq"]);
    assert_fails(dir.path(), &mesh, &["--count", "0"], &["--count"]);
    assert_fails(dir.path(), &mesh, &["--about", "0,0"], &["--about"]);
    assert_fails(dir.path(), &mesh, &["--about", "0,NaN,0"], &["--about"]);
    assert_fails(
        dir.path(),
        &mesh,
        &["--fix", "bore", "--fix", "handle"],
        &["handle", "bore", "outer"],
    );
}

#[test]
fn damaged_and_inverted_meshes_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let good = small_tube(dir.path(), ElementOrder::Tet4);
    let text = std::fs::read_to_string(&good).unwrap();

    let truncated = dir.path().join("truncated.msh");
    std::fs::write(&truncated, &text[..text.len() / 2]).unwrap();
    assert_fails(dir.path(), &truncated, &[], &["truncated.msh"]);

    // A node coordinate that is not a number: the message names the line.
    let lines: Vec<&str> = text.lines().collect();
    let nodes_at = lines.iter().position(|l| *l == "$Nodes").unwrap();
    // MSH 4.1: section header, entity block header, the block's node tags, then coordinates.
    let block: Vec<usize> = lines[nodes_at + 2]
        .split_whitespace()
        .map(|t| t.parse().unwrap())
        .collect();
    let bad_line = nodes_at + 3 + block[3];
    let mut damaged: Vec<String> = lines.iter().map(|s| s.to_string()).collect();
    damaged[bad_line] = "0.0 abc 0.0".to_string();
    let malformed = dir.path().join("malformed.msh");
    std::fs::write(&malformed, damaged.join("\n") + "\n").unwrap();
    assert_fails(
        dir.path(),
        &malformed,
        &[],
        &["malformed.msh", &format!("{}", bad_line + 1)],
    );

    // Swap two vertices of the first tetrahedron: negative volume.
    let elems_at = lines.iter().position(|l| *l == "$Elements").unwrap();
    let mut k = elems_at + 2;
    let mut inverted: Vec<String> = lines.iter().map(|s| s.to_string()).collect();
    loop {
        let head: Vec<&str> = lines[k].split_whitespace().collect();
        let (etype, count): (i32, usize) = (head[2].parse().unwrap(), head[3].parse().unwrap());
        if etype == 4 {
            let t: Vec<&str> = lines[k + 1].split_whitespace().collect();
            inverted[k + 1] = format!("{} {} {} {} {}", t[0], t[2], t[1], t[3], t[4]);
            break;
        }
        k += count + 1;
    }
    let inv = dir.path().join("inverted.msh");
    std::fs::write(&inv, inverted.join("\n") + "\n").unwrap();
    assert_fails(dir.path(), &inv, &[], &["inverted.msh", "element"]);

    let missing = dir.path().join("does-not-exist.msh");
    assert_fails(dir.path(), &missing, &[], &["does-not-exist.msh"]);
}

/// `--export-matrices DIR` was created only after the solve, so a bad path
/// failed after all the work; it is now checked before the mesh is even assembled.
#[test]
fn a_bad_export_directory_fails_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = small_tube(dir.path(), ElementOrder::Tet4);
    let blocker = dir.path().join("a-file");
    std::fs::write(&blocker, "x").unwrap();
    let o = modalflex(&[
        "modes",
        mesh.to_str().unwrap(),
        "--fix",
        "bore",
        "--export-matrices",
        blocker.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(err.contains("--export-matrices"), "{err}");
    assert!(
        !err.contains("assembled K and M"),
        "work was done first: {err}"
    );
}

/// `--max-freq 1e200` gave λ = inf and "singular at sigma = inf".
#[test]
fn an_overflowing_cutoff_is_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = small_tube(dir.path(), ElementOrder::Tet4);
    let o = modalflex(&["modes", mesh.to_str().unwrap(), "--max-freq", "1e200"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        err.contains("--max-freq") && err.contains("too large"),
        "{err}"
    );
    assert!(!err.contains("assembled K and M"), "{err}");
}

/// `--count N` could keep one of two exactly paired modes (which one
/// depended on the seed) without a word; the cut is now reported with the count that keeps
/// the whole cluster, in the report on stdout and in the JSON.
#[test]
fn count_that_cuts_a_degenerate_pair_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = small_tube(dir.path(), ElementOrder::Tet10);
    let json = dir.path().join("c.json");
    let freqs = |count: usize| -> (Vec<f64>, String, serde_json::Value) {
        let o = modalflex(&[
            "modes",
            mesh.to_str().unwrap(),
            "--fix",
            "bore",
            "--count",
            &count.to_string(),
            "--json",
            json.to_str().unwrap(),
            "--quiet",
        ]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "{err}");
        let out = String::from_utf8_lossy(&o.stdout).into_owned();
        let doc: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        let f = doc["frequencies_hz"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        (f, out, doc)
    };
    let (f, _, _) = freqs(12);
    // The generated tube is exactly C_n-symmetric: its bending modes come in exact pairs.
    let i = (0..f.len() - 1)
        .find(|&i| (f[i + 1] - f[i]).abs() < 1e-7 * f[i])
        .expect("an exact pair among the lowest modes");
    let (g, out, doc) = freqs(i + 1);
    assert_eq!(g.len(), i + 1, "{g:?}");
    assert!(
        out.contains("cuts a cluster") && out.contains(&format!("--count {}", i + 2)),
        "{out}"
    );
    assert_eq!(doc["cluster_beyond_count"], 1);
    let (g, out, doc) = freqs(i + 2);
    assert!(!out.contains("cuts a cluster"), "{out}");
    assert_eq!(doc["cluster_beyond_count"], 0);
    assert!((g[i + 1] - g[i]).abs() < 1e-7 * g[i]);
}
