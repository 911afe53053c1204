//! Craig–Bampton reduction of a free-free FE model with spider interfaces.
//!
//! Method (Craig & Bampton 1968, AIAA J. 6(7):1313):
//!
//! 1. **Spiders as a transformation.** The full DOFs u (3 per node, node-major x, y, z) are
//!    written as u = T û with û = [u_I; u_B]: u_I the *kept* DOFs (every DOF not eliminated,
//!    in increasing full-DOF order), u_B the 6 DOFs of each interface master in interface
//!    order. A rigid spider (RBE2) eliminates every slave DOF, u_s = G_s u_m. A distributing
//!    spider (RBE3) is six constraints u_m = A u_S, A = (BᵀWB)⁻¹BᵀW; six slave DOFs d are
//!    eliminated through them, u_d = A_d⁻¹(u_m − A_r u_r), chosen by column pivoting on A
//!    (rotation rows scaled by the patch radius) so that A_d is as well conditioned as the
//!    greedy choice gets; the other slave DOFs stay in u_I. Both are exact (no penalty, no
//!    Lagrange multiplier). K̂ = TᵀKT and M̂ = TᵀMT are formed block by block: the kept block
//!    K̂_II is K restricted to the kept DOFs (for RBE2 exactly K with the slave nodes clamped),
//!    plus the RBE3 corrections; K̂_IB and K̂_BB are dense (6 columns per interface).
//! 2. **Constraint modes** Ψ = −K̂_II⁻¹ K̂_IB: one sparse LDLᵀ of K̂_II
//!    ([`ShiftAnalysis::factor`] at σ = 0, which also proves K̂_II positive definite by its
//!    inertia) and one block solve with all 6·n_i right-hand sides.
//! 3. **Fixed-interface modes** Φ: every mode of (K̂_II, M̂_II) below the cutoff by
//!    [`eigen::solve_with_analysis`] (block shift-invert Lanczos, complete by the Sturm
//!    count; the symbolic analysis of step 2 is shared), M̂_II-orthonormal.
//! 4. **Residual vectors** (optional, order k = 1 or 2; Nastran's RESVEC, the "enhanced
//!    Craig–Bampton" basis of Kim & Lee, Int. J. Numer. Meth. Engng 103 (2015) 79–93). The
//!    interior response to a boundary motion u_B at frequency ω is
//!    u_I = Ψu_B + ω² K̂_II⁻¹ Y u_B + O(ω⁴) with Y = M̂_II Ψ + M̂_IB, the interior inertia load of
//!    the constraint modes. The first block R₁ = K̂_II⁻¹ Y (one block solve with the factor of
//!    the constraint modes: no new factorisation) restores what the truncated modes contribute
//!    to that quasi-static inertia term; R₂ = K̂_II⁻¹ M̂_II R₁ the next term. Each block is
//!    M̂_II-orthogonalised against Φ and the blocks before it by pivoted Gram–Schmidt on
//!    columns first scaled to unit M̂_II-norm (translation and rotation columns differ by
//!    orders of magnitude, so the rank test must not see their scale): a column whose new
//!    part is below [`RESIDUAL_RANK_TOL`] of its size adds nothing and is dropped (and
//!    counted). The kept vectors are then rotated to diagonalise K̂_II on their span, so that
//!    RᵀM̂_IIR = I and RᵀK̂_IIR = diag μ: μ are Ritz values, not eigenvalues, and since R is
//!    M̂_II-orthogonal to every mode below the cutoff (the Sturm count proves the set
//!    complete), μ ≥ ω_c² up to the modes' accuracy. A body of order k matches the full
//!    model's interface dynamic stiffness in its Taylor coefficients in ω² up to order 2k + 1
//!    at ω = 0 (plain Craig–Bampton: up to order 1).
//! 5. **Reduced matrices** on q = [u_B; η; ζ] (ζ the residual-vector coordinates, none for
//!    plain Craig–Bampton), with G = [Φ, R]:
//!    K_r = blockdiag(K̂_BB + K̂_IBᵀΨ, diag(ω_j², μ_k)), M_r = [[M̂_BB + ΨᵀY + M̂_IBᵀΨ, YᵀG],
//!    [GᵀY, I]]. K_bq = 0, the diagonal K_qq and M_qq = I are set exactly: they hold
//!    analytically (K̂_IIΨ + K̂_IB = 0; Φ, R M̂_II-orthonormal and K̂_II-orthogonal), and
//!    numerically to the residuals of Ψ and Φ. The coupling block M_bq = YᵀG is dense, so the
//!    residual coordinates couple to the interfaces exactly as modes do; the body's
//!    orthonormalised basis, damping, invariants and rescaling treat them like modes.
//!    The displacement field of every reduced coordinate at every node is
//!    N = T [[Ψ, Φ, R], [I, 0, 0]].
use std::sync::Arc;
use std::time::Instant;

use faer::linalg::solvers::{DenseSolveCore, SolveCore};
use faer::sparse::linalg::matmul::sparse_dense_matmul;
use faer::sparse::{Pair, SparseColMat, SparseColMatRef, SymbolicSparseColMat};
use faer::{Accum, Mat, MatRef, Par};

use super::eigen::{self, EigenError, EigenOptions, ModeSelection, Progress};
use super::interface::{InterfaceInfo, Spider};
use super::shift::{ShiftAnalysis, ShiftedFactor};

/// Errors of the reduction.
#[derive(Debug, thiserror::Error)]
pub enum CbError {
    /// Matrix sizes do not fit the nodes.
    #[error("shape mismatch: {0}")]
    Shape(String),
    /// No interface was given.
    #[error(
        "a Craig-Bampton body needs at least one interface (the interior stiffness of a free body is singular)"
    )]
    NoInterface,
    /// The interior stiffness is singular or indefinite.
    #[error(
        "the interior stiffness (interfaces held) is not positive definite: {0}; are the interfaces attached to every part of the mesh, and is K positive semi-definite?"
    )]
    InteriorNotDefinite(String),
    /// A distributing spider's constraints are rank deficient.
    #[error(
        "interface `{0}`: the distributing-spider constraints are rank deficient (nodes collinear or weights zero)"
    )]
    Rbe3Rank(String),
    /// An option is out of range.
    #[error("invalid option `{name}`: {reason}")]
    InvalidOption {
        /// Option name.
        name: &'static str,
        /// Why.
        reason: String,
    },
    /// The eigen solution failed.
    #[error(transparent)]
    Eigen(#[from] EigenError),
    /// Sparse construction failed.
    #[error("sparse matrix construction failed: {0}")]
    Sparse(String),
}

/// A pair (K, M) of sparse matrices on one pattern.
pub type SparsePair = (SparseColMat<usize, f64>, SparseColMat<usize, f64>);

fn sparse_err<E: std::fmt::Debug>(e: E) -> CbError {
    CbError::Sparse(format!("{e:?}"))
}

/// The spider transformation u = T û, stored row by row for the eliminated DOFs.
#[derive(Clone, Debug)]
pub struct SpiderTransform {
    n_full: usize,
    n_interior: usize,
    n_boundary: usize,
    /// Kept (interior) index of each full DOF, or `usize::MAX` when eliminated.
    kept: Vec<usize>,
    /// Full DOF of each kept index.
    interior_global: Vec<usize>,
    /// Row of T of each eliminated DOF (index by `elim_row[g]`): (û column, coefficient).
    elim_row: Vec<usize>,
    rows: Vec<Vec<(usize, f64)>>,
}

impl SpiderTransform {
    /// Builds T for `n_nodes` nodes at `coords` and the resolved `interfaces`.
    pub fn new(coords: &[[f64; 3]], interfaces: &[InterfaceInfo]) -> Result<Self, CbError> {
        let n_nodes = coords.len();
        let n_full = 3 * n_nodes;
        let n_boundary = 6 * interfaces.len();
        let mut eliminated: Vec<Option<Vec<(usize, f64)>>> = vec![None; n_full];
        // Master columns are numbered after the interior, so first collect eliminated DOFs
        // with master columns as "boundary k" (flagged by an offset) and interior slave
        // columns as full DOF indices; both are renumbered once the kept set is known.
        const MASTER: usize = 1 << 62;
        for (k, itf) in interfaces.iter().enumerate() {
            for &n in &itf.slave_nodes {
                if n >= n_nodes {
                    return Err(CbError::Shape(format!(
                        "interface `{}` names node {n}, but the model has {n_nodes} nodes",
                        itf.name
                    )));
                }
            }
            match itf.spider {
                Spider::Rigid => {
                    for &n in &itf.slave_nodes {
                        let g = itf.rigid_map(coords[n]);
                        for (c, row) in g.iter().enumerate() {
                            let entries = row
                                .iter()
                                .enumerate()
                                .filter(|(_, v)| **v != 0.0)
                                .map(|(j, &v)| (MASTER + 6 * k + j, v))
                                .collect();
                            eliminated[3 * n + c] = Some(entries);
                        }
                    }
                }
                Spider::Distributed => {
                    for (d, entries) in rbe3_rows(coords, itf, k)? {
                        eliminated[d] = Some(
                            entries
                                .into_iter()
                                .map(|(col, v)| match col {
                                    Rbe3Col::Master(j) => (MASTER + 6 * k + j, v),
                                    Rbe3Col::Slave(g) => (g, v),
                                })
                                .collect(),
                        );
                    }
                }
            }
        }
        let mut kept = vec![usize::MAX; n_full];
        let mut interior_global = Vec::with_capacity(n_full);
        for g in 0..n_full {
            if eliminated[g].is_none() {
                kept[g] = interior_global.len();
                interior_global.push(g);
            }
        }
        let n_interior = interior_global.len();
        let mut elim_row = vec![usize::MAX; n_full];
        let mut rows = Vec::new();
        for (g, e) in eliminated.into_iter().enumerate() {
            if let Some(entries) = e {
                elim_row[g] = rows.len();
                rows.push(
                    entries
                        .into_iter()
                        .map(|(col, v)| {
                            if col >= MASTER {
                                (n_interior + col - MASTER, v)
                            } else {
                                (kept[col], v)
                            }
                        })
                        .collect(),
                );
            }
        }
        Ok(SpiderTransform {
            n_full,
            n_interior,
            n_boundary,
            kept,
            interior_global,
            elim_row,
            rows,
        })
    }

    /// Number of full DOFs (3 per node).
    pub fn n_full(&self) -> usize {
        self.n_full
    }

    /// Number of kept (interior) DOFs.
    pub fn n_interior(&self) -> usize {
        self.n_interior
    }

    /// Number of boundary (master) DOFs, 6 per interface.
    pub fn n_boundary(&self) -> usize {
        self.n_boundary
    }

    /// The full DOF of each interior index.
    pub fn interior_global(&self) -> &[usize] {
        &self.interior_global
    }

    /// Row g of T as (û column, coefficient) pairs, calling `f` for each.
    #[inline]
    pub fn for_row(&self, g: usize, mut f: impl FnMut(usize, f64)) {
        let k = self.kept[g];
        if k != usize::MAX {
            f(k, 1.0);
        } else {
            for &(c, v) in &self.rows[self.elim_row[g]] {
                f(c, v);
            }
        }
    }

    /// u = T û for a block of columns (û: (n_I + n_B) × k → u: n_full × k).
    pub fn expand(&self, hat: MatRef<'_, f64>) -> Mat<f64> {
        let k = hat.ncols();
        let mut out = Mat::<f64>::zeros(self.n_full, k);
        for j in 0..k {
            let col = hat.col(j);
            for g in 0..self.n_full {
                let mut s = 0.0;
                self.for_row(g, |c, v| s += v * col[c]);
                out[(g, j)] = s;
            }
        }
        out
    }
}

enum Rbe3Col {
    Master(usize),
    Slave(usize),
}

type Rbe3Rows = Vec<(usize, Vec<(Rbe3Col, f64)>)>;

/// The six eliminated DOFs of a distributing spider and their rows of T.
fn rbe3_rows(coords: &[[f64; 3]], itf: &InterfaceInfo, _k: usize) -> Result<Rbe3Rows, CbError> {
    let nodes = &itf.slave_nodes;
    let s = nodes.len();
    // B (3s × 6) stacks G_s; W = diag(w_s ⊗ 1₃).
    let b = Mat::<f64>::from_fn(3 * s, 6, |r, c| {
        itf.rigid_map(coords[nodes[r / 3]])[r % 3][c]
    });
    let w: Vec<f64> = (0..3 * s).map(|r| itf.weights[r / 3]).collect();
    let btwb = Mat::<f64>::from_fn(6, 6, |i, j| {
        (0..3 * s).map(|r| b[(r, i)] * w[r] * b[(r, j)]).sum()
    });
    let llt = btwb
        .llt(faer::Side::Lower)
        .map_err(|_| CbError::Rbe3Rank(itf.name.clone()))?;
    // A = (BᵀWB)⁻¹ BᵀW (6 × 3s).
    let mut a = Mat::<f64>::from_fn(6, 3 * s, |i, r| b[(r, i)] * w[r]);
    llt.solve_in_place_with_conj(faer::Conj::No, a.as_mut());
    // Scale rotation rows by the patch radius for a unit-consistent pivot choice.
    let radius = nodes
        .iter()
        .map(|&n| {
            let p = coords[n];
            ((p[0] - itf.position[0]).powi(2)
                + (p[1] - itf.position[1]).powi(2)
                + (p[2] - itf.position[2]).powi(2))
            .sqrt()
        })
        .fold(0.0, f64::max)
        .max(f64::MIN_POSITIVE);
    let scaled = Mat::<f64>::from_fn(
        6,
        3 * s,
        |i, r| if i < 3 { a[(i, r)] } else { radius * a[(i, r)] },
    );
    // Greedy column pivoting (modified Gram–Schmidt on the columns of the scaled A).
    let mut work = scaled.clone();
    let mut chosen: Vec<usize> = Vec::with_capacity(6);
    let scale = (0..3 * s)
        .map(|r| (0..6).map(|i| scaled[(i, r)].powi(2)).sum::<f64>())
        .fold(0.0, f64::max)
        .sqrt();
    for _ in 0..6 {
        let (best, norm) = (0..3 * s)
            .filter(|r| !chosen.contains(r))
            .map(|r| (r, (0..6).map(|i| work[(i, r)].powi(2)).sum::<f64>().sqrt()))
            .fold(
                (usize::MAX, -1.0),
                |acc, x| if x.1 > acc.1 { x } else { acc },
            );
        if best == usize::MAX || norm <= 1e-10 * scale {
            return Err(CbError::Rbe3Rank(itf.name.clone()));
        }
        chosen.push(best);
        let q: Vec<f64> = (0..6).map(|i| work[(i, best)] / norm).collect();
        for r in 0..3 * s {
            let d: f64 = (0..6).map(|i| q[i] * work[(i, r)]).sum();
            for i in 0..6 {
                work[(i, r)] -= d * q[i];
            }
        }
    }
    chosen.sort_unstable();
    // A_d⁻¹ by LU; rows of T: u_d = A_d⁻¹ u_m − A_d⁻¹ A_r u_r.
    let a_d = Mat::<f64>::from_fn(6, 6, |i, j| a[(i, chosen[j])]);
    let lu = a_d.partial_piv_lu();
    let inv = lu.inverse();
    let retained: Vec<usize> = (0..3 * s).filter(|r| !chosen.contains(r)).collect();
    let mut out = Vec::with_capacity(6);
    for (row, &dloc) in chosen.iter().enumerate() {
        let g = 3 * nodes[dloc / 3] + dloc % 3;
        let mut entries = Vec::new();
        for j in 0..6 {
            if inv[(row, j)] != 0.0 {
                entries.push((Rbe3Col::Master(j), inv[(row, j)]));
            }
        }
        for &r in &retained {
            let v: f64 = -(0..6).map(|i| inv[(row, i)] * a[(i, r)]).sum::<f64>();
            if v != 0.0 {
                entries.push((Rbe3Col::Slave(3 * nodes[r / 3] + r % 3), v));
            }
        }
        out.push((g, entries));
    }
    Ok(out)
}

/// The transformed system K̂ = TᵀKT, M̂ = TᵀMT in blocks.
pub struct HatSystem {
    /// K̂_II (N/m), sparse, both triangles.
    pub kii: SparseColMat<usize, f64>,
    /// M̂_II (kg), sparse, the pattern of `kii`.
    pub mii: SparseColMat<usize, f64>,
    /// K̂_IB (n_I × n_B, dense).
    pub kib: Mat<f64>,
    /// M̂_IB (n_I × n_B, dense).
    pub mib: Mat<f64>,
    /// K̂_BB (n_B × n_B).
    pub kbb: Mat<f64>,
    /// M̂_BB (n_B × n_B).
    pub mbb: Mat<f64>,
}

/// K and M on one common pattern (the union), so that every later step zips their values.
pub fn common_pattern(
    k: SparseColMatRef<'_, usize, f64>,
    m: SparseColMatRef<'_, usize, f64>,
) -> Result<SparsePair, CbError> {
    let owned =
        |a: SparseColMatRef<'_, usize, f64>, s: f64| -> Result<SparseColMat<usize, f64>, CbError> {
            let sym = a.symbolic().to_owned().map_err(sparse_err)?;
            Ok(SparseColMat::new(
                sym,
                a.val().iter().map(|v| v * s).collect(),
            ))
        };
    if k.symbolic().col_ptr() == m.symbolic().col_ptr()
        && k.symbolic().row_idx() == m.symbolic().row_idx()
    {
        return Ok((owned(k, 1.0)?, owned(m, 1.0)?));
    }
    let ku = faer::sparse::ops::add(k, owned(m, 0.0)?.as_ref()).map_err(sparse_err)?;
    let mu = faer::sparse::ops::add(owned(k, 0.0)?.as_ref(), m).map_err(sparse_err)?;
    Ok((ku, mu))
}

impl HatSystem {
    /// Forms the blocks of TᵀKT and TᵀMT. K and M must share one pattern
    /// ([`common_pattern`]) and store both triangles.
    pub fn new(
        t: &SpiderTransform,
        k: SparseColMatRef<'_, usize, f64>,
        m: SparseColMatRef<'_, usize, f64>,
    ) -> Result<Self, CbError> {
        let n = t.n_full;
        if k.nrows() != n || k.ncols() != n || m.nrows() != n || m.ncols() != n {
            return Err(CbError::Shape(format!(
                "K is {}x{} and M is {}x{}, but the nodes give {n} DOFs",
                k.nrows(),
                k.ncols(),
                m.nrows(),
                m.ncols()
            )));
        }
        if k.symbolic().row_idx() != m.symbolic().row_idx()
            || k.symbolic().col_ptr() != m.symbolic().col_ptr()
        {
            return Err(CbError::Shape(
                "K and M must share one sparsity pattern".into(),
            ));
        }
        let (ni, nb) = (t.n_interior, t.n_boundary);
        // Kept block: filter the columns and rows of the kept DOFs (indices stay sorted
        // because the kept numbering is monotone in the full DOF).
        let mut col_ptr = Vec::with_capacity(ni + 1);
        col_ptr.push(0usize);
        let mut row_idx = Vec::new();
        let (mut kv, mut mv) = (Vec::new(), Vec::new());
        let mut kib = Mat::<f64>::zeros(ni, nb);
        let mut mib = Mat::<f64>::zeros(ni, nb);
        let mut kbb = Mat::<f64>::zeros(nb, nb);
        let mut mbb = Mat::<f64>::zeros(nb, nb);
        let mut corr_pairs: Vec<Pair<usize, usize>> = Vec::new();
        let (mut corr_k, mut corr_m) = (Vec::new(), Vec::new());
        for q in 0..n {
            let rows = k.symbolic().row_idx_of_col_raw(q);
            let kc = k.val_of_col(q);
            let mc = m.val_of_col(q);
            let q_kept = t.kept[q];
            if q_kept != usize::MAX {
                for (idx, &p) in rows.iter().enumerate() {
                    let p_kept = t.kept[p];
                    if p_kept != usize::MAX {
                        row_idx.push(p_kept);
                        kv.push(kc[idx]);
                        mv.push(mc[idx]);
                    }
                }
                col_ptr.push(row_idx.len());
            }
            for (idx, &p) in rows.iter().enumerate() {
                if q_kept != usize::MAX && t.kept[p] != usize::MAX {
                    continue; // already in the kept block
                }
                let (kval, mval) = (kc[idx], mc[idx]);
                t.for_row(p, |a, alpha| {
                    t.for_row(q, |b, beta| {
                        let (kx, mx) = (alpha * kval * beta, alpha * mval * beta);
                        match (a < ni, b < ni) {
                            (true, true) => {
                                corr_pairs.push(Pair::new(a, b));
                                corr_k.push(kx);
                                corr_m.push(mx);
                            }
                            (true, false) => {
                                kib[(a, b - ni)] += kx;
                                mib[(a, b - ni)] += mx;
                            }
                            (false, false) => {
                                kbb[(a - ni, b - ni)] += kx;
                                mbb[(a - ni, b - ni)] += mx;
                            }
                            // The mirror entry (b, a) is accumulated from K_qp = K_pq.
                            (false, true) => {}
                        }
                    })
                });
            }
        }
        let sym = SymbolicSparseColMat::new_checked(ni, ni, col_ptr, None, row_idx);
        let mut kii = SparseColMat::new(sym.clone(), kv);
        let mut mii = SparseColMat::new(sym, mv);
        if !corr_pairs.is_empty() {
            let (csym, argsort) = SymbolicSparseColMat::try_new_from_indices(ni, ni, &corr_pairs)
                .map_err(sparse_err)?;
            let ck = SparseColMat::new_from_argsort(csym.clone(), &argsort, &corr_k)
                .map_err(sparse_err)?;
            let cm = SparseColMat::new_from_argsort(csym, &argsort, &corr_m).map_err(sparse_err)?;
            kii = faer::sparse::ops::add(kii.as_ref(), ck.as_ref()).map_err(sparse_err)?;
            mii = faer::sparse::ops::add(mii.as_ref(), cm.as_ref()).map_err(sparse_err)?;
        }
        symmetrize(&mut kbb);
        symmetrize(&mut mbb);
        Ok(HatSystem {
            kii,
            mii,
            kib,
            mib,
            kbb,
            mbb,
        })
    }

    /// The whole K̂ and M̂ (n_I + n_B square, sparse, both triangles, one pattern): the
    /// unreduced model with the same spiders, for full-model FRFs and eigen solutions.
    pub fn assembled(&self) -> Result<SparsePair, CbError> {
        let (ni, nb) = (self.kib.nrows(), self.kib.ncols());
        let n = ni + nb;
        let mut pairs = Vec::with_capacity(self.kii.val().len() + 2 * ni * nb / 4 + nb * nb);
        let (mut kv, mut mv) = (Vec::new(), Vec::new());
        for j in 0..ni {
            for ((&i, &kx), &mx) in self
                .kii
                .symbolic()
                .row_idx_of_col_raw(j)
                .iter()
                .zip(self.kii.val_of_col(j))
                .zip(self.mii.val_of_col(j))
            {
                pairs.push(Pair::new(i, j));
                kv.push(kx);
                mv.push(mx);
            }
        }
        for b in 0..nb {
            for i in 0..ni {
                let (kx, mx) = (self.kib[(i, b)], self.mib[(i, b)]);
                if kx != 0.0 || mx != 0.0 {
                    pairs.push(Pair::new(i, ni + b));
                    pairs.push(Pair::new(ni + b, i));
                    kv.extend([kx, kx]);
                    mv.extend([mx, mx]);
                }
            }
            for c in 0..nb {
                pairs.push(Pair::new(ni + c, ni + b));
                kv.push(self.kbb[(c, b)]);
                mv.push(self.mbb[(c, b)]);
            }
        }
        let (sym, argsort) =
            SymbolicSparseColMat::try_new_from_indices(n, n, &pairs).map_err(sparse_err)?;
        let k = SparseColMat::new_from_argsort(sym.clone(), &argsort, &kv).map_err(sparse_err)?;
        let m = SparseColMat::new_from_argsort(sym, &argsort, &mv).map_err(sparse_err)?;
        Ok((k, m))
    }
}

fn symmetrize(a: &mut Mat<f64>) {
    let n = a.nrows();
    for j in 0..n {
        for i in j + 1..n {
            let v = 0.5 * (a[(i, j)] + a[(j, i)]);
            a[(i, j)] = v;
            a[(j, i)] = v;
        }
    }
}

/// Relative size below which a residual vector's part outside the span of the modes and the
/// vectors already kept counts as nothing (its columns are scaled to unit M̂_II-norm first).
pub const RESIDUAL_RANK_TOL: f64 = 1e-6;

/// The highest residual-vector order a reduction accepts.
pub const MAX_RESIDUAL_ORDER: usize = 2;

/// Options of a reduction.
#[derive(Clone)]
pub struct CbOptions {
    /// Keep every fixed-interface mode below this frequency (Hz); default 1500.
    pub max_freq_hz: f64,
    /// Eigen solver options (its `progress` also receives the reduction's stage lines).
    pub eigen: EigenOptions,
    /// Compute the displacement fields at every node (default true; large for soft tissue).
    pub keep_shapes: bool,
    /// Refine the fixed-interface modes by one subspace-iteration step with the factor of
    /// K̂_II (default true; see `refine_modes`).
    pub refine: bool,
    /// Residual-vector order k: 0 plain Craig–Bampton, 1 one block R₁ = K̂_II⁻¹(M̂_IIΨ + M̂_IB)
    /// per set of constraint modes, 2 also R₂ = K̂_II⁻¹M̂_II R₁ (see the module docs). Default 0
    /// here; the body builders default to 1.
    pub residual_vectors: usize,
}

impl Default for CbOptions {
    fn default() -> Self {
        CbOptions {
            max_freq_hz: 1500.0,
            eigen: EigenOptions::default(),
            keep_shapes: true,
            refine: true,
            residual_vectors: 0,
        }
    }
}

/// Wall-clock times of the reduction stages (s).
#[derive(Clone, Copy, Debug, Default, serde::Serialize, serde::Deserialize, PartialEq)]
pub struct CbTiming {
    /// Spider transformation and K̂, M̂ blocks.
    pub transform: f64,
    /// Factorisation of K̂_II, the constraint-mode block solve and the refinement step of
    /// the fixed-interface modes.
    pub constraint_modes: f64,
    /// Fixed-interface eigen solution.
    pub eigen: f64,
    /// Residual vectors: block solves with the factor of K̂_II and their orthogonalisation
    /// (0 for plain Craig–Bampton).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub residual_vectors: f64,
    /// Reduced matrices and mode shapes at the nodes.
    pub reduced: f64,
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

/// What the residual-vector block of a body holds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ResidualInfo {
    /// Order k asked for (0 = plain Craig–Bampton).
    pub order: usize,
    /// Residual vectors kept (reduced coordinates after the modes).
    pub count: usize,
    /// Vectors the rank test dropped (they added nothing to the basis).
    pub dropped: usize,
}

impl ResidualInfo {
    /// The basis name: `cb`, `cb+rv1` or `cb+rv2`.
    pub fn basis(&self) -> String {
        if self.order == 0 {
            "cb".into()
        } else {
            format!("cb+rv{}", self.order)
        }
    }
}

/// The raw result of the reduction, before the body-level quantities (orthonormal basis,
/// mass properties) are derived in [`super::reduced`].
pub struct CbParts {
    /// Reduced stiffness on [u_B; η; ζ].
    pub k_r: Mat<f64>,
    /// Reduced mass on [u_B; η; ζ].
    pub m_r: Mat<f64>,
    /// Fixed-interface eigenvalues ω_j² (rad²/s²), ascending.
    pub fixed_eigenvalues: Vec<f64>,
    /// The residual-vector block (order, count, dropped).
    pub residual: ResidualInfo,
    /// Sturm (inertia) count below the cutoff.
    pub sturm_count: Option<usize>,
    /// Displacement field (3·n_nodes rows, node-major) of each reduced coordinate.
    pub shapes: Option<Mat<f64>>,
    /// Interior DOFs, boundary DOFs.
    pub n_interior: usize,
    /// Residual ‖K̂_IIΨ + K̂_IB‖_F / ‖K̂_IB‖_F of the constraint modes.
    pub constraint_residual: f64,
    /// Largest relative residual of the fixed-interface modes (eigen statistics).
    pub eigen_residual: f64,
    /// Timings.
    pub timing: CbTiming,
}

fn say(opts: &CbOptions, msg: &str) {
    if let Some(p) = &opts.eigen.progress {
        p(msg);
    }
}

/// Checks the options before any work.
fn check_options(opts: &CbOptions) -> Result<(), CbError> {
    if !(opts.max_freq_hz.is_finite() && opts.max_freq_hz > 0.0) {
        return Err(CbError::InvalidOption {
            name: "max_freq_hz",
            reason: format!(
                "the cutoff must be a positive number of Hz, got {}",
                opts.max_freq_hz
            ),
        });
    }
    if opts.residual_vectors > MAX_RESIDUAL_ORDER {
        return Err(CbError::InvalidOption {
            name: "residual_vectors",
            reason: format!(
                "the residual-vector order must be 0 (plain Craig-Bampton), 1 or 2, got {}",
                opts.residual_vectors
            ),
        });
    }
    Ok(())
}

/// Reduces the free-free model (K, M over all 3·n_nodes DOFs, node-major) with the given
/// interfaces. `coords` are the node coordinates (m).
pub fn reduce(
    k: SparseColMatRef<'_, usize, f64>,
    m: SparseColMatRef<'_, usize, f64>,
    coords: &[[f64; 3]],
    interfaces: &[InterfaceInfo],
    opts: &CbOptions,
) -> Result<CbParts, CbError> {
    let mut parts = reduce_orders(k, m, coords, interfaces, opts, &[opts.residual_vectors])?;
    Ok(parts.remove(0))
}

/// Reduces once for several residual-vector orders (`opts.residual_vectors` is ignored):
/// the spiders, constraint modes and fixed-interface modes are computed once and shared,
/// each order adds its own residual block. Returns one result per order, in the order given;
/// each one's timing holds the shared stages plus its own residual vectors and reduced
/// matrices (what that body alone would cost).
pub fn reduce_orders(
    k: SparseColMatRef<'_, usize, f64>,
    m: SparseColMatRef<'_, usize, f64>,
    coords: &[[f64; 3]],
    interfaces: &[InterfaceInfo],
    opts: &CbOptions,
    orders: &[usize],
) -> Result<Vec<CbParts>, CbError> {
    if interfaces.is_empty() {
        return Err(CbError::NoInterface);
    }
    for &o in orders {
        check_options(&CbOptions {
            residual_vectors: o,
            ..opts.clone()
        })?;
    }
    let par = opts.eigen.par;
    let t0 = Instant::now();
    let (k, m) = common_pattern(k, m)?;
    let t = SpiderTransform::new(coords, interfaces)?;
    let hat = HatSystem::new(&t, k.as_ref(), m.as_ref())?;
    drop((k, m));
    let (ni, nb) = (t.n_interior(), t.n_boundary());
    let t_transform = t0.elapsed().as_secs_f64();
    say(
        opts,
        &format!(
            "spiders: {} interfaces, {ni} interior DOFs, {nb} boundary DOFs ({t_transform:.2} s)",
            interfaces.len()
        ),
    );

    let t1 = Instant::now();
    // One symbolic analysis of the interior pencil serves the constraint modes' factor at
    // σ = 0 and every shift of the fixed-interface eigen solution.
    let analysis =
        ShiftAnalysis::with_ordering(hat.kii.as_ref(), hat.mii.as_ref(), opts.eigen.ordering)?;
    let factor = interior_factor(&analysis, par)?;
    let (psi, constraint_residual) = constraint_modes_with(&hat, &factor, par)?;
    let mut t_cm = t1.elapsed().as_secs_f64();
    say(
        opts,
        &format!(
            "constraint modes: {nb} in one block solve, residual {constraint_residual:.1e} ({t_cm:.2} s)"
        ),
    );

    let t2 = Instant::now();
    let modes = eigen::solve_with_analysis(
        &analysis,
        hat.kii.as_ref(),
        hat.mii.as_ref(),
        ModeSelection::BelowFrequency {
            max_hz: opts.max_freq_hz,
        },
        &opts.eigen,
    )?;
    let t_eigen = t2.elapsed().as_secs_f64();
    let nq = modes.len();
    say(
        opts,
        &format!(
            "fixed-interface modes: {nq} below {} Hz (inertia count {:?}) ({t_eigen:.2} s)",
            opts.max_freq_hz, modes.sturm_count
        ),
    );
    let t_ref = Instant::now();
    let (lambda, phi) = if opts.refine {
        refine_modes(&hat, &factor, &modes.eigenvalues, &modes.shapes, par)?
    } else {
        (modes.eigenvalues.clone(), modes.shapes)
    };
    // Y = M̂_II Ψ + M̂_IB: the interior inertia load of the constraint modes.
    let mut y = hat.mib.clone();
    sparse_dense_matmul(
        y.as_mut(),
        Accum::Add,
        hat.mii.as_ref(),
        psi.as_ref(),
        1.0,
        par,
    );
    t_cm += t_ref.elapsed().as_secs_f64();
    let mut blocks = Vec::with_capacity(orders.len());
    for &order in orders {
        let t_rv = Instant::now();
        let residual = residual_vectors(&hat, &factor, &y, &phi, order, par)?;
        let t_rv = t_rv.elapsed().as_secs_f64();
        if order > 0 {
            say(
                opts,
                &format!(
                    "residual vectors: order {order}, {} kept, {} dropped, Ritz frequencies {} Hz ({t_rv:.2} s)",
                    residual.ritz_values.len(),
                    residual.dropped,
                    hz_range(&residual.ritz_values)
                ),
            );
        }
        blocks.push((order, residual, if order > 0 { t_rv } else { 0.0 }));
    }
    drop(factor);
    drop(analysis);

    let mut out = Vec::with_capacity(blocks.len());
    for (order, residual, t_rv) in blocks {
        let t3 = Instant::now();
        let (k_r, m_r) = reduced_matrices(&hat, &psi, &y, &phi, &lambda, &residual);
        let shapes = opts
            .keep_shapes
            .then(|| node_shapes(&t, &psi, &phi, &residual.vectors));
        let t_red = t3.elapsed().as_secs_f64();
        out.push(CbParts {
            k_r,
            m_r,
            fixed_eigenvalues: lambda.clone(),
            residual: ResidualInfo {
                order,
                count: residual.ritz_values.len(),
                dropped: residual.dropped,
            },
            sturm_count: modes.sturm_count,
            shapes,
            n_interior: ni,
            constraint_residual,
            eigen_residual: modes.stats.max_relative_residual,
            timing: CbTiming {
                transform: t_transform,
                constraint_modes: t_cm,
                eigen: t_eigen,
                residual_vectors: t_rv,
                reduced: t_red,
            },
        });
    }
    Ok(out)
}

/// `lo–hi` of the frequencies of eigenvalues `l` (Hz), or `none`.
fn hz_range(l: &[f64]) -> String {
    match (l.first(), l.last()) {
        (Some(&a), Some(&b)) => format!(
            "{:.0}-{:.0}",
            eigen::lambda_to_hz(a),
            eigen::lambda_to_hz(b)
        ),
        _ => "none".into(),
    }
}

/// K_r and M_r on [u_B; η; ζ] (see the module docs).
fn reduced_matrices(
    hat: &HatSystem,
    psi: &Mat<f64>,
    y: &Mat<f64>,
    phi: &Mat<f64>,
    lambda: &[f64],
    residual: &ResidualBlock,
) -> (Mat<f64>, Mat<f64>) {
    let (nb, nq, nv) = (psi.ncols(), phi.ncols(), residual.ritz_values.len());
    let nr = nb + nq + nv;
    let mut k_r = Mat::<f64>::zeros(nr, nr);
    let mut m_r = Mat::<f64>::zeros(nr, nr);
    let kbb = &hat.kbb + hat.kib.transpose() * psi;
    let mbb = &hat.mbb + psi.transpose() * y + hat.mib.transpose() * psi;
    let mbq = y.transpose() * phi;
    let mbv = y.transpose() * &residual.vectors;
    for i in 0..nb {
        for j in 0..nb {
            k_r[(i, j)] = 0.5 * (kbb[(i, j)] + kbb[(j, i)]);
            m_r[(i, j)] = 0.5 * (mbb[(i, j)] + mbb[(j, i)]);
        }
        for j in 0..nq {
            m_r[(i, nb + j)] = mbq[(i, j)];
            m_r[(nb + j, i)] = mbq[(i, j)];
        }
        for j in 0..nv {
            m_r[(i, nb + nq + j)] = mbv[(i, j)];
            m_r[(nb + nq + j, i)] = mbv[(i, j)];
        }
    }
    for (j, &l) in lambda.iter().chain(&residual.ritz_values).enumerate() {
        k_r[(nb + j, nb + j)] = l;
        m_r[(nb + j, nb + j)] = 1.0;
    }
    (k_r, m_r)
}

/// The displacement field at every node of each reduced coordinate, N = T [[Ψ, Φ, R], [I, 0, 0]].
fn node_shapes(t: &SpiderTransform, psi: &Mat<f64>, phi: &Mat<f64>, r: &Mat<f64>) -> Mat<f64> {
    let (ni, nb, nq, nv) = (psi.nrows(), psi.ncols(), phi.ncols(), r.ncols());
    let mut hat_cols = Mat::<f64>::zeros(ni + nb, nb + nq + nv);
    for c in 0..nb {
        hat_cols.col_mut(c).subrows_mut(0, ni).copy_from(psi.col(c));
        hat_cols[(ni + c, c)] = 1.0;
    }
    for c in 0..nq {
        hat_cols
            .col_mut(nb + c)
            .subrows_mut(0, ni)
            .copy_from(phi.col(c));
    }
    for c in 0..nv {
        hat_cols
            .col_mut(nb + nq + c)
            .subrows_mut(0, ni)
            .copy_from(r.col(c));
    }
    t.expand(hat_cols.as_ref())
}

/// The residual-vector block: interior fields R (n_I × n_v) with RᵀM̂_IIR = I,
/// ΦᵀM̂_IIR = 0 and RᵀK̂_IIR = diag(ritz_values).
pub struct ResidualBlock {
    /// The vectors R (interior DOFs × count).
    pub vectors: Mat<f64>,
    /// Ritz values μ_k = r_kᵀK̂_IIr_k (rad²/s²), ascending.
    pub ritz_values: Vec<f64>,
    /// Columns the rank test dropped.
    pub dropped: usize,
}

/// The residual vectors of order `order` (module docs, step 4) with the factor of K̂_II:
/// block k's load is Y for k = 1 and M̂_II R_{k−1} after.
fn residual_vectors(
    hat: &HatSystem,
    factor: &ShiftedFactor<'_>,
    y: &Mat<f64>,
    phi: &Mat<f64>,
    order: usize,
    par: Par,
) -> Result<ResidualBlock, CbError> {
    let ni = y.nrows();
    let mut kept = Mat::<f64>::zeros(ni, 0);
    let mut dropped = 0usize;
    let mut load = y.clone();
    let mphi = {
        let mut out = Mat::<f64>::zeros(ni, phi.ncols());
        sparse_dense_matmul(
            out.as_mut(),
            Accum::Replace,
            hat.mii.as_ref(),
            phi.as_ref(),
            1.0,
            par,
        );
        out
    };
    for _ in 0..order {
        let mut block = load;
        factor.solve_in_place(block.as_mut(), par);
        let (new, n_dropped) = orthonormal_new_directions(hat, phi, &mphi, &kept, block, par);
        dropped += n_dropped;
        if new.ncols() == 0 {
            break;
        }
        load = hat_m_times(hat, &new, par);
        let mut both = Mat::<f64>::zeros(ni, kept.ncols() + new.ncols());
        both.subcols_mut(0, kept.ncols()).copy_from(&kept);
        both.subcols_mut(kept.ncols(), new.ncols()).copy_from(&new);
        kept = both;
    }
    let nv = kept.ncols();
    if nv == 0 {
        return Ok(ResidualBlock {
            vectors: kept,
            ritz_values: Vec::new(),
            dropped,
        });
    }
    // Diagonalise K̂_II on the span (RᵀM̂R = I already): R ← R W with RᵀK̂R = W diag μ Wᵀ.
    let mut kr = Mat::<f64>::zeros(ni, nv);
    sparse_dense_matmul(
        kr.as_mut(),
        Accum::Replace,
        hat.kii.as_ref(),
        kept.as_ref(),
        1.0,
        par,
    );
    let a = kept.transpose() * &kr;
    let a = Mat::<f64>::from_fn(nv, nv, |i, j| 0.5 * (a[(i, j)] + a[(j, i)]));
    let evd = a
        .self_adjoint_eigen(faer::Side::Lower)
        .map_err(|e| CbError::Eigen(EigenError::Dense(format!("{e:?}"))))?;
    let ritz_values: Vec<f64> = (0..nv).map(|i| evd.S()[i]).collect();
    if let Some(bad) = ritz_values.iter().find(|v| !(v.is_finite() && **v > 0.0)) {
        return Err(CbError::InteriorNotDefinite(format!(
            "a residual vector has Ritz value {bad:e} (K_II not positive definite on it)"
        )));
    }
    Ok(ResidualBlock {
        vectors: &kept * evd.U(),
        ritz_values,
        dropped,
    })
}

/// M̂_II X.
fn hat_m_times(hat: &HatSystem, x: &Mat<f64>, par: Par) -> Mat<f64> {
    let mut out = Mat::<f64>::zeros(x.nrows(), x.ncols());
    sparse_dense_matmul(
        out.as_mut(),
        Accum::Replace,
        hat.mii.as_ref(),
        x.as_ref(),
        1.0,
        par,
    );
    out
}

/// Removes from the columns of `block` their M̂_II-components along Φ (with M̂_IIΦ = `mphi`)
/// and along `kept` (M̂_II-orthonormal), then keeps the new directions by pivoted
/// Gram–Schmidt with re-orthogonalisation: every column is first scaled to unit M̂_II-norm,
/// the largest remaining part is taken next, and the rest dropped once the largest is below
/// [`RESIDUAL_RANK_TOL`]. Returns the M̂_II-orthonormal new columns and the number dropped.
fn orthonormal_new_directions(
    hat: &HatSystem,
    phi: &Mat<f64>,
    mphi: &Mat<f64>,
    kept: &Mat<f64>,
    mut block: Mat<f64>,
    par: Par,
) -> (Mat<f64>, usize) {
    let (ni, nc) = (block.nrows(), block.ncols());
    // Unit M-norm columns; a zero or non-finite column is dropped at once.
    let mblock = hat_m_times(hat, &block, par);
    let mut alive: Vec<usize> = Vec::with_capacity(nc);
    for j in 0..nc {
        let nrm2 = block.col(j).transpose() * mblock.col(j);
        if nrm2.is_finite() && nrm2 > 0.0 {
            let s = 1.0 / nrm2.sqrt();
            block.col_mut(j).iter_mut().for_each(|v| *v *= s);
            alive.push(j);
        }
    }
    let mkept = hat_m_times(hat, kept, par);
    // Project out Φ and the kept vectors twice (classical Gram–Schmidt, twice is enough:
    // Giraud, Langou & Rozložník, Comput. Math. Appl. 50 (2005) 1069).
    let project = |x: &mut Mat<f64>| {
        for _ in 0..2 {
            if phi.ncols() > 0 {
                let c = mphi.transpose() * &*x;
                *x -= phi * &c;
            }
            if kept.ncols() > 0 {
                let c = mkept.transpose() * &*x;
                *x -= kept * &c;
            }
        }
    };
    let mut cand = Mat::<f64>::from_fn(ni, alive.len(), |i, j| block[(i, alive[j])]);
    project(&mut cand);
    let mut mcand = hat_m_times(hat, &cand, par);
    // Accepted vectors with their M-products.
    let mut accepted: Vec<(faer::Col<f64>, faer::Col<f64>)> = Vec::new();
    let mut remaining: Vec<usize> = (0..cand.ncols()).collect();
    while !remaining.is_empty() {
        let norms: Vec<f64> = remaining
            .iter()
            .map(|&j| (cand.col(j).transpose() * mcand.col(j)).max(0.0).sqrt())
            .collect();
        let (pos, &best) = norms
            .iter()
            .enumerate()
            .fold((0, &-1.0), |a, b| if *b.1 > *a.1 { b } else { a });
        // NaN (a non-finite column) is no direction either.
        if best.is_nan() || best <= RESIDUAL_RANK_TOL {
            break;
        }
        let j = remaining.swap_remove(pos);
        // Re-orthogonalise the pick against Φ, the kept and the accepted vectors, then
        // normalise; update the other candidates (and their M-products) against it.
        let mut v = Mat::<f64>::from_fn(ni, 1, |i, _| cand[(i, j)]);
        project(&mut v);
        let mut v = v.col(0).to_owned();
        for (a, ma) in &accepted {
            let d = ma.transpose() * &v;
            v -= a * d;
        }
        let mut mv = faer::Col::<f64>::zeros(ni);
        sparse_dense_matmul(
            mv.as_mat_mut(),
            Accum::Replace,
            hat.mii.as_ref(),
            v.as_mat(),
            1.0,
            par,
        );
        let s = 1.0 / (v.transpose() * &mv).sqrt();
        v *= faer::Scale(s);
        mv *= faer::Scale(s);
        for &r in &remaining {
            let d = mv.transpose() * cand.col(r);
            for i in 0..ni {
                cand[(i, r)] -= d * v[i];
                mcand[(i, r)] -= d * mv[i];
            }
        }
        accepted.push((v, mv));
    }
    let dropped = nc - accepted.len();
    let out = Mat::<f64>::from_fn(ni, accepted.len(), |i, j| accepted[j].0[i]);
    (out, dropped)
}

/// Ψ = −K̂_II⁻¹ K̂_IB with the factor of K̂_II; returns Ψ and the relative residual.
fn constraint_modes_with(
    hat: &HatSystem,
    factor: &ShiftedFactor<'_>,
    par: Par,
) -> Result<(Mat<f64>, f64), CbError> {
    let mut psi = Mat::<f64>::from_fn(hat.kib.nrows(), hat.kib.ncols(), |i, j| -hat.kib[(i, j)]);
    factor.solve_in_place(psi.as_mut(), par);
    let mut res = hat.kib.clone();
    sparse_dense_matmul(
        res.as_mut(),
        Accum::Add,
        hat.kii.as_ref(),
        psi.as_ref(),
        1.0,
        par,
    );
    let rel = res.norm_l2() / hat.kib.norm_l2().max(f64::MIN_POSITIVE);
    if rel.is_nan() || rel >= 1e-6 {
        return Err(CbError::InteriorNotDefinite(format!(
            "the constraint-mode solve has relative residual {rel:.1e} (singular or nearly singular interior stiffness)"
        )));
    }
    Ok((psi, rel))
}

/// The LDLᵀ of K̂_II at σ = 0, checked positive definite by its inertia.
fn interior_factor(analysis: &ShiftAnalysis, par: Par) -> Result<ShiftedFactor<'_>, CbError> {
    let factor = analysis
        .factor(0.0, par)
        .map_err(|e| CbError::InteriorNotDefinite(e.to_string()))?;
    if factor.negative_pivots > 0 {
        return Err(CbError::InteriorNotDefinite(format!(
            "{} negative pivots in its LDLT",
            factor.negative_pivots
        )));
    }
    Ok(factor)
}

/// Ψ = −K̂_II⁻¹ K̂_IB by one LDLᵀ (inertia-checked) and one block solve with all 6·n_i
/// right-hand sides; returns Ψ and the relative residual ‖K̂_IIΨ + K̂_IB‖_F / ‖K̂_IB‖_F.
pub fn constraint_modes(hat: &HatSystem, par: Par) -> Result<(Mat<f64>, f64), CbError> {
    let analysis = ShiftAnalysis::new(hat.kii.as_ref(), hat.mii.as_ref())?;
    let factor = interior_factor(&analysis, par)?;
    constraint_modes_with(hat, &factor, par)
}

/// One step of subspace iteration with Rayleigh–Ritz on the fixed-interface modes:
/// Z = K̂_II⁻¹ M̂_II Φ (one block solve with the factor already made for Ψ, columns scaled by
/// λ_j so that Z ≈ Φ), then the Ritz pairs of (ZᵀK̂Z, ZᵀM̂Z) = (ZᵀM̂Φ·λ, ZᵀM̂Z). Error
/// components along mode i shrink by λ_j/λ_i, which removes the rounding the shift-invert
/// Lanczos leaves in the vectors (relative residuals ~1e-10 → ~1e-13 on the test meshes).
/// The count is unchanged and the Ritz values can only decrease towards the eigenvalues.
fn refine_modes(
    hat: &HatSystem,
    factor: &ShiftedFactor<'_>,
    lambda: &[f64],
    phi: &Mat<f64>,
    par: Par,
) -> Result<(Vec<f64>, Mat<f64>), CbError> {
    let (ni, nq) = (phi.nrows(), phi.ncols());
    if nq == 0 {
        return Ok((Vec::new(), phi.clone()));
    }
    let mut mphi = Mat::<f64>::zeros(ni, nq);
    sparse_dense_matmul(
        mphi.as_mut(),
        Accum::Replace,
        hat.mii.as_ref(),
        phi.as_ref(),
        1.0,
        par,
    );
    let mut z = mphi.clone();
    factor.solve_in_place(z.as_mut(), par);
    for j in 0..nq {
        let l = lambda[j];
        for i in 0..ni {
            z[(i, j)] *= l;
        }
    }
    // K̂ Z = M̂ Φ diag(λ), so ZᵀK̂Z = Zᵀ M̂Φ diag(λ).
    let mut a = z.transpose() * &mphi;
    for j in 0..nq {
        for i in 0..nq {
            a[(i, j)] *= lambda[j];
        }
    }
    let mut mz = Mat::<f64>::zeros(ni, nq);
    sparse_dense_matmul(
        mz.as_mut(),
        Accum::Replace,
        hat.mii.as_ref(),
        z.as_ref(),
        1.0,
        par,
    );
    let b = z.transpose() * &mz;
    let sym = |x: &Mat<f64>| Mat::<f64>::from_fn(nq, nq, |i, j| 0.5 * (x[(i, j)] + x[(j, i)]));
    let (theta, c) = super::reduced::dense_generalized_eigen(sym(&a).as_ref(), sym(&b).as_ref())
        .map_err(|e| CbError::Eigen(EigenError::Dense(e.to_string())))?;
    Ok((theta, &z * &c))
}

/// Progress sink type re-exported for callers building [`CbOptions`].
pub type ProgressFn = Progress;

/// An `Arc` wrapper to make a progress callback from a closure.
pub fn progress_fn(f: impl Fn(&str) + Send + Sync + 'static) -> Progress {
    Arc::new(f)
}
