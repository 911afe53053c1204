//! Receptances between interface DOFs: of a reduced body, and of the unreduced FE model with
//! the same spiders (the truth every reduction error is measured against).
//!
//! Receptance H(ω) = Z(ω)⁻¹ restricted to the requested interface DOFs (m/N for forces and
//! displacements, rad/(N·m) for moments and rotations, m/(N·m) and rad/N across), with the
//! interfaces in `fixed` held (their 6 DOFs zero) and the others free.
//!
//! - **Reduced**, all interfaces free: exactly diagonal in the orthonormal basis,
//!   H = X_s diag(1/(λ_j(1 + iη) − ω² + iωc_j)) X_sᵀ.
//!   With held interfaces the reduced pair is sliced; for the loss factor and Rayleigh damping
//!   (diagonal in any eigenbasis of the sliced pair) its dense eigen solution gives the same
//!   diagonal form; modal-ratio damping is defined in the free body's basis and is not
//!   diagonal there, so Z(ω) = K(1+iη) − ω²M + iωC is solved by a dense complex LU per
//!   frequency.
//! - **Full model**: Z(ω) = K̂(1 + iη) − ω²M̂ + iω(αM̂ + βK̂) on the spidered model
//!   ([`super::craig_bampton::HatSystem::assembled`]). Z is complex *symmetric*, not
//!   Hermitian, and faer's sparse Cholesky/LDLᵀ are for self-adjoint matrices, so each
//!   frequency factors the real symmetric equivalent of twice the size by faer's supernodal
//!   LBLᵀ (Bunch–Kaufman pivots inside the supernodes) in a nested-dissection ordering
//!   computed once, and refines each solve against Z itself to a backward error of 1e-14;
//!   should the refinement stall, that frequency falls back to the complex sparse LU with
//!   partial pivoting (symbolic analysis once). On the shipped 31k-DOF mesh the sweep is
//!   several times faster than the LU and agrees with it to 1e-13. Modal-ratio damping has
//!   no full-model counterpart: asking for it is an error; use a loss factor or Rayleigh
//!   damping there.
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::lblt::factor::LbltParams;
use faer::linalg::solvers::Solve;
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::linalg::cholesky::{
    CholeskySymbolicParams, SymbolicCholesky, SymmetricOrdering, factorize_symbolic_cholesky,
};
use faer::sparse::linalg::lu::{NumericLu, factorize_symbolic_lu};
use faer::sparse::{SparseColMat, SparseColMatRef, SymbolicSparseColMat};
use faer::{Conj, Mat, Par, Side, c64};
use rayon::prelude::*;

use super::craig_bampton::{CbError, HatSystem, SpiderTransform, common_pattern};
use super::damping::Damping;
use super::interface::InterfaceInfo;
use super::reduced::{ReducedBody, dense_generalized_eigen};

/// Errors of FRF computations.
#[derive(Debug, thiserror::Error)]
pub enum FrfError {
    /// A DOF or interface name is wrong.
    #[error("{0}")]
    Invalid(String),
    /// A damping model has no counterpart here.
    #[error("{0}")]
    Damping(String),
    /// A factorisation failed.
    #[error("factorisation failed at {freq_hz} Hz: {reason}")]
    Factor {
        /// Frequency (Hz).
        freq_hz: f64,
        /// Why.
        reason: String,
    },
    /// Building the full model failed.
    #[error(transparent)]
    Cb(#[from] CbError),
}

/// The six DOF names of an interface, in coordinate order.
pub const DIRECTIONS: [&str; 6] = ["x", "y", "z", "rx", "ry", "rz"];

/// Parses `NAME:DIR` into a boundary coordinate (6 · interface + direction).
pub fn parse_dof(interfaces: &[InterfaceInfo], text: &str) -> Result<usize, FrfError> {
    let (name, dir) = text.rsplit_once(':').ok_or_else(|| {
        FrfError::Invalid(format!(
            "`{text}`: expected NAME:DIR with DIR one of x y z rx ry rz"
        ))
    })?;
    let k = interfaces
        .iter()
        .position(|i| i.name == name)
        .ok_or_else(|| {
            let names: Vec<&str> = interfaces.iter().map(|i| i.name.as_str()).collect();
            FrfError::Invalid(format!(
                "`{text}`: no interface `{name}`; the body has {}",
                names.join(", ")
            ))
        })?;
    let d = DIRECTIONS.iter().position(|&d| d == dir).ok_or_else(|| {
        FrfError::Invalid(format!(
            "`{text}`: unknown direction `{dir}` (x y z rx ry rz)"
        ))
    })?;
    Ok(6 * k + d)
}

/// Indices of interfaces named in `names`.
pub fn interface_indices(
    interfaces: &[InterfaceInfo],
    names: &[String],
) -> Result<Vec<usize>, FrfError> {
    names
        .iter()
        .map(|n| {
            interfaces.iter().position(|i| &i.name == n).ok_or_else(|| {
                let all: Vec<&str> = interfaces.iter().map(|i| i.name.as_str()).collect();
                FrfError::Invalid(format!(
                    "no interface `{n}` to hold; the body has {}",
                    all.join(", ")
                ))
            })
        })
        .collect()
}

fn check_dofs(n_interfaces: usize, fixed: &[usize], dofs: &[usize]) -> Result<(), FrfError> {
    for &d in dofs {
        if d >= 6 * n_interfaces {
            return Err(FrfError::Invalid(format!(
                "DOF {d} is not an interface DOF"
            )));
        }
        if fixed.contains(&(d / 6)) {
            return Err(FrfError::Invalid(format!(
                "DOF {} of interface {} is held (--fix): its receptance is zero",
                DIRECTIONS[d % 6],
                d / 6
            )));
        }
    }
    if fixed.iter().any(|&k| k >= n_interfaces) {
        return Err(FrfError::Invalid("held interface out of range".into()));
    }
    Ok(())
}

/// Receptance matrices (dofs × dofs, one per frequency) of the reduced body with `damping`.
pub fn reduced_receptance(
    body: &ReducedBody,
    fixed: &[usize],
    dofs: &[usize],
    freqs_hz: &[f64],
    damping: &Damping,
) -> Result<Vec<Mat<c64>>, FrfError> {
    damping
        .validate()
        .map_err(|e| FrfError::Damping(e.to_string()))?;
    let itfs = body.interfaces();
    for &d in dofs {
        if d < 6 * itfs.len() && fixed.contains(&(d / 6)) {
            return Err(FrfError::Invalid(format!(
                "DOF {} of interface `{}` is held: its receptance is zero",
                DIRECTIONS[d % 6],
                itfs[d / 6].name
            )));
        }
    }
    check_dofs(itfs.len(), fixed, dofs)?;
    let eta = damping.loss_factor().unwrap_or(0.0);
    let diagonal = |lambda: &[f64], coef: &[f64], xs: &Mat<f64>| -> Vec<Mat<c64>> {
        freqs_hz
            .iter()
            .map(|&f| {
                let w = 2.0 * std::f64::consts::PI * f;
                let d: Vec<c64> = lambda
                    .iter()
                    .zip(coef)
                    .map(|(&l, &c)| c64::new(1.0, 0.0) / c64::new(l - w * w, l * eta + w * c))
                    .collect();
                Mat::<c64>::from_fn(dofs.len(), dofs.len(), |i, j| {
                    let mut s = c64::new(0.0, 0.0);
                    for (k, dk) in d.iter().enumerate() {
                        s += *dk * (xs[(i, k)] * xs[(j, k)]);
                    }
                    s
                })
            })
            .collect()
    };
    if let Some(f) = freqs_hz.iter().find(|f| !(f.is_finite() && **f >= 0.0)) {
        return Err(FrfError::Invalid(format!(
            "frequency {f} Hz: frequencies must be finite and >= 0"
        )));
    }
    if fixed.is_empty() {
        let nrig = body.n_rigid();
        if nrig > 0
            && let Some(f) = freqs_hz.iter().find(|&&f| f == 0.0)
        {
            return Err(FrfError::Invalid(format!(
                "frequency {f} Hz: the body is free ({nrig} rigid modes, no interface held), so its static receptance is unbounded; hold an interface or start above 0 Hz"
            )));
        }
        let x = body.orthonormal_basis();
        let xs = Mat::<f64>::from_fn(dofs.len(), x.ncols(), |i, k| x[(dofs[i], k)]);
        // The rigid modes are exactly rigid: their stored eigenvalues are the round-off of the
        // reduced eigen solution (1e-8 … 1e-6 rad²/s² seen), which at low frequency is not
        // small against ω² and turned the rigid-body term −1/(ω² m) into a wrong finite value
        // (and the wrong sign below ~1e-4 Hz).
        let mut lambda = body.orthonormal_eigenvalues().to_vec();
        lambda[..nrig].iter_mut().for_each(|l| *l = 0.0);
        let coef = damping.coefficients(&lambda, nrig);
        return Ok(diagonal(&lambda, &coef, &xs));
    }
    let nr = body.n_coordinates();
    let free: Vec<usize> = (0..nr)
        .filter(|&c| c >= body.n_boundary() || !fixed.contains(&(c / 6)))
        .collect();
    let pos = |d: usize| free.iter().position(|&c| c == d).unwrap_or(0);
    let sl = |a: faer::MatRef<'_, f64>| {
        Mat::<f64>::from_fn(free.len(), free.len(), |i, j| a[(free[i], free[j])])
    };
    let ks = sl(body.stiffness_matrix());
    let ms = sl(body.mass_matrix());
    match damping {
        Damping::LossFactor { .. } | Damping::Rayleigh { .. } => {
            let (lambda, x) = dense_generalized_eigen(ks.as_ref(), ms.as_ref())
                .map_err(|e| FrfError::Invalid(e.to_string()))?;
            let coef = damping.coefficients(&lambda, 0);
            let xs = Mat::<f64>::from_fn(dofs.len(), x.ncols(), |i, k| x[(pos(dofs[i]), k)]);
            Ok(diagonal(&lambda, &coef, &xs))
        }
        _ => {
            let c = body
                .with_damping(damping.clone())
                .map_err(|e| FrfError::Damping(e.to_string()))?
                .damping_matrix();
            let cs = sl(c.as_ref());
            let n = free.len();
            freqs_hz
                .par_iter()
                .map(|&f| {
                    let w = 2.0 * std::f64::consts::PI * f;
                    let z = Mat::<c64>::from_fn(n, n, |i, j| {
                        c64::new(ks[(i, j)] - w * w * ms[(i, j)], w * cs[(i, j)])
                    });
                    let rhs = Mat::<c64>::from_fn(n, dofs.len(), |i, j| {
                        if i == pos(dofs[j]) {
                            c64::new(1.0, 0.0)
                        } else {
                            c64::new(0.0, 0.0)
                        }
                    });
                    let x = z.partial_piv_lu().solve(&rhs);
                    Ok(Mat::<c64>::from_fn(dofs.len(), dofs.len(), |i, j| {
                        x[(pos(dofs[i]), j)]
                    }))
                })
                .collect()
        }
    }
}

/// K̂, M̂ with held interfaces removed, and the new index of each DOF (`usize::MAX` if held).
pub type HeldModel = (
    SparseColMat<usize, f64>,
    SparseColMat<usize, f64>,
    Vec<usize>,
);

/// The unreduced FE model with the same spiders: K̂, M̂ over [kept DOFs; interface DOFs].
pub struct FullModel {
    k: SparseColMat<usize, f64>,
    m: SparseColMat<usize, f64>,
    n_interior: usize,
    n_interfaces: usize,
}

impl FullModel {
    /// Builds K̂ = TᵀKT, M̂ = TᵀMT from the free-free K, M (all 3n DOFs), node coordinates
    /// and resolved interfaces.
    pub fn new(
        k: SparseColMatRef<'_, usize, f64>,
        m: SparseColMatRef<'_, usize, f64>,
        nodes: &[[f64; 3]],
        interfaces: &[InterfaceInfo],
    ) -> Result<Self, FrfError> {
        let (k, m) = common_pattern(k, m)?;
        let t = SpiderTransform::new(nodes, interfaces)?;
        let hat = HatSystem::new(&t, k.as_ref(), m.as_ref())?;
        let (k, m) = hat.assembled()?;
        Ok(FullModel {
            k,
            m,
            n_interior: t.n_interior(),
            n_interfaces: interfaces.len(),
        })
    }

    /// The spidered K̂ and M̂ (for eigen solutions of the unreduced model).
    pub fn matrices(
        &self,
    ) -> (
        SparseColMatRef<'_, usize, f64>,
        SparseColMatRef<'_, usize, f64>,
    ) {
        (self.k.as_ref(), self.m.as_ref())
    }

    /// Number of DOFs of K̂.
    pub fn n_dofs(&self) -> usize {
        self.k.nrows()
    }

    /// K̂ and M̂ with the DOFs of the interfaces in `fixed` removed, and the index of each
    /// remaining DOF.
    pub fn held(&self, fixed: &[usize]) -> Result<HeldModel, FrfError> {
        let n = self.k.nrows();
        let removed =
            |g: usize| g >= self.n_interior && fixed.contains(&((g - self.n_interior) / 6));
        let mut map = vec![usize::MAX; n];
        let mut keep = Vec::new();
        for (g, slot) in map.iter_mut().enumerate() {
            if !removed(g) {
                *slot = keep.len();
                keep.push(g);
            }
        }
        let mut col_ptr = vec![0usize];
        let mut rows = Vec::new();
        let (mut kv, mut mv) = (Vec::new(), Vec::new());
        for &g in &keep {
            for ((&r, &a), &b) in self
                .k
                .symbolic()
                .row_idx_of_col_raw(g)
                .iter()
                .zip(self.k.val_of_col(g))
                .zip(self.m.val_of_col(g))
            {
                if map[r] != usize::MAX {
                    rows.push(map[r]);
                    kv.push(a);
                    mv.push(b);
                }
            }
            col_ptr.push(rows.len());
        }
        let nk = keep.len();
        let sym = SymbolicSparseColMat::new_checked(nk, nk, col_ptr, None, rows);
        Ok((
            SparseColMat::new(sym.clone(), kv),
            SparseColMat::new(sym, mv),
            map,
        ))
    }

    /// Receptance matrices (dofs × dofs) per frequency with the interfaces in `fixed` held.
    /// `dofs` are boundary coordinates (6 · interface + direction), as for the reduced body.
    pub fn receptance(
        &self,
        fixed: &[usize],
        dofs: &[usize],
        freqs_hz: &[f64],
        damping: &Damping,
    ) -> Result<Vec<Mat<c64>>, FrfError> {
        let (k, m, rows, coeffs) = self.prepare(fixed, dofs, damping)?;
        let solver = SymmetricSweep::new(&k, &m, coeffs)?;
        // One frequency per rayon task, each factorisation sequential (nested parallelism
        // was measured 5x slower on 2 cores).
        freqs_hz
            .par_iter()
            .map(|&f| match solver.solve(f, &rows) {
                Ok(x) => Ok(x),
                // The pivoting is confined to supernodes; should it ever leave a residual
                // the refinement cannot remove, the LU with partial pivoting decides.
                Err(SweepFailure::NotRefined) => {
                    lu_receptance(&k, &m, coeffs, &rows, &[f]).map(|mut v| v.remove(0))
                }
                Err(SweepFailure::Error(e)) => Err(e),
            })
            .collect()
    }

    /// The receptance by the sparse LU with partial pivoting (the previous method, kept as
    /// the fallback of [`Self::receptance`] and as its reference in tests).
    #[doc(hidden)]
    pub fn receptance_lu(
        &self,
        fixed: &[usize],
        dofs: &[usize],
        freqs_hz: &[f64],
        damping: &Damping,
    ) -> Result<Vec<Mat<c64>>, FrfError> {
        let (k, m, rows, coeffs) = self.prepare(fixed, dofs, damping)?;
        lu_receptance(&k, &m, coeffs, &rows, freqs_hz)
    }

    /// The held K̂, M̂, the rows of `dofs` in them and the damping coefficients.
    #[allow(clippy::type_complexity)]
    fn prepare(
        &self,
        fixed: &[usize],
        dofs: &[usize],
        damping: &Damping,
    ) -> Result<
        (
            SparseColMat<usize, f64>,
            SparseColMat<usize, f64>,
            Vec<usize>,
            DampingCoeffs,
        ),
        FrfError,
    > {
        check_dofs(self.n_interfaces, fixed, dofs)?;
        damping
            .validate()
            .map_err(|e| FrfError::Damping(e.to_string()))?;
        let coeffs = DampingCoeffs::of(damping)?;
        let (k, m, map) = self.held(fixed)?;
        let rows: Vec<usize> = dofs.iter().map(|&d| map[self.n_interior + d]).collect();
        Ok((k, m, rows, coeffs))
    }
}

/// The damping of the full model: Z(ω) = K(1 + iη) − ω²M + iω(αM + βK).
#[derive(Clone, Copy, Debug)]
struct DampingCoeffs {
    eta: f64,
    alpha: f64,
    beta: f64,
}

impl DampingCoeffs {
    /// The full model's counterpart of `damping`: a loss factor or Rayleigh damping (or none);
    /// modal-ratio damping is defined per reduced mode and has none.
    fn of(damping: &Damping) -> Result<Self, FrfError> {
        let (eta, alpha, beta) = match damping {
            Damping::LossFactor { eta } => (*eta, 0.0, 0.0),
            Damping::Rayleigh { alpha, beta } => (0.0, *alpha, *beta),
            Damping::ConstantRatio { ratio } if *ratio == 0.0 => (0.0, 0.0, 0.0),
            other => {
                return Err(FrfError::Damping(format!(
                    "{} has no full-model counterpart (it is defined per reduced mode); use a structural loss factor (--loss-factor ETA) or Rayleigh damping for the full model",
                    other.describe()
                )));
            }
        };
        Ok(DampingCoeffs { eta, alpha, beta })
    }

    /// Z(ω)'s entry from K's and M's.
    fn entry(&self, w: f64, kk: f64, mm: f64) -> c64 {
        c64::new(
            kk - w * w * mm,
            self.eta * kk + w * (self.alpha * mm + self.beta * kk),
        )
    }
}

fn singular(f: f64) -> FrfError {
    FrfError::Factor {
        freq_hz: f,
        reason: "singular dynamic stiffness (undamped resonance or a free body at 0 Hz)".into(),
    }
}

/// Columns `rows` of Z(ω)⁻¹ restricted to `rows`, by one sparse complex LU with partial
/// pivoting per frequency (symbolic analysis once).
fn lu_receptance(
    k: &SparseColMat<usize, f64>,
    m: &SparseColMat<usize, f64>,
    coeffs: DampingCoeffs,
    rows: &[usize],
    freqs_hz: &[f64],
) -> Result<Vec<Mat<c64>>, FrfError> {
    let cpx = |w: f64| -> Result<SparseColMat<usize, c64>, FrfError> {
        let vals: Vec<c64> = k
            .val()
            .iter()
            .zip(m.val())
            .map(|(&kk, &mm)| coeffs.entry(w, kk, mm))
            .collect();
        let sym = k
            .symbolic()
            .to_owned()
            .map_err(|e| FrfError::Invalid(format!("{e:?}")))?;
        Ok(SparseColMat::new(sym, vals))
    };
    let symbolic =
        factorize_symbolic_lu(k.symbolic(), Default::default()).map_err(|e| FrfError::Factor {
            freq_hz: f64::NAN,
            reason: format!("symbolic LU: {e:?}"),
        })?;
    let n = k.nrows();
    let par = Par::Seq;
    let solve_one = |f: f64| -> Result<Mat<c64>, FrfError> {
        let w = 2.0 * std::f64::consts::PI * f;
        let z = cpx(w)?;
        let mut numeric = NumericLu::<usize, c64>::new();
        let mut mem = MemBuffer::new(
            symbolic
                .factorize_numeric_lu_scratch::<c64>(par, Default::default())
                .or(symbolic.solve_in_place_scratch::<c64>(rows.len(), par)),
        );
        let lu = symbolic
            .factorize_numeric_lu(
                &mut numeric,
                z.as_ref(),
                par,
                MemStack::new(&mut mem),
                Default::default(),
            )
            .map_err(|e| FrfError::Factor {
                freq_hz: f,
                reason: format!("{e:?}"),
            })?;
        let mut rhs = Mat::<c64>::zeros(n, rows.len());
        for (j, &r) in rows.iter().enumerate() {
            rhs[(r, j)] = c64::new(1.0, 0.0);
        }
        lu.solve_in_place_with_conj(Conj::No, rhs.as_mut(), par, MemStack::new(&mut mem));
        let out = Mat::<c64>::from_fn(rows.len(), rows.len(), |i, j| rhs[(rows[i], j)]);
        if !all_finite(&out) {
            return Err(singular(f));
        }
        Ok(out)
    };
    freqs_hz.par_iter().map(|&f| solve_one(f)).collect()
}

fn all_finite(x: &Mat<c64>) -> bool {
    (0..x.ncols())
        .all(|j| (0..x.nrows()).all(|i| x[(i, j)].re.is_finite() && x[(i, j)].im.is_finite()))
}

/// Why the symmetric sweep gave no answer at a frequency.
enum SweepFailure {
    /// The refined residual stayed above [`SWEEP_BACKWARD_TOL`]: use the LU.
    NotRefined,
    /// A real error (singular matrix).
    Error(FrfError),
}

/// Backward error ‖b − Zx‖ / (‖Z‖‖x‖ + ‖b‖) (∞-norms, per right-hand side) the symmetric
/// sweep must reach: a few units of round-off, what a backward-stable LU gives.
const SWEEP_BACKWARD_TOL: f64 = 1e-14;

/// Refinement steps of the symmetric sweep before it gives up in favour of the LU.
const SWEEP_MAX_REFINEMENTS: usize = 3;

/// Frequency sweep of the complex symmetric Z(ω) = A_r + iA_i by its real symmetric
/// equivalent of twice the size,
///
/// ```text
/// [ A_r   A_i ] [  x_r ]   [ b_r ]
/// [ A_i  −A_r ] [ −x_i ] = [ b_i ],
/// ```
///
/// interleaved per DOF (the two unknowns of a DOF share one sparsity pattern, so they land in
/// one supernode). It is factored by faer's supernodal LBLᵀ with Bunch–Kaufman pivoting
/// inside the supernodes, the fill-reducing ordering (METIS nested dissection of the node
/// graph, each DOF's pair adjacent) and the supernodal structure computed once for all
/// frequencies. The equivalent is symmetric indefinite (its eigenvalues
/// come in ± pairs), which is what the 2 × 2 pivots are for; against the LU of the complex
/// matrix it saves the fill of LU's column ordering (which treats the pattern as
/// unsymmetric) and the partial pivoting across supernodes. Each solve is refined against the
/// complex Z(ω) itself until its backward error is below [`SWEEP_BACKWARD_TOL`].
struct SymmetricSweep<'a> {
    k: &'a SparseColMat<usize, f64>,
    m: &'a SparseColMat<usize, f64>,
    coeffs: DampingCoeffs,
    /// Lower triangle of the 2n pattern, and for each of its entries (source entry in K/M,
    /// which block: 0 = A_r, 1 = A_i, 2 = −A_r).
    pattern: SymbolicSparseColMat<usize>,
    source: Vec<(usize, u8)>,
    symbolic: SymbolicCholesky<usize>,
}

impl<'a> SymmetricSweep<'a> {
    fn new(
        k: &'a SparseColMat<usize, f64>,
        m: &'a SparseColMat<usize, f64>,
        coeffs: DampingCoeffs,
    ) -> Result<Self, FrfError> {
        let n = k.nrows();
        let sym = k.symbolic();
        let mut col_ptr = Vec::with_capacity(2 * n + 1);
        col_ptr.push(0usize);
        let mut row_idx = Vec::new();
        let mut source = Vec::new();
        for j in 0..n {
            let range = sym.col_range(j);
            let rows = sym.row_idx_of_col_raw(j);
            // Column 2j: rows 2i (A_r) and 2i + 1 (A_i) for i ≥ j; the entry (2j+1, 2j) is
            // A_i(j, j), already among them at i = j.
            for (p, &i) in range.clone().zip(rows) {
                if i >= j {
                    row_idx.push(2 * i);
                    source.push((p, 0u8));
                    row_idx.push(2 * i + 1);
                    source.push((p, 1u8));
                }
            }
            col_ptr.push(row_idx.len());
            // Column 2j + 1: rows 2i (A_i, i > j) and 2i + 1 (−A_r, i ≥ j).
            for (p, &i) in range.zip(rows) {
                if i > j {
                    row_idx.push(2 * i);
                    source.push((p, 1u8));
                }
                if i >= j {
                    row_idx.push(2 * i + 1);
                    source.push((p, 2u8));
                }
            }
            col_ptr.push(row_idx.len());
        }
        let pattern = SymbolicSparseColMat::new_checked(2 * n, 2 * n, col_ptr, None, row_idx);
        let params = CholeskySymbolicParams {
            supernodal_flop_ratio_threshold: SupernodalThreshold::FORCE_SUPERNODAL,
            ..Default::default()
        };
        // METIS nested dissection of K's node graph, each DOF's pair kept together: on 3D
        // solid meshes it leaves far less fill than AMD on the doubled pattern.
        let (fwd, inv) = super::ordering::nested_dissection(sym).map_err(|e| FrfError::Factor {
            freq_hz: f64::NAN,
            reason: format!("ordering: {e}"),
        })?;
        let fwd2: Vec<usize> = fwd.iter().flat_map(|&g| [2 * g, 2 * g + 1]).collect();
        let inv2: Vec<usize> = (0..2 * n).map(|g| 2 * inv[g / 2] + g % 2).collect();
        let perm = faer::perm::PermRef::new_checked(&fwd2, &inv2, 2 * n);
        let symbolic = factorize_symbolic_cholesky(
            pattern.as_ref(),
            Side::Lower,
            SymmetricOrdering::Custom(perm),
            params,
        )
        .map_err(|e| FrfError::Factor {
            freq_hz: f64::NAN,
            reason: format!("symbolic LBLT: {e:?}"),
        })?;
        Ok(SymmetricSweep {
            k,
            m,
            coeffs,
            pattern,
            source,
            symbolic,
        })
    }

    /// Z x for complex x (all n DOFs), with `z` Z's values on K's pattern.
    fn apply(&self, z: &[c64], x: &Mat<c64>) -> Mat<c64> {
        let sym = self.k.symbolic();
        let mut y = Mat::<c64>::zeros(x.nrows(), x.ncols());
        for c in 0..x.ncols() {
            for j in 0..sym.ncols() {
                let xj = x[(j, c)];
                for (p, &i) in sym.col_range(j).zip(sym.row_idx_of_col_raw(j)) {
                    y[(i, c)] += z[p] * xj;
                }
            }
        }
        y
    }

    /// Columns `rows` of Z(ω)⁻¹ at `f` Hz, restricted to `rows`.
    fn solve(&self, f: f64, rows: &[usize]) -> Result<Mat<c64>, SweepFailure> {
        let w = 2.0 * std::f64::consts::PI * f;
        // Z(ω)'s values on K's pattern, once: the real equivalent, the norm and the
        // refinement's products all read them.
        let z: Vec<c64> = self
            .k
            .val()
            .iter()
            .zip(self.m.val())
            .map(|(&kk, &mm)| self.coeffs.entry(w, kk, mm))
            .collect();
        let vals: Vec<f64> = self
            .source
            .iter()
            .map(|&(p, block)| match block {
                0 => z[p].re,
                1 => z[p].im,
                _ => -z[p].re,
            })
            .collect();
        let a = SparseColMatRef::new(self.pattern.as_ref(), &vals);
        let n2 = 2 * self.k.nrows();
        let par = Par::Seq;
        let params: faer::Spec<LbltParams, f64> = Default::default();
        let mut mem = MemBuffer::new(
            self.symbolic
                .factorize_numeric_intranode_lblt_scratch::<f64>(par, params)
                .or(self.symbolic.solve_in_place_scratch::<f64>(rows.len(), par)),
        );
        let mut l_values = vec![0.0; self.symbolic.len_val()];
        let mut subdiag = vec![0.0; n2];
        let (mut fwd, mut inv) = (vec![0usize; n2], vec![0usize; n2]);
        let lblt = self.symbolic.factorize_numeric_intranode_lblt(
            &mut l_values,
            &mut subdiag,
            &mut fwd,
            &mut inv,
            a,
            Side::Lower,
            par,
            MemStack::new(&mut mem),
            params,
        );
        let n = self.k.nrows();
        // Solve Z x = r for complex r through the real equivalent.
        let mut solve = |r: &Mat<c64>| -> Mat<c64> {
            let mut u = Mat::<f64>::from_fn(n2, r.ncols(), |i, c| {
                let v = r[(i / 2, c)];
                if i % 2 == 0 { v.re } else { v.im }
            });
            lblt.solve_in_place_with_conj(Conj::No, u.as_mut(), par, MemStack::new(&mut mem));
            Mat::<c64>::from_fn(n, r.ncols(), |i, c| {
                c64::new(u[(2 * i, c)], -u[(2 * i + 1, c)])
            })
        };
        let mut b = Mat::<c64>::zeros(n, rows.len());
        for (j, &r) in rows.iter().enumerate() {
            b[(r, j)] = c64::new(1.0, 0.0);
        }
        let mut x = solve(&b);
        if !all_finite(&x) {
            return Err(SweepFailure::Error(singular(f)));
        }
        let z_norm = self.inf_norm(&z);
        for _ in 0..=SWEEP_MAX_REFINEMENTS {
            let zx = self.apply(&z, &x);
            let res = Mat::<c64>::from_fn(n, rows.len(), |i, c| b[(i, c)] - zx[(i, c)]);
            let mut worst: f64 = 0.0;
            for c in 0..rows.len() {
                let (mut rn, mut xn): (f64, f64) = (0.0, 0.0);
                for i in 0..n {
                    rn = rn.max(res[(i, c)].norm());
                    xn = xn.max(x[(i, c)].norm());
                }
                worst = worst.max(rn / (z_norm * xn + 1.0));
            }
            if worst <= SWEEP_BACKWARD_TOL {
                let out = Mat::<c64>::from_fn(rows.len(), rows.len(), |i, j| x[(rows[i], j)]);
                return Ok(out);
            }
            let dx = solve(&res);
            if !all_finite(&dx) {
                return Err(SweepFailure::NotRefined);
            }
            x += &dx;
        }
        Err(SweepFailure::NotRefined)
    }

    /// ‖Z‖_∞, the largest absolute row sum (the scale of the backward error; Z is symmetric,
    /// so column sums serve), with `z` Z's values on K's pattern.
    fn inf_norm(&self, z: &[c64]) -> f64 {
        let sym = self.k.symbolic();
        (0..sym.ncols())
            .map(|j| sym.col_range(j).map(|p| z[p].norm()).sum::<f64>())
            .fold(0.0, f64::max)
    }
}

/// Errors of reduced receptances against the full model's (same frequencies and DOFs).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct FrfErrors {
    /// Largest normwise relative error over the frequencies (see [`frf_errors`]).
    pub max_rel_error: f64,
    /// RMS of the normwise relative error over the frequencies.
    pub rms_rel_error: f64,
    /// Largest entrywise error |ΔH_ij| / √(|H_ii||H_jj|) over entries i ≤ j and frequencies.
    pub max_entry_error: f64,
    /// RMS of the entrywise error.
    pub rms_entry_error: f64,
}

/// FRF errors of `reduced` against `full`.
///
/// - **Normwise** (the headline): with the frequency-independent scaling
///   S = diag(1/√max_ω|H_f,ii(ω)|), which makes translations and rotations commensurate,
///   e(ω) = ‖S ΔH(ω) S‖_F / ‖S H_f(ω) S‖_F over the whole interface receptance matrix;
///   max and RMS over ω. It does not blow up at the antiresonance of a single entry.
/// - **Entrywise**: e_ij(ω) = |ΔH_ij| / √(|H_f,ii(ω)||H_f,jj(ω)|) (relative to the local
///   driving points), max and RMS over i ≤ j and ω: the strictest reading, large near the
///   antiresonances of driving-point FRFs.
pub fn frf_errors(reduced: &[Mat<c64>], full: &[Mat<c64>]) -> FrfErrors {
    let n = full.first().map_or(0, |f| f.nrows());
    let scale: Vec<f64> = (0..n)
        .map(|i| {
            let m = full.iter().fold(0.0f64, |a, f| a.max(f[(i, i)].norm()));
            1.0 / m.max(f64::MIN_POSITIVE).sqrt()
        })
        .collect();
    let (mut nmax, mut nsum) = (0.0f64, 0.0f64);
    let (mut emax, mut esum, mut ecount) = (0.0f64, 0.0f64, 0usize);
    for (r, f) in reduced.iter().zip(full) {
        let (mut num, mut den) = (0.0f64, 0.0f64);
        for i in 0..n {
            for j in 0..n {
                let s = scale[i] * scale[j];
                num += ((r[(i, j)] - f[(i, j)]).norm() * s).powi(2);
                den += (f[(i, j)].norm() * s).powi(2);
                if j >= i {
                    let local = (f[(i, i)].norm() * f[(j, j)].norm()).sqrt();
                    let e = (r[(i, j)] - f[(i, j)]).norm() / local.max(f64::MIN_POSITIVE);
                    emax = emax.max(e);
                    esum += e * e;
                    ecount += 1;
                }
            }
        }
        let e = (num / den.max(f64::MIN_POSITIVE)).sqrt();
        nmax = nmax.max(e);
        nsum += e * e;
    }
    FrfErrors {
        max_rel_error: nmax,
        rms_rel_error: (nsum / full.len().max(1) as f64).sqrt(),
        max_entry_error: emax,
        rms_entry_error: (esum / ecount.max(1) as f64).sqrt(),
    }
}
