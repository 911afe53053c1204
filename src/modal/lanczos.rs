//! One block shift-invert Lanczos run at a fixed shift σ.
//!
//! The operator is Op = (K − σM)⁻¹ M, self-adjoint in the M-inner product, with eigenvalues
//! θ = 1/(λ − σ): the eigenvalues λ nearest σ on either side become the largest |θ| and
//! converge first. The basis V is M-orthonormal (full block Gram–Schmidt against the whole
//! basis), the projected matrix T = VᵀM Op V is block tridiagonal, and Ritz pairs are judged
//! converged from the usual Lanczos residual bound ‖Op x − θx‖_M = ‖B_j s_j‖ (Grimes, Lewis &
//! Simon, SIAM J. Matrix Anal. Appl. 15 (1994) 228–272, §3–4).
//!
//! Blocks make the triangular solves and the reorthogonalisation matrix–matrix work, and a
//! block of size ≥ 2 sees both members of the exactly paired bending modes of a tube.
//!
//! Cost structure of one step (what `EigenStats` times):
//! - *solve*: W = (K − σM)⁻¹ (M V_j), one multi-RHS pair of triangular solves;
//! - *orthogonalise*: one classical Gram–Schmidt pass of W against the locked modes and the
//!   basis, C = [X V]ᵀ(MW), W −= [X V] C, then MW = M·W by a sparse product (M on its own
//!   pattern is cheap; nothing else keeps M·V). A second pass is made only when a DGKS-type
//!   test (Daniel, Gragg, Kaufman & Stewart, Math. Comp. 30 (1976) 772–795) finds that a
//!   column lost more than a factor η of its M-norm in the first pass — the cancellation that
//!   makes one pass inaccurate ("twice is enough": Giraud, Langou & Rozložník, Comput. Math.
//!   Appl. 50 (2005) 1069–1075; η below). The block is then M-orthonormalised within itself
//!   (Cholesky-QR by a symmetric eigen-decomposition, repeated if ill-conditioned);
//! - *Rayleigh–Ritz*: the dense eigen-decomposition of T and the convergence tests. It costs
//!   O(q³) for a basis of q columns, so it is made only once the basis can hold the wanted
//!   pairs and then whenever the steps since the last test cost about as much (a flop
//!   model, so that the schedule — and the result — does not depend on the machine's load).

use std::time::Instant;

use faer::linalg::matmul::matmul;
use faer::sparse::SparseColMatRef;
use faer::{Accum, Mat, MatMut, MatRef, Par, Side};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

use super::eigen::{EigenError, Progress, Residuals};
use super::shift::ShiftedFactor;
use super::spmm::sym_times;

/// Reorthogonalisation threshold: a second Gram–Schmidt pass when ‖w_after‖ < η ‖w_before‖
/// (M-norms). One classical pass leaves W orthogonal to the basis to about ε‖w_before‖/‖w_after‖
/// (Giraud et al. 2005), so η = 10⁻² keeps the basis orthogonal to ~100ε. DGKS's own 1/√2
/// asked for a second pass on 60 of 61 steps of the 6k-DOF soft-tissue run (every Lanczos
/// step removes most of the new block's norm); 10⁻² asked for none there, with the same
/// eigenvalues, residuals and M-orthonormality (tests/eigen_lanczos.rs, tests/modal_fe.rs).
const DGKS_ETA: f64 = 1e-2;

/// Numerical settings of one run.
#[derive(Clone)]
pub(crate) struct RunConfig {
    /// Block size b.
    pub block: usize,
    /// Largest basis size (columns of V).
    pub max_basis: usize,
    /// Number of pairs the run is expected to deliver (schedules the first Rayleigh–Ritz).
    pub wanted: usize,
    /// Relative residual tolerance on θ.
    pub tol: f64,
    /// Parallelism of the dense and sparse kernels.
    pub par: Par,
    /// Seed of the random start block.
    pub seed: u64,
    /// Floating-point operations of one triangular solve with one right-hand side (about
    /// 4 × stored factor values): the cost model of the Rayleigh–Ritz schedule.
    pub solve_flops: f64,
    /// Per-step diagnostics (Ritz values, convergence), if wanted.
    pub trace: Option<Progress>,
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

/// A converged eigenpair: λ (rad²/s²) and its vector (M-normalised up to rounding).
pub(crate) struct RitzPair {
    pub lambda: f64,
    pub vector: Vec<f64>,
    /// The pair's true residual measures, once the eigen walk has computed them (zero
    /// before).
    pub residual: Residuals,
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
    /// Wall time of the triangular solves (s).
    pub solve_s: f64,
    /// Wall time of the orthogonalisation (s).
    pub orthogonalize_s: f64,
    /// Wall time of the Rayleigh–Ritz solves with their convergence tests (s).
    pub rayleigh_ritz_s: f64,
    /// Dense Rayleigh–Ritz solves made.
    pub ritz_solves: usize,
    /// Second Gram–Schmidt passes made.
    pub second_passes: usize,
}

/// The fixed context of a run: M, the locked vectors, parallelism, counters.
struct Ctx<'a> {
    m: SparseColMatRef<'a, usize, f64>,
    locked: Option<MatRef<'a, f64>>,
    par: Par,
    second_passes: usize,
}

impl Ctx<'_> {
    /// MW = M·W.
    fn m_times(&self, w: MatRef<'_, f64>, mw: MatMut<'_, f64>) {
        sym_times(self.m, w, mw, self.par);
    }

    /// One classical Gram–Schmidt pass of W against the locked vectors and `basis` (all
    /// M-orthonormal, mutually M-orthogonal), with MW = M·W on entry; on return W is
    /// updated, MW is stale, and the basis coefficients Vᵀ(MW) are returned.
    fn project_pass(
        &self,
        w: &mut Mat<f64>,
        mw: MatRef<'_, f64>,
        basis: MatRef<'_, f64>,
    ) -> Mat<f64> {
        if let Some(x) = self.locked {
            project(w, mw, x, self.par);
        }
        project(w, mw, basis, self.par)
    }

    /// Orthogonalises W (with MW = M·W on entry and on return) against the locked vectors
    /// and `basis`: one pass, and a second where the DGKS test asks for it. Returns the
    /// summed basis coefficients.
    fn orthogonalize(
        &mut self,
        w: &mut Mat<f64>,
        mw: &mut Mat<f64>,
        basis: MatRef<'_, f64>,
    ) -> Mat<f64> {
        let before = col_dots(w.as_ref(), mw.as_ref());
        let mut c = self.project_pass(w, mw.as_ref(), basis);
        self.m_times(w.as_ref(), mw.as_mut());
        let after = col_dots(w.as_ref(), mw.as_ref());
        let lost = before
            .iter()
            .zip(&after)
            .any(|(&b, &a)| a < DGKS_ETA * DGKS_ETA * b);
        if lost {
            self.second_passes += 1;
            let c2 = self.project_pass(w, mw.as_ref(), basis);
            self.m_times(w.as_ref(), mw.as_mut());
            c += c2;
        }
        c
    }
}

/// Runs block Lanczos with the factor of K − σM until the goals are met or the basis is full.
///
/// `locked` holds M-orthonormal vectors (accepted eigenvectors) whose M-orthogonal
/// complement the run works in: it neither finds them again nor spends steps on them.
pub(crate) fn run(
    fac: &ShiftedFactor<'_>,
    m: SparseColMatRef<'_, usize, f64>,
    locked: Option<MatRef<'_, f64>>,
    lower: LowerGoal,
    upper: UpperGoal,
    cfg: RunConfig,
) -> Result<RunResult, EigenError> {
    let n = m.nrows();
    let n_locked = locked.map_or(0, |l| l.ncols());
    let max_basis = cfg.max_basis.min(n.saturating_sub(n_locked)).max(1);
    let b0 = cfg.block.min(max_basis).max(1);
    let par = cfg.par;
    let mut rng = StdRng::seed_from_u64(cfg.seed);
    let mut ctx = Ctx {
        m,
        locked,
        par,
        second_passes: 0,
    };
    let mut v = Mat::<f64>::zeros(n, max_basis);
    let mut t = Mat::<f64>::zeros(max_basis, max_basis);
    let mut out = RunResult {
        pairs: Vec::new(),
        satisfied: false,
        steps: 0,
        basis: 0,
        solve_s: 0.0,
        orthogonalize_s: 0.0,
        rayleigh_ritz_s: 0.0,
        ritz_solves: 0,
        second_passes: 0,
    };

    // Start block: random, M-orthogonal to the locked vectors, M-orthonormal; its M·V is
    // the first right-hand side.
    let t_orth = Instant::now();
    let mut mv_block = {
        let mut w = Mat::<f64>::from_fn(n, b0, |_, _| rng.random_range(-1.0..1.0));
        let mut mw = Mat::<f64>::zeros(n, b0);
        ctx.m_times(w.as_ref(), mw.as_mut());
        ctx.orthogonalize(&mut w, &mut mw, v.as_ref().subcols(0, 0));
        orthonormalize(
            &mut w,
            &mut mw,
            v.as_ref().subcols(0, 0),
            &mut ctx,
            &mut rng,
        )?;
        v.as_mut().subcols_mut(0, b0).copy_from(&w);
        mw
    };
    out.orthogonalize_s += t_orth.elapsed().as_secs_f64();

    // Column ranges of the blocks: block j occupies [starts[j], starts[j+1]).
    let mut starts = vec![0usize, b0];
    let mut schedule = RitzSchedule::new(&cfg, lower, upper, n, n_locked, max_basis);
    loop {
        let j = starts.len() - 2;
        let (p, bj) = (starts[j], starts[j + 1] - starts[j]);
        let q = p + bj; // basis size so far
        out.steps += 1;

        // W = Op V_j = (K − σM)⁻¹ (M V_j).
        let t_solve = Instant::now();
        let mut w = mv_block;
        fac.solve_in_place(w.as_mut(), par);
        out.solve_s += t_solve.elapsed().as_secs_f64();

        // Full reorthogonalisation against V[:, 0..q] (and the locked vectors, which are
        // invariant under Op: W stays M-orthogonal to them up to rounding drift). The j-th
        // block of the coefficients is the diagonal block A_j of T.
        let t_orth = Instant::now();
        let mut mw = Mat::<f64>::zeros(n, bj);
        ctx.m_times(w.as_ref(), mw.as_mut());
        let coeff = ctx.orthogonalize(&mut w, &mut mw, v.as_ref().subcols(0, q));
        for c in 0..bj {
            for r in 0..bj {
                t[(p + r, p + c)] = 0.5 * (coeff[(p + r, c)] + coeff[(p + c, r)]);
            }
        }

        // Next block (if there is room): W = V_{j+1} B_j.
        let b_next = bj.min(max_basis - q);
        let full = b_next == 0;
        let b_j = if !full {
            let r = orthonormalize(
                &mut w,
                &mut mw,
                v.as_ref().subcols(0, q),
                &mut ctx,
                &mut rng,
            )?;
            // r: bj × bj with W_old = W_new r. Keep the first b_next new columns only when the
            // basis is about to be full (the rest of the coupling is then lost, which only
            // weakens the residual bound; the final block's residuals stay exact below).
            v.as_mut()
                .subcols_mut(q, b_next)
                .copy_from(w.as_ref().subcols(0, b_next));
            for c in 0..bj {
                for rr in 0..b_next {
                    t[(q + rr, p + c)] = r[(rr, c)];
                    t[(p + c, q + rr)] = r[(rr, c)];
                }
            }
            starts.push(q + b_next);
            r
        } else {
            residual_coupling(w.as_ref(), mw.as_ref(), par)?
        };
        mv_block = mw.as_ref().subcols(0, b_next).to_owned();
        out.orthogonalize_s += t_orth.elapsed().as_secs_f64();

        // Rayleigh–Ritz on T[0..q, 0..q] and the convergence tests, when scheduled.
        if !(full || schedule.due(q, bj)) {
            continue;
        }
        let t_ritz = Instant::now();
        out.ritz_solves += 1;
        let ritz = rayleigh_ritz(t.as_ref().submatrix(0, 0, q, q), b_j.as_ref(), p, bj)?;
        let verdict = ritz.judge(fac.sigma, lower, upper, cfg.tol);
        out.rayleigh_ritz_s += t_ritz.elapsed().as_secs_f64();
        if let Some(trace) = &cfg.trace {
            trace(&ritz.describe(out.steps, q, fac.sigma, lower, &verdict, cfg.tol));
        }
        schedule.tested(q);
        if verdict.done || full {
            let t_vec = Instant::now();
            out.pairs = ritz_pairs(
                v.as_ref().subcols(0, q),
                ritz.s.as_ref(),
                &verdict.accepted,
                &|i| ritz.lambda(fac.sigma, i),
                par,
            );
            out.rayleigh_ritz_s += t_vec.elapsed().as_secs_f64();
            out.satisfied = verdict.done;
            out.basis = q;
            out.second_passes = ctx.second_passes;
            return Ok(out);
        }
    }
}

/// When to make the next Rayleigh–Ritz solve: not before the basis can hold the wanted pairs
/// (wanted + one block), then whenever the steps since the last solve cost (by a flop
/// model) at least as much as one dense eigen-decomposition of the current T.
struct RitzSchedule {
    first_q: usize,
    /// Flops of one step per basis column already there (orthogonalisation) and fixed
    /// (solve, sparse products), per right-hand side.
    per_column: f64,
    fixed: f64,
    since_test: f64,
}

impl RitzSchedule {
    fn new(
        cfg: &RunConfig,
        lower: LowerGoal,
        upper: UpperGoal,
        n: usize,
        n_locked: usize,
        max_basis: usize,
    ) -> Self {
        let want_above = match upper {
            UpperGoal::AtLeast(k) => k,
            UpperGoal::Exactly { count, .. } => count,
        };
        let want = (lower.count + want_above).max(cfg.wanted);
        let nf = n as f64;
        RitzSchedule {
            first_q: (want + cfg.block).max(want * 3 / 2).min(max_basis),
            // Two GEMMs (coefficients, update) of 2·n flops per column and RHS, one pass.
            per_column: 4.0 * nf,
            fixed: cfg.solve_flops + 4.0 * nf * n_locked as f64,
            since_test: 0.0,
        }
    }

    /// Records a step that grew the basis to q columns with a block of bj; true when a
    /// Rayleigh–Ritz solve is due.
    fn due(&mut self, q: usize, bj: usize) -> bool {
        self.since_test += (self.fixed + self.per_column * q as f64) * bj as f64;
        let evd = 20.0 * (q as f64).powi(3);
        q >= self.first_q && self.since_test >= evd
    }

    fn tested(&mut self, _q: usize) {
        self.since_test = 0.0;
    }
}

/// The residual coupling b_j of the last block when the basis is full: bᵀb = WᵀMW after the
/// projection (the Ritz residual is then ‖b s_last‖ exactly).
fn residual_coupling(
    w: MatRef<'_, f64>,
    mw: MatRef<'_, f64>,
    par: Par,
) -> Result<Mat<f64>, EigenError> {
    let bj = w.ncols();
    let g = gram(w, mw, par);
    let evd = g
        .self_adjoint_eigen(Side::Lower)
        .map_err(|e| EigenError::Dense(format!("{e:?}")))?;
    let s = evd.S().column_vector();
    let u = evd.U();
    // b with bᵀ b = G: take Λ^{1/2} Uᵀ.
    Ok(Mat::from_fn(bj, bj, |rr, c| {
        s[rr].max(0.0).sqrt() * u[(c, rr)]
    }))
}

/// The Ritz values θ, vectors S of T, and the residual bounds ‖B_j S[last block, i]‖.
struct Ritz {
    theta: Vec<f64>,
    s: Mat<f64>,
    residual: Vec<f64>,
}

/// Which Ritz pairs converged and whether the goals are met.
struct Verdict {
    converged: Vec<bool>,
    /// Converged pairs with λ above the lower bound, ascending in λ.
    accepted: Vec<usize>,
    lower_hits: usize,
    upper_run: usize,
    done: bool,
}

fn rayleigh_ritz(
    t: MatRef<'_, f64>,
    b_j: MatRef<'_, f64>,
    p: usize,
    bj: usize,
) -> Result<Ritz, EigenError> {
    let q = t.nrows();
    let evd = t
        .to_owned()
        .self_adjoint_eigen(Side::Lower)
        .map_err(|e| EigenError::Dense(format!("{e:?}")))?;
    let theta: Vec<f64> = evd.S().column_vector().iter().copied().collect();
    let s = evd.U().to_owned();
    let residual = (0..q)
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
    Ok(Ritz { theta, s, residual })
}

impl Ritz {
    fn lambda(&self, sigma: f64, i: usize) -> f64 {
        sigma + 1.0 / self.theta[i]
    }

    fn judge(&self, sigma: f64, lower: LowerGoal, upper: UpperGoal, tol: f64) -> Verdict {
        let q = self.theta.len();
        let th = &self.theta;
        let converged: Vec<bool> = (0..q)
            .map(|i| th[i] != 0.0 && self.residual[i] <= tol * th[i].abs())
            .collect();
        // Lower side: θ < 0, λ in (lower, σ].
        let lower_hits = (0..q)
            .filter(|&i| th[i] < 0.0 && converged[i] && self.lambda(sigma, i) > lower.lower)
            .count();
        // Upper side: θ > 0 in descending θ = ascending λ above σ.
        let mut above: Vec<usize> = (0..q).filter(|&i| th[i] > 0.0).collect();
        above.sort_by(|&a, &b| th[b].total_cmp(&th[a]));
        let upper_run = above.iter().take_while(|&&i| converged[i]).count();
        let upper_ok = match upper {
            UpperGoal::AtLeast(k) => upper_run >= k,
            UpperGoal::Exactly { limit, count } => {
                above
                    .iter()
                    .filter(|&&i| converged[i] && self.lambda(sigma, i) <= limit)
                    .count()
                    >= count
            }
        };
        let mut accepted: Vec<usize> = (0..q)
            .filter(|&i| th[i] != 0.0 && converged[i] && self.lambda(sigma, i) > lower.lower)
            .collect();
        accepted.sort_by(|&a, &b| self.lambda(sigma, a).total_cmp(&self.lambda(sigma, b)));
        Verdict {
            done: lower_hits >= lower.count && upper_ok,
            converged,
            accepted,
            lower_hits,
            upper_run,
        }
    }

    /// One diagnostic line per test, with the four largest |θ|.
    fn describe(
        &self,
        step: usize,
        q: usize,
        sigma: f64,
        lower: LowerGoal,
        v: &Verdict,
        _tol: f64,
    ) -> String {
        let nconv = v.converged.iter().filter(|&&c| c).count();
        let mut idx: Vec<usize> = (0..q).collect();
        idx.sort_by(|&a, &b| self.theta[b].abs().total_cmp(&self.theta[a].abs()));
        let mut s = format!(
            "step {step} q {q} sigma {sigma:e} converged {nconv} lower {}/{} upper {} done {}",
            v.lower_hits, lower.count, v.upper_run, v.done
        );
        for &i in idx.iter().take(4) {
            s += &format!(
                "\n   theta {:e} lambda {:e} res/theta {:e}",
                self.theta[i],
                self.lambda(sigma, i),
                self.residual[i] / self.theta[i].abs()
            );
        }
        s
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
            residual: Residuals::default(),
        })
        .collect()
}

/// W −= X C with C = Xᵀ(MW) (MW = M·W before the update; X M-orthonormal); returns C.
fn project(w: &mut Mat<f64>, mw: MatRef<'_, f64>, x: MatRef<'_, f64>, par: Par) -> Mat<f64> {
    let mut c = Mat::<f64>::zeros(x.ncols(), w.ncols());
    if x.ncols() == 0 {
        return c;
    }
    matmul(c.as_mut(), Accum::Replace, x.transpose(), mw, 1.0, par);
    matmul(w.as_mut(), Accum::Add, x, c.as_ref(), -1.0, par);
    c
}

/// The M-norms squared wᵢᵀ(Mwᵢ) of the columns.
fn col_dots(w: MatRef<'_, f64>, mw: MatRef<'_, f64>) -> Vec<f64> {
    (0..w.ncols())
        .map(|c| {
            w.col(c)
                .iter()
                .zip(mw.col(c).iter())
                .map(|(a, b)| a * b)
                .sum()
        })
        .collect()
}

/// Symmetrised Gram matrix Wᵀ(MW).
fn gram(w: MatRef<'_, f64>, mw: MatRef<'_, f64>, par: Par) -> Mat<f64> {
    let b = w.ncols();
    let mut g = Mat::<f64>::zeros(b, b);
    matmul(g.as_mut(), Accum::Replace, w.transpose(), mw, 1.0, par);
    Mat::from_fn(b, b, |i, j| 0.5 * (g[(i, j)] + g[(j, i)]))
}

/// M-orthonormalises the columns of W (already orthogonalised against the basis V and the
/// locked vectors) among themselves; MW = M·W on entry and on return.
///
/// Returns R (b × b) with W_in = W_out R. Directions that are numerically dependent (the
/// Krylov space is exhausted) get random replacements, with zero rows in R, so the basis
/// keeps growing.
fn orthonormalize(
    w: &mut Mat<f64>,
    mw: &mut Mat<f64>,
    basis: MatRef<'_, f64>,
    ctx: &mut Ctx<'_>,
    rng: &mut StdRng,
) -> Result<Mat<f64>, EigenError> {
    let par = ctx.par;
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
            // Random replacements for the deficient directions, M-orthogonal to the locked
            // vectors, the basis and the good columns (two passes).
            let mut tail = Mat::<f64>::from_fn(n, b - n_good, |_, _| rng.random_range(-1.0..1.0));
            let mut mtail = Mat::<f64>::zeros(n, b - n_good);
            let head = w_new.as_ref().subcols(0, n_good).to_owned();
            for _ in 0..2 {
                ctx.m_times(tail.as_ref(), mtail.as_mut());
                ctx.project_pass(&mut tail, mtail.as_ref(), basis);
                project(&mut tail, mtail.as_ref(), head.as_ref(), par);
            }
            ctx.m_times(tail.as_ref(), mtail.as_mut());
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
        // rounding level after the caller's orthogonalisation, so it is not added to T.
        ctx.project_pass(w, mw.as_ref(), basis);
        ctx.m_times(w.as_ref(), mw.as_mut());
    }
    Ok(r_total)
}
