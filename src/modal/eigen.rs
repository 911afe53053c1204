//! The complete modal solution of K φ = ω² M φ: every mode below a cutoff, or the N lowest,
//! with a proof that none was missed.
//!
//! Method: block shift-invert Lanczos (`lanczos.rs`) on sparse LDLᵀ
//! factorisations of K − σM ([`super::shift`]), with spectrum slicing when many modes are
//! wanted. Every factorisation is also an *inertia checkpoint*: by Sylvester's law of
//! inertia its negative-pivot count ν(σ) is the number of eigenvalues below σ, so each
//! interval between two checkpoints is known to hold exactly ν(σᵢ) − ν(σᵢ₋₁) of them.
//! The walk places a shift inside the lowest interval that still lacks modes (by a Weyl-law
//! interpolation of the counts, aiming at about `slice_modes` new modes per run), runs
//! Lanczos there in the M-orthogonal complement of the modes already accepted (locking, so
//! nothing is found twice), and stops when every interval up to the goal holds as many
//! accepted modes as its inertia says — which is the completeness proof. The count at the
//! cutoff σ_c = (2π f_cut)² is reported as `sturm_count`. A mismatch is an error ("found N
//! of M modes"), never a silent gap.
//!
//! Accepted eigenvalues are Rayleigh quotients xᵀKx / xᵀMx of the Ritz vectors: the Ritz
//! value σ + 1/θ carries the rounding of the shift-invert operator, which grows with the
//! distance from σ, whereas the Rayleigh quotient is accurate to the square of the vector's
//! error.

use std::sync::Arc;
use std::time::Instant;

use faer::sparse::{SparseColMat, SparseColMatRef, SymbolicSparseColMat};
use faer::{Mat, MatRef, Par};

use super::lanczos::{self, LowerGoal, RitzPair, RunConfig, UpperGoal};
use super::ordering::FillOrdering;
use super::shift::{ShiftAnalysis, ShiftedFactor};
use super::spmm::sym_times;

/// Errors of the eigen solution.
#[derive(Debug, thiserror::Error)]
pub enum EigenError {
    /// K and M do not have matching square shapes.
    #[error("matrix shape mismatch: {0}")]
    Shape(String),
    /// A sparse factorisation failed.
    #[error("factorisation failed: {0}")]
    Factorization(String),
    /// A dense kernel failed (should not happen for finite input).
    #[error("dense eigen solve failed: {0}")]
    Dense(String),
    /// An option is out of range.
    #[error("invalid eigen option `{name}`: {reason}")]
    InvalidOption {
        /// Option name.
        name: &'static str,
        /// Why.
        reason: String,
    },
    /// K − σM has negative pivots for σ below zero: K is not positive semi-definite or M is
    /// not positive definite.
    #[error(
        "K - sigma*M has {negative} negative pivots at sigma = {sigma:e} < 0: the stiffness is not positive semi-definite (bad elements or constraints?)"
    )]
    Indefinite {
        /// The shift.
        sigma: f64,
        /// Negative pivots found.
        negative: usize,
    },
    /// The pencil has negative eigenvalues: K is not positive semi-definite.
    #[error(
        "K has {count} negative eigenvalues (lowest {lowest:e} rad^2/s^2): the stiffness is not positive semi-definite (bad elements or constraints?)"
    )]
    NotSemiDefinite {
        /// Number of negative eigenvalues found.
        count: usize,
        /// The lowest of them (rad²/s²).
        lowest: f64,
    },
    /// Consecutive Lanczos runs accepted no new mode while the inertia count still asks for
    /// some: the walk makes no progress (e.g. eigenvalues closer together than the solver can
    /// resolve, or a cutoff in rounding noise).
    #[error(
        "eigen solution stalled: {runs} Lanczos runs in a row found no new mode ({found} of {expected} found, lowest incomplete interval up to {below_hz:.6} Hz)"
    )]
    Stalled {
        /// Runs without progress.
        runs: usize,
        /// Modes found so far.
        found: usize,
        /// Modes the inertia count asks for.
        expected: usize,
        /// Top of the lowest incomplete interval (Hz).
        below_hz: f64,
    },
    /// The inertia count disagrees with the modes found: some were missed.
    #[error(
        "completeness check failed: found {found} of {expected} modes below {below_hz:.6} Hz (inertia count); the Lanczos runs missed some"
    )]
    Incomplete {
        /// Modes found below the check frequency.
        found: usize,
        /// Eigenvalues below it by inertia.
        expected: usize,
        /// The check frequency (Hz).
        below_hz: f64,
    },
}

/// Eigenvalues closer than this (relative) form a cluster that `Lowest` never cuts.
const CLUSTER_RTOL: f64 = 1e-6;

/// Consecutive Lanczos runs that accept no mode before the walk gives up ([`EigenError::Stalled`]).
const MAX_IDLE_RUNS: usize = 4;

/// Which modes to compute.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ModeSelection {
    /// Every mode with frequency below `max_hz` (Hz), proved complete by an inertia count.
    BelowFrequency {
        /// Cutoff frequency in Hz.
        max_hz: f64,
    },
    /// The `count` lowest modes (rigid modes included).
    Lowest {
        /// Number of modes.
        count: usize,
    },
}

/// A progress callback: receives one human-readable line per stage.
pub type Progress = Arc<dyn Fn(&str) + Send + Sync>;

/// Numerical options of the eigen solution.
#[derive(Clone)]
pub struct EigenOptions {
    /// Lanczos block size (default 12, the fastest of 8, 12, 16, 24 and 32 measured on 9k-
    /// to 87k-DOF Tet10 tubes). A block at least as large as an eigenvalue's multiplicity
    /// finds all its copies in one run; with smaller blocks later runs find the rest, as the
    /// inertia count demands.
    pub block_size: usize,
    /// Target number of new eigenvalues per Lanczos run when slicing (default 150); the
    /// Lanczos basis is sized from it (about 3 vectors per wanted mode).
    pub slice_modes: usize,
    /// Lanczos convergence tolerance: a Ritz pair (θ, s) of the shift-invert operator counts as
    /// converged when its residual bound ‖B_j s_last‖ is below `tol`·|θ|, θ = 1/(λ − σ)
    /// (default 1e-10). It is a bound on the operator's residual, not on ‖Kφ − λMφ‖: that is
    /// checked afterwards against `residual_tol`.
    pub tol: f64,
    /// Parallelism for the factorisations and dense kernels.
    pub par: Par,
    /// Seed of the random start blocks (results are reproducible for a given seed).
    pub seed: u64,
    /// Optional progress reporting: one line per factorisation and per Lanczos run.
    pub progress: Option<Progress>,
    /// Acceptance threshold on the true relative residual ‖Kφ − λMφ‖ / (‖Kφ‖ + |λ|‖Mφ‖) of
    /// each converged pair (default 10⁻⁶; rigid-body modes: on the normwise backward error).
    /// A pair above it is refused and found again by a later Lanczos run at another shift (the
    /// inertia count asks for it); if that copy is no better it is accepted and counted in
    /// [`EigenStats::accepted_above_residual_tol`].
    pub residual_tol: f64,
    /// For [`ModeSelection::Lowest`]: when the count ends inside a cluster of equal
    /// eigenvalues, return the whole cluster (default false: exactly `count` modes, the cut
    /// reported in [`EigenStats::cluster_beyond_count`]).
    pub extend_clusters: bool,
    /// Fill-reducing ordering of the shifted factorisations (default: nested dissection of
    /// the node graph).
    pub ordering: FillOrdering,
    /// Also send per-step Lanczos diagnostics (Ritz values, residuals, convergence counts)
    /// to `progress` (default off; replaces the former `MODALFLEX_DEBUG_STEPS` variable).
    pub trace_steps: bool,
}

impl Default for EigenOptions {
    fn default() -> Self {
        EigenOptions {
            block_size: 12,
            slice_modes: 150,
            tol: 1e-10,
            par: Par::rayon(0),
            seed: 0x6d6f_6461_6c66_6c78,
            progress: None,
            residual_tol: 1e-6,
            extend_clusters: false,
            ordering: FillOrdering::default(),
            trace_steps: false,
        }
    }
}

/// Counters of what the solution did.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct EigenStats {
    /// Shifts used, as frequencies in Hz (negative shifts reported as −√|σ|/2π).
    pub shifts_hz: Vec<f64>,
    /// Number of numeric LDLᵀ factorisations.
    pub factorizations: usize,
    /// Total block Lanczos steps over all runs.
    pub lanczos_steps: usize,
    /// Largest Lanczos basis used (columns).
    pub max_basis: usize,
    /// Largest relative residual ‖Kφ − λMφ‖ / (‖Kφ‖ + |λ|‖Mφ‖) over the returned modes
    /// that are not rigid-body modes (see [`residuals`]).
    pub max_relative_residual: f64,
    /// Largest normwise backward error ‖Kφ − λMφ‖ / ((‖K‖ + |λ| ‖M‖) ‖φ‖) over all
    /// returned modes, rigid ones included (see [`residuals`]).
    pub max_backward_error: f64,
    /// Stored values of one LDLᵀ factor (memory: 8 bytes each).
    pub factor_values: usize,
    /// Converged Ritz pairs refused because their true residual exceeded
    /// [`EigenOptions::residual_tol`] (found again by later runs).
    pub rejected_pairs: usize,
    /// Pairs accepted although above [`EigenOptions::residual_tol`]: refused once, then found
    /// again no better by a run at another shift (the pencil's conditioning limits them; the
    /// largest residual is in `max_relative_residual`).
    pub accepted_above_residual_tol: usize,
    /// For [`ModeSelection::Lowest`]: how many members of a cluster of equal eigenvalues
    /// (relative gap below 10⁻⁶) lie beyond the requested count — the count cut the cluster.
    /// They are returned as well when [`EigenOptions::extend_clusters`] is set.
    pub cluster_beyond_count: usize,
    /// Where the wall time went, summed over the whole solution (s).
    pub time: EigenTimes,
    /// One record per Lanczos run, in the order they were made.
    pub runs: Vec<RunStats>,
}

/// Wall time (s) of the stages of the eigen solution. Under load or with several threads the
/// stages are wall-clock intervals of one thread, so they add up to about the total.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct EigenTimes {
    /// Symbolic analysis (ordering and elimination tree) of the shared pattern, once.
    pub analysis_s: f64,
    /// Numeric LDLᵀ factorisations of K − σM (all shifts, inertia checkpoints included).
    pub factorize_s: f64,
    /// Triangular solves with the factors (the shift-invert operator).
    pub solve_s: f64,
    /// M·X products and Gram–Schmidt against the basis and the locked modes.
    pub orthogonalize_s: f64,
    /// Dense eigen solves of the projected matrix and the convergence tests.
    pub rayleigh_ritz_s: f64,
    /// Ritz vectors, Rayleigh-quotient refinement and the final residuals.
    pub refine_s: f64,
    /// The whole solution.
    pub total_s: f64,
}

/// What one Lanczos run (one shift) did.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct RunStats {
    /// The shift as a frequency (Hz; negative shifts as −√|σ|/2π).
    pub shift_hz: f64,
    /// Block steps.
    pub steps: usize,
    /// Final basis size (columns).
    pub basis: usize,
    /// Accepted modes the run was M-orthogonalised against.
    pub locked: usize,
    /// Modes this run added.
    pub new_modes: usize,
    /// Dense Rayleigh–Ritz solves (convergence tests) made.
    pub ritz_solves: usize,
    /// Second Gram–Schmidt passes made (the DGKS test asked for them).
    pub second_passes: usize,
    /// Triangular solves (s).
    pub solve_s: f64,
    /// Orthogonalisation (s).
    pub orthogonalize_s: f64,
    /// Rayleigh–Ritz (s).
    pub rayleigh_ritz_s: f64,
}

/// The result: eigenvalues λ = ω² (rad²/s²), M-orthonormal mode shapes, completeness proof.
pub struct Modes {
    /// Eigenvalues λ = ω² in (rad/s)², ascending. Rigid modes are ≈ 0 (may be slightly
    /// negative from rounding).
    pub eigenvalues: Vec<f64>,
    /// Mode shapes, n × k, columns M-orthonormal (φᵀMφ = 1, in 1/√kg).
    pub shapes: Mat<f64>,
    /// For [`ModeSelection::BelowFrequency`]: the number of eigenvalues below the cutoff by
    /// inertia (equal to the number returned, or the solve fails).
    pub sturm_count: Option<usize>,
    /// The frequency (Hz) at which the final inertia check was made.
    pub verified_below_hz: f64,
    /// Counters.
    pub stats: EigenStats,
}

impl Modes {
    /// Frequencies f = √λ / 2π in Hz (negative rounding-level λ reported as 0 Hz).
    pub fn frequencies_hz(&self) -> Vec<f64> {
        self.eigenvalues.iter().map(|&l| lambda_to_hz(l)).collect()
    }

    /// Number of modes.
    pub fn len(&self) -> usize {
        self.eigenvalues.len()
    }

    /// True when no mode was found.
    pub fn is_empty(&self) -> bool {
        self.eigenvalues.is_empty()
    }
}

/// f = √max(λ, 0) / 2π (Hz).
pub fn lambda_to_hz(lambda: f64) -> f64 {
    lambda.max(0.0).sqrt() / (2.0 * std::f64::consts::PI)
}

/// λ = (2π f)² (rad²/s²).
pub fn hz_to_lambda(f_hz: f64) -> f64 {
    let w = 2.0 * std::f64::consts::PI * f_hz;
    w * w
}

fn shift_hz(sigma: f64) -> f64 {
    sigma.signum() * sigma.abs().sqrt() / (2.0 * std::f64::consts::PI)
}

/// Computes the selected modes of K φ = λ M φ (K symmetric positive semi-definite, M
/// symmetric positive definite, both stored with both triangles; sharing one pattern is
/// fastest). Fails loudly if the inertia count disagrees with the modes found.
pub fn solve(
    k: SparseColMatRef<'_, usize, f64>,
    m: SparseColMatRef<'_, usize, f64>,
    selection: ModeSelection,
    opts: &EigenOptions,
) -> Result<Modes, EigenError> {
    check_inputs(k, m, selection, opts)?;
    let t_start = Instant::now();
    let analysis = ShiftAnalysis::with_ordering(k, m, opts.ordering)?;
    solve_analysed(&analysis, k, m, selection, opts, t_start)
}

/// [`solve`] with the symbolic analysis of K − σM already made (by
/// [`ShiftAnalysis::with_ordering`] of the same K and M, with `opts.ordering`): a caller that
/// factorises the same pencil for other purposes — the Craig–Bampton constraint modes at
/// σ = 0 — shares the ordering and the elimination tree instead of computing them twice.
/// The results are those of [`solve`] (same ordering, same factors).
pub fn solve_with_analysis(
    analysis: &ShiftAnalysis,
    k: SparseColMatRef<'_, usize, f64>,
    m: SparseColMatRef<'_, usize, f64>,
    selection: ModeSelection,
    opts: &EigenOptions,
) -> Result<Modes, EigenError> {
    check_inputs(k, m, selection, opts)?;
    if analysis.n() != k.nrows() || analysis.ordering() != opts.ordering {
        return Err(EigenError::InvalidOption {
            name: "analysis",
            reason: format!(
                "the shared analysis is of a {}-DOF pencil with ordering {:?}; the solve asks for {} DOFs with {:?}",
                analysis.n(),
                analysis.ordering(),
                k.nrows(),
                opts.ordering
            ),
        });
    }
    solve_analysed(analysis, k, m, selection, opts, Instant::now())
}

/// The option, shape and symmetry checks of [`solve`].
fn check_inputs(
    k: SparseColMatRef<'_, usize, f64>,
    m: SparseColMatRef<'_, usize, f64>,
    selection: ModeSelection,
    opts: &EigenOptions,
) -> Result<(), EigenError> {
    if opts.block_size == 0 {
        return Err(EigenError::InvalidOption {
            name: "block_size",
            reason: "must be at least 1".into(),
        });
    }
    if opts.slice_modes < 2 {
        return Err(EigenError::InvalidOption {
            name: "slice_modes",
            reason: "must be at least 2".into(),
        });
    }
    if !(opts.residual_tol > 0.0 && opts.residual_tol < 1.0) {
        return Err(EigenError::InvalidOption {
            name: "residual_tol",
            reason: format!("must be in (0, 1), got {}", opts.residual_tol),
        });
    }
    if !(opts.tol > 0.0 && opts.tol < 1e-2) {
        return Err(EigenError::InvalidOption {
            name: "tol",
            reason: format!("must be in (0, 1e-2), got {}", opts.tol),
        });
    }
    match selection {
        ModeSelection::BelowFrequency { max_hz } if !(max_hz.is_finite() && max_hz > 0.0) => {
            return Err(EigenError::InvalidOption {
                name: "max_hz",
                reason: format!("cutoff frequency must be positive and finite, got {max_hz}"),
            });
        }
        ModeSelection::BelowFrequency { max_hz } if !hz_to_lambda(max_hz).is_finite() => {
            return Err(EigenError::InvalidOption {
                name: "max_hz",
                reason: format!(
                    "cutoff frequency {max_hz:e} Hz is too large: (2 pi f)^2 overflows to infinity"
                ),
            });
        }
        ModeSelection::Lowest { count } if count > k.nrows() => {
            return Err(EigenError::InvalidOption {
                name: "count",
                reason: format!(
                    "{count} modes requested but the model has only {} DOFs",
                    k.nrows()
                ),
            });
        }
        _ => {}
    }
    if k.nrows() != k.ncols() || m.nrows() != k.nrows() || m.ncols() != k.nrows() {
        return Err(EigenError::Shape(format!(
            "K is {}x{} and M is {}x{}; both must be square and of the same size",
            k.nrows(),
            k.ncols(),
            m.nrows(),
            m.ncols()
        )));
    }
    check_symmetric(k, "K")?;
    check_symmetric(m, "M")
}

/// The walk through the spectrum, with the analysis made (`t_start`: when the solution
/// started, the analysis included).
fn solve_analysed(
    analysis: &ShiftAnalysis,
    k: SparseColMatRef<'_, usize, f64>,
    m: SparseColMatRef<'_, usize, f64>,
    selection: ModeSelection,
    opts: &EigenOptions,
    t_start: Instant,
) -> Result<Modes, EigenError> {
    // M is applied on its own pattern: the consistent mass of a vector field is a scalar node
    // matrix ⊗ I₃, so two thirds of the entries it has on K's pattern are exact zeros.
    let m_own = drop_exact_zeros(m)?;
    let analysis_s = t_start.elapsed().as_secs_f64();
    let n = k.nrows();
    let mut slicer = Slicer {
        analysis,
        k,
        m: m_own.as_ref(),
        opts,
        found: Vec::new(),
        checkpoints: Vec::new(),
        stats: EigenStats {
            factor_values: analysis.factor_len(),
            time: EigenTimes {
                analysis_s,
                ..Default::default()
            },
            ..Default::default()
        },
        run_index: 0,
        t_start,
        noise: rigid_noise(k, m),
        refused: Vec::new(),
        norm_k: one_norm(k),
        norm_m: one_norm(m),
        rigid: 1e-10 * one_norm(k) / one_norm(m).max(f64::MIN_POSITIVE),
    };
    if n == 0 {
        return Ok(slicer.finish(None, 0.0, usize::MAX));
    }
    match selection {
        ModeSelection::BelowFrequency { max_hz } => {
            let lambda_c = hz_to_lambda(max_hz);
            if lambda_c <= slicer.noise {
                return Err(EigenError::InvalidOption {
                    name: "max_hz",
                    reason: format!(
                        "cutoff {max_hz:e} Hz lies inside the rounding-noise band of the rigid-body modes (|lambda| < {:.3e} rad^2/s^2, i.e. below {:.3e} Hz): modes there cannot be told apart from zero; use a higher cutoff",
                        slicer.noise,
                        lambda_to_hz(slicer.noise)
                    ),
                });
            }
            // No factorisation below zero: the first interval is (−∞, σ₁], whose count
            // ν(σ₁) includes any negative eigenvalue, so the walk finds those too and the
            // check after it refuses a stiffness that is not positive semi-definite.
            slicer.checkpoints.push(Checkpoint {
                sigma: f64::NEG_INFINITY,
                nu: 0,
                used: true,
            });
            let nu_c = slicer.checkpoint(lambda_c)?.0;
            slicer.say(format!(
                "inertia at {max_hz} Hz: {nu_c} eigenvalues below the cutoff ({n} DOFs)"
            ));
            slicer.walk(Goal::Below { lambda_c })?;
            slicer.check_count(lambda_c, nu_c)?;
            slicer.check_semi_definite(lambda_c)?;
            Ok(slicer.finish(Some(nu_c), lambda_to_hz(lambda_c), usize::MAX))
        }
        ModeSelection::Lowest { count } => {
            if count == 0 {
                return Ok(slicer.finish(None, 0.0, 0));
            }
            slicer.checkpoints.push(Checkpoint {
                sigma: f64::NEG_INFINITY,
                nu: 0,
                used: true,
            });
            let top = slicer.bracket_lowest(count, weyl_estimate(k, m, count))?;
            slicer.walk(Goal::Below { lambda_c: top })?;
            slicer.check_semi_definite(top.abs())?;
            Ok(slicer.finish(None, lambda_to_hz(top), count))
        }
    }
}

/// An estimate of the `count`-th eigenvalue (rad²/s²) from Weyl's law for 3D solids,
/// N(λ) ∝ λ^{3/2}, scaled to the discrete spectrum: λ_N ≈ c · (ΣK_ii/ΣM_ii) · (N/n)^{2/3}.
/// c = 0.24 was read off the clamped Gmsh Tet10 tubes (N = 10 and 45 both gave 0.24 at 15k
/// DOFs); the estimate only places the first inertia checkpoint, which
/// [`Slicer::bracket_lowest`] then corrects from the counts.
fn weyl_estimate(
    k: SparseColMatRef<'_, usize, f64>,
    m: SparseColMatRef<'_, usize, f64>,
    count: usize,
) -> f64 {
    let n = k.nrows().max(1) as f64;
    let aim = (count as f64 * 1.1 + 2.0).min(n);
    0.24 * diag_ratio(k, m) * (aim / n).powf(2.0 / 3.0)
}

/// Σ diag K / Σ diag M: a scale of the upper part of the spectrum (rad²/s²).
fn diag_ratio(k: SparseColMatRef<'_, usize, f64>, m: SparseColMatRef<'_, usize, f64>) -> f64 {
    let diag = |a: SparseColMatRef<'_, usize, f64>| -> f64 {
        (0..a.ncols())
            .map(|j| {
                a.row_idx_of_col(j)
                    .zip(a.val_of_col(j))
                    .filter(|(i, _)| *i == j)
                    .map(|(_, v)| *v)
                    .sum::<f64>()
            })
            .sum()
    };
    let r = diag(k) / diag(m);
    if r.is_finite() && r > 0.0 { r } else { 1.0 }
}

/// What the walk through the spectrum must establish.
#[derive(Clone, Copy, Debug)]
enum Goal {
    /// Every eigenvalue below λ_c (a checkpoint made before the walk).
    Below { lambda_c: f64 },
}

/// A shift at which the inertia is known: ν(σ) eigenvalues lie below σ.
#[derive(Clone, Copy, Debug)]
struct Checkpoint {
    sigma: f64,
    nu: usize,
    /// Whether a Lanczos run was made at this shift.
    used: bool,
}

/// State of the walk: the accepted eigenpairs and the inertia checkpoints.
///
/// The interval (σ_{i−1}, σ_i] between consecutive checkpoints holds exactly
/// ν(σ_i) − ν(σ_{i−1}) eigenvalues (Sylvester). An interval is complete when that many
/// accepted eigenvalues lie in it. Each Lanczos run works in the M-orthogonal complement of
/// everything accepted so far (locking), so nothing is found twice and later runs need not
/// spend steps on earlier modes; the walk stops when every interval up to the goal is
/// complete, which is then a proof that no mode was missed.
struct Slicer<'a> {
    analysis: &'a ShiftAnalysis,
    k: SparseColMatRef<'a, usize, f64>,
    m: SparseColMatRef<'a, usize, f64>,
    opts: &'a EigenOptions,
    found: Vec<RitzPair>,
    checkpoints: Vec<Checkpoint>,

    stats: EigenStats,
    run_index: u64,
    /// When the solution started (for `EigenTimes::total_s`).
    t_start: Instant,
    /// Rounding-noise level of eigenvalues around zero (rad²/s², [`rigid_noise`]).
    noise: f64,
    /// Eigenvalues of pairs refused once for their residual.
    refused: Vec<f64>,
    /// ‖K‖₁, ‖M‖₁ and the rigid-mode threshold of [`residuals`].
    norm_k: f64,
    norm_m: f64,
    rigid: f64,
}

impl<'a> Slicer<'a> {
    fn say(&self, msg: String) {
        if let Some(p) = &self.opts.progress {
            p(&msg);
        }
    }

    fn factor(&mut self, sigma: f64) -> Result<ShiftedFactor<'a>, EigenError> {
        let t0 = Instant::now();
        let f = self.analysis.factor(sigma, self.opts.par)?;
        self.stats.factorizations += 1;
        self.stats.time.factorize_s += t0.elapsed().as_secs_f64();
        self.say(format!(
            "  LDLT at {:.3} Hz: {} eigenvalues below ({:.2} s)",
            shift_hz(f.sigma),
            f.negative_pivots,
            t0.elapsed().as_secs_f64()
        ));
        Ok(f)
    }

    /// Factorises at σ and records the checkpoint; returns ν(σ) and the factor.
    fn checkpoint(&mut self, sigma: f64) -> Result<(usize, ShiftedFactor<'a>), EigenError> {
        let f = self.factor(sigma)?;
        let cp = Checkpoint {
            sigma: f.sigma,
            nu: f.negative_pivots,
            used: false,
        };
        // Inertia is monotone in σ; a violation means the factorisation is unreliable.
        let pos = self.checkpoints.partition_point(|c| c.sigma < cp.sigma);
        let below_ok = pos == 0 || self.checkpoints[pos - 1].nu <= cp.nu;
        let above_ok = pos == self.checkpoints.len() || self.checkpoints[pos].nu >= cp.nu;
        if !(below_ok && above_ok) {
            return Err(EigenError::Factorization(format!(
                "inertia counts are not monotone near sigma = {:e}: the LDLT is numerically unreliable",
                cp.sigma
            )));
        }
        self.checkpoints.insert(pos, cp);
        Ok((cp.nu, f))
    }

    /// Refuses accepted eigenvalues below −max(10⁻⁸ `scale`, noise) (rad²/s²): K is then not
    /// positive semi-definite. Rigid modes sit at rounding level around zero, of order
    /// ε‖K‖/‖M‖ whatever the cutoff ([`rigid_noise`]), so the tolerance must not shrink
    /// with the cutoff (a free-free steel tube at 30 Hz was refused with λ = −6.2e-3).
    fn check_semi_definite(&self, scale: f64) -> Result<(), EigenError> {
        let tol = (1e-8 * scale).max(self.noise);
        let negative: Vec<f64> = self
            .found
            .iter()
            .map(|p| p.lambda)
            .filter(|&l| l < -tol)
            .collect();
        if negative.is_empty() {
            return Ok(());
        }
        Err(EigenError::NotSemiDefinite {
            count: negative.len(),
            lowest: negative.iter().copied().fold(f64::INFINITY, f64::min),
        })
    }

    fn found_below(&self, sigma: f64) -> usize {
        self.found.iter().filter(|p| p.lambda < sigma).count()
    }

    /// The lowest incomplete interval as checkpoint indices (i − 1, i), or None.
    fn first_incomplete(&self) -> Result<Option<usize>, EigenError> {
        for i in 1..self.checkpoints.len() {
            let cp = self.checkpoints[i];
            let below = self.found_below(cp.sigma);
            if below > cp.nu {
                return Err(EigenError::Factorization(format!(
                    "{below} modes accepted below {:.6} Hz but the inertia count is {}: an eigenvalue sits on the shift",
                    lambda_to_hz(cp.sigma),
                    cp.nu
                )));
            }
            if below < cp.nu {
                return Ok(Some(i));
            }
        }
        Ok(None)
    }

    fn config(&mut self, wanted: usize) -> RunConfig {
        self.run_index += 1;
        let b = self.opts.block_size;
        RunConfig {
            block: b,
            max_basis: (3 * wanted + 8 * b).max(16 * b),
            wanted,
            tol: self.opts.tol,
            par: self.opts.par,
            seed: self
                .opts
                .seed
                .wrapping_add(self.run_index.wrapping_mul(0x9e37_79b9_7f4a_7c15)),
            solve_flops: 4.0 * self.analysis.factor_len() as f64,
            trace: if self.opts.trace_steps {
                self.opts.progress.clone()
            } else {
                None
            },
        }
    }

    /// Finds a checkpoint σ with count ≤ ν(σ) ≤ 2·count + 12, starting from the estimate
    /// `sigma` and correcting by Weyl's law from each count; returns it (the top checkpoint).
    fn bracket_lowest(&mut self, count: usize, mut sigma: f64) -> Result<f64, EigenError> {
        let n = self.k.nrows();
        let aim = (count as f64 * 1.1 + 2.0).min(n as f64);
        for _ in 0..60 {
            let (nu, fac) = self.checkpoint(sigma)?;
            let used_sigma = fac.sigma;
            drop(fac);
            if nu >= count && (nu <= 2 * count + 12 || nu == n) {
                return Ok(used_sigma);
            }
            if nu > count {
                // Too far up: drop this checkpoint (the walk completes every interval up to
                // the top one) and come down.
                self.checkpoints.retain(|c| c.sigma != used_sigma);
            }
            let ratio = (aim / (nu.max(1) as f64)).powf(2.0 / 3.0).clamp(0.25, 4.0);
            sigma = if sigma > 0.0 {
                sigma * ratio
            } else {
                sigma.abs().max(f64::MIN_POSITIVE) * 4.0
            };
        }
        Err(EigenError::Incomplete {
            found: 0,
            expected: count,
            below_hz: lambda_to_hz(sigma),
        })
    }

    /// Walks up the spectrum until the goal is established; returns the highest shift
    /// below which every eigenvalue is known.
    fn walk(&mut self, goal: Goal) -> Result<f64, EigenError> {
        let s = self.opts.slice_modes;
        let Goal::Below { lambda_c: limit } = goal;
        let mut idle_runs = 0usize;
        for _ in 0..10_000 {
            let Some(i) = self.first_incomplete()? else {
                let top = *self
                    .checkpoints
                    .last()
                    .expect("the walk starts from a checkpoint at or below zero");
                return Ok(top.sigma);
            };
            let (lo, hi) = (self.checkpoints[i - 1], self.checkpoints[i]);
            let missing = missing_count(hi.nu, self.found_below(hi.sigma), hi.sigma)?;
            // Anchor the interpolation at the top of what is known inside the interval,
            // unless a run at the interval's top already fell short (then bisect by count).
            let (a, n_a) = if hi.used {
                (lo.sigma, lo.nu)
            } else {
                let top = self
                    .found
                    .iter()
                    .map(|p| p.lambda)
                    .filter(|&l| l > lo.sigma && l < hi.sigma)
                    .fold(lo.sigma, f64::max);
                (top, self.found.iter().filter(|p| p.lambda <= top).count())
            };
            let above_a = hi.nu.saturating_sub(n_a).max(1);
            let target = if missing <= s {
                above_a.div_ceil(2)
            } else {
                (s / 2).min(above_a.div_ceil(2))
            };
            let sigma = interpolate(a, n_a, hi.sigma, hi.nu, target, lo.sigma);
            let (nu, fac) = self.checkpoint(sigma)?;
            let lower_missing = missing_count(nu, self.found_below(fac.sigma), fac.sigma)?;
            if 2 * lower_missing > 3 * s {
                continue; // too many below the new shift: split again first
            }
            let (upper_missing, upper_limit) = {
                let j = self.checkpoints.partition_point(|c| c.sigma <= fac.sigma);
                let next = self.checkpoints[j];
                (
                    missing_count(next.nu, self.found_below(next.sigma), next.sigma)?,
                    next.sigma,
                )
            };
            let want_above = (s / 2).max(1);
            let between = upper_missing.checked_sub(lower_missing).ok_or_else(|| {
                on_shift_error(
                    fac.sigma,
                    lower_missing,
                    upper_missing,
                    "more modes missing below the shift than up to the next checkpoint",
                )
            })?;
            let upper = if between <= want_above {
                UpperGoal::Exactly {
                    limit: upper_limit,
                    count: between,
                }
            } else {
                UpperGoal::AtLeast(want_above)
            };
            let lower = LowerGoal {
                lower: lo.sigma,
                count: lower_missing,
            };
            let wanted = lower_missing
                + match upper {
                    UpperGoal::Exactly { count, .. } => count,
                    UpperGoal::AtLeast(k) => k,
                };
            let before = self.found.len();
            self.run_at(&fac, lower, upper, wanted, limit)?;
            // Stall detection: runs that accept nothing make no progress towards the proof.
            idle_runs = if self.found.len() == before {
                idle_runs + 1
            } else {
                0
            };
            if idle_runs >= MAX_IDLE_RUNS {
                return Err(EigenError::Stalled {
                    runs: idle_runs,
                    found: self.found.len(),
                    expected: self.checkpoints.last().map_or(0, |c| c.nu),
                    below_hz: lambda_to_hz(hi.sigma),
                });
            }
            let sig = fac.sigma;
            if let Some(c) = self.checkpoints.iter_mut().find(|c| c.sigma == sig) {
                c.used = true;
            }
        }
        Err(EigenError::Incomplete {
            found: self.found.len(),
            expected: self.checkpoints.last().map_or(0, |c| c.nu),
            below_hz: lambda_to_hz(self.checkpoints.last().map_or(0.0, |c| c.sigma)),
        })
    }

    /// One Lanczos run at the factor's shift, locked against all accepted modes; accepts
    /// every converged pair above the lower bound and below `limit`.
    fn run_at(
        &mut self,
        fac: &ShiftedFactor<'_>,
        lower: LowerGoal,
        upper: UpperGoal,
        wanted: usize,
        limit: f64,
    ) -> Result<(), EigenError> {
        let cfg = self.config(wanted);
        let n = self.k.nrows();
        // Lock the accepted modes above the lower bound (so none is found twice) and those in a
        // band below it a quarter as wide as (bound, σ]: they would converge again first and
        // waste basis. Modes further down have |θ| below 0.8 of any wanted one; they are not
        // locked (the deflation is about half the orthogonalisation work per locked vector
        // per step: a band as wide as (bound, σ] cost ~15 % more time on the 6k-DOF soft
        // tube) and any copy of them that converges falls below the bound, where nothing is
        // accepted.
        let sigma = fac.sigma;
        let band = 0.25 * (sigma - lower.lower).max(0.25 * sigma.abs());
        let lock: Vec<usize> = (0..self.found.len())
            .filter(|&j| self.found[j].lambda > lower.lower - band)
            .collect();
        let nl = lock.len();
        let x = Mat::<f64>::from_fn(n, nl, |i, j| self.found[lock[j]].vector[i]);
        let locked = (nl > 0).then(|| x.as_ref());
        let t0 = Instant::now();
        let res = lanczos::run(fac, self.m, locked, lower, upper, cfg)?;
        let before = self.found.len();
        let t_refine = Instant::now();
        let mut pairs: Vec<RitzPair> = res
            .pairs
            .into_iter()
            .filter(|p| p.lambda > lower.lower && p.lambda < limit)
            .collect();
        self.project_unlocked(&mut pairs, &lock);
        let (pairs, worst) = self.rayleigh_refine(pairs);
        self.stats.time.refine_s += t_refine.elapsed().as_secs_f64();
        if worst > 0.0 {
            self.say(format!(
                "  Rayleigh quotients moved the Ritz values by up to {worst:.1e} (relative)"
            ));
        }
        // The refined value decides on which side of the checkpoints a mode counts.
        self.found.extend(
            pairs
                .into_iter()
                .filter(|p| p.lambda > lower.lower && p.lambda < limit),
        );
        self.stats.shifts_hz.push(shift_hz(fac.sigma));
        self.stats.lanczos_steps += res.steps;
        self.stats.max_basis = self.stats.max_basis.max(res.basis);
        self.stats.time.solve_s += res.solve_s;
        self.stats.time.orthogonalize_s += res.orthogonalize_s;
        self.stats.time.rayleigh_ritz_s += res.rayleigh_ritz_s;
        self.stats.runs.push(RunStats {
            shift_hz: shift_hz(fac.sigma),
            steps: res.steps,
            basis: res.basis,
            locked: nl,
            new_modes: self.found.len() - before,
            ritz_solves: res.ritz_solves,
            second_passes: res.second_passes,
            solve_s: res.solve_s,
            orthogonalize_s: res.orthogonalize_s,
            rayleigh_ritz_s: res.rayleigh_ritz_s,
        });
        self.say(format!(
            "  Lanczos at {:.3} Hz: {} steps, basis {}, {nl} locked, {} new modes ({} in all){} ({:.2} s)",
            shift_hz(fac.sigma),
            res.steps,
            res.basis,
            self.found.len() - before,
            self.found.len(),
            if res.satisfied { "" } else { " (basis full)" },
            t0.elapsed().as_secs_f64()
        ));
        Ok(())
    }

    /// Projects the new pairs' vectors against the accepted modes the run was not locked
    /// against (one classical Gram–Schmidt pass, x −= X Xᵀ M x).
    ///
    /// Those modes lie far below the run's window, so the run's vectors are M-orthogonal to
    /// them only as far as both are accurate: |xᵢᵀ M x| ≲ ‖r‖ / |λᵢ − λ|, measured up to
    /// 7e-10 on a soft tube with 1284 modes (Ritz residuals of 1e-10 relative). The components
    /// removed are errors of x (the xᵢ are eigenvectors of other eigenvalues), so the pairs
    /// only improve; the returned set is then M-orthonormal to 1e-10 and better. It costs one
    /// pass over the unlocked modes per run for the coefficients (2 n k_unlocked k_new flops)
    /// and an update with the modes whose coupling is above rounding, against two passes per
    /// Lanczos step if they were locked.
    fn project_unlocked(&self, pairs: &mut [RitzPair], locked: &[usize]) {
        let n = self.k.nrows();
        let mut is_locked = vec![false; self.found.len()];
        for &j in locked {
            is_locked[j] = true;
        }
        let free: Vec<usize> = (0..self.found.len()).filter(|&j| !is_locked[j]).collect();
        if free.is_empty() || pairs.is_empty() {
            return;
        }
        let xs = Mat::<f64>::from_fn(n, free.len(), |i, c| self.found[free[c]].vector[i]);
        let mut y = Mat::<f64>::from_fn(n, pairs.len(), |i, c| pairs[c].vector[i]);
        let my = sparse_times(self.m, y.as_ref(), self.opts.par);
        let par = self.opts.par;
        let mut c = Mat::<f64>::zeros(free.len(), pairs.len());
        faer::linalg::matmul::matmul(
            c.as_mut(),
            faer::Accum::Replace,
            xs.transpose(),
            my.as_ref(),
            1.0,
            par,
        );
        // Only the modes with a coupling above 1e-11 take part in the update (a tenth of the
        // 1e-10 the set is held to): the coefficients cost one pass, the update less.
        let rows: Vec<usize> = (0..free.len())
            .filter(|&r| (0..pairs.len()).any(|j| c[(r, j)].abs() > 1e-11))
            .collect();
        if rows.is_empty() {
            return;
        }
        let xr = Mat::<f64>::from_fn(n, rows.len(), |i, r| xs[(i, rows[r])]);
        let cr = Mat::<f64>::from_fn(rows.len(), pairs.len(), |r, j| c[(rows[r], j)]);
        faer::linalg::matmul::matmul(
            y.as_mut(),
            faer::Accum::Add,
            xr.as_ref(),
            cr.as_ref(),
            -1.0,
            par,
        );
        for (j, p) in pairs.iter_mut().enumerate() {
            p.vector
                .copy_from_slice(y.col(j).try_as_col_major().expect("contiguous").as_slice());
        }
    }

    /// Replaces each Ritz value by the Rayleigh quotient xᵀKx / xᵀMx of its vector.
    ///
    /// The Ritz value σ + 1/θ carries the rounding of the shift-invert operator, which grows
    /// with the distance from σ (and for rigid modes with |σ|); the Rayleigh quotient is
    /// accurate to the square of the vector's error. Returns the largest relative change.
    fn rayleigh_refine(&mut self, mut pairs: Vec<RitzPair>) -> (Vec<RitzPair>, f64) {
        let n = self.k.nrows();
        let kk = pairs.len();
        if kk == 0 {
            return (pairs, 0.0);
        }
        let x = Mat::<f64>::from_fn(n, kk, |i, j| pairs[j].vector[i]);
        let kx = sparse_times(self.k, x.as_ref(), self.opts.par);
        let mx = sparse_times(self.m, x.as_ref(), self.opts.par);
        let mut worst = 0.0f64;
        let mut keep = vec![true; kk];
        for (j, p) in pairs.iter_mut().enumerate() {
            let xkx: f64 = (0..n).map(|i| x[(i, j)] * kx[(i, j)]).sum();
            let xmx: f64 = (0..n).map(|i| x[(i, j)] * mx[(i, j)]).sum();
            let rq = xkx / xmx;
            let scale = p.lambda.abs().max(rq.abs()).max(f64::MIN_POSITIVE);
            worst = worst.max((rq - p.lambda).abs() / scale);
            p.lambda = rq;
            // Acceptance on the true residual ‖Kx − λMx‖ / (‖Kx‖ + |λ|‖Mx‖) of the refined
            // pair (rigid-body modes, whose relative residual is rounding over rounding, are
            // judged by the normwise backward error instead, as in `residuals`).
            let (mut r2, mut k2, mut m2, mut x2) = (0.0, 0.0, 0.0, 0.0);
            for i in 0..n {
                let (a, b) = (kx[(i, j)], mx[(i, j)]);
                r2 += (a - rq * b).powi(2);
                k2 += a * a;
                m2 += b * b;
                x2 += x[(i, j)].powi(2);
            }
            let r = r2.sqrt();
            let backward =
                r / ((self.norm_k + rq.abs() * self.norm_m) * x2.sqrt()).max(f64::MIN_POSITIVE);
            let rel = if rq.abs() > self.rigid {
                r / (k2.sqrt() + rq.abs() * m2.sqrt()).max(f64::MIN_POSITIVE)
            } else {
                backward
            };
            // The measures of `residuals`, kept with the pair (both are ratios, so the
            // normalisation below does not change them): the final report needs no second
            // pass of K·X and M·X over every mode.
            p.residual = Residuals {
                relative: if rq.abs() > self.rigid { rel } else { 0.0 },
                backward,
            };
            keep[j] = rel <= self.opts.residual_tol && rel.is_finite();
            if !keep[j] && rel.is_finite() {
                // Refused once already (a later run at another shift found it no better):
                // the residual is at what this pencil allows; accept it and say so.
                let seen = self
                    .refused
                    .iter()
                    .any(|&l| (l - rq).abs() <= 1e-8 * l.abs().max(rq.abs()));
                if seen {
                    keep[j] = true;
                    self.stats.accepted_above_residual_tol += 1;
                } else {
                    self.refused.push(rq);
                }
            }
            let inv = 1.0 / xmx.sqrt();
            p.vector.iter_mut().for_each(|v| *v *= inv);
        }
        let before = pairs.len();
        let mut it = keep.iter();
        pairs.retain(|_| *it.next().expect("one flag per pair"));
        self.stats.rejected_pairs += before - pairs.len();
        (pairs, worst)
    }

    fn check_count(&self, lambda_c: f64, nu_c: usize) -> Result<(), EigenError> {
        let found = self.found_below(lambda_c);
        if found != nu_c {
            return Err(EigenError::Incomplete {
                found,
                expected: nu_c,
                below_hz: lambda_to_hz(lambda_c),
            });
        }
        Ok(())
    }

    /// Sorts, truncates (to `keep` or to the cutoff), computes residuals and packs the result.
    fn finish(mut self, sturm: Option<usize>, verified_hz: f64, keep: usize) -> Modes {
        self.found.sort_by(|a, b| a.lambda.total_cmp(&b.lambda));
        if let Some(nu) = sturm {
            self.found.truncate(nu);
        }
        // A count that ends inside a cluster (the exactly paired bending modes of a tube)
        // keeps an arbitrary member of it: count the members beyond it, and keep them too when
        // `extend_clusters` asks for it.
        let mut beyond = 0;
        while keep > 0 && keep + beyond < self.found.len() {
            let (a, b) = (
                self.found[keep + beyond - 1].lambda,
                self.found[keep + beyond].lambda,
            );
            if (b - a).abs() > CLUSTER_RTOL * a.abs().max(b.abs()) {
                break;
            }
            beyond += 1;
        }
        self.stats.cluster_beyond_count = beyond;
        let keep = if self.opts.extend_clusters {
            keep + beyond
        } else {
            keep
        };
        self.found.truncate(keep);
        let n = self.k.nrows();
        let kk = self.found.len();
        let shapes = Mat::<f64>::from_fn(n, kk, |i, j| self.found[j].vector[i]);
        let eigenvalues: Vec<f64> = self.found.iter().map(|p| p.lambda).collect();
        let res = self
            .found
            .iter()
            .fold(Residuals::default(), |a, p| Residuals {
                relative: a.relative.max(p.residual.relative),
                backward: a.backward.max(p.residual.backward),
            });
        self.stats.max_relative_residual = res.relative;
        self.stats.max_backward_error = res.backward;
        self.stats.time.total_s = self.t_start.elapsed().as_secs_f64();
        Modes {
            eigenvalues,
            shapes,
            sturm_count: sturm,
            verified_below_hz: verified_hz,
            stats: self.stats,
        }
    }
}

/// ν(σ) − (modes accepted below σ), refusing a negative difference (an accepted mode counted
/// below σ that the inertia does not have: an eigenvalue sits on the shift) instead of
/// wrapping around in unsigned arithmetic.
fn missing_count(nu: usize, found: usize, sigma: f64) -> Result<usize, EigenError> {
    nu.checked_sub(found)
        .ok_or_else(|| on_shift_error(sigma, found, nu, "accepted modes exceed the inertia count"))
}

fn on_shift_error(sigma: f64, a: usize, b: usize, what: &str) -> EigenError {
    EigenError::Factorization(format!(
        "{what} at {:.6} Hz ({a} > {b}): an eigenvalue sits on the shift",
        lambda_to_hz(sigma)
    ))
}

/// The shift σ in (a, b) where a model N(λ) = N_a + (N_b − N_a)·(λ^{3/2} − a^{3/2}) /
/// (b^{3/2} − a^{3/2}) (Weyl's law for 3D solids, with a clipped at max(a, 0)) reaches
/// N_a + target; kept strictly inside (max(a, floor), b).
fn interpolate(a: f64, n_a: usize, b: f64, n_b: usize, target: usize, floor: f64) -> f64 {
    let a0 = a.max(floor).max(0.0);
    let span = n_b.saturating_sub(n_a).max(1) as f64;
    let t = (target as f64 / span).clamp(0.02, 0.98);
    let p = |x: f64| x.max(0.0).powf(1.5);
    let sigma = (p(a0) + t * (p(b) - p(a0))).powf(2.0 / 3.0);
    // The shifts stay above zero: a stiffness is positive semi-definite (and one that is not
    // is refused after the walk), and the first checkpoint may be at −∞.
    let lo = a.max(floor).max(0.0);
    let width = b - lo;
    sigma.clamp(lo + 0.02 * width, b - 0.02 * width)
}

/// Refuses a matrix that is not stored with both triangles of a symmetric matrix: every
/// stored (i, j) needs a stored (j, i) equal to it up to rounding (the solver multiplies by
/// both triangles; a lower-triangle-only M gave wrong modes).
fn check_symmetric(a: SparseColMatRef<'_, usize, f64>, name: &str) -> Result<(), EigenError> {
    use rayon::prelude::*;
    let sym = a.symbolic();
    let col = |j: usize| -> (&[usize], &[f64]) {
        let start = sym.col_ptr()[j];
        let len = sym
            .col_nnz()
            .map_or(sym.col_ptr()[j + 1] - start, |nz| nz[j]);
        (
            &sym.row_idx()[start..start + len],
            &a.val()[start..start + len],
        )
    };
    let sorted = (0..a.ncols()).into_par_iter().all(|j| col(j).0.is_sorted());
    let scale = a.val().iter().fold(0.0f64, |acc, v| acc.max(v.abs()));
    let lookup = |i: usize, j: usize| -> Option<f64> {
        let (rows, vals) = col(j);
        let pos = if sorted {
            rows.binary_search(&i).ok()
        } else {
            rows.iter().position(|&r| r == i)
        };
        pos.map(|p| vals[p])
    };
    let bad = (0..a.ncols()).into_par_iter().find_map_first(|j| {
        let (rows, vals) = col(j);
        rows.iter().zip(vals).find_map(|(&i, &v)| {
            if i == j {
                return None;
            }
            let w = lookup(j, i).unwrap_or(0.0);
            let ok = (v - w).abs() <= 1e-10 * (v.abs() + w.abs()) + 1e-14 * scale;
            (!ok || !v.is_finite()).then_some((i, j, v, lookup(j, i)))
        })
    });
    match bad {
        None => Ok(()),
        Some((i, j, v, w)) => Err(EigenError::Shape(format!(
            "{name} must be symmetric with both triangles stored: entry ({i}, {j}) = {v:e} but ({j}, {i}) = {}",
            w.map_or("not stored".to_string(), |w| format!("{w:e}"))
        ))),
    }
}

/// A copy of A without its stored exact zeros (same values, smaller pattern).
fn drop_exact_zeros(
    a: SparseColMatRef<'_, usize, f64>,
) -> Result<SparseColMat<usize, f64>, EigenError> {
    let mut col_ptr = Vec::with_capacity(a.ncols() + 1);
    col_ptr.push(0usize);
    let mut row_idx = Vec::new();
    let mut val = Vec::new();
    for j in 0..a.ncols() {
        for (i, &v) in a.row_idx_of_col(j).zip(a.val_of_col(j)) {
            if v != 0.0 {
                row_idx.push(i);
                val.push(v);
            }
        }
        col_ptr.push(row_idx.len());
    }
    let sym =
        SymbolicSparseColMat::new_unsorted_checked(a.nrows(), a.ncols(), col_ptr, None, row_idx);
    Ok(SparseColMat::new(sym, val))
}

/// A·X for a sparse A and a dense block X (an empty X gives an empty product).
fn sparse_times(a: SparseColMatRef<'_, usize, f64>, x: MatRef<'_, f64>, par: Par) -> Mat<f64> {
    let mut ax = Mat::<f64>::zeros(a.nrows(), x.ncols());
    sym_times(a, x, ax.as_mut(), par);
    ax
}

/// The residuals of each pair: (‖Kφ − λMφ‖₂, ‖Kφ‖₂, ‖Mφ‖₂, ‖φ‖₂).
fn residual_norms(
    k: SparseColMatRef<'_, usize, f64>,
    m: SparseColMatRef<'_, usize, f64>,
    shapes: &Mat<f64>,
    eigenvalues: &[f64],
    par: Par,
) -> Vec<[f64; 4]> {
    let kx = sparse_times(k, shapes.as_ref(), par);
    let mx = sparse_times(m, shapes.as_ref(), par);
    (0..shapes.ncols())
        .map(|j| {
            let l = eigenvalues[j];
            let mut s = [0.0; 4];
            for i in 0..shapes.nrows() {
                let (a, b) = (kx[(i, j)], mx[(i, j)]);
                s[0] += (a - l * b).powi(2);
                s[1] += a * a;
                s[2] += b * b;
                s[3] += shapes[(i, j)].powi(2);
            }
            s.map(f64::sqrt)
        })
        .collect()
}

/// Residual measures of eigenpairs (λ_i, φ_i), both dimensionless.
///
/// * `relative`: max_i ‖Kφ_i − λ_i Mφ_i‖ / (‖Kφ_i‖ + |λ_i| ‖Mφ_i‖) over the elastic modes —
///   the accuracy of each pair relative to its own size, the strict measure for the modes
///   that matter. Rigid-body modes (|λ| below 1e-10 ‖K‖₁/‖M‖₁, far below any elastic mode)
///   are left out: there Kφ and λMφ are both rounding-level and their ratio is ~1 whatever
///   the accuracy.
/// * `backward`: max_i ‖Kφ_i − λ_i Mφ_i‖₂ / ((‖K‖₁ + |λ_i| ‖M‖₁) ‖φ_i‖₂) over all pairs —
///   the normwise backward error (Higham & Higham, 1998), the relative perturbation of K and
///   M for which the pair is exact; meaningful for rigid modes too. The 1-norm bounds the
///   2-norm of a symmetric matrix from above, so this is at most the 2-norm backward error.
pub fn residuals(
    k: SparseColMatRef<'_, usize, f64>,
    m: SparseColMatRef<'_, usize, f64>,
    shapes: &Mat<f64>,
    eigenvalues: &[f64],
    par: Par,
) -> Residuals {
    let (norm_k, norm_m) = (one_norm(k), one_norm(m));
    let rigid = 1e-10 * norm_k / norm_m.max(f64::MIN_POSITIVE);
    let mut out = Residuals::default();
    for ([r, nk, nm, nx], &l) in residual_norms(k, m, shapes, eigenvalues, par)
        .iter()
        .zip(eigenvalues)
    {
        let tiny = f64::MIN_POSITIVE;
        if l.abs() > rigid {
            out.relative = out.relative.max(r / (nk + l.abs() * nm).max(tiny));
        }
        out.backward = out
            .backward
            .max(r / ((norm_k + l.abs() * norm_m) * nx).max(tiny));
    }
    out
}

/// The two residual measures of [`residuals`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Residuals {
    /// Largest relative residual over the elastic modes.
    pub relative: f64,
    /// Largest normwise backward error over all modes.
    pub backward: f64,
}

/// The rounding-noise level of eigenvalues near zero: 100 ε ‖K‖₁/‖M‖₁ (rad²/s²). A rigid-body
/// mode's computed λ is the Rayleigh quotient of a vector carrying relative rounding ε, so
/// |λ| ≲ ε‖K‖/‖M‖ up to a modest factor; nothing below this level is distinguishable from 0.
fn rigid_noise(k: SparseColMatRef<'_, usize, f64>, m: SparseColMatRef<'_, usize, f64>) -> f64 {
    let r = 100.0 * f64::EPSILON * one_norm(k) / one_norm(m).max(f64::MIN_POSITIVE);
    if r.is_finite() { r } else { 0.0 }
}

/// ‖A‖₁: the largest absolute column sum.
fn one_norm(a: SparseColMatRef<'_, usize, f64>) -> f64 {
    (0..a.ncols())
        .map(|j| a.val_of_col(j).iter().map(|v| v.abs()).sum::<f64>())
        .fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn missing_counts_refuse_to_go_negative() {
        // `nu - found` wrapped in release builds when a refined mode fell
        // just below a checkpoint that did not count it.
        assert_eq!(missing_count(5, 3, 1.0).unwrap(), 2);
        let e = missing_count(2, 3, hz_to_lambda(100.0))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("sits on the shift") && e.contains("100.000000 Hz"),
            "{e}"
        );
    }
}
