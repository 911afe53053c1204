//! Modal participation factors and effective masses for base excitation.
//!
//! When the fixed DOFs of a body move together as a rigid base (the bone a wobbling mass is
//! clamped to, or a shaker table), a unit rigid base motion c — a translation, or a small
//! rotation about an axis through a point — moves the free DOFs quasi-statically along the
//! influence vector r_c (the rigid motion evaluated at the free DOFs, built by
//! [`crate::fe::DofMap::rigid_influence`]; exact for a clamped body, since a rigid motion
//! strains nothing). With M-orthonormal modes φ_i the participation factor is
//! Γ_ic = φ_iᵀ M r_c (√kg; √kg·m for a rotation) and the effective modal mass m_ic = Γ_ic²
//! (kg; for a rotation an effective inertia, kg·m²). Over the complete set of modes
//! Σ_i m_ic = r_cᵀ M r_c, the mass (inertia) that moves with the base (Chopra, *Dynamics of
//! Structures*, §13.2; Clough & Penzien §26): the share of it captured below a cutoff is the
//! standard measure of how much a modal truncation keeps of the body's response to base
//! vibration. For a free-free body the six rigid modes carry all of it.

use faer::sparse::SparseColMatRef;
use faer::sparse::linalg::matmul::sparse_dense_matmul;
use faer::{Accum, Mat, MatRef, Par};

use super::EigenError;

/// Participation of each mode in the rigid base motions given as columns of an influence
/// matrix (units per column: kg-based for translations, kg·m-based for rotations).
#[derive(Clone, Debug)]
pub struct Participation {
    /// Γ = Φᵀ M R: one row per mode, one column per base motion (√kg or √kg·m).
    pub factors: Mat<f64>,
    /// Effective modal masses (kg) or inertias (kg·m²) Γ², same layout.
    pub effective_mass: Mat<f64>,
    /// r_cᵀ M r_c per base motion (kg or kg·m²): what Γ² over all modes sums to.
    pub moving_mass: Vec<f64>,
}

impl Participation {
    /// Σ_i m_ic over the modes given, per base motion (kg or kg·m²).
    pub fn captured_mass(&self) -> Vec<f64> {
        (0..self.effective_mass.ncols())
            .map(|c| {
                (0..self.effective_mass.nrows())
                    .map(|i| self.effective_mass[(i, c)])
                    .sum()
            })
            .collect()
    }
}

/// Participation factors and effective masses of the M-orthonormal `shapes` (n × modes) for
/// the base translations in the columns of `influence` (n × directions).
pub fn participation(
    m: SparseColMatRef<'_, usize, f64>,
    shapes: MatRef<'_, f64>,
    influence: MatRef<'_, f64>,
    par: Par,
) -> Result<Participation, EigenError> {
    let n = m.nrows();
    if m.ncols() != n || shapes.nrows() != n || influence.nrows() != n {
        return Err(EigenError::Shape(format!(
            "participation needs M ({}x{}), mode shapes ({} rows) and influence vectors \
             ({} rows) of one size",
            m.nrows(),
            m.ncols(),
            shapes.nrows(),
            influence.nrows()
        )));
    }
    let mut mr = Mat::<f64>::zeros(n, influence.ncols());
    if influence.ncols() > 0 {
        sparse_dense_matmul(mr.as_mut(), Accum::Replace, m, influence, 1.0, par);
    }
    let factors = shapes.transpose() * &mr;
    let effective_mass = Mat::from_fn(factors.nrows(), factors.ncols(), |i, c| {
        factors[(i, c)] * factors[(i, c)]
    });
    let moving_mass = (0..influence.ncols())
        .map(|c| (0..n).map(|i| influence[(i, c)] * mr[(i, c)]).sum())
        .collect();
    Ok(Participation {
        factors,
        effective_mass,
        moving_mass,
    })
}
