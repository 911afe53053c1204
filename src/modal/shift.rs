//! Shifted sparse LDLᵀ factorisations of K − σM with their inertia (negative-pivot count).
//!
//! By Sylvester's law of inertia the number of negative pivots of an LDLᵀ of K − σM equals
//! the number of eigenvalues of K φ = λ M φ below σ (M positive definite). The same factor is
//! the shift-invert operator of the Lanczos iteration, so one factorisation serves both.
//!
//! The symbolic analysis (fill-reducing ordering, [`FillOrdering`]) is made once; the value
//! buffer of K − σM, the factor values and the factorisation and solve workspaces are
//! recycled from one shift to the next (a dropped [`ShiftedFactor`] returns its factor
//! buffer), so a walk over many shifts allocates them once.

use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::cholesky::ldlt::factor::LdltRegularization;
use faer::perm::PermRef;
use faer::sparse::linalg::cholesky::{
    CholeskySymbolicParams, LdltRef, SymbolicCholesky, SymbolicCholeskyRaw, SymmetricOrdering,
    factorize_symbolic_cholesky, supernodal::SupernodalLdltRef,
};
use faer::sparse::{SparseColMat, SparseColMatRef};
use faer::{Conj, MatMut, Par, Side};
use std::sync::Mutex;

use super::eigen::EigenError;
use super::ordering::{self, FillOrdering};

/// The symbolic analysis (ordering and factor structure) of the common pattern of K and M,
/// computed once and reused for every shift.
pub struct ShiftAnalysis {
    symbolic: SymbolicCholesky<usize>,
    /// Pattern and values of K, and values of M on the same pattern.
    k: SparseColMat<usize, f64>,
    m_val: Vec<f64>,
    ordering: FillOrdering,
    /// ΣK_ii / ΣM_ii (rad²/s²): the scale of the shift perturbations.
    lambda_scale: f64,
    /// Recycled buffers: values of K − σM, factor values (one per live factor), the
    /// factorisation workspace.
    shifted_vals: Mutex<Vec<f64>>,
    factor_pool: Mutex<Vec<Vec<f64>>>,
    factor_mem: Mutex<Option<(StackReq, MemBuffer)>>,
}

impl ShiftAnalysis {
    /// Analyses the pattern of K (which M must share, or both are brought onto the union of
    /// their patterns) with the default ordering ([`FillOrdering::NestedDissection`]).
    pub fn new(
        k: SparseColMatRef<'_, usize, f64>,
        m: SparseColMatRef<'_, usize, f64>,
    ) -> Result<Self, EigenError> {
        Self::with_ordering(k, m, FillOrdering::default())
    }

    /// Analyses the pattern with the given fill-reducing ordering.
    pub fn with_ordering(
        k: SparseColMatRef<'_, usize, f64>,
        m: SparseColMatRef<'_, usize, f64>,
        ordering: FillOrdering,
    ) -> Result<Self, EigenError> {
        let (n, nc) = (k.nrows(), k.ncols());
        if n != nc || m.nrows() != n || m.ncols() != n {
            return Err(EigenError::Shape(format!(
                "K is {}x{} and M is {}x{}; both must be square and of the same size",
                n,
                nc,
                m.nrows(),
                m.ncols()
            )));
        }
        let same_pattern = k.symbolic().col_ptr() == m.symbolic().col_ptr()
            && k.symbolic().row_idx() == m.symbolic().row_idx();
        let (k_own, m_val) = if same_pattern {
            (owned(k)?, m.val().to_vec())
        } else {
            // Bring both onto the union pattern so K - σM is a plain zip of values.
            let zero_k = scaled(k, 0.0)?;
            let zero_m = scaled(m, 0.0)?;
            let ku = faer::sparse::ops::add(k, zero_m.as_ref()).map_err(sparse_err)?;
            let mu = faer::sparse::ops::add(zero_k.as_ref(), m).map_err(sparse_err)?;
            debug_assert_eq!(ku.symbolic().row_idx(), mu.symbolic().row_idx());
            (ku, mu.val().to_vec())
        };
        let nd = match ordering {
            FillOrdering::Amd => None,
            FillOrdering::NestedDissection => Some(ordering::nested_dissection(k_own.symbolic())?),
        };
        let order = match &nd {
            None => SymmetricOrdering::Amd,
            Some((fwd, inv)) => SymmetricOrdering::Custom(PermRef::new_checked(fwd, inv, n)),
        };
        let symbolic = factorize_symbolic_cholesky(
            k_own.symbolic(),
            Side::Lower,
            order,
            CholeskySymbolicParams::default(),
        )
        .map_err(|e| EigenError::Factorization(format!("symbolic analysis failed: {e:?}")))?;
        let diag = |vals: &[f64]| -> f64 {
            (0..n)
                .map(|j| {
                    k_own
                        .row_idx_of_col(j)
                        .zip(&vals[k_own.symbolic().col_ptr()[j]..])
                        .filter(|(i, _)| *i == j)
                        .map(|(_, v)| *v)
                        .sum::<f64>()
                })
                .sum()
        };
        let ratio = diag(k_own.val()) / diag(&m_val);
        let lambda_scale = if ratio.is_finite() && ratio > 0.0 {
            ratio
        } else {
            1.0
        };
        Ok(ShiftAnalysis {
            symbolic,
            k: k_own,
            m_val,
            ordering,
            lambda_scale,
            shifted_vals: Mutex::new(Vec::new()),
            factor_pool: Mutex::new(Vec::new()),
            factor_mem: Mutex::new(None),
        })
    }

    /// A shift perturbation: `rel`·|σ| plus a floor at the scale of the spectrum, so that a
    /// shift at zero (a free body's rigid modes) moves too.
    fn nudge(&self, sigma: f64, rel: f64) -> f64 {
        rel * sigma.abs() + 1e-3 * rel * self.lambda_scale
    }

    /// The fill-reducing ordering in use.
    pub fn ordering(&self) -> FillOrdering {
        self.ordering
    }

    /// Number of rows (DOFs).
    pub fn n(&self) -> usize {
        self.k.nrows()
    }

    /// Number of stored values of the factor L (a measure of its memory: 8 bytes each).
    pub fn factor_len(&self) -> usize {
        self.symbolic.len_val()
    }

    /// Factorises K − σM = L D Lᵀ (no pivoting) and counts its negative pivots.
    ///
    /// An exactly singular K − σM (σ on an eigenvalue) gives a zero pivot; σ is then nudged
    /// by a relative 1e-9 (plus 1e-12 of ΣK_ii/ΣM_ii, so that σ = 0 moves too) and the
    /// factorisation repeated. A pivot at rounding level of the largest one (|d| ≤ n ε max|d|:
    /// the factor is unreliable without pivoting) moves σ by a relative 1e-7 likewise.
    pub fn factor(&self, sigma: f64, par: Par) -> Result<ShiftedFactor<'_>, EigenError> {
        // faer's parallel supernodal factorisation lost to its sequential one at every size
        // measured on the 2-core machine, one factorisation after the other in one process
        // (medians of 7 at σ = 1500 Hz, load 1.6–1.8): 0.0195 against 0.0325 s at 5 958 DOFs
        // (1.1 M factor values), 0.091 against 0.143 s at 15 540 (4.6 M), 0.302 against
        // 0.465 s at 26 784 (12.1 M); at 63 786 (37.6 M) 1.65 against 2.40 s but under load
        // 3.2 only, so above the threshold `par` still decides.
        let par = if self.symbolic.len_val() < SEQUENTIAL_FACTOR_BELOW {
            Par::Seq
        } else {
            par
        };
        let mut sigma = sigma;
        let mut vals = std::mem::take(&mut *lock(&self.shifted_vals));
        let mut l_vals = lock(&self.factor_pool).pop().unwrap_or_default();
        l_vals.resize(self.symbolic.len_val(), 0.0);
        let req = self
            .symbolic
            .factorize_numeric_ldlt_scratch::<f64>(par, Default::default());
        let mut mem_slot = lock(&self.factor_mem);
        if mem_slot.as_ref().is_none_or(|(r, _)| *r != req) {
            *mem_slot = Some((req, MemBuffer::new(req)));
        }
        let (_, mem) = mem_slot.as_mut().expect("just filled");
        const ATTEMPTS: usize = 4;
        for attempt in 0..ATTEMPTS {
            vals.clear();
            vals.extend(
                self.k
                    .val()
                    .iter()
                    .zip(&self.m_val)
                    .map(|(&k, &m)| k - sigma * m),
            );
            let a = SparseColMatRef::new(self.k.symbolic(), &vals);
            let res = self.symbolic.factorize_numeric_ldlt(
                &mut l_vals,
                a,
                Side::Lower,
                LdltRegularization::default(),
                par,
                MemStack::new(mem),
                Default::default(),
            );
            match res {
                Ok(_) => {
                    let d = ldlt_diagonal(&self.symbolic, &l_vals);
                    if d.iter().any(|x| !x.is_finite()) {
                        lock(&self.factor_pool).push(l_vals);
                        return Err(EigenError::Factorization(format!(
                            "LDLT of K - sigma*M at sigma = {sigma:e} produced non-finite pivots"
                        )));
                    }
                    let negative = d.iter().filter(|&&x| x < 0.0).count();
                    let min_abs_pivot = d.iter().fold(f64::INFINITY, |a, &x| a.min(x.abs()));
                    let max_abs_pivot = d.iter().fold(0.0f64, |a, &x| a.max(x.abs()));
                    // No pivoting: a pivot at rounding level of the largest one means σ sits
                    // almost on an eigenvalue of a leading submatrix, where growth makes the
                    // factor (and the inertia read off it) unreliable. Move σ and factor again.
                    let tiny = min_abs_pivot <= d.len() as f64 * f64::EPSILON * max_abs_pivot;
                    if tiny && attempt + 1 < ATTEMPTS {
                        sigma += self.nudge(sigma, 1e-7);
                        continue;
                    }
                    *lock(&self.shifted_vals) = vals;
                    return Ok(ShiftedFactor {
                        analysis: self,
                        sigma,
                        l_vals,
                        negative_pivots: negative,
                        min_abs_pivot,
                        solve_mem: Mutex::new(Vec::new()),
                    });
                }
                Err(_) => {
                    sigma += self.nudge(sigma, 1e-9);
                }
            }
        }
        lock(&self.factor_pool).push(l_vals);
        *lock(&self.shifted_vals) = vals;
        Err(EigenError::Factorization(format!(
            "K - sigma*M is singular at sigma = {sigma:e} even after nudging the shift"
        )))
    }
}

/// Factor size (stored values of L) below which the numeric factorisation is sequential.
pub const SEQUENTIAL_FACTOR_BELOW: usize = 1 << 24;

/// Locks a buffer slot; a slot poisoned by a panic elsewhere is still a valid buffer.
fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

fn sparse_err<E: std::fmt::Debug>(e: E) -> EigenError {
    EigenError::Factorization(format!("sparse matrix operation failed: {e:?}"))
}

fn owned(a: SparseColMatRef<'_, usize, f64>) -> Result<SparseColMat<usize, f64>, EigenError> {
    let sym = a.symbolic().to_owned().map_err(sparse_err)?;
    Ok(SparseColMat::new(sym, a.val().to_vec()))
}

fn scaled(
    a: SparseColMatRef<'_, usize, f64>,
    s: f64,
) -> Result<SparseColMat<usize, f64>, EigenError> {
    let mut o = owned(a)?;
    for v in o.val_mut() {
        *v *= s;
    }
    Ok(o)
}

/// The diagonal D of an LDLᵀ factor (in the factor's permuted order).
fn ldlt_diagonal(sym: &SymbolicCholesky<usize>, vals: &[f64]) -> Vec<f64> {
    match sym.raw() {
        SymbolicCholeskyRaw::Simplicial(s) => {
            // The diagonal entry is stored first in each column of the simplicial factor.
            (0..s.nrows()).map(|j| vals[s.col_ptr()[j]]).collect()
        }
        SymbolicCholeskyRaw::Supernodal(s) => {
            let f = SupernodalLdltRef::new(s, vals);
            (0..s.n_supernodes())
                .flat_map(|k| {
                    let b = f.supernode(k).val();
                    (0..b.ncols()).map(move |i| b[(i, i)])
                })
                .collect()
        }
    }
}

/// A numeric LDLᵀ factorisation of K − σM and its inertia.
pub struct ShiftedFactor<'a> {
    analysis: &'a ShiftAnalysis,
    /// The shift σ actually used (rad²/s²).
    pub sigma: f64,
    l_vals: Vec<f64>,
    /// Number of negative pivots = number of eigenvalues below σ.
    pub negative_pivots: usize,
    /// Smallest |pivot|, a warning sign when σ sits almost on an eigenvalue.
    pub min_abs_pivot: f64,
    /// Solve workspaces (one per concurrently solved column chunk), each sized for the widest
    /// chunk seen so far.
    solve_mem: Mutex<Vec<(usize, MemBuffer)>>,
}

impl ShiftedFactor<'_> {
    /// Overwrites `rhs` (n × k) with (K − σM)⁻¹ rhs.
    ///
    /// faer's supernodal triangular solve walks the supernodes one after the other and only
    /// the few large ones use more than one thread (measured: 1.2 cores busy on 2). The
    /// columns of a block are independent, so with `par` allowing several threads the block
    /// is cut into column chunks solved side by side, each sequentially. Not when called from
    /// inside a rayon task (several bodies reduced in parallel already fill the cores: there
    /// the chunks only contended for memory bandwidth; a cold `compare` took 58.6 s with
    /// them against 50.0–52.6 s without).
    pub fn solve_in_place(&self, rhs: MatMut<'_, f64>, par: Par) {
        let k = rhs.ncols();
        let threads = match par {
            Par::Rayon(t) if rayon::current_thread_index().is_none() => t.get(),
            _ => 1,
        };
        // At least 4 columns per chunk: narrower ones lose the blocked kernels' reuse.
        let chunks = threads.min(k / 4).max(1);
        if chunks == 1 {
            self.solve_chunk(rhs, par);
            return;
        }
        let width = k.div_ceil(chunks);
        let mut parts = Vec::with_capacity(chunks);
        let mut rest = rhs;
        while rest.ncols() > width {
            let (head, tail) = rest.split_at_col_mut(width);
            parts.push(head);
            rest = tail;
        }
        parts.push(rest);
        rayon::scope(|s| {
            for part in parts {
                s.spawn(move |_| self.solve_chunk(part, Par::Seq));
            }
        });
    }

    /// One column chunk of [`Self::solve_in_place`], with a workspace from the pool.
    fn solve_chunk(&self, rhs: MatMut<'_, f64>, par: Par) {
        let sym = &self.analysis.symbolic;
        let k = rhs.ncols();
        // A workspace wide enough, else a new one that replaces a narrow one (so the pool
        // never holds more workspaces than chunks were ever solved at once).
        let taken = {
            let mut pool = lock(&self.solve_mem);
            match pool.iter().position(|(w, _)| *w >= k) {
                Some(i) => Some(pool.swap_remove(i)),
                None => {
                    pool.pop();
                    None
                }
            }
        };
        let (width, mut mem) = taken.unwrap_or_else(|| {
            (
                k,
                MemBuffer::new(sym.solve_in_place_scratch::<f64>(k, Par::rayon(0))),
            )
        });
        LdltRef::new(sym, &self.l_vals).solve_in_place_with_conj(
            Conj::No,
            rhs,
            par,
            MemStack::new(&mut mem),
        );
        lock(&self.solve_mem).push((width, mem));
    }
}

impl Drop for ShiftedFactor<'_> {
    fn drop(&mut self) {
        lock(&self.analysis.factor_pool).push(std::mem::take(&mut self.l_vals));
    }
}
