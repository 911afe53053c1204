//! The whole chain mesh → assembly → complete eigen solution on real FE pencils, checked
//! against references that share none of the eigen code: closed-form beam and shaft
//! frequencies, and a dense generalised eigen solve (Cholesky reduction, faer's dense EVD).

mod modal_common;

use modal_common::dense_eigenvalues;
use modalflex::fe::element::{ElementRules, check_jacobians};
use modalflex::fe::{DofMap, Material, assemble};
use modalflex::mesh::generate::{TubeSpec, tube};
use modalflex::mesh::gmsh::read_msh;
use modalflex::mesh::{ElementOrder, TetMesh};
use modalflex::modal::eigen::{
    EigenOptions, ModeSelection, Modes, hz_to_lambda, lambda_to_hz, solve,
};
use std::f64::consts::PI;
use std::path::PathBuf;

const STEEL: (f64, f64, f64) = (210e9, 0.3, 7850.0);

fn steel_tube(length: f64, size: f64, order: ElementOrder) -> TetMesh {
    tube(&TubeSpec {
        outer_diameter: 0.018,
        inner_diameter: 0.008,
        length,
        size,
        order,
    })
    .unwrap()
}

/// Clamps the nodes on z = 0 (the tube's `ends` set holds both ends).
fn clamp_base(mesh: &TetMesh) -> DofMap {
    let base: Vec<usize> = (0..mesh.n_nodes())
        .filter(|&i| mesh.nodes()[i][2].abs() < 1e-9)
        .collect();
    assert!(!base.is_empty());
    DofMap::fixing_nodes(mesh.n_nodes(), &base).unwrap()
}

fn modes_of(
    mesh: &TetMesh,
    dm: &DofMap,
    mat: &Material,
    sel: ModeSelection,
    opts: &EigenOptions,
) -> Modes {
    let (k, m) = assemble(mesh, mat, dm).unwrap();
    solve(k.as_ref(), m.as_ref(), sel, opts).unwrap()
}

/// Fraction of the (nodal, unweighted) displacement of a mode that is circumferential.
fn torsional_fraction(mesh: &TetMesh, dm: &DofMap, modes: &Modes, j: usize) -> f64 {
    let col: Vec<f64> = modes.shapes.col(j).iter().copied().collect();
    let full = dm.to_full(&col).unwrap();
    let (mut tang, mut all) = (0.0, 0.0);
    for (i, p) in mesh.nodes().iter().enumerate() {
        let r = (p[0] * p[0] + p[1] * p[1]).sqrt();
        let u = [full[3 * i], full[3 * i + 1], full[3 * i + 2]];
        let ut = (-p[1] * u[0] + p[0] * u[1]) / r;
        tang += ut * ut;
        all += u[0] * u[0] + u[1] * u[1] + u[2] * u[2];
    }
    tang / all
}

/// Euler–Bernoulli cantilever, first bending frequency (Hz): (β₁L)²/(2πL²)·√(EI/ρA).
fn beam_first_bending_hz(e: f64, rho: f64, length: f64) -> f64 {
    let (d, di) = (0.018f64, 0.008f64);
    let i = PI / 64.0 * (d.powi(4) - di.powi(4));
    let a = PI / 4.0 * (d * d - di * di);
    let beta_l = 1.875_104_068_711_961_f64;
    beta_l * beta_l / (2.0 * PI * length * length) * (e * i / (rho * a)).sqrt()
}

#[test]
fn clamped_steel_tube_matches_torsion_and_bending_theory() {
    let length = 0.2;
    let mesh = steel_tube(length, 0.003, ElementOrder::Tet10);
    let dm = clamp_base(&mesh);
    let (e, nu, rho) = STEEL;
    let mat = Material::new(e, nu, rho).unwrap();
    let g = e / (2.0 * (1.0 + nu));
    let f_torsion = (g / rho).sqrt() / (4.0 * length);
    let f_bend = beam_first_bending_hz(e, rho, length);
    let modes = modes_of(
        &mesh,
        &dm,
        &mat,
        ModeSelection::BelowFrequency {
            max_hz: 1.1 * f_torsion,
        },
        &EigenOptions::default(),
    );
    let f = modes.frequencies_hz();
    assert_eq!(modes.sturm_count, Some(f.len()));
    // The first bending pair: two equal frequencies (axisymmetry) within 2 % of beam theory.
    let pair_split = (f[1] - f[0]) / f[0];
    assert!(
        pair_split < 1e-6,
        "bending pair split {pair_split:e}: {f:?}"
    );
    for fb in &f[..2] {
        let err = (fb - f_bend) / f_bend;
        assert!(
            err.abs() < 0.02,
            "bending {fb} Hz vs beam theory {f_bend} Hz: {:.3} %",
            100.0 * err
        );
    }
    // The first torsional mode, identified by its shape, within 0.5 % of (1/4L)√(G/ρ).
    let j = (0..f.len())
        .find(|&j| torsional_fraction(&mesh, &dm, &modes, j) > 0.9)
        .expect("a torsional mode below 1.1 × the shaft frequency");
    let err = (f[j] - f_torsion) / f_torsion;
    assert!(
        err.abs() < 0.005,
        "torsion {} Hz vs {f_torsion} Hz: {:.3} %",
        f[j],
        100.0 * err
    );
    eprintln!(
        "Tet10 steel tube: bending {:.2} Hz (beam {f_bend:.2}), torsion {:.2} Hz (shaft {f_torsion:.2}), mode {}",
        f[0],
        f[j],
        j + 1
    );
}

#[test]
fn tet4_locks_at_nearly_incompressible_and_tet10_converges() {
    // A short, stubby tube keeps this quick; the beam formula is only used as a scale.
    let length = 0.1;
    let (e, nu, rho) = (1e6, 0.49, 1050.0);
    let mat = Material::new(e, nu, rho).unwrap();
    let first = |size: f64, order: ElementOrder| -> f64 {
        let mesh = steel_tube(length, size, order);
        let dm = clamp_base(&mesh);
        let modes = modes_of(
            &mesh,
            &dm,
            &mat,
            ModeSelection::Lowest { count: 1 },
            &EigenOptions::default(),
        );
        modes.frequencies_hz()[0]
    };
    let tet10_coarse = first(0.004, ElementOrder::Tet10);
    let tet10_fine = first(0.003, ElementOrder::Tet10);
    let tet4_coarse = first(0.004, ElementOrder::Tet4);
    let tet4_fine = first(0.003, ElementOrder::Tet4);
    let beam = beam_first_bending_hz(e, rho, length);
    eprintln!(
        "nu = 0.49 first bending: Tet10 {tet10_coarse:.3} -> {tet10_fine:.3} Hz, Tet4 {tet4_coarse:.3} -> {tet4_fine:.3} Hz, beam {beam:.3} Hz"
    );
    // Tet10 converges from above (a conforming displacement method) and changes by less
    // than 1.5 % under refinement; the stubby tube sits a little below Euler–Bernoulli
    // theory, as shear deformation and rotary inertia predict.
    assert!(tet10_fine < tet10_coarse);
    assert!((tet10_coarse - tet10_fine) / tet10_fine < 0.015);
    assert!(((tet10_fine - beam) / beam).abs() < 0.02);
    // Tet4 is far too stiff at ν = 0.49 (volumetric locking) even when refined.
    assert!(
        tet4_coarse > 1.3 * tet10_fine,
        "Tet4 {tet4_coarse} vs Tet10 {tet10_fine}"
    );
    assert!(
        tet4_fine > 1.2 * tet10_fine,
        "Tet4 fine {tet4_fine} vs Tet10 {tet10_fine}"
    );
    assert!(
        tet4_fine < tet4_coarse,
        "refinement should relax Tet4 locking a little"
    );
}

/// Dense reference: all eigenpairs of K x = λ M x by Cholesky reduction C = L⁻¹ K L⁻ᵀ.
#[test]
fn lanczos_equals_a_dense_solve_on_a_small_tube() {
    let mesh = tube(&TubeSpec {
        outer_diameter: 0.018,
        inner_diameter: 0.008,
        length: 0.025,
        size: 0.005,
        order: ElementOrder::Tet10,
    })
    .unwrap();
    let dm = DofMap::fixing_sets(&mesh, &["bore"]).unwrap();
    let mat = Material::new(1e6, 0.45, 1050.0).unwrap();
    let (k, m) = assemble(&mesh, &mat, &dm).unwrap();
    let n = k.nrows();
    assert!(n > 300 && n < 2500, "{n} DOFs");
    let dense = dense_eigenvalues(&k, &m);
    // A cutoff between two distinct dense eigenvalues that keeps about 40 % of the spectrum,
    // with small slices so that several shifts are used.
    let mut i = (0.4 * n as f64) as usize;
    while (dense[i + 1] - dense[i]) < 1e-6 * dense[i] {
        i += 1;
    }
    let f_cut = lambda_to_hz(0.5 * (dense[i] + dense[i + 1]));
    let opts = EigenOptions {
        block_size: 8,
        slice_modes: 60,
        ..Default::default()
    };
    let modes = solve(
        k.as_ref(),
        m.as_ref(),
        ModeSelection::BelowFrequency { max_hz: f_cut },
        &opts,
    )
    .unwrap();
    assert_eq!(modes.sturm_count, Some(i + 1), "inertia count vs dense");
    assert_eq!(modes.len(), i + 1, "modes found vs dense");
    assert!(
        modes.stats.shifts_hz.len() >= 3,
        "{:?}",
        modes.stats.shifts_hz
    );
    for (j, (l, d)) in modes.eigenvalues.iter().zip(&dense).enumerate() {
        let err = (l - d).abs() / d;
        assert!(
            err < 1e-8,
            "mode {j}: Lanczos {l:e}, dense {d:e}, rel err {err:e}"
        );
    }
    // The same pencil by count.
    let lowest = solve(
        k.as_ref(),
        m.as_ref(),
        ModeSelection::Lowest { count: 25 },
        &opts,
    )
    .unwrap();
    for (l, d) in lowest.eigenvalues.iter().zip(&dense[..25]) {
        assert!((l - d).abs() / d < 1e-8);
    }
    assert!(hz_to_lambda(lowest.verified_below_hz) > dense[24]);
}

#[test]
fn free_free_tube_has_six_rigid_modes() {
    let mesh = tube(&TubeSpec {
        outer_diameter: 0.018,
        inner_diameter: 0.008,
        length: 0.025,
        size: 0.005,
        order: ElementOrder::Tet10,
    })
    .unwrap();
    let dm = DofMap::all_free(mesh.n_nodes());
    let mat = Material::new(1e6, 0.45, 1050.0).unwrap();
    let (k, m) = assemble(&mesh, &mat, &dm).unwrap();
    let dense = dense_eigenvalues(&k, &m);
    let modes = solve(
        k.as_ref(),
        m.as_ref(),
        ModeSelection::Lowest { count: 16 },
        &EigenOptions::default(),
    )
    .unwrap();
    let f = modes.frequencies_hz();
    let f7 = f[6];
    assert!(f7 > 50.0, "first elastic mode {f7} Hz");
    for (j, fj) in f[..6].iter().enumerate() {
        assert!(
            *fj < 1e-4 * f7,
            "rigid mode {j}: {fj} Hz vs first elastic {f7} Hz"
        );
    }
    for (l, d) in modes.eigenvalues[6..].iter().zip(&dense[6..16]) {
        assert!((l - d).abs() / d < 1e-8, "{l} vs {d}");
    }
    // Residuals: the per-mode relative residual leaves the rigid modes out (there it would be
    // rounding over rounding, ~1); the backward error covers them.
    assert!(
        modes.stats.max_relative_residual < 1e-6,
        "{:?}",
        modes.stats
    );
    // The rigid modes sit at the far end of the shift-inverted spectrum (θ = −1/σ, the
    // smallest |θ|), so their backward error is rounding amplified by the Lanczos path: over
    // seeds 1–7 it ranged 8e-11 … 2.4e-10 before the column-chunked solves and 5e-12 … 2.1e-10
    // after (the default seed gave 3.8e-12 and 2.3e-10: a 1e-10 bound on one seed held by
    // luck). It follows the Lanczos tolerance: at tol 1e-11 the same eight seeds give at most
    // 1.5e-11 (at 1e-10: 2.3e-10), so a bound equal to the default tol is marginal by
    // construction. Checked on four seeds with a bound above that spread.
    assert!(modes.stats.max_backward_error < 1e-9, "{:?}", modes.stats);
    for seed in 1..4u64 {
        let again = solve(
            k.as_ref(),
            m.as_ref(),
            ModeSelection::Lowest { count: 16 },
            &EigenOptions {
                seed,
                ..Default::default()
            },
        )
        .unwrap();
        assert!(
            again.stats.max_backward_error < 1e-9,
            "seed {seed}: {:?}",
            again.stats
        );
        assert!(
            again.stats.max_relative_residual < 1e-6,
            "seed {seed}: {:?}",
            again.stats
        );
    }
    // With a cutoff the six rigid modes are counted by inertia too.
    let below = solve(
        k.as_ref(),
        m.as_ref(),
        ModeSelection::BelowFrequency { max_hz: 0.5 * f7 },
        &EigenOptions::default(),
    )
    .unwrap();
    assert_eq!(below.sturm_count, Some(6));
    assert_eq!(below.len(), 6);
}

fn shipped(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("meshes")
        .join(name)
}

#[test]
fn msh22_and_msh41_of_one_gmsh_mesh_give_identical_k_and_m() {
    let a = read_msh(&shipped("gmsh-tube-o2-v41.msh")).unwrap();
    let b = read_msh(&shipped("gmsh-tube-o2-v22.msh")).unwrap();
    assert_eq!(a.order(), ElementOrder::Tet10);
    // Gmsh's curved (isoparametric) Tet10 and ours: det J > 0 at every quadrature point of
    // the stiffness and mass rules, in every element.
    for mesh in [&a, &b] {
        check_jacobians(mesh, &ElementRules::default_for(mesh.order())).unwrap();
    }
    for name in ["middle-phalanx-tet10.msh", "proximal-phalanx-tet10.msh"] {
        let m = read_msh(&shipped(name)).unwrap();
        check_jacobians(&m, &ElementRules::default_for(m.order())).unwrap();
    }
    let mat = Material::new(1e6, 0.45, 1050.0).unwrap();
    let names: Vec<String> = a.node_sets().keys().cloned().collect();
    assert!(names.iter().any(|s| s == "bore"), "{names:?}");
    let (ka, ma) = assemble(&a, &mat, &DofMap::fixing_sets(&a, &["bore"]).unwrap()).unwrap();
    let (kb, mb) = assemble(&b, &mat, &DofMap::fixing_sets(&b, &["bore"]).unwrap()).unwrap();
    assert_eq!(ka.symbolic().col_ptr(), kb.symbolic().col_ptr());
    assert_eq!(ka.symbolic().row_idx(), kb.symbolic().row_idx());
    assert!(ka.val() == kb.val(), "K differs");
    assert!(ma.val() == mb.val(), "M differs");
    // And both have the modes of one body.
    let sel = ModeSelection::Lowest { count: 8 };
    let fa = solve(ka.as_ref(), ma.as_ref(), sel, &EigenOptions::default())
        .unwrap()
        .frequencies_hz();
    let fb = solve(kb.as_ref(), mb.as_ref(), sel, &EigenOptions::default())
        .unwrap()
        .frequencies_hz();
    for (x, y) in fa.iter().zip(&fb) {
        assert!((x - y).abs() <= 1e-9 * x);
    }
}

#[test]
fn soft_tissue_tube_has_over_a_thousand_modes_below_1500_hz() {
    // E = 50 kPa: the wobbling mass of a soft hand. A coarse Tet10 tube (8160 free DOFs)
    // already has well over a thousand modes below 1500 Hz; all must be found, proved by
    // inertia, accurate and M-orthonormal across the many slices.
    let mesh = tube(&TubeSpec {
        outer_diameter: 0.018,
        inner_diameter: 0.008,
        length: 0.025,
        size: 0.0035,
        order: ElementOrder::Tet10,
    })
    .unwrap();
    let dm = DofMap::fixing_sets(&mesh, &["bore"]).unwrap();
    let mat = Material::new(5e4, 0.45, 1050.0).unwrap();
    let (k, m) = assemble(&mesh, &mat, &dm).unwrap();
    let modes = solve(
        k.as_ref(),
        m.as_ref(),
        ModeSelection::BelowFrequency { max_hz: 1500.0 },
        &EigenOptions::default(),
    )
    .unwrap();
    let n_modes = modes.len();
    assert!(n_modes > 1000, "{n_modes} modes");
    assert_eq!(modes.sturm_count, Some(n_modes));
    assert!(
        modes.stats.shifts_hz.len() >= 4,
        "{:?}",
        modes.stats.shifts_hz
    );
    assert!(
        modes.stats.max_relative_residual < 1e-6,
        "{:?}",
        modes.stats
    );
    let f = modes.frequencies_hz();
    assert!(f.windows(2).all(|w| w[0] <= w[1]) && f[n_modes - 1] < 1500.0);
    // XᵀMX = I over the full set, to 1e-10: the runs lock only the accepted modes near
    // their window (a band below the lower bound); the modes of windows far apart were
    // M-orthogonal only as far as both were accurate (7.4e-10 measured here) until each
    // run's new vectors were projected once against them.
    let loss = modal_common::m_orthonormality_loss(m.as_ref(), &modes.shapes);
    eprintln!("max |XtMX - I| over {n_modes} modes: {loss:e}");
    assert!(loss <= 1e-10, "loss of M-orthonormality {loss:e}");
}
