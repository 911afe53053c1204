//! What the Craig–Bampton bodies must show: the bone interface alone is a clamp,
//! statics are exact, free-free modes and interface FRFs match the full model, mass
//! properties match the mesh and closed forms, the material rescale equals a fresh reduction,
//! modes can be disabled.
// Index loops mirror the tensor notation (a, b: components).
#![allow(clippy::needless_range_loop)]

mod cb_common;

use cb_common::*;
use faer::Mat;
use modalflex::fe::{AssemblyPlan, DofMap, Material};
use modalflex::mesh::generate::{BoxSpec, TubeSpec, box_mesh, tube};
use modalflex::mesh::{ElementOrder, TetMesh};
use modalflex::modal::build::{ReduceOptions, reduce_mesh};
use modalflex::modal::damping::Damping;
use modalflex::modal::eigen::{self, EigenOptions, ModeSelection};
use modalflex::modal::frf::{FullModel, frf_errors, reduced_receptance};
use modalflex::modal::interface::InterfaceSpec;

const OD: f64 = 0.018;
const ID: f64 = 0.008;
const LEN: f64 = 0.025;
const DUMMY: &str = "sector:-36.87,36.87,0.0095,0.0155";

fn small_tube() -> TetMesh {
    tube(&TubeSpec {
        outer_diameter: OD,
        inner_diameter: ID,
        length: LEN,
        size: 0.004,
        order: ElementOrder::Tet10,
    })
    .unwrap()
}

fn itfs(names: &[&str]) -> Vec<InterfaceSpec> {
    names
        .iter()
        .map(|t| InterfaceSpec::parse(t).unwrap())
        .collect()
}

fn patches() -> Vec<(String, String)> {
    vec![("dummy".into(), DUMMY.into())]
}

fn opts(max_hz: f64) -> ReduceOptions {
    ReduceOptions {
        max_freq_hz: max_hz,
        ..Default::default()
    }
}

fn full_km(
    mesh: &TetMesh,
    mat: &Material,
) -> (
    faer::sparse::SparseColMat<usize, f64>,
    faer::sparse::SparseColMat<usize, f64>,
) {
    AssemblyPlan::new(mesh, &DofMap::all_free(mesh.n_nodes()))
        .unwrap()
        .assemble(mat)
        .unwrap()
}

#[test]
fn bone_interface_alone_is_the_clamped_bore() {
    let mesh = small_tube();
    let mat = Material::new(1e6, 0.45, 1050.0).unwrap();
    let body = reduce_mesh(&mesh, &mat, &[], &itfs(&["bone=bore:rigid"]), &opts(1500.0)).unwrap();
    let dm = DofMap::fixing_sets(&mesh, &["bore"]).unwrap();
    let (k, m) = AssemblyPlan::new(&mesh, &dm)
        .unwrap()
        .assemble(&mat)
        .unwrap();
    let modes = eigen::solve(
        k.as_ref(),
        m.as_ref(),
        ModeSelection::BelowFrequency { max_hz: 1500.0 },
        &EigenOptions::default(),
    )
    .unwrap();
    assert!(modes.len() >= 4, "{} clamped modes", modes.len());
    assert_eq!(body.n_modes(), modes.len());
    assert_eq!(body.sturm_count(), modes.sturm_count);
    for (a, b) in body
        .fixed_interface_frequencies_hz()
        .iter()
        .zip(modes.frequencies_hz())
    {
        assert!((a - b).abs() <= 1e-8 * b, "{a} vs {b} Hz");
    }
    // The bore master sits on the axis.
    let p = body.interfaces()[0].position;
    assert!(
        p[0].abs() < 1e-12 && p[1].abs() < 1e-12 && (p[2] - LEN / 2.0).abs() < 1e-12,
        "{p:?}"
    );
}

/// H_r vs H_f at 0 Hz, undamped: the static interface flexibilities (1e-9 rel).
#[test]
fn statics_are_exact() {
    let mesh = small_tube();
    let mat = Material::new(1e6, 0.45, 1050.0).unwrap();
    let body = reduce_mesh(
        &mesh,
        &mat,
        &patches(),
        &itfs(&["bone=bore:rigid", "dummy=dummy:distributed"]),
        &opts(800.0),
    )
    .unwrap();
    let (k, m) = full_km(&mesh, &mat);
    let full = FullModel::new(k.as_ref(), m.as_ref(), mesh.nodes(), body.interfaces()).unwrap();
    let none = Damping::LossFactor { eta: 0.0 };
    for (fixed, loaded) in [(0usize, 1usize), (1, 0)] {
        let dofs: Vec<usize> = (6 * loaded..6 * loaded + 6).collect();
        let hr = reduced_receptance(&body, &[fixed], &dofs, &[0.0], &none).unwrap();
        let hf = full.receptance(&[fixed], &dofs, &[0.0], &none).unwrap();
        let worst = frf_errors(&hr, &hf).max_entry_error;
        assert!(
            worst < 1e-9,
            "hold {fixed}, load {loaded}: static flexibility differs by {worst:e}"
        );
        assert!(hf[0][(0, 0)].re > 0.0 && hf[0][(0, 0)].im == 0.0);
    }
}

#[test]
fn free_free_modes_match_the_full_model() {
    let mesh = small_tube();
    let mat = Material::new(2e5, 0.45, 1050.0).unwrap();
    let cutoff = 1500.0;
    // Bone RBE2, dummy RBE3: worst free-free error 0.46 % (mode 31 of 83 below 900 Hz, at
    // 569 Hz). With a rigid (RBE2) dummy patch the same mesh gives 0.503 % on one mode at
    // 570 Hz: the patch's rigidity loads the interface strongly and CB converges slower.
    let body = reduce_mesh(
        &mesh,
        &mat,
        &patches(),
        &itfs(&["bone=bore:rigid", "dummy=dummy:distributed"]),
        &opts(cutoff),
    )
    .unwrap();
    let (k, m) = full_km(&mesh, &mat);
    let full = FullModel::new(k.as_ref(), m.as_ref(), mesh.nodes(), body.interfaces()).unwrap();
    let (kh, mh) = full.matrices();
    let fm = eigen::solve(
        kh,
        mh,
        ModeSelection::BelowFrequency {
            max_hz: 0.6 * cutoff,
        },
        &EigenOptions::default(),
    )
    .unwrap();
    let ff = fm.frequencies_hz();
    let fr = body.orthonormal_frequencies_hz();
    assert!(
        ff.len() >= 30,
        "{} full modes below {} Hz",
        ff.len(),
        0.6 * cutoff
    );
    for j in 0..6 {
        assert!(
            ff[j] < 1e-2 && fr[j] < 1e-2,
            "rigid mode {j}: full {} reduced {} Hz",
            ff[j],
            fr[j]
        );
    }
    let mut worst = 0.0f64;
    for j in 6..ff.len() {
        let e = (fr[j] - ff[j]) / ff[j];
        assert!(
            e >= -1e-9,
            "reduced mode {j} below the full one ({} < {} Hz)",
            fr[j],
            ff[j]
        );
        worst = worst.max(e);
    }
    assert!(worst < 5e-3, "free-free frequency error {worst:e}");
    eprintln!(
        "{} modes below {} Hz, worst rel. error {worst:.2e}",
        ff.len() - 6,
        0.6 * cutoff
    );
}

#[test]
fn interface_frfs_match_the_full_model_and_improve_with_the_cutoff() {
    let mesh = tube(&TubeSpec {
        outer_diameter: OD,
        inner_diameter: ID,
        length: LEN,
        size: 0.005,
        order: ElementOrder::Tet10,
    })
    .unwrap();
    let mat = Material::new(1e6, 0.45, 1050.0).unwrap();
    let body = reduce_mesh(
        &mesh,
        &mat,
        &patches(),
        &itfs(&["bone=bore:rigid", "dummy=dummy:rigid"]),
        &opts(1500.0),
    )
    .unwrap();
    let (k, m) = full_km(&mesh, &mat);
    let full = FullModel::new(k.as_ref(), m.as_ref(), mesh.nodes(), body.interfaces()).unwrap();
    let eta = Damping::LossFactor { eta: 0.1 };
    let freqs: Vec<f64> = (0..25).map(|i| 10.0 + 20.0 * i as f64).collect();
    // (a) Bone held (the wobbling mass on its bone): every dummy driving-point and transfer FRF.
    let dummy: Vec<usize> = (6..12).collect();
    let hf = full.receptance(&[0], &dummy, &freqs, &eta).unwrap();
    let held = frf_errors(
        &reduced_receptance(&body, &[0], &dummy, &freqs, &eta).unwrap(),
        &hf,
    );
    // (b) Free-free, all 12 interface DOFs.
    let all: Vec<usize> = (0..12).collect();
    let hf_free = full.receptance(&[], &all, &freqs, &eta).unwrap();
    let free = frf_errors(
        &reduced_receptance(&body, &[], &all, &freqs, &eta).unwrap(),
        &hf_free,
    );
    eprintln!("bone held: {held:?}\nfree-free: {free:?}");
    // The headline (normwise over the interface receptance matrix) within 1 %; measured
    // 0.77 % held and 0.13 % free-free. Entrywise, relative to the local driving points,
    // the error peaks at driving-point antiresonances: measured 1.2 % held, 4.1 % free-free
    // (free-free, a constant residual of the inertia-relief loads, see the README).
    assert!(held.max_rel_error < 1e-2, "bone held: {held:?}");
    assert!(free.max_rel_error < 1e-2, "free-free: {free:?}");
    assert!(held.rms_entry_error < 1e-2 && free.rms_entry_error < 1e-2);
    // Lower cutoffs (disabled modes = nested reductions): the error grows as modes go.
    let mut last = held.max_rel_error;
    for c in [1000.0, 700.0, 400.0] {
        let b = body.without_modes_in_range(c, f64::INFINITY).unwrap();
        let e = frf_errors(
            &reduced_receptance(&b, &[0], &dummy, &freqs, &eta).unwrap(),
            &hf,
        );
        assert!(
            e.max_rel_error >= last,
            "cutoff {c} Hz: {e:?} below the error at a higher cutoff ({last:e})"
        );
        last = e.max_rel_error;
    }
}

/// ∫ρ, ∫ρx, ∫ρ x xᵀ over straight tetrahedra in closed form (vertices only).
fn exact_moments(mesh: &TetMesh, rho: f64) -> (f64, [f64; 3], [[f64; 3]; 3]) {
    let (mut m, mut s, mut q) = (0.0, [0.0; 3], [[0.0; 3]; 3]);
    for e in 0..mesh.n_elements() {
        let v: Vec<[f64; 3]> = mesh.element(e)[..4]
            .iter()
            .map(|&n| mesh.nodes()[n])
            .collect();
        let vol = mesh.vertex_volume(e);
        let sum: [f64; 3] = std::array::from_fn(|i| v.iter().map(|p| p[i]).sum());
        m += rho * vol;
        for i in 0..3 {
            s[i] += rho * vol * sum[i] / 4.0;
            for j in 0..3 {
                let pp: f64 = v.iter().map(|p| p[i] * p[j]).sum();
                q[i][j] += rho * vol / 20.0 * (pp + sum[i] * sum[j]);
            }
        }
    }
    (m, s, q)
}

#[test]
fn mass_properties_match_the_mesh_and_the_hollow_cylinder() {
    let mat = Material::new(1e6, 0.45, 1050.0).unwrap();
    // Straight Tet10 box, shifted off the origin: exact integrals.
    let mut mesh = box_mesh(&BoxSpec {
        lx: 0.03,
        ly: 0.02,
        lz: 0.012,
        size: 0.006,
        order: ElementOrder::Tet10,
    })
    .unwrap();
    let shifted: Vec<[f64; 3]> = mesh
        .nodes()
        .iter()
        .map(|p| [p[0] + 0.011, p[1] - 0.004, p[2] + 0.02])
        .collect();
    mesh = TetMesh::new(shifted, mesh.order(), mesh.elements().to_vec())
        .map(|mut m2| {
            for (k, v) in mesh.node_sets() {
                m2.insert_node_set(k, v.clone());
            }
            m2
        })
        .unwrap();
    let body = reduce_mesh(
        &mesh,
        &mat,
        &[],
        &itfs(&["a=xmin", "b=xmax:distributed"]),
        &opts(1500.0),
    )
    .unwrap();
    let (m, s, q) = exact_moments(&mesh, mat.density);
    let c = s.map(|v| v / m);
    assert!((body.mass_kg() - m).abs() <= 1e-10 * m);
    for i in 0..3 {
        assert!(
            (body.center_of_mass()[i] - c[i]).abs() <= 1e-10 * 0.03,
            "CoM {i}"
        );
    }
    let j = body.inertia_about_com();
    let tr: f64 = (0..3).map(|i| q[i][i] - m * c[i] * c[i]).sum();
    for a in 0..3 {
        for b in 0..3 {
            let qc = q[a][b] - m * c[a] * c[b];
            let want = if a == b { tr - qc } else { -qc };
            assert!(
                (j[a][b] - want).abs() <= 1e-10 * tr,
                "J[{a}][{b}] {} vs {want}",
                j[a][b]
            );
        }
    }
    // Invariants: I1 = m, I2 = m c, I3 = I4 = 0 (mean axis), I6 = I, I7 = J_C + parallel axis.
    let inv = body.inertia_invariants().unwrap();
    assert!((inv.i1 - m).abs() <= 1e-10 * m);
    for i in 0..3 {
        assert!((inv.i2[i] - s[i]).abs() <= 1e-10 * m * 0.03);
    }
    let ne = inv.n_modes;
    assert_eq!(ne, body.n_coordinates() - 6);
    let phi_scale = 1.0 / m.sqrt();
    for jm in 0..ne {
        for i in 0..3 {
            assert!(
                inv.i3[jm][i].abs() < 1e-9 * m.sqrt(),
                "I3[{jm}] = {:?}",
                inv.i3[jm]
            );
            assert!(
                inv.i4[jm][i].abs() < 1e-9 * m.sqrt() * 0.05,
                "I4[{jm}] = {:?}",
                inv.i4[jm]
            );
        }
        for k in 0..ne {
            let want = if jm == k { 1.0 } else { 0.0 };
            assert!((inv.i6[jm * ne + k] - want).abs() < 1e-9);
        }
    }
    let _ = phi_scale;
    for a in 0..3 {
        for b in 0..3 {
            let want = q[a][b];
            let i7_ab = if a == b {
                (0..3).map(|i| q[i][i]).sum::<f64>()
            } else {
                0.0
            } - want;
            assert!(
                (inv.i7[a][b] - i7_ab).abs() <= 1e-10 * tr * 10.0,
                "I7[{a}][{b}]"
            );
        }
    }
    // I5, I8, I9 against a direct Σ m_pq evaluation from the orthonormal shapes.
    let shapes = body
        .orthonormal_shapes(&(6..body.n_coordinates()).collect::<Vec<_>>())
        .unwrap();
    let (_, mfull) = full_km(&mesh, &mat);
    let md = mfull.as_ref().to_dense();
    let nn = mesh.n_nodes();
    let mnode = Mat::<f64>::from_fn(nn, nn, |p, qq| md[(3 * p, 3 * qq)]);
    let comp = |a: usize| Mat::<f64>::from_fn(nn, ne, |p, jj| shapes[(3 * p + a, jj)]);
    let u: Vec<Mat<f64>> = (0..3).map(comp).collect();
    let g = |b: usize, cc: usize| u[b].transpose() * &mnode * &u[cc];
    let gs: Vec<Mat<f64>> = (0..9).map(|bc| g(bc / 3, bc % 3)).collect();
    let x = Mat::<f64>::from_fn(nn, 3, |p, a| mesh.nodes()[p][a]);
    for jm in [0, ne / 2, ne - 1] {
        for k in [0, 1, ne - 1] {
            let i5 = inv.i5(jm, k);
            let want = [
                gs[5][(jm, k)] - gs[7][(jm, k)],
                gs[6][(jm, k)] - gs[2][(jm, k)],
                gs[1][(jm, k)] - gs[3][(jm, k)],
            ];
            for a in 0..3 {
                assert!(
                    (i5[a] - want[a]).abs() < 1e-9,
                    "I5[{jm},{k}][{a}] {} vs {}",
                    i5[a],
                    want[a]
                );
            }
            let i9 = inv.i9(jm, k);
            let tr = gs[0][(jm, k)] + gs[4][(jm, k)] + gs[8][(jm, k)];
            for a in 0..3 {
                for b in 0..3 {
                    let want = if a == b { tr } else { 0.0 } - gs[3 * b + a][(jm, k)];
                    assert!((i9[a][b] - want).abs() < 1e-9, "I9");
                }
            }
        }
        // I8_j[a][b] = ∫ρ φ_ja x_b − δ_ab ∫ρ x·φ_j.
        let p = x.transpose() * &mnode * Mat::<f64>::from_fn(nn, 3, |pp, a| u[a][(pp, jm)]); // p[(b, a)] = ∫ρ x_b φ_a
        let tr = p[(0, 0)] + p[(1, 1)] + p[(2, 2)];
        for a in 0..3 {
            for b in 0..3 {
                let want = p[(b, a)] - if a == b { tr } else { 0.0 };
                assert!(
                    (inv.i8[jm][a][b] - want).abs() < 1e-9 * m.sqrt() * 0.05,
                    "I8"
                );
            }
        }
    }

    // Tube: the hollow cylinder's closed forms to mesh accuracy (curved Tet10).
    let mesh = small_tube();
    let body = reduce_mesh(&mesh, &mat, &[], &itfs(&["bone=bore"]), &opts(1500.0)).unwrap();
    let (ro, ri) = (OD / 2.0, ID / 2.0);
    let mass = mat.density * std::f64::consts::PI * (ro * ro - ri * ri) * LEN;
    let jz = mass * (ro * ro + ri * ri) / 2.0;
    let jx = mass * (3.0 * (ro * ro + ri * ri) + LEN * LEN) / 12.0;
    let rel = |a: f64, b: f64| (a - b).abs() / b;
    assert!(
        rel(body.mass_kg(), mass) < 2e-3,
        "mass {} vs {mass}",
        body.mass_kg()
    );
    let j = body.inertia_about_com();
    assert!(
        rel(j[2][2], jz) < 4e-3 && rel(j[0][0], jx) < 4e-3 && rel(j[1][1], jx) < 4e-3,
        "{j:?} vs {jx} {jz}"
    );
    assert!(j[0][1].abs() < 1e-9 * jz && j[0][2].abs() < 1e-9 * jz);
    let c = body.center_of_mass();
    assert!(
        c[0].abs() < 1e-12 && c[1].abs() < 1e-12 && (c[2] - LEN / 2.0).abs() < 1e-12,
        "{c:?}"
    );
}

#[test]
fn material_rescale_equals_a_fresh_reduction() {
    let mesh = small_tube();
    let mat = Material::new(1e6, 0.45, 1050.0).unwrap();
    let specs = itfs(&["bone=bore:rigid", "dummy=dummy:rigid"]);
    let body = reduce_mesh(&mesh, &mat, &patches(), &specs, &opts(1500.0)).unwrap();
    let (e2, r2) = (3.1e5, 1210.0);
    let t = std::time::Instant::now();
    let scaled = body.with_material(e2, r2).unwrap();
    let dt = t.elapsed();
    // Same modes below the *rescaled* cutoff: the fresh reduction at cutoff × √((E'/E)/(ρ'/ρ)).
    let f = ((e2 / 1e6) / (r2 / 1050.0)).sqrt();
    let fresh = reduce_mesh(
        &mesh,
        &Material::new(e2, 0.45, r2).unwrap(),
        &patches(),
        &specs,
        &opts(1500.0 * f),
    )
    .unwrap();
    assert_eq!(scaled.n_modes(), fresh.n_modes());
    for (a, b) in scaled
        .fixed_interface_eigenvalues()
        .iter()
        .zip(fresh.fixed_interface_eigenvalues())
    {
        assert!((a - b).abs() <= 1e-10 * b, "{a} vs {b}");
    }
    let nb = body.n_boundary();
    let (ks, ms) = sign_normalised(scaled.stiffness_matrix(), scaled.mass_matrix(), nb);
    let (kf, mf) = sign_normalised(fresh.stiffness_matrix(), fresh.mass_matrix(), nb);
    let (dk, dm) = (scaled_diff(&ks, &kf), scaled_diff(&ms, &mf));
    assert!(dk < 1e-10 && dm < 1e-9, "K_r {dk:e}, M_r {dm:e}");
    for (a, b) in scaled.orthonormal_eigenvalues()[6..]
        .iter()
        .zip(&fresh.orthonormal_eigenvalues()[6..])
    {
        assert!((a - b).abs() <= 1e-9 * b, "orthonormal {a} vs {b}");
    }
    assert!((scaled.mass_kg() - fresh.mass_kg()).abs() <= 1e-12 * fresh.mass_kg());
    let x = scaled.orthonormal_basis();
    let xtmx = x.transpose() * scaled.mass_matrix() * x;
    for i in 0..xtmx.nrows() {
        assert!((xtmx[(i, i)] - 1.0).abs() < 1e-9);
    }
    // Shapes: constraint modes unchanged, fixed-interface modes × 1/√(ρ'/ρ).
    let s0 = body.cb_shape(nb).unwrap();
    let s1 = scaled.cb_shape(nb).unwrap();
    let ratio = (r2 / 1050.0f64).sqrt();
    assert!(
        s0.iter()
            .zip(&s1)
            .all(|(a, b)| (a / ratio - b).abs() <= 1e-15 * a.abs().max(1e-300) + 1e-300)
    );
    assert_eq!(body.cb_shape(0).unwrap(), scaled.cb_shape(0).unwrap());
    eprintln!(
        "with_material took {dt:?} for n_r = {}",
        body.n_coordinates()
    );
}

#[test]
fn disabling_modes_equals_a_reduction_at_the_lower_cutoff() {
    // A plain Craig-Bampton property: the residual vectors of a lower cutoff are orthogonal
    // to fewer modes, so with them the nested body differs from the lower reduction.
    let mesh = small_tube();
    let mat = Material::new(3e5, 0.45, 1050.0).unwrap();
    let specs = itfs(&["bone=bore:rigid", "dummy=dummy:distributed"]);
    let plain = |c: f64| ReduceOptions {
        residual_vectors: 0,
        ..opts(c)
    };
    let body = reduce_mesh(&mesh, &mat, &patches(), &specs, &plain(1500.0)).unwrap();
    let low = reduce_mesh(&mesh, &mat, &patches(), &specs, &plain(900.0)).unwrap();
    let cut = body.without_modes_in_range(900.0, f64::INFINITY).unwrap();
    assert!(low.n_modes() < body.n_modes());
    assert_eq!(cut.n_modes(), low.n_modes());
    assert_eq!(
        cut.fixed_mode_indices(),
        &(0..low.n_modes()).collect::<Vec<_>>()[..]
    );
    for (a, b) in cut.orthonormal_eigenvalues()[6..]
        .iter()
        .zip(&low.orthonormal_eigenvalues()[6..])
    {
        assert!((a - b).abs() <= 1e-9 * b, "{a} vs {b}");
    }
    assert!(body.without_modes(&[body.n_modes()]).is_err());
    let one = body.without_modes(&[0, 2]).unwrap();
    assert_eq!(one.n_modes(), body.n_modes() - 2);
    assert_eq!(one.fixed_mode_indices()[..2], [1, 3]);
}

/// The full model's receptance by the symmetric-indefinite sweep against the complex LU with
/// partial pivoting and against a dense complex solve (no shared factorisation): loss factor,
/// Rayleigh and undamped, the bone held and nothing held, below and above resonances.
#[test]
fn full_model_sweep_matches_lu_and_dense_solves() {
    use faer::c64;
    // A coarse tube keeps the dense reference cheap (about 1 800 DOFs).
    let mesh = tube(&TubeSpec {
        outer_diameter: OD,
        inner_diameter: ID,
        length: LEN,
        size: 0.006,
        order: ElementOrder::Tet10,
    })
    .unwrap();
    let mat = Material::new(2e5, 0.45, 1050.0).unwrap();
    let body = reduce_mesh(
        &mesh,
        &mat,
        &patches(),
        &itfs(&["bone=bore:rigid", "dummy=dummy:distributed"]),
        &opts(300.0),
    )
    .unwrap();
    let (k, m) = full_km(&mesh, &mat);
    let full = FullModel::new(k.as_ref(), m.as_ref(), mesh.nodes(), body.interfaces()).unwrap();
    let dofs: Vec<usize> = (6..12).collect();
    let freqs = [10.0, 333.0, 500.0];
    let cases = [
        (vec![0usize], Damping::LossFactor { eta: 0.05 }),
        (
            vec![0],
            Damping::Rayleigh {
                alpha: 5.0,
                beta: 2e-5,
            },
        ),
        (vec![0], Damping::LossFactor { eta: 0.0 }),
        (vec![], Damping::LossFactor { eta: 0.05 }),
    ];
    for (fixed, damping) in &cases {
        let sweep = full.receptance(fixed, &dofs, &freqs, damping).unwrap();
        let lu = full.receptance_lu(fixed, &dofs, &freqs, damping).unwrap();
        let worst = frf_errors(&sweep, &lu).max_entry_error;
        assert!(
            worst < 1e-10,
            "held {fixed:?}, {damping:?}: sweep against LU {worst:e}"
        );
        // Dense reference at one frequency above the first resonances.
        let (kh, mh, map) = full.held(fixed).unwrap();
        let (eta, alpha, beta) = match damping {
            Damping::LossFactor { eta } => (*eta, 0.0, 0.0),
            Damping::Rayleigh { alpha, beta } => (0.0, *alpha, *beta),
            _ => unreachable!(),
        };
        let w = 2.0 * std::f64::consts::PI * freqs[1];
        let n = kh.nrows();
        let mut z = Mat::<c64>::zeros(n, n);
        let sym = kh.symbolic();
        for j in 0..n {
            for (p, &i) in sym.col_range(j).zip(sym.row_idx_of_col_raw(j)) {
                let (kk, mm) = (kh.val()[p], mh.val()[p]);
                z[(i, j)] = c64::new(kk - w * w * mm, eta * kk + w * (alpha * mm + beta * kk));
            }
        }
        let n_interior = full.n_dofs() - 6 * body.interfaces().len();
        let rows: Vec<usize> = dofs.iter().map(|&d| map[n_interior + d]).collect();
        let rhs = Mat::<c64>::from_fn(n, rows.len(), |i, j| {
            if i == rows[j] {
                c64::new(1.0, 0.0)
            } else {
                c64::new(0.0, 0.0)
            }
        });
        use faer::linalg::solvers::Solve;
        let x = z.partial_piv_lu().solve(&rhs);
        let dense = Mat::<c64>::from_fn(rows.len(), rows.len(), |i, j| x[(rows[i], j)]);
        let worst = frf_errors(&sweep[1..2], &[dense]).max_entry_error;
        assert!(
            worst < 1e-10,
            "held {fixed:?}, {damping:?}: sweep against dense {worst:e}"
        );
    }
}
