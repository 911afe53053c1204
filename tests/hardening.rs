//! Regression tests for defects found by a review of the eigen solver, the element checks and
//! the inputs, one per defect, each named after what it guards. Each one that compiles against
//! the code before its fix (commit 6b05d41) was run there, one test at a time, and failed (the
//! degenerate-pair test uses the newer `cluster_beyond_count`/`extend_clusters` API; its CLI
//! twin in tests/modes_cli.rs failed there).

use faer::sparse::{SparseColMat, Triplet};
use modalflex::fe::{AssemblyPlan, DofMap, Material, assemble};
use modalflex::mesh::generate::{TubeSpec, tube};
use modalflex::mesh::{ElementOrder, TetMesh};
use modalflex::modal::eigen::{EigenError, EigenOptions, ModeSelection, solve};
use modalflex::modal::shift::ShiftAnalysis;

fn tube_mesh(size: f64) -> TetMesh {
    tube(&TubeSpec {
        outer_diameter: 0.018,
        inner_diameter: 0.008,
        length: 0.025,
        size,
        order: ElementOrder::Tet10,
    })
    .unwrap()
}

/// K and M of a free-free steel tube (element size in m).
fn steel_free_free(size: f64) -> (SparseColMat<usize, f64>, SparseColMat<usize, f64>) {
    let mesh = tube_mesh(size);
    let steel = Material::new(2.1e11, 0.3, 7850.0).unwrap();
    assemble(&mesh, &steel, &DofMap::all_free(mesh.n_nodes())).unwrap()
}

/// Rigid-mode eigenvalues are rounding noise of order ε‖K‖/‖M‖, so a free-free steel
/// body at a low cutoff was refused as "not positive semi-definite" by a tolerance that
/// shrank with the cutoff (−1e-8·λ_c). Whether the noise of a given cutoff's run falls below
/// that tolerance is a matter of rounding, so several cutoffs are asked: on the code before
/// the fix 2, 5 and 10 Hz were refused (two "negative" eigenvalues, down to −5.2e-4) and
/// 30 Hz passed.
#[test]
fn free_free_steel_tube_at_a_low_cutoff_keeps_its_rigid_modes() {
    let (k, m) = steel_free_free(0.004);
    for max_hz in [2.0, 5.0, 10.0, 30.0] {
        let sel = ModeSelection::BelowFrequency { max_hz };
        let modes = solve(k.as_ref(), m.as_ref(), sel, &EigenOptions::default())
            .unwrap_or_else(|e| panic!("{max_hz} Hz: {e}"));
        assert_eq!(modes.sturm_count, Some(6), "{max_hz} Hz");
        assert_eq!(modes.len(), 6, "{max_hz} Hz");
        assert!(
            modes.frequencies_hz().iter().all(|&f| f < 1.0),
            "{max_hz} Hz"
        );
    }
}

/// A cutoff inside the rigid-mode noise band was not refused: the walk ran Lanczos
/// run after run and then failed obscurely (a reported run saw "inertia counts are not monotone"
/// after 37 s; on this coarse tube the code before the fix failed with a dense
/// `NoConvergence` after 11 s). It is now refused at once with a named option.
#[test]
fn cutoff_inside_the_rigid_mode_noise_is_refused_up_front() {
    let (k, m) = steel_free_free(0.008);
    let sel = ModeSelection::BelowFrequency { max_hz: 0.001 };
    let t = std::time::Instant::now();
    match solve(k.as_ref(), m.as_ref(), sel, &EigenOptions::default()) {
        Err(EigenError::InvalidOption {
            name: "max_hz",
            reason,
        }) => {
            assert!(reason.contains("noise"), "{reason}")
        }
        other => panic!("{:?}", other.map(|m| m.len())),
    }
    assert!(t.elapsed().as_secs_f64() < 10.0, "{:?}", t.elapsed());
}

/// `Lowest { count }` could keep one mode of an exactly degenerate pair (which one
/// depended on the seed) without a word. The library now reports the cut
/// (`cluster_beyond_count`) and returns the whole cluster with `extend_clusters`; `modes
/// --count` reports it (tests/modes_cli.rs).
#[test]
fn count_never_cuts_a_degenerate_pair_silently() {
    // The generated tube is exactly C_n-symmetric: its bending modes come in exact pairs.
    let mesh = tube_mesh(0.005);
    let dm = DofMap::fixing_sets(&mesh, &["bore"]).unwrap();
    let (k, m) = assemble(&mesh, &Material::new(1e6, 0.45, 1050.0).unwrap(), &dm).unwrap();
    let opts = EigenOptions::default();
    let all = solve(
        k.as_ref(),
        m.as_ref(),
        ModeSelection::Lowest { count: 12 },
        &opts,
    )
    .unwrap();
    let l = &all.eigenvalues;
    let i = (0..l.len() - 1)
        .find(|&i| (l[i + 1] - l[i]).abs() < 1e-8 * l[i])
        .expect("the tube has an exact pair among its lowest modes");
    // Ask for the modes up to the first member of the pair only.
    let sel = ModeSelection::Lowest { count: i + 1 };
    let cut = solve(k.as_ref(), m.as_ref(), sel, &opts).unwrap();
    assert_eq!(cut.len(), i + 1);
    assert_eq!(cut.stats.cluster_beyond_count, 1);
    let opts = EigenOptions {
        extend_clusters: true,
        ..Default::default()
    };
    let whole = solve(k.as_ref(), m.as_ref(), sel, &opts).unwrap();
    assert_eq!(whole.len(), i + 2, "the pair at {:e} was cut", l[i]);
    let c = &whole.eigenvalues;
    assert!((c[i + 1] - c[i]).abs() < 1e-8 * c[i]);
}

/// The LDLᵀ has no pivoting; a shift that leaves a pivot at rounding level (σ almost
/// on an eigenvalue of a leading submatrix) gave a factor with huge growth. The shift is now
/// moved and the factor made again, and the inertia still matches the dense count.
#[test]
fn a_near_zero_pivot_moves_the_shift() {
    // K = [[2, 1], [1, 2]] (eigenvalues 1 and 3), M = I; at σ = 2 + 9 ulp the first pivot of
    // an unpivoted LDLᵀ is −4.4e-15 (both diagonal entries are 2, so any order hits it).
    let k = SparseColMat::<usize, f64>::try_new_from_triplets(
        2,
        2,
        &[
            Triplet::new(0, 0, 2.0),
            Triplet::new(1, 0, 1.0),
            Triplet::new(0, 1, 1.0),
            Triplet::new(1, 1, 2.0),
        ],
    )
    .unwrap();
    let m = SparseColMat::<usize, f64>::try_new_from_triplets(
        2,
        2,
        &[Triplet::new(0, 0, 1.0), Triplet::new(1, 1, 1.0)],
    )
    .unwrap();
    let a = ShiftAnalysis::new(k.as_ref(), m.as_ref()).unwrap();
    let sigma = 2.0 + 9.0 * f64::EPSILON;
    let f = a.factor(sigma, faer::Par::Seq).unwrap();
    assert_eq!(f.negative_pivots, 1, "one eigenvalue (1) lies below sigma");
    assert!(
        f.min_abs_pivot > 1e-12,
        "pivot {:e} at sigma {:e}",
        f.min_abs_pivot,
        f.sigma
    );
}

/// det J was checked at the quadrature points only, so a Tet10 whose midside node
/// sits at 0.18 of its edge (det J < 0 near a vertex) was solved without complaint.
#[test]
fn tet10_with_an_inverted_corner_is_refused_by_the_assembly_plan() {
    let v = [
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, 0.0, 1.0],
    ];
    let edges = [[0, 1], [1, 2], [2, 0], [3, 0], [3, 2], [3, 1]];
    let mut nodes = v.to_vec();
    for (k, [p, q]) in edges.iter().enumerate() {
        // Edge 01: the midside node at 0.18 of the way from vertex 0 instead of 0.5.
        let t = if k == 0 { 0.18 } else { 0.5 };
        nodes.push(std::array::from_fn(|d| (1.0 - t) * v[*p][d] + t * v[*q][d]));
    }
    let mesh = TetMesh::new(nodes, ElementOrder::Tet10, (0..10).collect()).unwrap();
    let err = AssemblyPlan::new(&mesh, &DofMap::all_free(10))
        .map(|_| ())
        .expect_err("an inverted Tet10 must be refused")
        .to_string();
    assert!(
        err.contains("element 0") && err.contains("Jacobian"),
        "{err}"
    );
}

/// A cutoff whose λ = (2πf)² overflows gave "singular at sigma = inf".
#[test]
fn an_infinite_cutoff_eigenvalue_is_refused_by_name() {
    let (k, m) = steel_free_free(0.008);
    let sel = ModeSelection::BelowFrequency { max_hz: 1e200 };
    match solve(k.as_ref(), m.as_ref(), sel, &EigenOptions::default()) {
        Err(EigenError::InvalidOption {
            name: "max_hz",
            reason,
        }) => {
            assert!(reason.contains("too large"), "{reason}")
        }
        other => panic!("{:?}", other.map(|m| m.len())),
    }
}

/// `eigen::solve` multiplies by both triangles; a lower-triangle-only M was taken
/// as given (on this tube the code before the fix ran 20 s and failed with a dense
/// `NoConvergence`; wrong modes where it converged). It is now refused up front.
#[test]
fn a_lower_triangle_only_mass_is_refused() {
    let mesh = tube_mesh(0.008);
    let dm = DofMap::fixing_sets(&mesh, &["bore"]).unwrap();
    let (k, m) = assemble(&mesh, &Material::new(1e6, 0.45, 1050.0).unwrap(), &dm).unwrap();
    let mut lower = Vec::new();
    for j in 0..m.ncols() {
        for (i, &v) in m.as_ref().row_idx_of_col(j).zip(m.as_ref().val_of_col(j)) {
            if i >= j {
                lower.push(Triplet::new(i, j, v));
            }
        }
    }
    let ml =
        SparseColMat::<usize, f64>::try_new_from_triplets(m.nrows(), m.ncols(), &lower).unwrap();
    let sel = ModeSelection::BelowFrequency { max_hz: 600.0 };
    match solve(k.as_ref(), ml.as_ref(), sel, &EigenOptions::default()) {
        Err(EigenError::Shape(msg)) => assert!(msg.contains("symmetric"), "{msg}"),
        other => panic!("{:?}", other.map(|m| m.len())),
    }
}
