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
//!   ([`super::craig_bampton::HatSystem::assembled`]), one sparse LU with partial pivoting per
//!   frequency (faer `sparse::linalg::solvers::Lu`, symbolic analysis once). faer 0.24's
//!   sparse Cholesky/LDLᵀ are for self-adjoint matrices; Z is complex *symmetric*, not
//!   Hermitian, and faer has no non-conjugating complex LDLᵀ, so its LU is the safe choice
//!   (twice the work of an LDLᵀ). Modal-ratio damping has no full-model counterpart: asking
//!   for it is an error; use a loss factor or Rayleigh damping there.
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::solvers::Solve;
use faer::sparse::linalg::lu::{NumericLu, factorize_symbolic_lu};
use faer::sparse::{SparseColMat, SparseColMatRef, SymbolicSparseColMat};
use faer::{Conj, Mat, Par, c64};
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
        damping
            .validate()
            .map_err(|e| FrfError::Damping(e.to_string()))?;
        check_dofs(self.n_interfaces, fixed, dofs)?;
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
        let (k, m, map) = self.held(fixed)?;
        let rows: Vec<usize> = dofs.iter().map(|&d| map[self.n_interior + d]).collect();
        let cpx = |w: f64| -> Result<SparseColMat<usize, c64>, FrfError> {
            let vals: Vec<c64> = k
                .val()
                .iter()
                .zip(m.val())
                .map(|(&kk, &mm)| {
                    c64::new(kk - w * w * mm, eta * kk + w * (alpha * mm + beta * kk))
                })
                .collect();
            let sym = k
                .symbolic()
                .to_owned()
                .map_err(|e| FrfError::Invalid(format!("{e:?}")))?;
            Ok(SparseColMat::new(sym, vals))
        };
        let symbolic = factorize_symbolic_lu(k.symbolic(), Default::default()).map_err(|e| {
            FrfError::Factor {
                freq_hz: f64::NAN,
                reason: format!("symbolic LU: {e:?}"),
            }
        })?;
        let n = k.nrows();
        // One frequency per rayon task, each factorisation sequential (nested parallelism
        // was measured 5x slower on 2 cores).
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
            if out
                .col_iter()
                .flat_map(|c| c.iter().copied().collect::<Vec<_>>())
                .any(|v| !(v.re.is_finite() && v.im.is_finite()))
            {
                return Err(FrfError::Factor {
                    freq_hz: f,
                    reason:
                        "singular dynamic stiffness (undamped resonance or a free body at 0 Hz)"
                            .into(),
                });
            }
            Ok(out)
        };
        freqs_hz.par_iter().map(|&f| solve_one(f)).collect()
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
