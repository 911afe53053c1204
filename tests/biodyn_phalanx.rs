//! Phalanx-model tests against independent references: the printed eq. 10, an energy Hessian
//! computed by finite differences, a Lagrange-multiplier solution of the plate constraint
//! (nalgebra, not faer), SVD checks of the eigenvalues, Table 1 of the paper, and bad input.

use modalflex::biodyn::{Bounds, PhalanxCount, PhalanxModel, PhalanxParams, c64};
use nalgebra::{Complex, DMatrix, DVector};
use std::collections::BTreeMap;
use std::f64::consts::PI;
use std::path::Path;

fn load(name: &str) -> PhalanxParams {
    PhalanxParams::from_toml_file(Path::new(&format!("models/index-finger/{name}.toml"))).unwrap()
}

fn all_models() -> Vec<PhalanxParams> {
    ["1-phalanx", "2-phalanx", "3-phalanx"]
        .iter()
        .map(|n| load(n))
        .collect()
}

fn to_na(m: &faer::Mat<f64>) -> DMatrix<f64> {
    DMatrix::from_fn(m.nrows(), m.ncols(), |i, j| m[(i, j)])
}

/// Potential energy (or Rayleigh function with `damping`) of the chain written out point by
/// point, independently of the library: the additional body, then the phalanges proximal to
/// distal, DOFs [y_a, φ_a, (y, φ, y_s) per phalanx].
fn energy(p: &PhalanxParams, q: &[f64], damping: bool) -> f64 {
    let v = |k: &str| p.values()[k];
    let (t, r) = if damping {
        ("c_", "cr_")
    } else {
        ("k_", "kr_")
    };
    let a = match p.model().number() {
        1 => "a1",
        2 => "a2",
        _ => "a3",
    };
    let phal: &[(&str, &str)] = match p.model().number() {
        1 => &[("d", "dm")],
        2 => &[("m", "mp"), ("d", "dm")],
        _ => &[("p", "pi"), ("m", "mp"), ("d", "dm")],
    };
    let la = v(&format!("l_{a}"));
    // Point displacement: y + s φ at distance s from the centre.
    let point = |iy: usize, s: f64| q[iy] + s * q[iy + 1];
    let mut e = 0.5 * v(&format!("{t}{a}")) * point(0, -la / 2.0).powi(2)
        + 0.5 * v(&format!("{r}{a}")) * q[1].powi(2);
    let (mut prev_y, mut prev_l) = (0usize, la);
    for (i, (x, j)) in phal.iter().enumerate() {
        let iy = 2 + 3 * i;
        let l = v(&format!("l_{x}"));
        let joint = point(prev_y, prev_l / 2.0) - point(iy, -l / 2.0);
        e += 0.5 * v(&format!("{t}{j}")) * joint.powi(2);
        e += 0.5 * v(&format!("{r}{j}")) * (q[iy + 1] - q[prev_y + 1]).powi(2);
        e += 0.5 * v(&format!("{t}{x}")) * (q[iy] - q[iy + 2]).powi(2);
        prev_y = iy;
        prev_l = l;
    }
    e
}

/// Hessian of a quadratic form by central differences (exact up to round-off for h = 1).
fn hessian(n: usize, f: &dyn Fn(&[f64]) -> f64) -> DMatrix<f64> {
    let h = 1.0;
    DMatrix::from_fn(n, n, |i, j| {
        let at = |si: f64, sj: f64| {
            let mut q = vec![0.0; n];
            q[i] += si * h;
            q[j] += sj * h;
            f(&q)
        };
        (at(1.0, 1.0) - at(1.0, -1.0) - at(-1.0, 1.0) + at(-1.0, -1.0)) / (4.0 * h * h)
    })
}

fn rel_diff(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
    (a - b).abs().max() / b.abs().max()
}

#[test]
fn one_phalanx_matrices_equal_printed_eq10() {
    let p = load("1-phalanx");
    let v = |k: &str| p.values()[k];
    let m = PhalanxModel::new(&p).unwrap();
    let (la, ld) = (v("l_a1"), v("l_d"));
    // eq. 10 transcribed literally; the damping matrix has the same pattern with c for k.
    let eq10 = |ka: f64, kdm: f64, kra: f64, krdm: f64, kd: f64| {
        DMatrix::from_row_slice(
            5,
            5,
            &[
                ka + kdm,
                (kdm - ka) * la / 2.0,
                -kdm,
                kdm * ld / 2.0,
                0.0,
                (kdm - ka) * la / 2.0,
                kra + krdm + (ka + kdm) * la * la / 4.0,
                -kdm * la / 2.0,
                -krdm + kdm * la * ld / 4.0,
                0.0,
                -kdm,
                -kdm * la / 2.0,
                kdm + kd,
                -kdm * ld / 2.0,
                -kd,
                kdm * ld / 2.0,
                -krdm + kdm * la * ld / 4.0,
                -kdm * ld / 2.0,
                krdm + kdm * ld * ld / 4.0,
                0.0,
                0.0,
                0.0,
                -kd,
                0.0,
                kd,
            ],
        )
    };
    let k = eq10(v("k_a1"), v("k_dm"), v("kr_a1"), v("kr_dm"), v("k_d"));
    let c = eq10(v("c_a1"), v("c_dm"), v("cr_a1"), v("cr_dm"), v("c_d"));
    assert!(rel_diff(&to_na(m.stiffness()), &k) < 1e-14);
    assert!(rel_diff(&to_na(m.damping()), &c) < 1e-14);
    // M of eq. 9 with J = m l²/12 (slender rod; the paper does not state J).
    let md = DMatrix::from_diagonal(&DVector::from_vec(vec![
        v("m_a1"),
        v("m_a1") * la * la / 12.0,
        v("m_d"),
        v("m_d") * ld * ld / 12.0,
        v("m_ds"),
    ]));
    assert!(rel_diff(&to_na(m.mass()), &md) < 1e-15);
    assert_eq!(m.dof_names(), ["y_a1", "phi_a1", "y_d", "phi_d", "y_ds"]);
}

#[test]
fn matrices_symmetric_definite_and_equal_to_energy_hessian() {
    for p in all_models() {
        let m = PhalanxModel::new(&p).unwrap();
        let n = m.mass().nrows();
        assert_eq!(n, 2 + 3 * p.model().number());
        let (mm, cc, kk) = (to_na(m.mass()), to_na(m.damping()), to_na(m.stiffness()));
        for x in [&mm, &cc, &kk] {
            assert_eq!(x, &x.transpose(), "not symmetric");
        }
        // M positive definite (Cholesky exists), K positive definite (grounded chain).
        assert!(mm.clone().cholesky().is_some());
        assert!(kk.clone().cholesky().is_some());
        let hk = hessian(n, &|q| energy(&p, q, false));
        let hc = hessian(n, &|q| energy(&p, q, true));
        assert!(
            rel_diff(&kk, &hk) < 1e-12,
            "K differs: {}",
            rel_diff(&kk, &hk)
        );
        assert!(
            rel_diff(&cc, &hc) < 1e-12,
            "C differs: {}",
            rel_diff(&cc, &hc)
        );
    }
}

/// Apparent mass by a different route: the full dynamic stiffness with the plate motion as
/// Lagrange-multiplier constraints y_s = Y, solved densely by nalgebra's LU. The plate force
/// on the finger is minus the sum of the multipliers.
fn am_lagrange(p: &PhalanxParams, f: f64) -> (Complex<f64>, DVector<Complex<f64>>) {
    let n = 2 + 3 * p.model().number();
    let k = hessian(n, &|q| energy(p, q, false));
    let c = hessian(n, &|q| energy(p, q, true));
    let mut mdiag = vec![0.0; n];
    let v = |k: &str| p.values()[k];
    let a = p.model().additional();
    mdiag[0] = v(&format!("m_{a}"));
    mdiag[1] = v(&format!("m_{a}")) * v(&format!("l_{a}")).powi(2) / 12.0;
    let mut skin = Vec::new();
    for (i, x) in p.model().phalanges().iter().enumerate() {
        mdiag[2 + 3 * i] = v(&format!("m_{x}"));
        mdiag[3 + 3 * i] = v(&format!("m_{x}")) * v(&format!("l_{x}")).powi(2) / 12.0;
        mdiag[4 + 3 * i] = v(&format!("m_{x}s"));
        skin.push(4 + 3 * i);
    }
    let w = 2.0 * PI * f;
    let ns = skin.len();
    let mut a_mat = DMatrix::<Complex<f64>>::zeros(n + ns, n + ns);
    for i in 0..n {
        for j in 0..n {
            let mij = if i == j { mdiag[i] } else { 0.0 };
            a_mat[(i, j)] = Complex::new(k[(i, j)] - w * w * mij, w * c[(i, j)]);
        }
    }
    let mut rhs = DVector::<Complex<f64>>::zeros(n + ns);
    for (r, &s) in skin.iter().enumerate() {
        a_mat[(n + r, s)] = Complex::new(1.0, 0.0);
        a_mat[(s, n + r)] = Complex::new(1.0, 0.0);
        rhs[n + r] = Complex::new(1.0, 0.0);
    }
    let x = a_mat.lu().solve(&rhs).unwrap();
    let force: Complex<f64> = -(0..ns).map(|r| x[n + r]).sum::<Complex<f64>>();
    (force / (-w * w), x.rows(0, n).into_owned())
}

#[test]
fn apparent_mass_equals_independent_constrained_solution() {
    let freqs = [5.0, 17.3, 49.0, 120.0, 333.3, 500.0, 2500.0];
    for p in all_models() {
        let am = PhalanxModel::new(&p)
            .unwrap()
            .apparent_mass(&freqs)
            .unwrap();
        for (f, a) in freqs.iter().zip(&am) {
            let (r, _) = am_lagrange(&p, *f);
            let r = c64::new(r.re, r.im);
            assert!((a - r).norm() <= 1e-9 * r.norm(), "{f} Hz: {a} vs {r}");
        }
    }
    // eq. 18 with its typos corrected: AM = [−ω² m_ds + (k_d + jω c_d)(Y − Y_d)] / (−ω² Y).
    let p = load("1-phalanx");
    let v = |k: &str| p.values()[k];
    for f in freqs {
        let (_, q) = am_lagrange(&p, f);
        let w = 2.0 * PI * f;
        let yd = c64::new(q[2].re, q[2].im);
        let eq18 = (c64::new(-w * w * v("m_ds"), 0.0)
            + c64::new(v("k_d"), w * v("c_d")) * (c64::new(1.0, 0.0) - yd))
            / (-w * w);
        let am = PhalanxModel::new(&p).unwrap().apparent_mass(&[f]).unwrap()[0];
        assert!((am - eq18).norm() <= 1e-9 * am.norm(), "{f} Hz");
    }
}

#[test]
fn far_above_all_modes_the_apparent_mass_is_the_skin_mass() {
    for p in all_models() {
        let m = PhalanxModel::new(&p).unwrap();
        let top = *m.natural_frequencies_hz().unwrap().last().unwrap();
        let skin: f64 = p
            .model()
            .phalanges()
            .iter()
            .map(|x| p.values()[&format!("m_{x}s")])
            .sum();
        let f = 1000.0 * top;
        let am = m.apparent_mass(&[f]).unwrap()[0];
        assert!(
            (am - c64::new(skin, 0.0)).norm() < 1e-3 * skin,
            "{am} vs {skin}"
        );
        // ... and it is not the skin mass at 50 Hz (the bones take part there).
        let low = m.apparent_mass(&[50.0]).unwrap()[0];
        assert!((low - c64::new(skin, 0.0)).norm() > 0.5 * skin);
    }
}

#[test]
fn natural_frequencies_are_roots_and_match_table1_in_rad_per_s() {
    // Table 1 prints f1, f2, f3 "in Hz"; our eq. 9 frequencies times 2π reproduce them for the
    // 1- and 3-phalanx models (the paper evidently printed ω in rad/s, rounded down), and f1
    // of the 2-phalanx model. The 2-phalanx f2, f3 (425, 591) are not reproduced: we get
    // 411.6 and 707.2 rad/s (see the docs of `modalflex::biodyn::phalanx` for the search
    // for a misprint).
    let table1: [&[f64]; 3] = [
        &[49.0, 359.0, 1072.0],
        &[40.0, 425.0, 591.0],
        &[30.0, 209.0, 437.0],
    ];
    let ours: [&[f64]; 3] = [
        &[49.73, 359.33, 1072.27],
        &[40.43, 411.61, 707.16],
        &[30.72, 209.02, 437.28],
    ];
    for (i, p) in all_models().iter().enumerate() {
        let m = PhalanxModel::new(p).unwrap();
        let f = m.natural_frequencies_hz().unwrap();
        // Independent check: K − ω²M is singular at every eigenvalue (nalgebra SVD).
        let (k, mm) = (to_na(m.stiffness()), to_na(m.mass()));
        for fi in &f {
            let w2 = (2.0 * PI * fi).powi(2);
            let s = (&k - &mm * w2).singular_values();
            assert!(s.min() < 1e-8 * s.max(), "{fi} Hz is not an eigenfrequency");
        }
        for j in 0..3 {
            let omega = 2.0 * PI * f[j];
            assert!(
                (omega - ours[i][j]).abs() < 0.01,
                "model {} f{}: {omega}",
                i + 1,
                j + 1
            );
            if i != 1 || j == 0 {
                assert!(
                    omega >= table1[i][j] && omega < table1[i][j] + 1.0,
                    "{omega}"
                );
            }
        }
    }
}

#[test]
fn shipped_files_agree_with_the_paper() {
    // bounds.toml is eqs. 27–29 in SI, and the Table 2 sets lie inside them.
    let b = Bounds::from_toml_file(Path::new("models/index-finger/bounds.toml")).unwrap();
    assert_eq!(b, Bounds::paper());
    assert_eq!(b.map["m_d"], (0.008, 0.032));
    assert_eq!(b.map["m_ds"], (1e-5, 0.005));
    for p in all_models() {
        for (k, v) in p.values() {
            if let Some((lo, hi)) = b.map.get(k) {
                assert!(v >= lo && v <= hi, "{k}");
            }
        }
    }
    let p3 = load("3-phalanx");
    assert_eq!(p3.values()["m_a3"], 0.23711);
    assert_eq!(p3.values()["l_a3"], 0.080);
    assert_eq!(p3.model(), PhalanxCount::Three);
    // TOML written by the library reads back identically.
    let text = p3.to_toml_string("round trip");
    assert_eq!(
        PhalanxParams::from_toml_str(&text, Path::new("x.toml")).unwrap(),
        p3
    );
}

fn parse_err(text: &str) -> String {
    PhalanxParams::from_toml_str(text, Path::new("bad.toml"))
        .unwrap_err()
        .to_string()
}

#[test]
fn bad_parameter_files_give_named_errors() {
    let good = std::fs::read_to_string("models/index-finger/1-phalanx.toml").unwrap();
    // Missing key.
    let e = parse_err(&good.replace("k_dm = 1527.32", ""));
    assert!(
        e.contains("missing parameter `k_dm`") && e.contains("1-phalanx"),
        "{e}"
    );
    // Unknown key, with its line.
    let e = parse_err(&format!("{good}k_xx = 3.0\n"));
    let line = good.lines().count() + 1;
    assert!(
        e.contains(&format!("bad.toml:{line}: unknown parameter `k_xx`")),
        "{e}"
    );
    // A key of another model.
    let e = parse_err(&format!("{good}m_m = 0.01\n"));
    assert!(e.contains("`m_m`") && e.contains("2-phalanx"), "{e}");
    // Negative mass, NaN, wrong type, bad model, syntax error.
    let e = parse_err(&good.replace("m_d = 0.013297", "m_d = -0.013297"));
    assert!(
        e.contains("bad.toml:4:") && e.contains("`m_d`") && e.contains("positive"),
        "{e}"
    );
    let e = parse_err(&good.replace("k_d = 1570.12", "k_d = nan"));
    assert!(e.contains("`k_d`") && e.contains("finite"), "{e}");
    let e = parse_err(&good.replace("c_d = 24.959", "c_d = \"soft\""));
    assert!(e.contains("`c_d`") && e.contains("number"), "{e}");
    let e = parse_err(&good.replace("model = 1", "model = 4"));
    assert!(e.contains("model") && e.contains("1, 2 or 3"), "{e}");
    let e = parse_err(&good.replace("k_a1 = 177.00", "k_a1 = = 177"));
    assert!(e.starts_with("bad.toml:11:"), "{e}");
    // Negative damping through the API.
    let mut p = load("1-phalanx");
    assert!(p.set("c_d", -1.0).unwrap_err().to_string().contains("c_d"));
    let mut map: BTreeMap<String, f64> = p.values().clone();
    map.remove("l_d");
    let e = PhalanxParams::new(PhalanxCount::One, map)
        .unwrap_err()
        .to_string();
    assert!(e.contains("`l_d`"), "{e}");
    // Bounds files.
    let e = Bounds::from_toml_str("m_d = [0.03, 0.01]\n", Path::new("b.toml"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("b.toml:1:") && e.contains("lo < hi"), "{e}");
    let e = Bounds::from_toml_str("m_q = [0.0, 0.01]\n", Path::new("b.toml"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("`m_q`"), "{e}");
}

#[test]
fn phalanx_cli_writes_csv_and_json() {
    let dir = tempfile::tempdir().unwrap();
    let (csv, json) = (dir.path().join("am.csv"), dir.path().join("am.json"));
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_modalflex"))
        .args([
            "phalanx",
            "models/index-finger/2-phalanx.toml",
            "--freq",
            "10:100:5",
            "--csv",
        ])
        .arg(&csv)
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("f1 = 6.435"), "{stdout}");
    let p = load("2-phalanx");
    let model = PhalanxModel::new(&p).unwrap();
    let r = modalflex::biodyn::csvio::read_response_csv(
        &csv,
        modalflex::biodyn::ResponseKind::Impedance,
    )
    .unwrap();
    assert_eq!(r.kind(), modalflex::biodyn::ResponseKind::ApparentMass);
    assert_eq!(r.len(), 19);
    assert_eq!(
        r.values(),
        model.apparent_mass(r.freqs_hz()).unwrap().as_slice()
    );
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let nf = j["natural_frequencies_hz"].as_array().unwrap();
    assert_eq!(nf.len(), 8);
    assert!((nf[0].as_f64().unwrap() - model.natural_frequencies_hz().unwrap()[0]).abs() < 1e-12);
    assert_eq!(j["apparent_mass"]["freq_hz"].as_array().unwrap().len(), 19);
    assert_eq!(
        j["apparent_mass"]["re"][0].as_f64().unwrap(),
        r.values()[0].re
    );
    assert_eq!(
        j["apparent_mass"]["im"][0].as_f64().unwrap(),
        r.values()[0].im
    );
    // A bad file fails with a message naming the file and key, and writes nothing.
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "model = 1\nm_d = -1\n").unwrap();
    let out2 = dir.path().join("none.csv");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_modalflex"))
        .args(["phalanx"])
        .arg(&bad)
        .arg("--csv")
        .arg(&out2)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("bad.toml:2:") && err.contains("m_d"), "{err}");
    assert!(!out2.exists());
}

#[test]
fn parameter_order_follows_eqs_24_to_26() {
    let eq24 = "m_d m_ds m_a1 k_d kr_dm k_dm kr_a1 k_a1 c_d cr_dm c_dm cr_a1 c_a1";
    let eq25 = "m_m m_ms m_a2 k_m kr_mp k_mp kr_a2 k_a2 c_m cr_mp c_mp cr_a2 c_a2";
    let eq26 = "m_p m_ps m_a3 k_p kr_pi k_pi kr_a3 k_a3 c_p cr_pi c_pi cr_a3 c_a3";
    let distal = "m_d m_ds k_d kr_dm k_dm c_d cr_dm c_dm";
    let middle = "m_m m_ms k_m kr_mp k_mp c_m cr_mp c_mp";
    let names = |m: PhalanxCount| m.parameter_names().join(" ");
    assert_eq!(names(PhalanxCount::One), format!("{eq24} l_d l_a1"));
    assert_eq!(
        names(PhalanxCount::Two),
        format!("{distal} {eq25} l_d l_m l_a2")
    );
    assert_eq!(
        names(PhalanxCount::Three),
        format!("{distal} {middle} {eq26} l_d l_m l_p l_a3")
    );
}
