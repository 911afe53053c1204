//! The shipped example models run through `modalflex run`'s library path, each checked against
//! an independent reference: two-dof (closed form, 1e-10), pendulum (elliptic-integral period,
//! 0.1 %), finger-rigid (a planar Lagrange model in joint angles written here, 1e-8); and the
//! named errors of bad model files.
#![allow(clippy::needless_range_loop)] // index loops over paired reference arrays read clearer

use std::f64::consts::PI;
use std::path::{Path, PathBuf};

use faer::c64 as C;
use nalgebra::{DMatrix, DVector};

fn examples() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("models/examples")
}

fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let names: Vec<String> = lines
        .next()
        .unwrap()
        .split(',')
        .map(|s| s.to_string())
        .collect();
    let mut cols = vec![Vec::new(); names.len()];
    for l in lines {
        for (c, v) in cols.iter_mut().zip(l.split(',')) {
            c.push(v.parse::<f64>().unwrap());
        }
    }
    (names, cols)
}

/// Reduction caches live in cargo's persistent test folder (a clean clone reduces once).
fn cache_dir() -> PathBuf {
    Path::new(env!("CARGO_TARGET_TMPDIR")).join("mbs-model-cache")
}

fn run(name: &str) -> (tempfile::TempDir, serde_json::Value) {
    let dir = tempfile::tempdir().unwrap();
    let mut src = modalflex::mbs::model::FileFlexSource {
        cache_dir: Some(cache_dir()),
        ..Default::default()
    };
    let s = modalflex::mbs::run::run_file_with(
        &examples().join(format!("{name}.toml")),
        dir.path(),
        &mut src,
    )
    .unwrap();
    let again: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("summary.json")).unwrap())
            .unwrap();
    // The file holds the same summary (floats compared loosely: JSON parsing may differ in
    // the last bit).
    for k in [
        "model",
        "bodies",
        "dofs",
        "analysis",
        "coordinates",
        "constraints",
    ] {
        assert_eq!(s[k], again[k], "{k}");
    }
    (dir, s)
}

#[test]
fn two_dof_model_impedance_equals_closed_form() {
    let (dir, s) = run("two-dof");
    assert_eq!(s["dofs"], 2);
    assert_eq!(s["frf"]["quantity"], "impedance");
    let (names, cols) = read_csv(&dir.path().join("frf.csv"));
    assert_eq!(names, ["freq_hz", "re", "im"]);
    assert_eq!(cols[0].len(), 199);
    assert!(
        std::fs::read_to_string(dir.path().join("frf.svg"))
            .unwrap()
            .starts_with("<svg")
    );
    let (m1, m2, k1, c1, k2, c2) = (1.0, 0.5, 1.0e4, 2.0, 5.0e3, 1.0);
    for i in 0..cols[0].len() {
        let w = 2.0 * PI * cols[0][i];
        let d11 = C::new(k1 + k2 - w * w * m1, w * (c1 + c2));
        let d22 = C::new(k2 - w * w * m2, w * c2);
        let d12 = C::new(-k2, -w * c2);
        let h = d22 / (d11 * d22 - d12 * d12);
        let z = C::new(1.0, 0.0) / (C::new(0.0, w) * h);
        let got = C::new(cols[1][i], cols[2][i]);
        assert!(
            (got - z).norm() <= 1e-10 * z.norm(),
            "{} Hz: {got} vs {z}",
            cols[0][i]
        );
    }
    let f: Vec<f64> = serde_json::from_value(s["modes"]["frequencies_hz"].clone()).unwrap();
    assert!(
        (f[0] - 5000f64.sqrt() / (2.0 * PI)).abs() < 1e-9
            && (f[1] - 20000f64.sqrt() / (2.0 * PI)).abs() < 1e-9
    );
}

fn ellk(k: f64) -> f64 {
    let (mut a, mut b) = (1.0f64, (1.0 - k * k).sqrt());
    for _ in 0..40 {
        let (a1, b1) = (0.5 * (a + b), (a * b).sqrt());
        a = a1;
        b = b1;
    }
    PI / (2.0 * a)
}

#[test]
fn pendulum_model_period_within_0_1_percent() {
    let (dir, s) = run("pendulum");
    let (names, cols) = read_csv(&dir.path().join("transient.csv"));
    assert_eq!(names, ["t_s", "angle"]);
    let (t, a) = (&cols[0], &cols[1]);
    assert!((t[t.len() - 1] - 10.0).abs() < 1e-9);
    assert!((a[0] - 5f64.to_radians()).abs() < 1e-12);
    let mut c = Vec::new();
    for i in 1..a.len() {
        if a[i - 1] > 0.0 && a[i] <= 0.0 {
            c.push(t[i - 1] + (t[i] - t[i - 1]) * a[i - 1] / (a[i - 1] - a[i]));
        }
    }
    let period = (c[c.len() - 1] - c[0]) / (c.len() - 1) as f64;
    let (l, g) = (0.5f64, 9.81f64);
    let exact =
        2.0 * PI * (2.0 * l / (3.0 * g)).sqrt() * 2.0 / PI * ellk((5f64.to_radians() / 2.0).sin());
    assert!(
        ((period - exact) / exact).abs() < 1e-3,
        "{period} vs {exact}"
    );
    assert!(s["transient"]["max_constraint_violation"].as_f64().unwrap() < 1e-10);
}

/// Independent planar model of finger-rigid: coordinates [φ1, φ2, φ3 (joint angles),
/// u_k, v_k, ψ_k (wobbling mass k relative to its bone: x, y, rotation)], small motions about
/// the straight finger along x.
fn finger_reference(freqs: &[f64]) -> Vec<C> {
    let len = [0.035, 0.025, 0.025];
    let xj = [0.0, 0.035, 0.060];
    let (rbs, ros, rhob, rhow) = (
        [0.005f64, 0.004, 0.004],
        [0.010f64, 0.009, 0.009],
        1900.0,
        1050.0,
    );
    let (kj, cj) = ([0.5, 0.2, 0.2], [0.002, 0.001, 0.001]);
    let (kt, ct, kr, cr) = (2000.0, 2.0, 0.5, 0.0005);
    let n = 12;
    let mut m = DMatrix::<f64>::zeros(n, n);
    let mut k = DMatrix::<f64>::zeros(n, n);
    let mut c = DMatrix::<f64>::zeros(n, n);
    let mut ydrive = DVector::<f64>::zeros(n);
    for b in 0..3 {
        let (l, rb, ro) = (len[b], rbs[b], ros[b]);
        let cx = xj[b] + l / 2.0;
        let mb = rhob * PI * rb * rb * l;
        let jb = mb * (3.0 * rb * rb + l * l) / 12.0;
        let mw = rhow * PI * (ro * ro - rb * rb) * l;
        let jw = mw * (3.0 * (ro * ro + rb * rb) + l * l) / 12.0;
        // y of the bone centre and its rotation as rows over q.
        let mut y = DVector::<f64>::zeros(n);
        let mut th = DVector::<f64>::zeros(n);
        for j in 0..=b {
            y[j] = cx - xj[j];
            th[j] = 1.0;
        }
        let (iu, iv, ip) = (3 + 3 * b, 4 + 3 * b, 5 + 3 * b);
        let mut yw = y.clone();
        yw[iv] += 1.0;
        let mut tw = th.clone();
        tw[ip] += 1.0;
        m += mb * &y * y.transpose()
            + jb * &th * th.transpose()
            + mw * &yw * yw.transpose()
            + jw * &tw * tw.transpose();
        m[(iu, iu)] += mw;
        for (i, kk, cc) in [(iu, kt, ct), (iv, kt, ct), (ip, kr, cr)] {
            k[(i, i)] += kk;
            c[(i, i)] += cc;
        }
        k[(b, b)] += kj[b];
        c[(b, b)] += cj[b];
        if b == 1 {
            ydrive = y;
        }
    }
    freqs
        .iter()
        .map(|f| {
            let w = 2.0 * PI * f;
            let d = DMatrix::<C>::from_fn(n, n, |i, j| {
                C::new(k[(i, j)] - w * w * m[(i, j)], w * c[(i, j)])
            });
            let rhs = DVector::<C>::from_fn(n, |i, _| C::new(ydrive[i], 0.0));
            let x = d.lu().solve(&rhs).unwrap();
            let h: C = (0..n).map(|i| x[i] * ydrive[i]).sum();
            C::new(1.0, 0.0) / (C::new(0.0, w) * h)
        })
        .collect()
}

#[test]
fn finger_rigid_model_equals_planar_lagrange_reference() {
    let (dir, s) = run("finger-rigid");
    assert_eq!(s["bodies"], 6);
    let (_, cols) = read_csv(&dir.path().join("frf.csv"));
    assert_eq!(cols[0].len(), 491);
    let zref = finger_reference(&cols[0]);
    for i in 0..cols[0].len() {
        let got = C::new(cols[1][i], cols[2][i]);
        assert!(
            (got - zref[i]).norm() <= 1e-8 * zref[i].norm(),
            "{} Hz: {got} vs {}",
            cols[0][i],
            zref[i]
        );
    }
}

fn parse_err(text: &str) -> String {
    modalflex::mbs::model::parse_model(text, Path::new("bad.toml"))
        .unwrap_err()
        .to_string()
}

fn build_err(text: &str) -> String {
    let m = modalflex::mbs::model::parse_model(text, Path::new("bad.toml")).unwrap();
    m.build(
        Path::new("."),
        &mut modalflex::mbs::model::FileFlexSource::default(),
    )
    .unwrap_err()
    .to_string()
}

#[test]
fn bad_model_files_are_named_errors() {
    let body = "[[bodies]]\nname = \"b\"\nmass = 1.0\ninertia = [1.0, 1.0, 1.0]\n";
    // Unknown keys at every level, named with their line.
    let e = parse_err(&format!("{body}masss = 2.0\n"));
    assert!(
        e.contains("bad.toml") && e.contains("masss") && e.contains("line 5"),
        "{e}"
    );
    let e = parse_err("[model]\ngravty = [0.0, 0.0, 0.0]\n");
    assert!(e.contains("gravty"), "{e}");
    let e = parse_err(
        "[frf]\ninput = { marker = \"b.cm\", direction = [1.0, 0.0, 0.0], dir = 1 }\nquantity = \"impedance\"\nfreq_hz = { start = 1.0, stop = 2.0, step = 1.0 }\n",
    );
    assert!(e.contains("dir"), "{e}");
    // Unknown body and marker names.
    let e = build_err(&format!("{body}[[markers]]\nname = \"m\"\nbody = \"bb\"\n"));
    assert!(e.contains("unknown body `bb`"), "{e}");
    let e = build_err(&format!(
        "{body}[[joints]]\nname = \"j\"\ntype = \"fixed\"\ni = \"ground.origin\"\nj = \"b.nope\"\n"
    ));
    assert!(e.contains("unknown marker `b.nope` in joint `j`"), "{e}");
    // Non-positive mass, non-SPD inertia.
    let e = build_err("[[bodies]]\nname = \"b\"\nmass = 0.0\ninertia = [1.0, 1.0, 1.0]\n");
    assert!(
        e.contains("body `b`") && e.contains("mass must be positive"),
        "{e}"
    );
    let e = build_err("[[bodies]]\nname = \"b\"\nmass = 1.0\ninertia = [1.0, -1.0, 1.0]\n");
    assert!(
        e.contains("body `b`") && e.contains("not positive definite"),
        "{e}"
    );
    // A key that does not apply to the element's type.
    let e = build_err(&format!(
        "{body}[[forces]]\nname = \"f\"\ntype = \"force\"\nmarker = \"b.cm\"\ndirection = [1.0, 0.0, 0.0]\nsignal = {{ type = \"constant\", value = 1.0 }}\nstiffness = 3.0\n"
    ));
    assert!(
        e.contains("force `f`") && e.contains("key `stiffness` does not apply"),
        "{e}"
    );
    // Redundant constraints are reported, not fatal: two fixed joints between the same bodies.
    let m = modalflex::mbs::model::parse_model(
        &format!("{body}[[joints]]\nname = \"a\"\ntype = \"fixed\"\ni = \"ground.origin\"\nj = \"b.cm\"\n[[joints]]\nname = \"b2\"\ntype = \"revolute\"\ni = \"ground.origin\"\nj = \"b.cm\"\n"),
        Path::new("r.toml"),
    )
    .unwrap();
    let sys = m
        .build(
            Path::new("."),
            &mut modalflex::mbs::model::FileFlexSource::default(),
        )
        .unwrap();
    assert_eq!(sys.redundant.len(), 5, "{:?}", sys.redundant);
    assert!(
        sys.redundant[0].starts_with("joint `b2` axis"),
        "{:?}",
        sys.redundant
    );
    assert_eq!(sys.n_dofs(), 0);
}

#[test]
fn no_convergence_reports_the_residual() {
    // A hanging mass on a very soft spring with one Newton iteration allowed.
    let text = "[model]\ngravity = [0.0, -9.81, 0.0]\n[[bodies]]\nname = \"b\"\nmass = 1.0\ninertia = [1.0, 1.0, 1.0]\nposition = [0.0, -1.0, 0.0]\n[[markers]]\nname = \"rail\"\nbody = \"ground\"\nposition = [0.0, -1.0, 0.0]\nrotation = { z_axis = [0.0, 1.0, 0.0] }\n[[markers]]\nname = \"rail\"\nbody = \"b\"\nrotation = { z_axis = [0.0, 1.0, 0.0] }\n[[joints]]\nname = \"p\"\ntype = \"prismatic\"\ni = \"ground.rail\"\nj = \"b.rail\"\n[[forces]]\nname = \"s\"\ntype = \"spring_damper\"\ni = \"ground.origin\"\nj = \"b.cm\"\nstiffness = 10.0\n[statics]\nmax_iterations = 0\n";
    let m = modalflex::mbs::model::parse_model(text, Path::new("n.toml")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let e = modalflex::mbs::run::run_model(
        &m,
        Path::new("."),
        dir.path(),
        &mut modalflex::mbs::model::FileFlexSource::default(),
        0.0,
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("statics did not converge in 0 iterations: residual 9.81"),
        "{e}"
    );
    assert!(!dir.path().join("summary.json").exists());
}

/// The reduced body a model's flexible body spec resolves to (read from the shared cache).
fn reduced(model: &str, body: &str) -> modalflex::modal::reduced::ReducedBody {
    let m = modalflex::mbs::model::read_model(&examples().join(format!("{model}.toml"))).unwrap();
    let b = m.bodies.iter().find(|b| b.name == body).unwrap();
    let mut spec = b.reduction.clone().unwrap();
    spec.resolve_paths(&examples());
    let key = spec.key().unwrap();
    let path = cache_dir().join(format!("{}.mfb", &key[..16]));
    modalflex::modal::mfb::read(&path, &Default::default()).unwrap()
}

fn cb_z(
    k: &faer::MatRef<'_, f64>,
    m: &faer::MatRef<'_, f64>,
    c: &faer::Mat<f64>,
    w: f64,
    i: usize,
    j: usize,
) -> C {
    C::new(k[(i, j)] - w * w * m[(i, j)], w * c[(i, j)])
}

#[test]
fn clamped_tube_model_equals_cb_superelement() {
    let (dir, s) = run("clamped-tube");
    let rb = reduced("clamped-tube", "tube");
    assert_eq!(s["modal_coordinates"], rb.n_coordinates() - 6);
    let (_, cols) = read_csv(&dir.path().join("frf.csv"));
    let (k, m, c) = (rb.stiffness_matrix(), rb.mass_matrix(), rb.damping_matrix());
    let n = k.nrows();
    let d = 6 * rb.interface_index("dummy").unwrap();
    for i in (0..cols[0].len()).step_by(7) {
        let w = 2.0 * PI * cols[0][i];
        // Bone DOFs 0..6 clamped; unit force on the dummy's x.
        let z = DMatrix::<C>::from_fn(n - 6, n - 6, |a, b| cb_z(&k, &m, &c, w, a + 6, b + 6));
        let rhs = DVector::<C>::from_fn(n - 6, |a, _| {
            C::new(if a + 6 == d { 1.0 } else { 0.0 }, 0.0)
        });
        let x = z.lu().solve(&rhs).unwrap();
        let zref = C::new(1.0, 0.0) / (C::new(0.0, w) * x[d - 6]);
        let got = C::new(cols[1][i], cols[2][i]);
        assert!(
            (got - zref).norm() <= 1e-8 * zref.norm(),
            "{} Hz: {got} vs {zref}",
            cols[0][i]
        );
    }
}

#[test]
fn finger_flexible_model_equals_cb_assembly_in_joint_angles() {
    let (dir, s) = run("finger-flexible");
    assert_eq!(s["bodies"], 6);
    let (_, cols) = read_csv(&dir.path().join("frf.csv"));
    let names = ["proximal", "middle", "distal"];
    let rbs: Vec<_> = names
        .iter()
        .map(|n| reduced("finger-flexible", &format!("{n}_wm")))
        .collect();
    let len = [0.035, 0.025, 0.025];
    let xj = [0.0, 0.035, 0.060];
    let rbone = [0.005f64, 0.004, 0.004];
    let (kj, cj) = ([0.5, 0.2, 0.2], [0.002, 0.001, 0.001]);
    let kb = [2000.0, 2000.0, 2000.0, 0.5, 0.5, 0.5];
    let cbv = [2.0, 2.0, 2.0, 0.0005, 0.0005, 0.0005];
    let offs: Vec<usize> = {
        let mut o = vec![3];
        for r in &rbs[..2] {
            o.push(o[o.len() - 1] + r.n_coordinates());
        }
        o
    };
    let n = offs[2] + rbs[2].n_coordinates();
    let mut mm = DMatrix::<f64>::zeros(n, n);
    let mut kk = DMatrix::<f64>::zeros(n, n);
    let mut cc = DMatrix::<f64>::zeros(n, n);
    let mut ydrive = DVector::<f64>::zeros(n);
    for b in 0..3 {
        let l = len[b];
        let cx = xj[b] + l / 2.0;
        let mb = 1900.0 * PI * rbone[b] * rbone[b] * l;
        let jb = mb * (3.0 * rbone[b] * rbone[b] + l * l) / 12.0;
        let mut y = DVector::<f64>::zeros(n);
        let mut th = DVector::<f64>::zeros(n);
        for j in 0..=b {
            y[j] = cx - xj[j];
            th[j] = 1.0;
        }
        mm += mb * &y * y.transpose() + jb * &th * th.transpose();
        kk[(b, b)] += kj[b];
        cc[(b, b)] += cj[b];
        if b == 1 {
            ydrive = y.clone();
        }
        // CB body in mesh axes (x = world y, y = world z, z = world x).
        let rb = &rbs[b];
        let (k, m, c) = (rb.stiffness_matrix(), rb.mass_matrix(), rb.damping_matrix());
        let o = offs[b];
        for i in 0..rb.n_coordinates() {
            for j in 0..rb.n_coordinates() {
                kk[(o + i, o + j)] += k[(i, j)];
                mm[(o + i, o + j)] += m[(i, j)];
                cc[(o + i, o + j)] += c[(i, j)];
            }
        }
        // Bushing on s = u_bone − (bone motion at its centre in bone = mesh axes): the bone's
        // world-y displacement is along mesh x, its rotation about world z is about mesh y.
        let ib = 6 * rb.interface_index("bone").unwrap();
        for a in 0..6 {
            let mut t = DVector::<f64>::zeros(n);
            t[o + ib + a] = 1.0;
            if a == 0 {
                t -= &y;
            }
            if a == 4 {
                t -= &th;
            }
            kk += kb[a] * &t * t.transpose();
            cc += cbv[a] * &t * t.transpose();
        }
    }
    for i in (0..cols[0].len()).step_by(10) {
        let w = 2.0 * PI * cols[0][i];
        let d = DMatrix::<C>::from_fn(n, n, |a, b| {
            C::new(kk[(a, b)] - w * w * mm[(a, b)], w * cc[(a, b)])
        });
        let rhs = DVector::<C>::from_fn(n, |a, _| C::new(ydrive[a], 0.0));
        let x = d.lu().solve(&rhs).unwrap();
        let h: C = (0..n).map(|a| x[a] * ydrive[a]).sum();
        let zref = C::new(1.0, 0.0) / (C::new(0.0, w) * h);
        let got = C::new(cols[1][i], cols[2][i]);
        assert!(
            (got - zref).norm() <= 1e-8 * zref.norm(),
            "{} Hz: {got} vs {zref}",
            cols[0][i]
        );
    }
}

#[test]
fn transient_inertia_and_deformation_options_are_checked() {
    let body = "[[bodies]]\nname = \"b\"\nmass = 1.0\ninertia = [1.0, 1.0, 1.0]\n[transient]\nduration_s = 0.01\nstep_s = 0.001\n";
    let run = |text: &str| {
        let m = modalflex::mbs::model::parse_model(text, Path::new("t.toml")).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let r = modalflex::mbs::run::run_model(
            &m,
            Path::new("."),
            dir.path(),
            &mut modalflex::mbs::model::FileFlexSource::default(),
            0.0,
        );
        (r.map_err(|e| e.to_string()), dir)
    };
    let (e, _) = run(&format!("{body}flexible_inertia = \"fulll\"\n"));
    let e = e.unwrap_err();
    assert!(
        e.contains("flexible_inertia must be `full` or `partial`, got `fulll`"),
        "{e}"
    );
    let (e, _) = run(&format!(
        "{body}[[transient.outputs]]\nname = \"d\"\nmarker = \"b.cm\"\ndirection = [1.0, 0.0, 0.0]\nquantity = \"deformation\"\n"
    ));
    let e = e.unwrap_err();
    assert!(
        e.contains("`deformation` needs an interface marker of a flexible body, `b.cm` is not one"),
        "{e}"
    );
    // Both inertia settings are accepted and reported.
    for mode in ["full", "partial"] {
        let (s, dir) = run(&format!("{body}flexible_inertia = \"{mode}\"\n"));
        let s = s.unwrap();
        assert_eq!(s["transient"]["flexible_inertia"], mode, "{s}");
        assert!(dir.path().join("transient.csv").exists());
    }
}
