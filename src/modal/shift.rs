//! Shifted sparse LDLᵀ factorisations of K − σM with their inertia (negative-pivot count).
//!
//! By Sylvester's law of inertia the number of negative pivots of an LDLᵀ of K − σM equals
//! the number of eigenvalues of K φ = λ M φ below σ (M positive definite). The same factor is
//! the shift-invert operator of the Lanczos iteration, so one factorisation serves both.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::ldlt::factor::LdltRegularization;
use faer::sparse::linalg::cholesky::{
    CholeskySymbolicParams, LdltRef, SymbolicCholesky, SymbolicCholeskyRaw, SymmetricOrdering,
    factorize_symbolic_cholesky, supernodal::SupernodalLdltRef,
};
use faer::sparse::{SparseColMat, SparseColMatRef};
use faer::{Conj, MatMut, Par, Side};

use super::eigen::EigenError;

/// The symbolic analysis (ordering and factor structure) of the common pattern of K and M,
/// computed once and reused for every shift.
pub struct ShiftAnalysis {
    symbolic: SymbolicCholesky<usize>,
    /// Pattern and values of K, and values of M on the same pattern.
    k: SparseColMat<usize, f64>,
    m_val: Vec<f64>,
}

impl ShiftAnalysis {
    /// Analyses the pattern of K (which M must share) with an AMD ordering.
    pub fn new(
        k: SparseColMatRef<'_, usize, f64>,
        m: SparseColMatRef<'_, usize, f64>,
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
        let symbolic = factorize_symbolic_cholesky(
            k_own.symbolic(),
            Side::Lower,
            SymmetricOrdering::Amd,
            CholeskySymbolicParams::default(),
        )
        .map_err(|e| EigenError::Factorization(format!("symbolic analysis failed: {e:?}")))?;
        Ok(ShiftAnalysis {
            symbolic,
            k: k_own,
            m_val,
        })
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
    /// by a relative 1e-9 and the factorisation repeated.
    pub fn factor(&self, sigma: f64, par: Par) -> Result<ShiftedFactor<'_>, EigenError> {
        let mut sigma = sigma;
        for _attempt in 0..4 {
            let vals: Vec<f64> = self
                .k
                .val()
                .iter()
                .zip(&self.m_val)
                .map(|(&k, &m)| k - sigma * m)
                .collect();
            let a = SparseColMatRef::new(self.k.symbolic(), &vals);
            let mut l_vals = vec![0.0; self.symbolic.len_val()];
            let mut mem = MemBuffer::new(
                self.symbolic
                    .factorize_numeric_ldlt_scratch::<f64>(par, Default::default()),
            );
            let res = self.symbolic.factorize_numeric_ldlt(
                &mut l_vals,
                a,
                Side::Lower,
                LdltRegularization::default(),
                par,
                MemStack::new(&mut mem),
                Default::default(),
            );
            match res {
                Ok(_) => {
                    let d = ldlt_diagonal(&self.symbolic, &l_vals);
                    if d.iter().any(|x| !x.is_finite()) {
                        return Err(EigenError::Factorization(format!(
                            "LDLT of K - sigma*M at sigma = {sigma:e} produced non-finite pivots"
                        )));
                    }
                    let negative = d.iter().filter(|&&x| x < 0.0).count();
                    let min_abs_pivot = d.iter().fold(f64::INFINITY, |a, &x| a.min(x.abs()));
                    return Ok(ShiftedFactor {
                        analysis: self,
                        sigma,
                        l_vals,
                        negative_pivots: negative,
                        min_abs_pivot,
                    });
                }
                Err(_) => {
                    let nudge = 1e-9 * sigma.abs().max(f64::MIN_POSITIVE);
                    sigma += nudge;
                }
            }
        }
        Err(EigenError::Factorization(format!(
            "K - sigma*M is singular at sigma = {sigma:e} even after nudging the shift"
        )))
    }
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
}

impl ShiftedFactor<'_> {
    /// Overwrites `rhs` (n × k) with (K − σM)⁻¹ rhs.
    pub fn solve_in_place(&self, rhs: MatMut<'_, f64>, par: Par) {
        let sym = &self.analysis.symbolic;
        let mut mem = MemBuffer::new(sym.solve_in_place_scratch::<f64>(rhs.ncols(), par));
        LdltRef::new(sym, &self.l_vals).solve_in_place_with_conj(
            Conj::No,
            rhs,
            par,
            MemStack::new(&mut mem),
        );
    }
}
