//! The eigen solver against closed-form spectra.
//!
//! The trilinear (Q1) finite-element Laplacian on a uniform grid is a Kronecker sum of 1D
//! linear-element pencils, K = K₁⊗M₁⊗M₁ + M₁⊗K₁⊗M₁ + M₁⊗M₁⊗K₁, M = M₁⊗M₁⊗M₁, so its
//! generalised eigenvalues are λ_i + λ_j + λ_k with the 1D values
//! λ = (6/h²)(1 − cos θ)/(2 + cos θ). On a cube grid the spectrum is full of exact
//! degeneracies (multiplicity 3 and 6) — the hard case for Lanczos.

mod modal_common;

use faer::sparse::{SparseColMat, Triplet};
use modalflex::modal::eigen::{EigenOptions, ModeSelection, lambda_to_hz, solve};

struct Pencil1d {
    k: Vec<Vec<f64>>,
    m: Vec<Vec<f64>>,
    lambdas: Vec<f64>,
}

/// 1D linear elements on [0, 1] with `nel` elements; Dirichlet removes both end nodes.
fn pencil_1d(nel: usize, dirichlet: bool) -> Pencil1d {
    let h = 1.0 / nel as f64;
    let nn = nel + 1;
    let mut k = vec![vec![0.0; nn]; nn];
    let mut m = vec![vec![0.0; nn]; nn];
    for e in 0..nel {
        let (a, b) = (e, e + 1);
        k[a][a] += 1.0 / h;
        k[b][b] += 1.0 / h;
        k[a][b] -= 1.0 / h;
        k[b][a] -= 1.0 / h;
        m[a][a] += h / 3.0;
        m[b][b] += h / 3.0;
        m[a][b] += h / 6.0;
        m[b][a] += h / 6.0;
    }
    let range: Vec<usize> = if dirichlet {
        (1..nel).collect()
    } else {
        (0..nn).collect()
    };
    let sub = |a: &Vec<Vec<f64>>| -> Vec<Vec<f64>> {
        range
            .iter()
            .map(|&i| range.iter().map(|&j| a[i][j]).collect())
            .collect()
    };
    let ks: Vec<usize> = if dirichlet {
        (1..nel).collect()
    } else {
        (0..nn).collect()
    };
    let lambdas = ks
        .iter()
        .map(|&kk| {
            let th = std::f64::consts::PI * kk as f64 / nel as f64;
            6.0 / (h * h) * (1.0 - th.cos()) / (2.0 + th.cos())
        })
        .collect();
    Pencil1d {
        k: sub(&k),
        m: sub(&m),
        lambdas,
    }
}

/// The 3D Kronecker-sum pencil for grids of `nel` elements per direction, scaled so that
/// eigenvalues sit in a physically plausible range (`scale`·λ).
fn pencil_3d(
    nel: [usize; 3],
    dirichlet: bool,
    scale: f64,
) -> (SparseColMat<usize, f64>, SparseColMat<usize, f64>, Vec<f64>) {
    let p: Vec<Pencil1d> = nel.iter().map(|&n| pencil_1d(n, dirichlet)).collect();
    let dims: Vec<usize> = p.iter().map(|q| q.k.len()).collect();
    let n = dims[0] * dims[1] * dims[2];
    let idx = |i: usize, j: usize, l: usize| (i * dims[1] + j) * dims[2] + l;
    let mut tk = Vec::new();
    let mut tm = Vec::new();
    for i in 0..dims[0] {
        for i2 in 0..dims[0] {
            if (i as isize - i2 as isize).abs() > 1 {
                continue;
            }
            for j in 0..dims[1] {
                for j2 in 0..dims[1] {
                    if (j as isize - j2 as isize).abs() > 1 {
                        continue;
                    }
                    for l in 0..dims[2] {
                        for l2 in 0..dims[2] {
                            if (l as isize - l2 as isize).abs() > 1 {
                                continue;
                            }
                            let (kx, mx) = (p[0].k[i][i2], p[0].m[i][i2]);
                            let (ky, my) = (p[1].k[j][j2], p[1].m[j][j2]);
                            let (kz, mz) = (p[2].k[l][l2], p[2].m[l][l2]);
                            let kv = scale * (kx * my * mz + mx * ky * mz + mx * my * kz);
                            let mv = mx * my * mz;
                            let (r, c) = (idx(i, j, l), idx(i2, j2, l2));
                            tk.push(Triplet::new(r, c, kv));
                            tm.push(Triplet::new(r, c, mv));
                        }
                    }
                }
            }
        }
    }
    let k = SparseColMat::try_new_from_triplets(n, n, &tk).unwrap();
    let m = SparseColMat::try_new_from_triplets(n, n, &tm).unwrap();
    let mut exact = Vec::with_capacity(n);
    for a in &p[0].lambdas {
        for b in &p[1].lambdas {
            for c in &p[2].lambdas {
                exact.push(scale * (a + b + c));
            }
        }
    }
    exact.sort_by(f64::total_cmp);
    (k, m, exact)
}

fn assert_spectrum(found: &[f64], exact: &[f64], rel: f64) {
    assert_eq!(found.len(), exact.len(), "mode count");
    let top = exact.last().copied().unwrap_or(1.0).abs();
    for (i, (f, e)) in found.iter().zip(exact).enumerate() {
        let err = (f - e).abs() / e.abs().max(1e-12 * top);
        assert!(
            err < rel,
            "eigenvalue {i}: found {f:e}, exact {e:e}, rel err {err:e}"
        );
    }
}

/// A cutoff frequency halfway between two distinct exact eigenvalues near index `near`.
fn cutoff_between(exact: &[f64], near: usize) -> (f64, usize) {
    let mut i = near;
    while exact[i + 1] - exact[i] < 1e-6 * exact[i] {
        i += 1;
    }
    (lambda_to_hz(0.5 * (exact[i] + exact[i + 1])), i + 1)
}

#[test]
fn cube_with_degenerate_spectrum_single_slice() {
    let (k, m, exact) = pencil_3d([9, 9, 9], true, 1e5);
    let (fc, count) = cutoff_between(&exact, 60);
    let opts = EigenOptions {
        block_size: 8,
        ..Default::default()
    };
    let modes = solve(
        k.as_ref(),
        m.as_ref(),
        ModeSelection::BelowFrequency { max_hz: fc },
        &opts,
    )
    .unwrap();
    assert_eq!(modes.sturm_count, Some(count));
    assert_spectrum(&modes.eigenvalues, &exact[..count], 1e-9);
    assert!(
        modes.stats.max_relative_residual < 1e-8,
        "{:?}",
        modes.stats
    );
}

#[test]
fn cube_spectrum_slicing_many_shifts() {
    // 1331 DOFs, ~400 modes below the cutoff, slices of 60: forces many shifts.
    let (k, m, exact) = pencil_3d([12, 12, 12], true, 1e5);
    let (fc, count) = cutoff_between(&exact, 400);
    let opts = EigenOptions {
        block_size: 8,
        slice_modes: 60,
        ..Default::default()
    };
    let modes = solve(
        k.as_ref(),
        m.as_ref(),
        ModeSelection::BelowFrequency { max_hz: fc },
        &opts,
    )
    .unwrap();
    assert!(
        modes.stats.shifts_hz.len() >= 4,
        "expected slicing, got {:?}",
        modes.stats.shifts_hz
    );
    assert_eq!(modes.sturm_count, Some(count));
    assert_spectrum(&modes.eigenvalues, &exact[..count], 1e-9);
    // M-orthonormality across slices.
    modal_common::assert_m_orthonormal(m.as_ref(), &modes.shapes, 1e-8);
}

#[test]
fn paired_spectrum_with_small_blocks() {
    // nx = ny != nz: exact pairs, found with block size 2 and slicing.
    let (k, m, exact) = pencil_3d([10, 10, 7], true, 1e5);
    let (fc, count) = cutoff_between(&exact, 120);
    let opts = EigenOptions {
        block_size: 2,
        slice_modes: 40,
        ..Default::default()
    };
    let modes = solve(
        k.as_ref(),
        m.as_ref(),
        ModeSelection::BelowFrequency { max_hz: fc },
        &opts,
    )
    .unwrap();
    assert_spectrum(&modes.eigenvalues, &exact[..count], 1e-9);
}

#[test]
fn free_free_lowest_count() {
    // Neumann grid: one zero eigenvalue (the scalar "rigid mode").
    let (k, m, exact) = pencil_3d([8, 8, 6], false, 1e5);
    let opts = EigenOptions::default();
    let modes = solve(
        k.as_ref(),
        m.as_ref(),
        ModeSelection::Lowest { count: 40 },
        &opts,
    )
    .unwrap();
    assert_eq!(modes.len(), 40);
    assert!(
        modes.eigenvalues[0].abs() < 1e-8 * exact[1],
        "zero mode: {}",
        modes.eigenvalues[0]
    );
    assert_spectrum(&modes.eigenvalues[1..], &exact[1..40], 1e-9);
    // Many more than one slice holds.
    let opts = EigenOptions {
        slice_modes: 30,
        block_size: 6,
        ..Default::default()
    };
    let modes = solve(
        k.as_ref(),
        m.as_ref(),
        ModeSelection::Lowest { count: 150 },
        &opts,
    )
    .unwrap();
    assert_eq!(modes.len(), 150);
    assert_spectrum(&modes.eigenvalues[1..], &exact[1..150], 1e-9);
}

#[test]
fn whole_spectrum_of_a_tiny_pencil() {
    // n = 64: the Krylov space is exhausted; every eigenvalue must still come out.
    let (k, m, exact) = pencil_3d([5, 5, 5], true, 1.0);
    let fc = lambda_to_hz(exact.last().unwrap() * 1.01);
    let modes = solve(
        k.as_ref(),
        m.as_ref(),
        ModeSelection::BelowFrequency { max_hz: fc },
        &EigenOptions::default(),
    )
    .unwrap();
    assert_eq!(modes.sturm_count, Some(64));
    assert_spectrum(&modes.eigenvalues, &exact, 1e-9);
}

#[test]
fn no_mode_below_cutoff() {
    let (k, m, exact) = pencil_3d([6, 6, 6], true, 1e5);
    let fc = lambda_to_hz(0.5 * exact[0]);
    let modes = solve(
        k.as_ref(),
        m.as_ref(),
        ModeSelection::BelowFrequency { max_hz: fc },
        &EigenOptions::default(),
    )
    .unwrap();
    assert_eq!(modes.sturm_count, Some(0));
    assert!(modes.is_empty());
}

#[test]
fn rejects_bad_options_and_indefinite_stiffness() {
    let (k, m, exact) = pencil_3d([4, 4, 4], true, 1.0);
    let bad = EigenOptions {
        block_size: 0,
        ..Default::default()
    };
    assert!(
        solve(
            k.as_ref(),
            m.as_ref(),
            ModeSelection::Lowest { count: 3 },
            &bad
        )
        .is_err()
    );
    let err = solve(
        k.as_ref(),
        m.as_ref(),
        ModeSelection::BelowFrequency { max_hz: -1.0 },
        &EigenOptions::default(),
    )
    .err()
    .unwrap();
    assert!(err.to_string().contains("max_hz"), "{err}");
    let err = solve(
        k.as_ref(),
        m.as_ref(),
        ModeSelection::Lowest { count: 1000 },
        &EigenOptions::default(),
    )
    .err()
    .unwrap();
    assert!(err.to_string().contains("count"), "{err}");
    // K − 2λ_min M is indefinite: the solver must refuse it.
    let shift = 2.0 * exact[0];
    let n = k.nrows();
    let mut trips = Vec::new();
    for j in 0..n {
        for (i, (v, w)) in k.as_ref().row_idx_of_col(j).zip(
            k.as_ref()
                .val_of_col(j)
                .iter()
                .zip(m.as_ref().val_of_col(j)),
        ) {
            trips.push(Triplet::new(i, j, v - shift * w));
        }
    }
    let kneg = SparseColMat::try_new_from_triplets(n, n, &trips).unwrap();
    let err = solve(
        kneg.as_ref(),
        m.as_ref(),
        ModeSelection::BelowFrequency { max_hz: 10.0 },
        &EigenOptions::default(),
    )
    .err()
    .unwrap();
    assert!(
        err.to_string().contains("not positive semi-definite"),
        "{err}"
    );
}

#[test]
fn shift_exactly_on_an_eigenvalue_is_nudged_and_counts_consistently() {
    use modalflex::modal::shift::ShiftAnalysis;
    // K = diag(1, 2, ..., 8), M = I: K − 2M has an exact zero pivot.
    let n = 8;
    let tk: Vec<_> = (0..n).map(|i| Triplet::new(i, i, (i + 1) as f64)).collect();
    let tm: Vec<_> = (0..n).map(|i| Triplet::new(i, i, 1.0)).collect();
    let k = SparseColMat::try_new_from_triplets(n, n, &tk).unwrap();
    let m = SparseColMat::try_new_from_triplets(n, n, &tm).unwrap();
    let a = ShiftAnalysis::new(k.as_ref(), m.as_ref()).unwrap();
    let f = a.factor(2.0, faer::Par::Seq).unwrap();
    assert!(f.sigma != 2.0, "shift not nudged: {}", f.sigma);
    assert!((f.sigma - 2.0).abs() < 1e-6, "nudged too far: {}", f.sigma);
    // The nudge goes up, so the eigenvalue 2 now counts below the shift.
    assert_eq!(f.negative_pivots, 2);
    let mut rhs = faer::Mat::<f64>::from_fn(n, 1, |i, _| (i + 1) as f64);
    f.solve_in_place(rhs.as_mut(), faer::Par::Seq);
    assert!((0..n).all(|i| rhs[(i, 0)].is_finite()));
    // A cutoff exactly on an eigenvalue: the modes strictly below it and the inertia count
    // must agree, whichever side the boundary eigenvalue is put on.
    let max_hz = 3.0f64.sqrt() / (2.0 * std::f64::consts::PI);
    let modes = solve(
        k.as_ref(),
        m.as_ref(),
        ModeSelection::BelowFrequency { max_hz },
        &EigenOptions {
            block_size: 2,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(modes.sturm_count, Some(modes.eigenvalues.len()));
    assert!(
        modes.eigenvalues.len() == 2 || modes.eigenvalues.len() == 3,
        "{:?}",
        modes.eigenvalues
    );
}

/// Convergence was judged by the Lanczos bound on θ only and the true
/// residuals were reported but never checked (2.3e-6 seen with tol 1e-10 on a cube at block
/// size 1). Every returned pair must now meet the stated threshold (`residual_tol`, 1e-6).
#[test]
fn every_returned_mode_meets_the_true_residual_threshold() {
    let (k, m, exact) = pencil_3d([9, 9, 9], true, 1e5);
    let (fc, count) = cutoff_between(&exact, 40);
    let opts = EigenOptions {
        block_size: 1,
        tol: 1e-10,
        ..Default::default()
    };
    let modes = solve(
        k.as_ref(),
        m.as_ref(),
        ModeSelection::BelowFrequency { max_hz: fc },
        &opts,
    )
    .unwrap();
    assert_eq!(modes.sturm_count, Some(count));
    assert_spectrum(&modes.eigenvalues, &exact[..count], 1e-8);
    assert!(
        modes.stats.max_relative_residual <= 1e-6,
        "{:?}",
        modes.stats
    );
}

#[test]
fn block_solve_in_column_chunks_equals_the_sequential_solve() {
    use modalflex::modal::shift::ShiftAnalysis;
    // A diagonally dominant band (SPD, eigenvalues in [2, 10]: well conditioned) and M = I.
    let n = 300;
    let mut tk = Vec::new();
    for i in 0..n {
        tk.push(Triplet::new(i, i, 6.0));
        for d in [1usize, 7] {
            if i + d < n {
                tk.push(Triplet::new(i, i + d, -1.0));
                tk.push(Triplet::new(i + d, i, -1.0));
            }
        }
    }
    let tm: Vec<_> = (0..n).map(|i| Triplet::new(i, i, 1.0)).collect();
    let k = SparseColMat::try_new_from_triplets(n, n, &tk).unwrap();
    let m = SparseColMat::try_new_from_triplets(n, n, &tm).unwrap();
    let a = ShiftAnalysis::new(k.as_ref(), m.as_ref()).unwrap();
    let sigma = 0.5;
    let f = a.factor(sigma, faer::Par::Seq).unwrap();
    // 13 columns: two chunks of 7 and 6 with two threads.
    let b = faer::Mat::<f64>::from_fn(n, 13, |i, j| ((i * 31 + j * 17) % 23) as f64 - 11.0);
    let mut seq = b.clone();
    f.solve_in_place(seq.as_mut(), faer::Par::Seq);
    let two = faer::Par::rayon(2);
    let mut chunked = b.clone();
    f.solve_in_place(chunked.as_mut(), two);
    // The same from inside a rayon task (where the solve stays one chunk).
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let mut nested = b.clone();
    pool.install(|| f.solve_in_place(nested.as_mut(), two));
    let scale = seq.norm_max();
    assert!((&chunked - &seq).norm_max() <= 1e-13 * scale);
    assert!((&nested - &seq).norm_max() <= 1e-13 * scale);
    // And it is the solution: (K − σM) X = B.
    let mut ax = faer::Mat::<f64>::zeros(n, 13);
    for j in 0..n {
        for (i, v) in k.as_ref().row_idx_of_col(j).zip(k.as_ref().val_of_col(j)) {
            for c in 0..13 {
                ax[(i, c)] += v * chunked[(j, c)];
            }
        }
    }
    let r = &ax - sigma * &chunked - &b;
    assert!(r.norm_max() <= 1e-12 * b.norm_max(), "{}", r.norm_max());
}

/// An analysis shared with an earlier factorisation (as the Craig–Bampton reduction shares
/// the one of its constraint modes at σ = 0, whose factor stays alive during the walk) gives
/// the same modes as a solve that makes its own: same ordering, same factors, same seeds.
#[test]
fn shared_analysis_gives_the_modes_of_a_fresh_one() {
    use modalflex::modal::eigen::solve_with_analysis;
    use modalflex::modal::shift::ShiftAnalysis;
    let (k, m, exact) = pencil_3d([10, 9, 8], true, 1e5);
    let (fc, count) = cutoff_between(&exact, 150);
    let opts = EigenOptions {
        block_size: 8,
        slice_modes: 60,
        ..Default::default()
    };
    let sel = ModeSelection::BelowFrequency { max_hz: fc };
    let fresh = solve(k.as_ref(), m.as_ref(), sel, &opts).unwrap();
    let analysis = ShiftAnalysis::with_ordering(k.as_ref(), m.as_ref(), opts.ordering).unwrap();
    let at_zero = analysis.factor(0.0, opts.par).unwrap();
    assert_eq!(at_zero.negative_pivots, 0);
    let shared = solve_with_analysis(&analysis, k.as_ref(), m.as_ref(), sel, &opts).unwrap();
    drop(at_zero);
    assert_eq!(shared.sturm_count, Some(count));
    assert_eq!(shared.eigenvalues, fresh.eigenvalues);
    assert_eq!(
        (&shared.shapes - &fresh.shapes).norm_max(),
        0.0,
        "mode shapes differ"
    );
    assert!(
        fresh.stats.shifts_hz.len() >= 2,
        "{:?}",
        fresh.stats.shifts_hz
    );
    // An analysis of another pencil or with another ordering is refused by name.
    let (k2, m2, _) = pencil_3d([6, 6, 6], true, 1e5);
    let other = ShiftAnalysis::new(k2.as_ref(), m2.as_ref()).unwrap();
    let e = solve_with_analysis(&other, k.as_ref(), m.as_ref(), sel, &opts)
        .err()
        .expect("a foreign analysis must be refused")
        .to_string();
    assert!(e.contains("analysis"), "{e}");
}

/// The residual maxima in the statistics (kept per pair when it is accepted) equal an
/// independent recomputation over the returned modes, for elastic and rigid-body modes.
#[test]
fn reported_residuals_equal_a_recomputation() {
    use modalflex::modal::eigen::residuals;
    for dirichlet in [true, false] {
        let (k, m, exact) = pencil_3d([9, 8, 7], dirichlet, 1e5);
        let (fc, _) = cutoff_between(&exact, 90);
        let opts = EigenOptions {
            block_size: 6,
            slice_modes: 40,
            ..Default::default()
        };
        let modes = solve(
            k.as_ref(),
            m.as_ref(),
            ModeSelection::BelowFrequency { max_hz: fc },
            &opts,
        )
        .unwrap();
        let r = residuals(
            k.as_ref(),
            m.as_ref(),
            &modes.shapes,
            &modes.eigenvalues,
            faer::Par::Seq,
        );
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-6 * b.abs().max(1e-300);
        assert!(r.backward > 0.0 && r.relative > 0.0, "{r:?}");
        assert!(
            close(modes.stats.max_relative_residual, r.relative),
            "relative: reported {:e}, recomputed {:e}",
            modes.stats.max_relative_residual,
            r.relative
        );
        assert!(
            close(modes.stats.max_backward_error, r.backward),
            "backward: reported {:e}, recomputed {:e}",
            modes.stats.max_backward_error,
            r.backward
        );
    }
}
