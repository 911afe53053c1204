//! Modal participation factors and effective masses for base excitation.
//!
//! When the fixed DOFs of a body move together as a rigid base (the bone a wobbling mass is
//! clamped to, or a shaker table), a base translation in direction c moves the free DOFs
//! quasi-statically along the influence vector r_c (1 on the free DOFs of component c, 0
//! elsewhere — exact for a clamped body, since a rigid translation strains nothing). With
//! M-orthonormal modes φ_i the participation factor is Γ_ic = φ_iᵀ M r_c (√kg) and the
//! effective modal mass m_ic = Γ_ic² (kg). Over the complete set of modes
//! Σ_i m_ic = r_cᵀ M r_c, the mass that moves with the base (Chopra, *Dynamics of
//! Structures*, §13.2; Clough & Penzien §26): the share of it captured below a cutoff is the
//! standard measure of how much a modal truncation keeps of the body's response to base
//! vibration. For a free-free body the six rigid modes carry all of it.

use faer::sparse::SparseColMatRef;
use faer::sparse::linalg::matmul::sparse_dense_matmul;
use faer::{Accum, Mat, MatRef, Par};

use super::EigenError;

/// Participation of each mode in base translations along the columns of an influence matrix.
#[derive(Clone, Debug)]
pub struct Participation {
    /// Γ = Φᵀ M R: one row per mode, one column per direction (√kg).
    pub factors: Mat<f64>,
    /// Effective modal masses Γ², same layout (kg).
    pub effective_mass: Mat<f64>,
    /// r_cᵀ M r_c per direction (kg): what the effective masses of all modes sum to.
    pub moving_mass: Vec<f64>,
}

impl Participation {
    /// Σ_i m_ic over the modes given, per direction (kg).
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
