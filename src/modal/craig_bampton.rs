//! Craig–Bampton reduction of a free-free FE model with spider interfaces.
//!
//! Method (Craig & Bampton 1968, AIAA J. 6(7):1313; DESIGN §7):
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
//!    [`eigen::solve`] (block shift-invert Lanczos, complete by the Sturm count),
//!    M̂_II-orthonormal.
//! 4. **Reduced matrices** on q = [u_B; η], with Y = M̂_II Ψ + M̂_IB:
//!    K_r = blockdiag(K̂_BB + K̂_IBᵀΨ, diag ω_j²), M_r = [[M̂_BB + ΨᵀY + M̂_IBᵀΨ, YᵀΦ],
//!    [ΦᵀY, I]]. K_bq = 0, K_qq = diag ω², M_qq = I are set exactly (they hold analytically).
//!    The displacement field of every reduced coordinate at every node is N = T [[Ψ, Φ], [I, 0]].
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
) -> Result<(SparseColMat<usize, f64>, SparseColMat<usize, f64>), CbError> {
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
    pub fn assembled(
        &self,
    ) -> Result<(SparseColMat<usize, f64>, SparseColMat<usize, f64>), CbError> {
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
}

impl Default for CbOptions {
    fn default() -> Self {
        CbOptions {
            max_freq_hz: 1500.0,
            eigen: EigenOptions::default(),
            keep_shapes: true,
            refine: true,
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
    /// Reduced matrices and mode shapes at the nodes.
    pub reduced: f64,
}

/// The raw result of the reduction, before the body-level quantities (orthonormal basis,
/// mass properties) are derived in [`super::reduced`].
pub struct CbParts {
    /// Reduced stiffness on [u_B; η].
    pub k_r: Mat<f64>,
    /// Reduced mass on [u_B; η].
    pub m_r: Mat<f64>,
    /// Fixed-interface eigenvalues ω_j² (rad²/s²), ascending.
    pub fixed_eigenvalues: Vec<f64>,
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

/// Reduces the free-free model (K, M over all 3·n_nodes DOFs, node-major) with the given
/// interfaces. `coords` are the node coordinates (m).
pub fn reduce(
    k: SparseColMatRef<'_, usize, f64>,
    m: SparseColMatRef<'_, usize, f64>,
    coords: &[[f64; 3]],
    interfaces: &[InterfaceInfo],
    opts: &CbOptions,
) -> Result<CbParts, CbError> {
    if interfaces.is_empty() {
        return Err(CbError::NoInterface);
    }
    if !(opts.max_freq_hz.is_finite() && opts.max_freq_hz > 0.0) {
        return Err(CbError::InvalidOption {
            name: "max_freq_hz",
            reason: format!(
                "the cutoff must be a positive number of Hz, got {}",
                opts.max_freq_hz
            ),
        });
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
    let analysis = ShiftAnalysis::new(hat.kii.as_ref(), hat.mii.as_ref())?;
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
    let modes = eigen::solve(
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
    t_cm += t_ref.elapsed().as_secs_f64();
    drop(factor);
    drop(analysis);
    let t3 = Instant::now();
    // Y = M̂_II Ψ + M̂_IB.
    let mut y = hat.mib.clone();
    sparse_dense_matmul(
        y.as_mut(),
        Accum::Add,
        hat.mii.as_ref(),
        psi.as_ref(),
        1.0,
        par,
    );
    let nr = nb + nq;
    let mut k_r = Mat::<f64>::zeros(nr, nr);
    let mut m_r = Mat::<f64>::zeros(nr, nr);
    let kbb = &hat.kbb + hat.kib.transpose() * &psi;
    let mbb = &hat.mbb + psi.transpose() * &y + hat.mib.transpose() * &psi;
    let mbq = y.transpose() * &phi;
    for i in 0..nb {
        for j in 0..nb {
            k_r[(i, j)] = 0.5 * (kbb[(i, j)] + kbb[(j, i)]);
            m_r[(i, j)] = 0.5 * (mbb[(i, j)] + mbb[(j, i)]);
        }
        for j in 0..nq {
            m_r[(i, nb + j)] = mbq[(i, j)];
            m_r[(nb + j, i)] = mbq[(i, j)];
        }
    }
    for j in 0..nq {
        k_r[(nb + j, nb + j)] = lambda[j];
        m_r[(nb + j, nb + j)] = 1.0;
    }
    let shapes = opts.keep_shapes.then(|| {
        let mut hat_cols = Mat::<f64>::zeros(ni + nb, nr);
        for c in 0..nb {
            for i in 0..ni {
                hat_cols[(i, c)] = psi[(i, c)];
            }
            hat_cols[(ni + c, c)] = 1.0;
        }
        for c in 0..nq {
            for i in 0..ni {
                hat_cols[(i, nb + c)] = phi[(i, c)];
            }
        }
        t.expand(hat_cols.as_ref())
    });
    let t_red = t3.elapsed().as_secs_f64();
    Ok(CbParts {
        k_r,
        m_r,
        fixed_eigenvalues: lambda,
        sturm_count: modes.sturm_count,
        shapes,
        n_interior: ni,
        constraint_residual,
        eigen_residual: modes.stats.max_relative_residual,
        timing: CbTiming {
            transform: t_transform,
            constraint_modes: t_cm,
            eigen: t_eigen,
            reduced: t_red,
        },
    })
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
    if !(rel < 1e-6) {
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
