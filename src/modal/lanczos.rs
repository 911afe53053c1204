//! One block shift-invert Lanczos run at a fixed shift σ.
//!
//! The operator is Op = (K − σM)⁻¹ M, self-adjoint in the M-inner product, with eigenvalues
//! θ = 1/(λ − σ): the eigenvalues λ nearest σ on either side become the largest |θ| and
//! converge first. The basis V is M-orthonormal (full two-pass block Gram–Schmidt against
//! the whole basis), the projected matrix T = VᵀM Op V is block tridiagonal, and Ritz pairs
//! are judged converged from the usual Lanczos residual bound ‖Op x − θx‖_M = ‖B_j s_j‖
//! (Grimes, Lewis & Simon, SIAM J. Matrix Anal. Appl. 15 (1994) 228–272, §3–4).
//!
//! Blocks make the triangular solves and the reorthogonalisation matrix–matrix work, and a
//! block of size ≥ 2 sees both members of the exactly paired bending modes of a tube.

use faer::linalg::matmul::matmul;
use faer::sparse::SparseColMatRef;
use faer::sparse::linalg::matmul::sparse_dense_matmul;
use faer::{Accum, Mat, MatRef, Par, Side};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

use super::eigen::EigenError;
use super::shift::ShiftedFactor;

/// Numerical settings of one run.
#[derive(Clone, Copy, Debug)]
pub(crate) struct RunConfig {
    /// Block size b.
    pub block: usize,
    /// Largest basis size (columns of V).
    pub max_basis: usize,
    /// Relative residual tolerance on θ.
    pub tol: f64,
    /// Parallelism of the dense and sparse kernels.
    pub par: Par,
    /// Seed of the random start block.
    pub seed: u64,
}

/// What the run must find below σ: exactly `count` eigenvalues in (`lower`, σ].
#[derive(Clone, Copy, Debug)]
pub(crate) struct LowerGoal {
    pub lower: f64,
    pub count: usize,
}

/// What the run must find above σ.
#[derive(Clone, Copy, Debug)]
pub(crate) enum UpperGoal {
    /// At least `n` converged Ritz values directly above σ with no unconverged one between.
    AtLeast(usize),
    /// Exactly `count` eigenvalues in (σ, `limit`] (known from an inertia count).
    Exactly { limit: f64, count: usize },
}

/// A converged eigenpair: λ (rad²/s²), M-normalised vector, relative residual bound on θ.
pub(crate) struct RitzPair {
    pub lambda: f64,
    pub vector: Vec<f64>,
}

/// An M-orthonormal set of vectors X with M X: the Lanczos basis, or the already accepted
/// eigenvectors (locked: the run works in their M-orthogonal complement, so it neither finds
/// them again nor spends steps on them).
#[derive(Clone, Copy)]
pub(crate) struct Locked<'a> {
    pub x: MatRef<'a, f64>,
    pub mx: MatRef<'a, f64>,
}

/// Outcome of a run.
pub(crate) struct RunResult {
    /// Every converged pair with λ above the lower goal's bound, sorted by λ (both sides of σ).
    pub pairs: Vec<RitzPair>,
    /// Whether both goals were met before the basis was full.
    pub satisfied: bool,
    /// Number of block steps taken.
    pub steps: usize,
    /// Final basis size.
    pub basis: usize,
    /// Wall time of the triangular solves, the orthogonalisation and the Rayleigh–Ritz
    /// solves with convergence tests (s).
    pub solve_s: f64,
    pub orthogonalize_s: f64,
    pub rayleigh_ritz_s: f64,
    /// Dense Rayleigh–Ritz solves made, and second Gram–Schmidt passes made.
    pub ritz_solves: usize,
    pub second_passes: usize,
}

/// Runs block Lanczos with the factor of K − σM until the goals are met or the basis is full.
pub(crate) fn run(
    fac: &ShiftedFactor<'_>,
    m: SparseColMatRef<'_, usize, f64>,
    locked: Option<Locked<'_>>,
    lower: LowerGoal,
    upper: UpperGoal,
    cfg: RunConfig,
) -> Result<RunResult, EigenError> {
    let n = m.nrows();
    let n_locked = locked.map_or(0, |l| l.x.ncols());
    let sigma = fac.sigma;
    let max_basis = cfg.max_basis.min(n.saturating_sub(n_locked)).max(1);
    let b0 = cfg.block.min(max_basis).max(1);
    let par = cfg.par;
    let mut rng = StdRng::seed_from_u64(cfg.seed);

    let mut v = Mat::<f64>::zeros(n, max_basis);
    let mut mv = Mat::<f64>::zeros(n, max_basis);
    let mut t = Mat::<f64>::zeros(max_basis, max_basis);

    // Start block: random, M-orthonormalised.
    {
        let mut w = Mat::<f64>::from_fn(n, b0, |_, _| rng.random_range(-1.0..1.0));
        let mut mw = Mat::<f64>::zeros(n, b0);
        sparse_dense_matmul(mw.as_mut(), Accum::Replace, m, w.as_ref(), 1.0, par);
        for _ in 0..2 {
            deflate(&mut w, &mut mw, locked, par);
        }
        let (_r, bw) = orthonormalize(
            &mut w,
            &mut mw,
            Locked {
                x: v.as_ref().subcols(0, 0),
                mx: mv.as_ref().subcols(0, 0),
            },
            locked,
            m,
            &mut rng,
            par,
        )?;
        debug_assert_eq!(bw, b0);
        v.as_mut().subcols_mut(0, b0).copy_from(&w);
        mv.as_mut().subcols_mut(0, b0).copy_from(&mw);
    }

    // Column ranges of the blocks: block j occupies [starts[j], starts[j+1]).
    let mut starts = vec![0usize, b0];
    let mut steps = 0usize;
    let (mut solve_s, mut orth_s, mut ritz_s) = (0.0, 0.0, 0.0);
    let mut ritz_solves = 0usize;
    loop {
        let j = starts.len() - 2;
        let (p, bj) = (starts[j], starts[j + 1] - starts[j]);
        let q = p + bj; // basis size so far
        steps += 1;

        // W = Op V_j = (K − σM)⁻¹ (M V_j).
        let mut w = mv.as_ref().subcols(p, bj).to_owned();
        let t_solve = std::time::Instant::now();
        fac.solve_in_place(w.as_mut(), par);
        let t_solve = t_solve.elapsed().as_secs_f64();
        solve_s += t_solve;
        let t_orth = std::time::Instant::now();
        let mut mw = Mat::<f64>::zeros(n, bj);
        sparse_dense_matmul(mw.as_mut(), Accum::Replace, m, w.as_ref(), 1.0, par);

        // Locked vectors are invariant under Op, so W stays M-orthogonal to them in exact
        // arithmetic; one pass removes the drift. Then full reorthogonalisation against
        // V[:, 0..q]; the j-th block of the coefficients is the diagonal block A_j of T.
        deflate(&mut w, &mut mw, locked, par);
        let coeff = project_out(
            &mut w,
            &mut mw,
            v.as_ref().subcols(0, q),
            mv.as_ref().subcols(0, q),
            par,
        );
        let coeff2 = project_out(
            &mut w,
            &mut mw,
            v.as_ref().subcols(0, q),
            mv.as_ref().subcols(0, q),
            par,
        );
        for c in 0..bj {
            for r in 0..bj {
                let a = coeff[(p + r, c)] + coeff2[(p + r, c)];
                let at = coeff[(p + c, r)] + coeff2[(p + c, r)];
                t[(p + r, p + c)] = 0.5 * (a + at);
            }
        }

        // Next block (if there is room): W = V_{j+1} B_j.
        let room = max_basis - q;
        let b_next = bj.min(room);
        let mut b_j = Mat::<f64>::zeros(bj, bj); // residual coupling for the Ritz test
        let full = b_next == 0;
        if !full {
            let (r, _) = orthonormalize(
                &mut w,
                &mut mw,
                Locked {
                    x: v.as_ref().subcols(0, q),
                    mx: mv.as_ref().subcols(0, q),
                },
                locked,
                m,
                &mut rng,
                par,
            )?;
            // r: bj × bj with W_old = W_new r. Keep the first b_next new columns only when the
            // basis is about to be full (the rest of the coupling is then lost, which only
            // weakens the residual bound; the final block's residuals stay exact below).
            v.as_mut()
                .subcols_mut(q, b_next)
                .copy_from(w.as_ref().subcols(0, b_next));
            mv.as_mut()
                .subcols_mut(q, b_next)
                .copy_from(mw.as_ref().subcols(0, b_next));
            for c in 0..bj {
                for rr in 0..b_next {
                    t[(q + rr, p + c)] = r[(rr, c)];
                    t[(p + c, q + rr)] = r[(rr, c)];
                }
            }
            b_j = r;
            starts.push(q + b_next);
        } else {
            // Basis full: the residual of the last block is ‖W‖_M after projection.
            let g = gram(w.as_ref(), mw.as_ref(), par);
            let evd = g
                .self_adjoint_eigen(Side::Lower)
                .map_err(|e| EigenError::Dense(format!("{e:?}")))?;
            let s = evd.S().column_vector();
            let u = evd.U();
            // b_j with b_jᵀ b_j = G: take Λ^{1/2} Uᵀ.
            for rr in 0..bj {
                let sq = s[rr].max(0.0).sqrt();
                for c in 0..bj {
                    b_j[(rr, c)] = sq * u[(c, rr)];
                }
            }
        }

        // Rayleigh–Ritz on T[0..q, 0..q] and the convergence tests.
        let t_orth = t_orth.elapsed().as_secs_f64();
        orth_s += t_orth;
        let t_ritz = std::time::Instant::now();
        ritz_solves += 1;
        let tq = t.as_ref().submatrix(0, 0, q, q).to_owned();
        let evd = tq
            .self_adjoint_eigen(Side::Lower)
            .map_err(|e| EigenError::Dense(format!("{e:?}")))?;
        let theta: Vec<f64> = evd.S().column_vector().iter().copied().collect();
        let s = evd.U();
        let residual: Vec<f64> = (0..q)
            .map(|i| {
                let mut acc = 0.0;
                for rr in 0..b_j.nrows() {
                    let mut x = 0.0;
                    for c in 0..bj {
                        x += b_j[(rr, c)] * s[(p + c, i)];
                    }
                    acc += x * x;
                }
                acc.sqrt()
            })
            .collect();
        let converged: Vec<bool> = (0..q)
            .map(|i| theta[i] != 0.0 && residual[i] <= cfg.tol * theta[i].abs())
            .collect();
        let lam = |i: usize| sigma + 1.0 / theta[i];

        // Lower side: θ < 0, λ in (lower, σ].
        let lower_hits: Vec<usize> = (0..q)
            .filter(|&i| theta[i] < 0.0 && converged[i] && lam(i) > lower.lower)
            .collect();
        let lower_ok = lower_hits.len() >= lower.count;
        // Upper side: θ > 0 in descending θ = ascending λ above σ.
        let mut above: Vec<usize> = (0..q).filter(|&i| theta[i] > 0.0).collect();
        above.sort_by(|&a, &b| theta[b].total_cmp(&theta[a]));
        let contiguous: Vec<usize> = above
            .iter()
            .copied()
            .take_while(|&i| converged[i])
            .collect();
        let limit = match upper {
            UpperGoal::Exactly { limit, .. } => limit,
            _ => f64::INFINITY,
        };
        let upper_ok = match upper {
            UpperGoal::AtLeast(k) => contiguous.len() >= k,
            UpperGoal::Exactly { count, .. } => {
                let hits = above
                    .iter()
                    .filter(|&&i| converged[i] && lam(i) <= limit)
                    .count();
                hits >= count
            }
        };
        let done = lower_ok && upper_ok;
        ritz_s += t_ritz.elapsed().as_secs_f64();
        if std::env::var_os("MODALFLEX_DEBUG_STEPS").is_some() {
            let nconv = converged.iter().filter(|&&c| c).count();
            eprintln!(
                "step {steps} q {q} sigma {sigma:e} conv {nconv} lower {}/{} upper {} ok {upper_ok} solve {t_solve:.3} orth {t_orth:.3} ritz {:.3}",
                lower_hits.len(),
                lower.count,
                contiguous.len(),
                t_ritz.elapsed().as_secs_f64()
            );
            let mut idx: Vec<usize> = (0..q).collect();
            idx.sort_by(|&a, &b| theta[b].abs().total_cmp(&theta[a].abs()));
            for &i in idx.iter().take(4) {
                eprintln!(
                    "   theta {:e} lam {:e} res/theta {:e}",
                    theta[i],
                    lam(i),
                    residual[i] / theta[i].abs()
                );
            }
        }
        if done || full {
            let mut sel: Vec<usize> = (0..q)
                .filter(|&i| theta[i] != 0.0 && converged[i] && lam(i) > lower.lower)
                .collect();
            sel.sort_by(|&a, &b| lam(a).total_cmp(&lam(b)));
            let pairs = ritz_pairs(v.as_ref().subcols(0, q), s, &sel, &lam, par);
            return Ok(RunResult {
                pairs,
                satisfied: done,
                steps,
                basis: q,
                solve_s,
                orthogonalize_s: orth_s,
                rayleigh_ritz_s: ritz_s,
                ritz_solves,
                second_passes: steps,
            });
        }
    }
}

/// W −= X (MXᵀ W) for the locked vectors X (and MW alike).
fn deflate(w: &mut Mat<f64>, mw: &mut Mat<f64>, locked: Option<Locked<'_>>, par: Par) {
    if let Some(l) = locked {
        project_out(w, mw, l.x, l.mx, par);
    }
}

/// Ritz vectors X = V S[:, sel] with their eigenvalues.
fn ritz_pairs(
    v: MatRef<'_, f64>,
    s: MatRef<'_, f64>,
    sel: &[usize],
    lam: &dyn Fn(usize) -> f64,
    par: Par,
) -> Vec<RitzPair> {
    let (n, q) = (v.nrows(), v.ncols());
    let ssel = Mat::<f64>::from_fn(q, sel.len(), |r, c| s[(r, sel[c])]);
    let mut x = Mat::<f64>::zeros(n, sel.len());
    matmul(x.as_mut(), Accum::Replace, v, ssel.as_ref(), 1.0, par);
    sel.iter()
        .enumerate()
        .map(|(c, &i)| RitzPair {
            lambda: lam(i),
            vector: x.col(c).iter().copied().collect(),
        })
        .collect()
}

/// W −= V (MVᵀ W), MW −= MV (MVᵀ W); returns the coefficients MVᵀ W (q × b).
fn project_out(
    w: &mut Mat<f64>,
    mw: &mut Mat<f64>,
    v: MatRef<'_, f64>,
    mv: MatRef<'_, f64>,
    par: Par,
) -> Mat<f64> {
    let q = v.ncols();
    let b = w.ncols();
    let mut c = Mat::<f64>::zeros(q, b);
    if q == 0 {
        return c;
    }
    matmul(
        c.as_mut(),
        Accum::Replace,
        mv.transpose(),
        w.as_ref(),
        1.0,
        par,
    );
    matmul(w.as_mut(), Accum::Add, v, c.as_ref(), -1.0, par);
    matmul(mw.as_mut(), Accum::Add, mv, c.as_ref(), -1.0, par);
    c
}

/// Symmetrised Gram matrix Wᵀ(MW).
fn gram(w: MatRef<'_, f64>, mw: MatRef<'_, f64>, par: Par) -> Mat<f64> {
    let b = w.ncols();
    let mut g = Mat::<f64>::zeros(b, b);
    matmul(g.as_mut(), Accum::Replace, w.transpose(), mw, 1.0, par);
    Mat::from_fn(b, b, |i, j| 0.5 * (g[(i, j)] + g[(j, i)]))
}

/// M-orthonormalises the columns of W against the basis V and among themselves.
///
/// Returns R (b × b) with W_in = W_out R (after the projection against V), and the number of
/// columns b. Directions that are numerically dependent (the Krylov space is exhausted) get
/// random replacements, with zero rows in R, so the basis keeps growing.
fn orthonormalize(
    w: &mut Mat<f64>,
    mw: &mut Mat<f64>,
    basis: Locked<'_>,
    locked: Option<Locked<'_>>,
    m: SparseColMatRef<'_, usize, f64>,
    rng: &mut StdRng,
    par: Par,
) -> Result<(Mat<f64>, usize), EigenError> {
    let b = w.ncols();
    let n = w.nrows();
    let mut r_total = Mat::<f64>::identity(b, b);
    let reference = gram(w.as_ref(), mw.as_ref(), par);
    let ref_max = (0..b).fold(0.0f64, |a, i| a.max(reference[(i, i)]));
    // Up to three rounds: the second one fixes the loss of orthogonality after heavy
    // cancellation (CholQR2-like); the third covers random replacements.
    for round in 0..3 {
        let g = gram(w.as_ref(), mw.as_ref(), par);
        let evd = g
            .self_adjoint_eigen(Side::Lower)
            .map_err(|e| EigenError::Dense(format!("{e:?}")))?;
        let lam: Vec<f64> = evd.S().column_vector().iter().copied().collect();
        let u = evd.U().to_owned();
        let lmax = lam.iter().fold(0.0f64, |a, &x| a.max(x));
        let scale = if round == 0 { ref_max.max(lmax) } else { lmax };
        let thresh = 1e-18 * scale.max(f64::MIN_POSITIVE);
        // Strongest directions first, so that a truncated last block keeps the best ones.
        let good: Vec<usize> = (0..b).rev().filter(|&i| lam[i] > thresh).collect();
        // New W = W U_good Λ^{-1/2}, R_round = Λ^{1/2} U_goodᵀ (rows of deficient ones zero).
        let mut transform = Mat::<f64>::zeros(b, b);
        let mut r_round = Mat::<f64>::zeros(b, b);
        for (k, &i) in good.iter().enumerate() {
            let sq = lam[i].sqrt();
            for row in 0..b {
                transform[(row, k)] = u[(row, i)] / sq;
                r_round[(k, row)] = sq * u[(row, i)];
            }
        }
        let mut w_new = Mat::<f64>::zeros(n, b);
        let mut mw_new = Mat::<f64>::zeros(n, b);
        matmul(
            w_new.as_mut(),
            Accum::Replace,
            w.as_ref(),
            transform.as_ref(),
            1.0,
            par,
        );
        matmul(
            mw_new.as_mut(),
            Accum::Replace,
            mw.as_ref(),
            transform.as_ref(),
            1.0,
            par,
        );
        let n_good = good.len();
        if n_good < b {
            // Random replacements for the deficient directions.
            for c in n_good..b {
                for i in 0..n {
                    w_new[(i, c)] = rng.random_range(-1.0..1.0);
                }
            }
            let mut tail = w_new.as_ref().subcols(n_good, b - n_good).to_owned();
            let mut mtail = Mat::<f64>::zeros(n, b - n_good);
            sparse_dense_matmul(mtail.as_mut(), Accum::Replace, m, tail.as_ref(), 1.0, par);
            for _ in 0..2 {
                deflate(&mut tail, &mut mtail, locked, par);
                project_out(&mut tail, &mut mtail, basis.x, basis.mx, par);
                let head = w_new.as_ref().subcols(0, n_good).to_owned();
                let mhead = mw_new.as_ref().subcols(0, n_good).to_owned();
                project_out(&mut tail, &mut mtail, head.as_ref(), mhead.as_ref(), par);
            }
            w_new
                .as_mut()
                .subcols_mut(n_good, b - n_good)
                .copy_from(&tail);
            mw_new
                .as_mut()
                .subcols_mut(n_good, b - n_good)
                .copy_from(&mtail);
        }
        // Accumulate R: W_prev = W_new R_round, so W_in = W_new (R_round R_total).
        let mut r_acc = Mat::<f64>::zeros(b, b);
        matmul(
            r_acc.as_mut(),
            Accum::Replace,
            r_round.as_ref(),
            r_total.as_ref(),
            1.0,
            par,
        );
        r_total = r_acc;
        *w = w_new;
        *mw = mw_new;
        // Another round if the Gram matrix was far from the identity (cancellation) or if
        // replacements were added; then also project against V again.
        let lmin_good = good.iter().map(|&i| lam[i]).fold(f64::INFINITY, f64::min);
        let needs_more = n_good < b || lmin_good < 1e-4 * scale;
        if !needs_more || round == 2 {
            break;
        }
        // Heavy cancellation: project against V once more. The coupling this removes is at
        // rounding level after the caller's two full passes, so it is not added to T.
        deflate(w, mw, locked, par);
        project_out(w, mw, basis.x, basis.mx, par);
    }
    Ok((r_total, b))
}
