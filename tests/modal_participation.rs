//! Effective modal masses for base translation, checked against references that do not share
//! the participation code: the body's mass ρV (free-free: the rigid modes carry all of it),
//! and a dense generalised eigen solve whose complete mode set must sum to the moving mass.

mod modal_common;

use modal_common::dense_modes;
use modalflex::fe::element::mesh_volume;
use modalflex::fe::{DofMap, Material, assemble};
use modalflex::mesh::generate::{TubeSpec, tube};
use modalflex::mesh::{ElementOrder, TetMesh};
use modalflex::modal::eigen::{EigenOptions, ModeSelection, solve};
use modalflex::modal::participation;

fn small_tube() -> TetMesh {
    tube(&TubeSpec {
        outer_diameter: 0.018,
        inner_diameter: 0.008,
        length: 0.025,
        size: 0.005,
        order: ElementOrder::Tet10,
    })
    .unwrap()
}

fn tissue() -> Material {
    Material::new(1e6, 0.45, 1050.0).unwrap()
}

#[test]
fn free_free_rigid_modes_carry_the_whole_mass_and_inertia() {
    let mesh = small_tube();
    let mat = tissue();
    let dm = DofMap::all_free(mesh.n_nodes());
    let (k, m) = assemble(&mesh, &mat, &dm).unwrap();
    let total = mat.density * mesh_volume(&mesh).unwrap();
    let modes = solve(
        k.as_ref(),
        m.as_ref(),
        ModeSelection::Lowest { count: 14 },
        &EigenOptions::default(),
    )
    .unwrap();
    // Rotations about the tube's centre: the closed-form inertia of a hollow cylinder.
    let (ro, ri, len) = (0.009, 0.004, 0.025);
    let r = dm
        .rigid_influence(mesh.nodes(), [0.0, 0.0, 0.5 * len])
        .unwrap();
    let p = participation(
        m.as_ref(),
        modes.shapes.as_ref(),
        r.as_ref(),
        faer::Par::Seq,
    )
    .unwrap();
    let mass = mat.density * std::f64::consts::PI * (ro * ro - ri * ri) * len;
    let i_axis = 0.5 * mass * (ro * ro + ri * ri);
    let i_transverse = mass * (3.0 * (ro * ro + ri * ri) + len * len) / 12.0;
    for (c, want) in [(3, i_transverse), (4, i_transverse), (5, i_axis)] {
        // Consistent mass integrates ρ|e × (x − p)|² over the curved Tet10 mesh: the cylinder
        // is approximated by its mesh (2e-4 off here; the same holds for the volume).
        let got = p.moving_mass[c];
        assert!(
            (got - want).abs() < 1e-3 * want,
            "rotation {c}: rᵀMr = {got:e} kg m², closed form {want:e}"
        );
        let rigid: f64 = (0..6).map(|i| p.effective_mass[(i, c)]).sum();
        assert!(
            (rigid - got).abs() < 1e-8 * got,
            "rotation {c}: rigid modes carry {rigid:e} of {got:e} kg m²"
        );
        for i in 6..14 {
            assert!(p.effective_mass[(i, c)] < 1e-10 * got);
        }
    }
    assert!((total - mass).abs() < 1e-3 * mass, "ρV {total} vs {mass}");
    for c in 0..3 {
        assert!(
            (p.moving_mass[c] - total).abs() < 1e-12 * total,
            "moving mass {c}: {} vs ρV {total}",
            p.moving_mass[c]
        );
        // The six rigid modes span every rigid translation, whatever basis Lanczos returned.
        let rigid: f64 = (0..6).map(|i| p.effective_mass[(i, c)]).sum();
        assert!(
            (rigid - total).abs() < 1e-8 * total,
            "direction {c}: rigid modes carry {rigid} kg of {total} kg"
        );
        // Elastic modes are M-orthogonal to the rigid translations.
        for i in 6..14 {
            assert!(
                p.effective_mass[(i, c)] < 1e-10 * total,
                "elastic mode {i} carries {} kg in direction {c}",
                p.effective_mass[(i, c)]
            );
        }
    }
}

#[test]
fn clamped_effective_masses_sum_to_the_moving_mass_and_match_a_dense_solve() {
    let mesh = small_tube();
    let dm = DofMap::fixing_sets(&mesh, &["bore"]).unwrap();
    let (k, m) = assemble(&mesh, &tissue(), &dm).unwrap();
    // Translations and rotations about the bore's centre (on the axis, at mid-length).
    let r = dm
        .rigid_influence(mesh.nodes(), [0.0, 0.0, 0.0125])
        .unwrap();
    let (lambda, phi) = dense_modes(&k, &m);
    let all = participation(m.as_ref(), phi.as_ref(), r.as_ref(), faer::Par::Seq).unwrap();
    // rᵀMr by a direct walk over the stored entries of M.
    let mut moving = [0.0; 6];
    for (j, col) in (0..m.ncols()).map(|j| (j, m.as_ref().col_range(j))) {
        for idx in col {
            let i = m.as_ref().row_idx()[idx];
            for (c, mv) in moving.iter_mut().enumerate() {
                *mv += r[(i, c)] * m.as_ref().val()[idx] * r[(j, c)];
            }
        }
    }
    let captured_all = all.captured_mass();
    for c in 0..6 {
        assert!((all.moving_mass[c] - moving[c]).abs() < 1e-13 * moving[c]);
        assert!(
            (captured_all[c] - moving[c]).abs() < 1e-9 * moving[c],
            "direction {c}: all {} modes carry {} kg, moving mass {} kg",
            lambda.len(),
            captured_all[c],
            moving[c]
        );
    }
    // The body is C_n-symmetric about z: x and y see the same mass and inertia.
    assert!((moving[0] - moving[1]).abs() < 1e-12 * moving[0]);
    assert!((moving[3] - moving[4]).abs() < 1e-12 * moving[3]);

    // Lanczos modes below a cutoff: per mode the same effective masses as the dense modes,
    // summed over each group of equal eigenvalues (a pair's basis is arbitrary, its sum not).
    // Γ is linear in the vector error, which is about residual / relative gap (residual
    // ~3e-9 here, neighbouring groups 0.4 % apart): hence 1e-6 of the moving mass, where
    // the eigenvalues agree with the dense ones to better than 1e-8 (tests/modal_fe.rs).
    let f_cut = 1500.0;
    let modes = solve(
        k.as_ref(),
        m.as_ref(),
        ModeSelection::BelowFrequency { max_hz: f_cut },
        &EigenOptions::default(),
    )
    .unwrap();
    let n = modes.len();
    assert!(n > 20, "{n} modes below {f_cut} Hz");
    let p = participation(
        m.as_ref(),
        modes.shapes.as_ref(),
        r.as_ref(),
        faer::Par::Seq,
    )
    .unwrap();
    let mut i = 0;
    let mut groups = 0;
    while i < n {
        let mut j = i + 1;
        while j < n && (lambda[j] - lambda[i]).abs() < 1e-6 * lambda[i] {
            j += 1;
        }
        for (c, &mc) in moving.iter().enumerate() {
            let lz: f64 = (i..j).map(|q| p.effective_mass[(q, c)]).sum();
            let dz: f64 = (i..j).map(|q| all.effective_mass[(q, c)]).sum();
            assert!(
                (lz - dz).abs() < 1e-6 * mc,
                "modes {i}..{j} direction {c}: Lanczos {lz:e} kg, dense {dz:e} kg"
            );
        }
        groups += 1;
        i = j;
    }
    assert!(groups < n, "the tube has paired modes; none grouped");
    let captured = p.captured_mass();
    for c in 0..6 {
        assert!(captured[c] > 0.1 * moving[c] && captured[c] < moving[c]);
    }
}
