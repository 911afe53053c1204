//! Element-level checks against independent references: textbook BᵀDB for Tet4 (and for Tet10
//! at every point), the closed-form Tet10 consistent mass, and a Gauss–Legendre/Duffy
//! reference rule built here.
// Index loops mirror the tensor notation (a, b: nodes; i, j: components).
#![allow(clippy::needless_range_loop)]

use modalflex::fe::element::{
    BlockMatrix, Shape, Tet4, Tet10, element_mass, element_stiffness, element_volume, gradients,
};
use modalflex::fe::quadrature::{TET_1, TET_4, TET_11_KEAST, TET_14, TetRule};
use modalflex::fe::{FeError, Material};
use modalflex::mesh::{TET10_EDGES, tet_volume};

const VERTS: [[f64; 3]; 4] = [
    [0.1, 0.0, 0.05],
    [1.2, 0.1, -0.1],
    [0.2, 0.9, 0.1],
    [0.05, 0.2, 1.1],
];

fn steel() -> Material {
    Material::new(2.1e11, 0.3, 7850.0).unwrap()
}

fn tet10_nodes(v: [[f64; 3]; 4], curve: impl Fn([f64; 3]) -> [f64; 3]) -> [[f64; 3]; 10] {
    let mut x = [[0.0; 3]; 10];
    x[..4].copy_from_slice(&v);
    for (k, &[p, q]) in TET10_EDGES.iter().enumerate() {
        let m = [
            0.5 * (v[p][0] + v[q][0]),
            0.5 * (v[p][1] + v[q][1]),
            0.5 * (v[p][2] + v[q][2]),
        ];
        let d = curve(m);
        x[4 + k] = [m[0] + d[0], m[1] + d[1], m[2] + d[2]];
    }
    x
}

fn curved(x: [f64; 3]) -> [f64; 3] {
    [
        0.06 * (3.0 * x[1]).sin(),
        -0.05 * (2.0 * x[2]).cos(),
        0.04 * (x[0] * x[1] * 5.0).sin(),
    ]
}

/// Inverse of a 4×4 matrix by Gauss–Jordan with partial pivoting.
fn inv4(mut a: [[f64; 4]; 4]) -> [[f64; 4]; 4] {
    let mut b = [[0.0; 4]; 4];
    for (i, row) in b.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    for c in 0..4 {
        let p = (c..4)
            .max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs()))
            .unwrap();
        a.swap(c, p);
        b.swap(c, p);
        let d = a[c][c];
        for k in 0..4 {
            a[c][k] /= d;
            b[c][k] /= d;
        }
        for r in 0..4 {
            if r != c {
                let f = a[r][c];
                for k in 0..4 {
                    a[r][k] -= f * a[c][k];
                    b[r][k] -= f * b[c][k];
                }
            }
        }
    }
    b
}

/// Isotropic D (Voigt: xx, yy, zz, γxy, γyz, γzx) from E and ν, textbook form.
fn d_matrix(e: f64, nu: f64) -> [[f64; 6]; 6] {
    let f = e / ((1.0 + nu) * (1.0 - 2.0 * nu));
    let mut d = [[0.0; 6]; 6];
    for i in 0..3 {
        for j in 0..3 {
            d[i][j] = f * if i == j { 1.0 - nu } else { nu };
        }
        d[3 + i][3 + i] = f * (1.0 - 2.0 * nu) / 2.0;
    }
    d
}

/// Textbook strain-displacement matrix B (6 × 3N) from physical gradients.
fn b_matrix(g: &[[f64; 3]]) -> Vec<[f64; 6]> {
    // Column-wise: B[:, 3a+i]
    let mut cols = Vec::new();
    for ga in g {
        let (b, c, d) = (ga[0], ga[1], ga[2]);
        cols.push([b, 0.0, 0.0, c, 0.0, d]);
        cols.push([0.0, c, 0.0, b, d, 0.0]);
        cols.push([0.0, 0.0, d, 0.0, c, b]);
    }
    cols
}

/// ∫ BᵀDB accumulated into a dense 3N × 3N matrix with weight `w`.
fn add_btdb(kd: &mut [Vec<f64>], g: &[[f64; 3]], d: &[[f64; 6]; 6], w: f64) {
    let b = b_matrix(g);
    for (r, br) in b.iter().enumerate() {
        for (c, bc) in b.iter().enumerate() {
            let mut s = 0.0;
            for i in 0..6 {
                for j in 0..6 {
                    s += br[i] * d[i][j] * bc[j];
                }
            }
            kd[r][c] += w * s;
        }
    }
}

fn max_block_diff<const N: usize>(k: &BlockMatrix<N>, kd: &[Vec<f64>]) -> (f64, f64) {
    let mut diff: f64 = 0.0;
    let mut big: f64 = 0.0;
    for a in 0..N {
        for b in 0..N {
            for i in 0..3 {
                for j in 0..3 {
                    diff = diff.max((k[a][b][i][j] - kd[3 * a + i][3 * b + j]).abs());
                    big = big.max(kd[3 * a + i][3 * b + j].abs());
                }
            }
        }
    }
    (diff, big)
}

#[test]
fn tet4_stiffness_equals_textbook_v_bt_d_b() {
    let mat = steel();
    let v = tet_volume(VERTS[0], VERTS[1], VERTS[2], VERTS[3]);
    assert!(v > 0.0);
    // Independent gradients: N(x) = [1 x y z] C⁻¹ with C rows [1, x_a, y_a, z_a].
    let c: [[f64; 4]; 4] = std::array::from_fn(|a| [1.0, VERTS[a][0], VERTS[a][1], VERTS[a][2]]);
    let ci = inv4(c);
    let g: Vec<[f64; 3]> = (0..4).map(|a| [ci[1][a], ci[2][a], ci[3][a]]).collect();
    let mut kd = vec![vec![0.0; 12]; 12];
    add_btdb(
        &mut kd,
        &g,
        &d_matrix(mat.youngs_modulus, mat.poisson_ratio),
        v,
    );
    for rule in [TET_1, TET_4, TET_14] {
        let mut k: BlockMatrix<4> = [[[[0.0; 3]; 3]; 4]; 4];
        element_stiffness::<Tet4, 4>(
            &VERTS,
            mat.lame_lambda(),
            mat.shear_modulus(),
            &rule,
            0,
            &mut k,
        )
        .unwrap();
        let (diff, big) = max_block_diff(&k, &kd);
        assert!(
            diff < 1e-13 * big,
            "{}: diff {diff:e} of {big:e}",
            rule.name
        );
    }
}

#[test]
fn tet10_stiffness_equals_bt_d_b_pointwise_form_curved() {
    // Same quadrature points, textbook BᵀDB instead of the isotropic block form.
    let mat = Material::new(1.0e5, 0.45, 1000.0).unwrap();
    let x = tet10_nodes(VERTS, curved);
    let d = d_matrix(mat.youngs_modulus, mat.poisson_ratio);
    let mut kd = vec![vec![0.0; 30]; 30];
    for (q, (&xi, &w)) in TET_14.points.iter().zip(TET_14.weights).enumerate() {
        let (g, det) = gradients(&x, &Tet10::ref_gradients(xi), 0, q).unwrap();
        add_btdb(&mut kd, &g, &d, w * det);
    }
    let mut k: BlockMatrix<10> = [[[[0.0; 3]; 3]; 10]; 10];
    element_stiffness::<Tet10, 10>(
        &x,
        mat.lame_lambda(),
        mat.shear_modulus(),
        &TET_14,
        0,
        &mut k,
    )
    .unwrap();
    let (diff, big) = max_block_diff(&k, &kd);
    assert!(diff < 1e-12 * big, "diff {diff:e} of {big:e}");
}

#[test]
fn straight_tet10_stiffness_is_exact_with_every_rule_of_degree_2() {
    // The integrand is degree 2 on a straight Tet10: 4-, 11- and 14-point rules agree.
    let mat = steel();
    let x = tet10_nodes(VERTS, |_| [0.0; 3]);
    let mut k4: BlockMatrix<10> = [[[[0.0; 3]; 3]; 10]; 10];
    let mut k = k4;
    element_stiffness::<Tet10, 10>(
        &x,
        mat.lame_lambda(),
        mat.shear_modulus(),
        &TET_4,
        0,
        &mut k4,
    )
    .unwrap();
    for rule in [TET_11_KEAST, TET_14] {
        element_stiffness::<Tet10, 10>(
            &x,
            mat.lame_lambda(),
            mat.shear_modulus(),
            &rule,
            0,
            &mut k,
        )
        .unwrap();
        let flat4: Vec<Vec<f64>> = (0..30)
            .map(|r| (0..30).map(|c| k4[r / 3][c / 3][r % 3][c % 3]).collect())
            .collect();
        let (diff, big) = max_block_diff(&k, &flat4);
        assert!(diff < 1e-12 * big, "{}: {diff:e}", rule.name);
    }
    // …and the 1-point rule is not exact (the test has teeth).
    element_stiffness::<Tet10, 10>(
        &x,
        mat.lame_lambda(),
        mat.shear_modulus(),
        &TET_1,
        0,
        &mut k,
    )
    .unwrap();
    let flat4: Vec<Vec<f64>> = (0..30)
        .map(|r| (0..30).map(|c| k4[r / 3][c / 3][r % 3][c % 3]).collect())
        .collect();
    let (diff, big) = max_block_diff(&k, &flat4);
    assert!(diff > 1e-3 * big);
}

/// Gauss–Legendre nodes and weights on [0, 1] (Newton on P_n).
fn gauss_legendre01(n: usize) -> Vec<(f64, f64)> {
    (0..n)
        .map(|i| {
            let mut x = (std::f64::consts::PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
            let mut dp = 0.0;
            for _ in 0..100 {
                let (mut p0, mut p1) = (1.0, x);
                for k in 2..=n {
                    let p2 = ((2 * k - 1) as f64 * x * p1 - (k - 1) as f64 * p0) / k as f64;
                    p0 = p1;
                    p1 = p2;
                }
                dp = n as f64 * (x * p1 - p0) / (x * x - 1.0);
                let dx = p1 / dp;
                x -= dx;
                if dx.abs() < 1e-16 {
                    break;
                }
            }
            let w = 2.0 / ((1.0 - x * x) * dp * dp);
            (0.5 * (1.0 + x), 0.5 * w)
        })
        .collect()
}

/// Collapsed (Duffy) Gauss–Legendre product rule on the reference tet, exact to degree
/// 2n − 3 in (ξ, η, ζ): an independent high-order reference.
fn duffy(n: usize, mut f: impl FnMut([f64; 3]) -> f64) -> f64 {
    let gl = gauss_legendre01(n);
    let mut s = 0.0;
    for &(u, wu) in &gl {
        for &(v, wv) in &gl {
            for &(w, ww) in &gl {
                let p = [u, v * (1.0 - u), w * (1.0 - u) * (1.0 - v)];
                s += wu * wv * ww * (1.0 - u) * (1.0 - u) * (1.0 - v) * f(p);
            }
        }
    }
    s
}

#[test]
fn duffy_reference_rule_is_exact() {
    // Sanity of the reference itself: ∫ ξ² η ζ³ = 2!·1!·3!/(6+3)! .
    let exact = 2.0 * 6.0 / 362_880.0;
    let q = duffy(6, |p| p[0] * p[0] * p[1] * p[2].powi(3));
    assert!((q - exact).abs() < 1e-13 * exact, "{q} vs {exact}");
}

fn duffy_mass(x: &[[f64; 3]; 10], rho: f64) -> [[f64; 10]; 10] {
    let mut m = [[0.0; 10]; 10];
    for a in 0..10 {
        for b in 0..10 {
            m[a][b] = duffy(8, |p| {
                let n = Tet10::values(p);
                let dn = Tet10::ref_gradients(p);
                let j = modalflex::fe::element::jacobian(x, &dn);
                rho * n[a] * n[b] * modalflex::fe::element::det3(&j)
            });
        }
    }
    m
}

#[test]
fn straight_tet10_mass_equals_closed_form() {
    let rho = 1100.0;
    let x = tet10_nodes(VERTS, |_| [0.0; 3]);
    let v = tet_volume(VERTS[0], VERTS[1], VERTS[2], VERTS[3]);
    // Closed form ρV/420 · {6, 1; −4 (own edge), −6; 32, 16 (adjacent), 8 (opposite)}.
    let mut exact = [[0.0; 10]; 10];
    let edge = |k: usize| TET10_EDGES[k - 4];
    for (a, row) in exact.iter_mut().enumerate() {
        for (b, e) in row.iter_mut().enumerate() {
            let c = match (a < 4, b < 4) {
                (true, true) => {
                    if a == b {
                        6.0
                    } else {
                        1.0
                    }
                }
                (true, false) => {
                    if edge(b).contains(&a) {
                        -4.0
                    } else {
                        -6.0
                    }
                }
                (false, true) => {
                    if edge(a).contains(&b) {
                        -4.0
                    } else {
                        -6.0
                    }
                }
                (false, false) => {
                    if a == b {
                        32.0
                    } else if edge(a).iter().any(|v| edge(b).contains(v)) {
                        16.0
                    } else {
                        8.0
                    }
                }
            };
            *e = rho * v / 420.0 * c;
        }
    }
    let dm = duffy_mass(&x, rho);
    let mut m = [[0.0; 10]; 10];
    for rule in [TET_11_KEAST, TET_14] {
        element_mass::<Tet10, 10>(&x, rho, &rule, 0, &mut m).unwrap();
        for a in 0..10 {
            for b in 0..10 {
                let tol = 1e-13 * rho * v;
                assert!(
                    (m[a][b] - exact[a][b]).abs() < tol,
                    "{} ({a},{b}): {} vs {}",
                    rule.name,
                    m[a][b],
                    exact[a][b]
                );
                assert!((dm[a][b] - exact[a][b]).abs() < tol, "duffy ({a},{b})");
            }
        }
    }
    // Teeth: the degree-2 rule is not exact for the degree-4 mass integrand.
    element_mass::<Tet10, 10>(&x, rho, &TET_4, 0, &mut m).unwrap();
    assert!((m[0][0] - exact[0][0]).abs() > 1e-3 * exact[0][0].abs());
}

#[test]
fn tet4_mass_equals_closed_form() {
    let rho = 1100.0;
    let v = tet_volume(VERTS[0], VERTS[1], VERTS[2], VERTS[3]);
    let mut m = [[0.0; 4]; 4];
    element_mass::<Tet4, 4>(&VERTS, rho, &TET_4, 0, &mut m).unwrap();
    for a in 0..4 {
        for b in 0..4 {
            let e = rho * v / 20.0 * if a == b { 2.0 } else { 1.0 };
            assert!((m[a][b] - e).abs() < 1e-14 * rho * v);
        }
    }
}

/// Max |M₁₄ − M_ref| / max |M_ref| for a Tet10 curved by `amp · curved`.
fn curved_mass_error(amp: f64) -> f64 {
    let rho = 1000.0;
    let x = tet10_nodes(VERTS, |p| curved(p).map(|c| c * amp));
    let dm = duffy_mass(&x, rho);
    let mut m = [[0.0; 10]; 10];
    element_mass::<Tet10, 10>(&x, rho, &TET_14, 0, &mut m).unwrap();
    let big = dm.iter().flatten().fold(0.0_f64, |a, v| a.max(v.abs()));
    let mut worst: f64 = 0.0;
    for a in 0..10 {
        for b in 0..10 {
            worst = worst.max((m[a][b] - dm[a][b]).abs());
        }
    }
    worst / big
}

#[test]
fn curved_tet10_mass_close_to_high_order_reference_and_volume_exact() {
    // Curved: det J is cubic, the mass integrand degree 7 — the 14-point rule is not exact
    // but close, with an error that vanishes like the square of the curvature; the volume
    // (degree 3) is exact.
    let rho = 1000.0;
    let x = tet10_nodes(VERTS, curved);
    let v14 = element_volume::<Tet10, 10>(&x, &TET_14, 0).unwrap();
    let vref = duffy(8, |p| {
        modalflex::fe::element::det3(&modalflex::fe::element::jacobian(
            &x,
            &Tet10::ref_gradients(p),
        ))
    });
    assert!((v14 - vref).abs() < 1e-14 * vref, "{v14} vs {vref}");
    let straight = tet_volume(VERTS[0], VERTS[1], VERTS[2], VERTS[3]);
    assert!(
        (v14 - straight).abs() > 1e-4 * straight,
        "the element is really curved"
    );
    let mut m = [[0.0; 10]; 10];
    element_mass::<Tet10, 10>(&x, rho, &TET_14, 0, &mut m).unwrap();
    let total: f64 = m.iter().flatten().sum();
    assert!(
        (total - rho * v14).abs() < 1e-13 * rho * v14,
        "Σ M = ρV (pointwise exact)"
    );
    let e1 = curved_mass_error(1.0);
    let e2 = curved_mass_error(0.5);
    assert!(e1 < 2e-3, "14-point vs reference on a curved Tet10: {e1:e}");
    assert!(
        e1 > 1e-8,
        "not exact on curved elements (else the reference is suspicious)"
    );
    assert!(
        e2 < e1 / 3.0,
        "error should shrink ~quadratically with curvature: {e1:e} -> {e2:e}"
    );
}

#[test]
fn inverted_tet4_and_curved_inverted_tet10_report_bad_jacobian() {
    let mut inv = VERTS;
    inv.swap(0, 1);
    let mut k4: BlockMatrix<4> = [[[[0.0; 3]; 3]; 4]; 4];
    let e = element_stiffness::<Tet4, 4>(&inv, 1.0, 1.0, &TET_1, 42, &mut k4).unwrap_err();
    assert!(
        matches!(e, FeError::BadJacobian { element: 42, point: 0, det_j } if det_j < 0.0),
        "{e}"
    );
    // A Tet10 whose vertices are fine but whose midside node (edge 01) is pulled across the
    // element: the Jacobian turns negative inside.
    let mut x = tet10_nodes(VERTS, |_| [0.0; 3]);
    x[4] = [x[4][0] + 0.1, x[4][1] + 1.2, x[4][2] + 0.9];
    assert!(tet_volume(x[0], x[1], x[2], x[3]) > 0.0);
    let e = element_volume::<Tet10, 10>(&x, &TET_14, 7).unwrap_err();
    assert!(
        matches!(e, FeError::BadJacobian { element: 7, det_j, .. } if det_j <= 0.0),
        "{e}"
    );
    let msg = e.to_string();
    assert!(msg.contains("element 7"), "{msg}");
    let mut m = [[0.0; 10]; 10];
    assert!(element_mass::<Tet10, 10>(&x, 1.0, &TET_14, 7, &mut m).is_err());
}

#[test]
fn all_rules_integrate_volume_of_straight_elements() {
    let v = tet_volume(VERTS[0], VERTS[1], VERTS[2], VERTS[3]);
    let x = tet10_nodes(VERTS, |_| [0.0; 3]);
    let rules: [TetRule; 4] = modalflex::fe::quadrature::ALL_RULES;
    for rule in rules {
        let v4 = element_volume::<Tet4, 4>(&VERTS, &rule, 0).unwrap();
        let v10 = element_volume::<Tet10, 10>(&x, &rule, 0).unwrap();
        assert!(
            (v4 - v).abs() < 1e-15 && (v10 - v).abs() < 1e-14,
            "{}",
            rule.name
        );
    }
}
