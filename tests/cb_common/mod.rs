//! Dense references for the Craig–Bampton tests, sharing no code with `craig_bampton.rs`:
//! spiders as explicit constraint rows on [u; u_B], Guyan shapes from the dense KKT system,
//! fixed-interface modes in the null space of the constraints (full QR), everything by dense
//! linear algebra on the same assembled K and M.
#![allow(dead_code)]

use faer::linalg::solvers::Solve;
use faer::{Mat, Side};
use modalflex::fe::{AssemblyPlan, DofMap, Material};
use modalflex::mesh::TetMesh;
use modalflex::modal::interface::{InterfaceInfo, Spider};

/// Free-free K, M of a mesh as dense matrices.
pub fn dense_km(mesh: &TetMesh, mat: &Material) -> (Mat<f64>, Mat<f64>) {
    let dm = DofMap::all_free(mesh.n_nodes());
    let (k, m) = AssemblyPlan::new(mesh, &dm).unwrap().assemble(mat).unwrap();
    (k.as_ref().to_dense(), m.as_ref().to_dense())
}

/// u_s = u_m + θ × (x_s − x_m), written out independently of `InterfaceInfo::rigid_map`.
fn g_matrix(x: [f64; 3], p: [f64; 3]) -> [[f64; 6]; 3] {
    let (rx, ry, rz) = (x[0] - p[0], x[1] - p[1], x[2] - p[2]);
    // θ × r = (θy rz − θz ry, θz rx − θx rz, θx ry − θy rx)
    [
        [1.0, 0.0, 0.0, 0.0, rz, -ry],
        [0.0, 1.0, 0.0, -rz, 0.0, rx],
        [0.0, 0.0, 1.0, ry, -rx, 0.0],
    ]
}

/// Constraint rows C_u u + C_B u_B = 0 of all spiders (RBE2: u_s − G_s u_m; RBE3:
/// (BᵀWB)⁻¹BᵀW u_S − u_m).
pub fn constraints(nodes: &[[f64; 3]], itfs: &[InterfaceInfo]) -> (Mat<f64>, Mat<f64>) {
    let n = 3 * nodes.len();
    let nb = 6 * itfs.len();
    let rows: usize = itfs
        .iter()
        .map(|i| match i.spider {
            Spider::Rigid => 3 * i.slave_nodes.len(),
            Spider::Distributed => 6,
        })
        .sum();
    let mut cu = Mat::<f64>::zeros(rows, n);
    let mut cb = Mat::<f64>::zeros(rows, nb);
    let mut r = 0;
    for (k, itf) in itfs.iter().enumerate() {
        match itf.spider {
            Spider::Rigid => {
                for &s in &itf.slave_nodes {
                    let g = g_matrix(nodes[s], itf.position);
                    for c in 0..3 {
                        cu[(r, 3 * s + c)] = 1.0;
                        for j in 0..6 {
                            cb[(r, 6 * k + j)] = -g[c][j];
                        }
                        r += 1;
                    }
                }
            }
            Spider::Distributed => {
                let ns = itf.slave_nodes.len();
                let mut btwb = Mat::<f64>::zeros(6, 6);
                let mut btw = Mat::<f64>::zeros(6, 3 * ns);
                for (a, &s) in itf.slave_nodes.iter().enumerate() {
                    let g = g_matrix(nodes[s], itf.position);
                    let w = itf.weights[a];
                    for c in 0..3 {
                        for i in 0..6 {
                            btw[(i, 3 * a + c)] = g[c][i] * w;
                            for j in 0..6 {
                                btwb[(i, j)] += g[c][i] * w * g[c][j];
                            }
                        }
                    }
                }
                let inv = btwb.partial_piv_lu().solve(Mat::<f64>::identity(6, 6));
                let a = &inv * &btw;
                for i in 0..6 {
                    for (aa, &s) in itf.slave_nodes.iter().enumerate() {
                        for c in 0..3 {
                            cu[(r + i, 3 * s + c)] = a[(i, 3 * aa + c)];
                        }
                    }
                    cb[(r + i, 6 * k + i)] = -1.0;
                }
                r += 6;
            }
        }
    }
    (cu, cb)
}

/// The dense Craig–Bampton reference: (K_r, M_r, fixed-interface eigenvalues) with the modes
/// below `max_hz`, each fixed-interface mode's sign chosen so that its largest |entry| of
/// M_bq is positive (the same convention is applied to the body under test).
pub struct DenseCb {
    pub k_r: Mat<f64>,
    pub m_r: Mat<f64>,
    pub lambda: Vec<f64>,
    /// Guyan shapes (3n × n_B) of the full DOFs.
    pub guyan: Mat<f64>,
}

pub fn dense_cb(
    k: &Mat<f64>,
    m: &Mat<f64>,
    nodes: &[[f64; 3]],
    itfs: &[InterfaceInfo],
    max_hz: f64,
) -> DenseCb {
    let n = k.nrows();
    let (cu, cb) = constraints(nodes, itfs);
    let nc = cu.nrows();
    let nb = cb.ncols();
    // KKT [[K, Cuᵀ], [Cu, 0]] [u; μ] = [0; −C_B e_k].
    let kkt = Mat::<f64>::from_fn(n + nc, n + nc, |i, j| match (i < n, j < n) {
        (true, true) => k[(i, j)],
        (true, false) => cu[(j - n, i)],
        (false, true) => cu[(i - n, j)],
        (false, false) => 0.0,
    });
    let rhs = Mat::<f64>::from_fn(n + nc, nb, |i, j| if i < n { 0.0 } else { -cb[(i - n, j)] });
    let sol = kkt.partial_piv_lu().solve(&rhs);
    let guyan = sol.get(..n, ..).to_owned();
    // Null space of Cu: the last n − nc columns of the full Q of Cuᵀ.
    let q = cu.transpose().to_owned().qr().compute_Q();
    let z = q.get(.., nc..).to_owned();
    let kz = z.transpose() * k * &z;
    let mz = z.transpose() * m * &z;
    // The inverse pencil M y = μ K y (μ = 1/λ) by Cholesky reduction with K: its largest μ,
    // the low modes wanted, come out to relative rounding ~ε (a reduction with M would give
    // them only to ε·λ_max/λ).
    let l = kz.llt(Side::Lower).unwrap().L().to_owned();
    let mut c = mz.clone();
    l.solve_lower_triangular_in_place(c.as_mut());
    let mut c = c.transpose().to_owned();
    l.solve_lower_triangular_in_place(c.as_mut());
    let nz = c.nrows();
    let c = Mat::<f64>::from_fn(nz, nz, |i, j| 0.5 * (c[(i, j)] + c[(j, i)]));
    let evd = c.self_adjoint_eigen(Side::Lower).unwrap();
    let lam_c = (2.0 * std::f64::consts::PI * max_hz).powi(2);
    // Descending μ = ascending λ.
    let keep: Vec<usize> = (0..nz)
        .rev()
        .filter(|&i| 1.0 / evd.S()[i] < lam_c)
        .collect();
    let mut y = evd.U().to_owned();
    l.transpose().solve_upper_triangular_in_place(y.as_mut());
    // y is K-orthonormal (yᵀKy = 1); M-normalise: yᵀMy = μ.
    for j in 0..nz {
        let s = evd.S()[j].sqrt();
        for i in 0..nz {
            y[(i, j)] /= s;
        }
    }
    let yk = Mat::<f64>::from_fn(nz, keep.len(), |i, j| y[(i, keep[j])]);
    // One dense subspace-iteration step with Rayleigh–Ritz (kz⁻¹ mz Y), which takes the
    // dense EVD's rounding out of the vectors.
    let w = kz.llt(Side::Lower).unwrap().solve(&mz * &yk);
    let a = w.transpose() * &kz * &w;
    let b = w.transpose() * &mz * &w;
    let nk = keep.len();
    let sym = |x: &Mat<f64>| Mat::<f64>::from_fn(nk, nk, |i, j| 0.5 * (x[(i, j)] + x[(j, i)]));
    let lb = sym(&b).llt(Side::Lower).unwrap().L().to_owned();
    let mut ca = sym(&a);
    lb.solve_lower_triangular_in_place(ca.as_mut());
    let mut ca = ca.transpose().to_owned();
    lb.solve_lower_triangular_in_place(ca.as_mut());
    let ca = sym(&ca);
    let e2 = ca.self_adjoint_eigen(Side::Lower).unwrap();
    let mut cvec = e2.U().to_owned();
    lb.transpose()
        .solve_upper_triangular_in_place(cvec.as_mut());
    let nq = nk;
    let refined: Vec<f64> = (0..nq).map(|i| e2.S()[i]).collect();
    let phi = &z * (&w * &cvec);
    let kbb = guyan.transpose() * k * &guyan;
    let mbb = guyan.transpose() * m * &guyan;
    let mut mbq = guyan.transpose() * m * &phi;
    for j in 0..nq {
        let s = sign_of_largest(mbq.col(j).iter().copied());
        for i in 0..nb {
            mbq[(i, j)] *= s;
        }
    }
    let nr = nb + nq;
    let mut k_r = Mat::<f64>::zeros(nr, nr);
    let mut m_r = Mat::<f64>::zeros(nr, nr);
    for i in 0..nb {
        for j in 0..nb {
            k_r[(i, j)] = kbb[(i, j)];
            m_r[(i, j)] = mbb[(i, j)];
        }
        for j in 0..nq {
            m_r[(i, nb + j)] = mbq[(i, j)];
            m_r[(nb + j, i)] = mbq[(i, j)];
        }
    }
    let lambda = refined;
    for (j, &l) in lambda.iter().enumerate() {
        k_r[(nb + j, nb + j)] = l;
        m_r[(nb + j, nb + j)] = 1.0;
    }
    DenseCb {
        k_r,
        m_r,
        lambda,
        guyan,
    }
}

/// +1 or −1: the sign of the first entry larger than 1e-3 of the largest magnitude (robust to
/// the exact ± ties that a symmetric pair of interfaces produces).
pub fn sign_of_largest(v: impl Iterator<Item = f64>) -> f64 {
    let v: Vec<f64> = v.collect();
    let big = v.iter().fold(0.0f64, |a, x| a.max(x.abs()));
    let first = v
        .iter()
        .copied()
        .find(|x| x.abs() > 1e-3 * big)
        .unwrap_or(0.0);
    if first < 0.0 { -1.0 } else { 1.0 }
}

/// The body's M_r, K_r with each modal coordinate's sign normalised like [`dense_cb`].
pub fn sign_normalised(
    k_r: faer::MatRef<'_, f64>,
    m_r: faer::MatRef<'_, f64>,
    nb: usize,
) -> (Mat<f64>, Mat<f64>) {
    let nr = k_r.nrows();
    let s: Vec<f64> = (0..nr)
        .map(|j| {
            if j < nb {
                1.0
            } else {
                sign_of_largest((0..nb).map(|i| m_r[(i, j)]))
            }
        })
        .collect();
    (
        Mat::<f64>::from_fn(nr, nr, |i, j| s[i] * s[j] * k_r[(i, j)]),
        Mat::<f64>::from_fn(nr, nr, |i, j| s[i] * s[j] * m_r[(i, j)]),
    )
}

/// max_ij |a_ij − b_ij| / sqrt(|d_i d_j|), d = diag of `b` (a unit-consistent relative
/// difference for matrices mixing m, rad and modal coordinates).
pub fn scaled_diff(a: &Mat<f64>, b: &Mat<f64>) -> f64 {
    assert_eq!((a.nrows(), a.ncols()), (b.nrows(), b.ncols()));
    let d: Vec<f64> = (0..b.nrows())
        .map(|i| b[(i, i)].abs().max(1e-300))
        .collect();
    let mut worst = 0.0f64;
    for i in 0..a.nrows() {
        for j in 0..a.ncols() {
            worst = worst.max((a[(i, j)] - b[(i, j)]).abs() / (d[i] * d[j]).sqrt());
        }
    }
    worst
}

/// Where [`scaled_diff`] is largest: (i, j, a_ij, b_ij).
pub fn worst_entry(a: &Mat<f64>, b: &Mat<f64>) -> (usize, usize, f64, f64) {
    let d: Vec<f64> = (0..b.nrows())
        .map(|i| b[(i, i)].abs().max(1e-300))
        .collect();
    let mut best = (0, 0, 0.0, 0.0, -1.0);
    for i in 0..a.nrows() {
        for j in 0..a.ncols() {
            let e = (a[(i, j)] - b[(i, j)]).abs() / (d[i] * d[j]).sqrt();
            if e > best.4 {
                best = (i, j, a[(i, j)], b[(i, j)], e);
            }
        }
    }
    (best.0, best.1, best.2, best.3)
}

/// The leading r × c block.
pub fn sub(a: &Mat<f64>, r: usize, c: usize) -> Mat<f64> {
    a.get(..r, ..c).to_owned()
}
