//! The grip rig (the whole hand closed on the handle) and the thumb rig: the grip force as the
//! statics share it, the handle's and the hand's static balance, the impedance per direction
//! against the 3×3 matrix, and the command line's named errors.

use modalflex::hand::HandParams;
use modalflex::hand::build::{FileLayout, Rig, Variant};
use modalflex::hand::compare::ReducedSet;
use modalflex::hand::grip::{Direction, grip_tolerance, run_grip_at};
use std::path::{Path, PathBuf};

fn layout(dir: &Path) -> FileLayout {
    FileLayout {
        mesh_dir: dir.join("meshes"),
        cache_dir: dir.join("cache"),
    }
}

const FREQS: [f64; 4] = [12.0, 40.0, 150.0, 480.0];

/// The grip force is the sensor's reading of `rig.grip_force`, the finger half's contacts sum
/// to it along the palm normal (the half's static balance) and so do the palm half's; every
/// pad meant to press carries load; the handle's contacts and shear springs sum to the push and
/// the arm's coupling springs carry it.
#[test]
fn grip_contacts_share_the_grip_force_and_the_push_reaches_the_arm() {
    for push in [0.0, 5.0] {
        let mut p = HandParams::defaults();
        p.set("rig.push_force", push).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let t = std::time::Instant::now();
        let model = Rig::Grip
            .build(&p, Variant::Rigid, &layout(dir.path()))
            .unwrap();
        let run = run_grip_at(&p, &model, &ReducedSet::default(), Direction::X, &FREQS).unwrap();
        let elapsed = t.elapsed().as_secs_f64();
        let g = run.grip.as_ref().unwrap();
        let target = p.get("rig.grip_force").unwrap();
        let tol = grip_tolerance(Variant::Rigid);
        assert!((g.grip_force_n - target).abs() <= tol, "{}", g.grip_force_n);
        // The finger half is massless and slides on the sensor along the palm normal: its
        // contacts balance the sensor (to the statics residual).
        assert!(
            (g.finger_half_contacts_n - g.grip_force_n).abs() < 1e-8,
            "{} vs {}",
            g.finger_half_contacts_n,
            g.grip_force_n
        );
        assert!((g.palm_half_contacts_n - g.grip_force_n).abs() < 1e-8);
        assert!(run.statics_residual < tol);
        // The handle: contacts and shear springs push it with the push along +x, nothing else.
        let l = g.handle_load_n;
        assert!(
            (l[0] - push).abs() < 1e-8 && l[1].abs() < 1e-8 && l[2].abs() < 1e-8,
            "handle load {l:?}"
        );
        // The hand: the coupling springs (the arm) push it with the push.
        let c = g.coupling_force_n;
        assert!(
            (c[0] - push).abs() < 1e-6 && c[1].abs() < 1e-6 && c[2].abs() < 1e-6,
            "coupling {c:?}"
        );
        // Every intended pad presses; a middle phalanx bridges the handle with a gap.
        let grip = model.grip.as_ref().unwrap();
        assert_eq!(grip.contacts.len(), 15);
        for (gc, (name, pen, f)) in grip.contacts.iter().zip(&run.contact_forces) {
            assert_eq!(&gc.name, name);
            if gc.pressed {
                assert!(*f > 0.5 && *pen > 0.0, "{name}: {f} N, {pen} m");
            } else {
                assert!(*f == 0.0 && *pen < 0.0, "{name}: {f} N, {pen} m");
            }
        }
        // Palm and all five digits touch.
        for digit in ["palm", "thumb", "index", "middle", "ring", "little"] {
            assert!(
                run.contact_forces
                    .iter()
                    .any(|(n, _, f)| n.starts_with(digit) && *f > 0.0),
                "{digit}"
            );
        }
        assert!(elapsed < 5.0, "rigid grip rig took {elapsed:.2} s");
    }
}

/// `--direction all` reports the driving-point entries of the 3×3 impedance matrix, equal to
/// the single-direction runs; the matrix is that of a passive handle (Re Z_dd > 0).
#[test]
fn direction_all_holds_the_single_direction_impedances_on_its_diagonal() {
    let p = HandParams::defaults();
    let dir = tempfile::tempdir().unwrap();
    let model = Rig::Grip
        .build(&p, Variant::Rigid, &layout(dir.path()))
        .unwrap();
    let all = run_grip_at(&p, &model, &ReducedSet::default(), Direction::All, &FREQS).unwrap();
    let ga = all.grip.as_ref().unwrap();
    let m = ga.matrix.as_ref().expect("the 3x3 matrix");
    assert_eq!(m.len(), FREQS.len());
    assert_eq!(ga.impedances.len(), 3);
    for (d, dir_run) in [Direction::X, Direction::Y, Direction::Z]
        .into_iter()
        .enumerate()
    {
        let one = run_grip_at(&p, &model, &ReducedSet::default(), dir_run, &FREQS).unwrap();
        let g = one.grip.as_ref().unwrap();
        assert!(g.matrix.is_none());
        assert_eq!(g.impedances.len(), 1);
        let (axis, z) = &g.impedances[0];
        assert_eq!(*axis, d);
        for (k, v) in z.values().iter().enumerate() {
            let diag = m[k][d][d];
            assert!(
                (v - diag).norm() <= 1e-12 * diag.norm(),
                "{d} {k}: {v} vs {diag}"
            );
            assert!(
                diag.re > 0.0,
                "passive: Re Z_{d}{d} = {} at {} Hz",
                diag.re,
                FREQS[k]
            );
        }
        assert_eq!(one.impedance.values(), z.values());
    }
    assert!(
        Direction::parse("w")
            .unwrap_err()
            .to_string()
            .contains("--direction")
    );
    assert_eq!(Direction::parse("all").unwrap(), Direction::All);
}

/// The thumb rig at the defaults: the pull reaches ground through the coupling springs, both
/// pads (metacarpal and distal) press on the handle, the resonance lies inside the band.
#[test]
fn thumb_rig_carries_the_preload_on_both_pads() {
    use modalflex::hand::compare::run_variant;
    let p = HandParams::defaults();
    let dir = tempfile::tempdir().unwrap();
    let rig = Rig::Thumb
        .build(&p, Variant::Rigid, &layout(dir.path()))
        .unwrap();
    assert_eq!(rig.model.model.name, "thumb-rig-rigid");
    let run = run_variant(&p, Rig::Thumb, Variant::Rigid, dir.path(), &|_| {}).unwrap();
    assert_eq!(run.contact_forces.len(), 2);
    let names: Vec<&str> = run.contact_forces.iter().map(|c| c.0.as_str()).collect();
    assert_eq!(
        names,
        ["thumb_metacarpal_wm_handle", "thumb_distal_wm_handle"]
    );
    for (n, pen, f) in &run.contact_forces {
        assert!(*f > 0.0 && *pen > 0.0, "{n}: {f} N");
    }
    assert!(run.statics_residual < 1e-9);
    let (f0, f1) = (p.get("rig.f_min").unwrap(), p.get("rig.f_max").unwrap());
    assert!(
        run.resonance_hz > f0 && run.resonance_hz < f1,
        "{}",
        run.resonance_hz
    );
}

fn bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_modalflex"))
}

fn run(args: &[&str]) -> (bool, String, String) {
    let out = std::process::Command::new(bin())
        .args(args)
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Bad `--direction` values and flags the grip rig has not are named errors before any work;
/// `--list-rigs` lists the new rigs.
#[test]
fn grip_flags_are_checked_and_named() {
    let dir = tempfile::tempdir().unwrap();
    let o = dir.path().join("out");
    let o = o.to_str().unwrap();
    let (ok, _, err) = run(&["compare", "--rig", "grip", "--direction", "w", "-o", o]);
    assert!(!ok);
    assert!(
        err.contains("--direction: unknown direction `w`; the directions are x, y, z, all"),
        "{err}"
    );
    let (ok, _, err) = run(&["compare", "--direction", "x", "-o", o]);
    assert!(
        !ok && err.contains("--direction applies to --rig grip only"),
        "{err}"
    );
    let (ok, _, err) = run(&["compare", "--rig", "grip", "--cutoffs", "500,1000", "-o", o]);
    assert!(
        !ok && err.contains("--cutoffs is not available on the grip rig"),
        "{err}"
    );
    assert!(!Path::new(o).join("summary.json").exists());
    let (ok, out, _) = run(&["compare", "--list-rigs"]);
    assert!(ok);
    for r in ["index", "middle", "ring", "little", "thumb", "grip"] {
        assert!(out.lines().any(|l| l.starts_with(r)), "{r}: {out}");
    }
}

/// `--variants rigid` runs the rigid variant alone: the CSV keeps its five columns with the
/// flexible cells empty, the summary holds the rigid variant only, and the grip's
/// `--direction all` writes its three tables so; bad or repeated variants are named errors.
#[test]
fn variants_rigid_runs_alone_and_leaves_the_flexible_cells_empty() {
    let dir = tempfile::tempdir().unwrap();
    let o = dir.path().join("out");
    let o = o.to_str().unwrap();
    let (ok, _, err) = run(&["compare", "--variants", "rigid", "-o", o]);
    assert!(ok, "{err}");
    let csv = std::fs::read_to_string(Path::new(o).join("impedance.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next().unwrap(),
        "freq_hz,rigid_mag,rigid_phase_deg,flexible_mag,flexible_phase_deg"
    );
    let rows: Vec<&str> = lines.collect();
    assert!(rows.len() > 10);
    for row in &rows {
        let cells: Vec<&str> = row.split(',').collect();
        assert_eq!(cells.len(), 5, "{row}");
        assert!(cells[1].parse::<f64>().unwrap() > 0.0, "{row}");
        assert!(cells[3].is_empty() && cells[4].is_empty(), "{row}");
    }
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(Path::new(o).join("summary.json")).unwrap())
            .unwrap();
    assert!(s["resonance_hz"]["rigid"].as_f64().unwrap() > 10.0);
    assert!(
        s["resonance_hz"].get("flexible").is_none(),
        "{}",
        s["resonance_hz"]
    );

    let g = dir.path().join("grip");
    let g = g.to_str().unwrap();
    let (ok, _, err) = run(&[
        "compare",
        "--rig",
        "grip",
        "--direction",
        "all",
        "--variants",
        "rigid",
        "-o",
        g,
    ]);
    assert!(ok, "{err}");
    for d in ["x", "y", "z"] {
        let t = std::fs::read_to_string(Path::new(g).join(format!("impedance_{d}.csv"))).unwrap();
        let row = t.lines().nth(1).unwrap();
        assert!(row.ends_with(",,"), "{d}: {row}");
    }

    for (args, msg) in [
        (
            vec!["--variants", "rigid,soft"],
            "--variants: `soft` is not a variant",
        ),
        (
            vec!["--variants", "rigid,rigid"],
            "--variants: `rigid` given twice",
        ),
    ] {
        let mut a = vec!["compare", "-o", o];
        a.extend(args);
        let (ok, _, err) = run(&a);
        assert!(!ok && err.contains(msg), "{err}");
    }
}
