//! Linearisation at a static equilibrium: M, C, K on the body/interface coordinates x, the
//! null-space basis N of the constraint Jacobian (x = N y, y independent), the reduced
//! matrices NᵀMN, NᵀCN, NᵀKN, and the flexible bodies' diagonal modal blocks.
//!
//! K is the full tangent −∂(Q − Gᵀλ)/∂x at the equilibrium, so preloads (gravity on a
//! pendulum, constraint forces, a preloaded contact) give their geometric stiffness; C is
//! −∂Q/∂ẋ (dampers, contact damping at the equilibrium penetration; the gyroscopic term
//! vanishes at rest). A flexible body adds, per elastic mode, unit mass, stiffness λ_j
//! (λ_j(1 + iη) with a loss factor, frequency domain only) and damping 2ζ_jω_j, coupled
//! through w = Φξ. Linearised at rest this is exactly the Craig–Bampton superelement: its
//! coordinates [u_b; η] = X [ξ_rigid; ξ] are a fixed linear transform of the frame motion and
//! ξ (test `mbs_flexible`).

use faer::Mat;
use nalgebra::Vector3;

use super::statics::StaticResult;
use super::system::{EvalMode, MarkerId, State, System};
use super::{MbsError, Result};

/// A flexible body in a linear model.
#[derive(Clone, Debug)]
pub(crate) struct FlexLinear {
    pub w_off: usize,
    pub xi_off: usize,
    pub phi: Mat<f64>,
    pub lambda: Vec<f64>,
    pub zeta: Vec<f64>,
    pub loss: f64,
}

/// The linearised system.
#[derive(Clone, Debug)]
pub struct LinearModel {
    /// Equilibrium state.
    pub state: State,
    /// Stiffness on x (N/m, N·m/rad, …), with geometric terms.
    pub k: Mat<f64>,
    /// Damping on x.
    pub c: Mat<f64>,
    /// Mass on x (interface rows zero).
    pub m: Mat<f64>,
    /// Null-space basis N (n_x × n_y), orthonormal columns.
    pub null: Mat<f64>,
    /// NᵀKN.
    pub k_red: Mat<f64>,
    /// NᵀCN.
    pub c_red: Mat<f64>,
    /// NᵀMN.
    pub m_red: Mat<f64>,
    pub(crate) flex: Vec<FlexLinear>,
    /// Rows of N that are interface coordinates, stacked per flexible body (Eᵀ N).
    pub(crate) en: Mat<f64>,
    pub(crate) n_xi: usize,
}

/// Linearises at a static equilibrium.
pub fn linearise(sys: &System, eq: &StaticResult) -> Result<LinearModel> {
    linearise_at(sys, &eq.state, &eq.lambda)
}

/// Linearises at any state and multipliers (normally an equilibrium).
pub fn linearise_at(sys: &System, st: &State, lambda: &[f64]) -> Result<LinearModel> {
    let ev = sys.evaluate(
        st,
        Some(lambda),
        EvalMode {
            tangent: true,
            statics: true,
            geometric: true,
        },
    );
    let k = ev.k.expect("tangent");
    let mut c = ev.c.expect("tangent");
    // Gyroscopic damping [Ω]×J − [JΩ]× (zero at rest).
    for (b, off) in sys.body_off.iter().enumerate() {
        if let Some(o) = *off {
            let (_, j) = sys.bodies[b].mass_inertia();
            let w = st.w[b];
            let g = w.cross_matrix() * j - (j * w).cross_matrix();
            super::dense::add_block3(&mut c, o + 3, o + 3, &g, 1.0);
        }
    }
    let m = sys.mass_matrix();
    let g = sys.constraint_jacobian(st);
    let null = super::dense::null_space(g.as_ref()).map_err(MbsError::Numerical)?;
    let nt = null.transpose();
    let k_red = nt * &k * &null;
    let c_red = nt * &c * &null;
    let m_red = nt * &m * &null;
    let mut flex = Vec::new();
    let mut rows = Vec::new();
    for f in &sys.flex {
        let d = &f.data;
        flex.push(FlexLinear {
            w_off: f.w_off,
            xi_off: f.xi_off,
            phi: d.phi.clone(),
            lambda: d.lambda.clone(),
            zeta: d.zeta.clone(),
            loss: d.loss_factor.unwrap_or(0.0),
        });
        rows.extend(f.w_off..f.w_off + 6 * d.n_interfaces());
    }
    let en = Mat::from_fn(rows.len(), null.ncols(), |i, j| null[(rows[i], j)]);
    Ok(LinearModel {
        state: st.clone(),
        k,
        c,
        m,
        null,
        k_red,
        c_red,
        m_red,
        flex,
        en,
        n_xi: sys.n_xi,
    })
}

/// A dense model on all independent coordinates (x without interface rows, and ξ), for modal
/// analysis and as the reference of the condensed solves.
#[derive(Clone, Debug)]
pub struct DenseModel {
    /// u → x map P (n_x × n_u): identity on the non-interface rows, Φ on the interface rows.
    pub p: Mat<f64>,
    /// Null-space basis of G P (n_u × n_z).
    pub null: Mat<f64>,
    /// Reduced stiffness (n_z).
    pub k: Mat<f64>,
    /// Reduced structural-damping stiffness η·Λ part (frequency domain: K + i·this).
    pub k_loss: Mat<f64>,
    /// Reduced damping.
    pub c: Mat<f64>,
    /// Reduced mass.
    pub m: Mat<f64>,
}

impl LinearModel {
    /// Number of independent coordinates (excluding the condensed modal coordinates).
    pub fn n_independent(&self) -> usize {
        self.null.ncols()
    }

    /// Total degrees of freedom of the linear model (independent body/interface coordinates
    /// minus interface rows, plus the modal coordinates).
    pub fn n_dofs(&self) -> usize {
        self.null.ncols() - self.en.nrows().min(self.null.ncols()) + self.n_xi
    }

    /// Linear functional on x of a marker's displacement (rotational = small rotation) along
    /// a world direction: out = ℓᵀ x.
    pub fn marker_functional(
        &self,
        sys: &System,
        marker: MarkerId,
        dir: &Vector3<f64>,
        rotational: bool,
    ) -> Vec<f64> {
        let me = sys.marker_eval(&self.state, marker);
        let mut l = vec![0.0; sys.n_x];
        let o = if rotational { 3 } else { 0 };
        for (off, blk) in &me.blocks {
            for c in 0..6 {
                let mut s = 0.0;
                for r in 0..3 {
                    s += dir[r] * blk[(o + r, c)];
                }
                l[off + c] += s;
            }
        }
        l
    }

    /// The dense model on u = [x without interface rows; ξ] with the constraints eliminated by
    /// a null-space basis of G·P (computed at the linearisation state).
    pub fn dense(&self, sys: &System) -> Result<DenseModel> {
        let nx = sys.n_x;
        let is_w = |i: usize| super::statics::is_w_row(sys, i);
        let rigid_rows: Vec<usize> = (0..nx).filter(|&i| !is_w(i)).collect();
        let nu = rigid_rows.len() + self.n_xi;
        let mut p = Mat::<f64>::zeros(nx, nu);
        for (c, &r) in rigid_rows.iter().enumerate() {
            p[(r, c)] = 1.0;
        }
        let base = rigid_rows.len();
        for f in &self.flex {
            for i in 0..f.phi.nrows() {
                for j in 0..f.phi.ncols() {
                    p[(f.w_off + i, base + f.xi_off + j)] = f.phi[(i, j)];
                }
            }
        }
        let g = sys.constraint_jacobian(&self.state);
        let gp = &g * &p;
        let null = super::dense::null_space(gp.as_ref()).map_err(MbsError::Numerical)?;
        let mut ku = p.transpose() * &self.k * &p;
        let mut cu = p.transpose() * &self.c * &p;
        let mut mu = p.transpose() * &self.m * &p;
        let mut kl = Mat::<f64>::zeros(nu, nu);
        for f in &self.flex {
            for j in 0..f.lambda.len() {
                let i = base + f.xi_off + j;
                ku[(i, i)] += f.lambda[j];
                kl[(i, i)] += f.loss * f.lambda[j];
                cu[(i, i)] += 2.0 * f.zeta[j] * f.lambda[j].sqrt();
                mu[(i, i)] += 1.0;
            }
        }
        let nt = null.transpose();
        Ok(DenseModel {
            k: nt * &ku * &null,
            k_loss: nt * &kl * &null,
            c: nt * &cu * &null,
            m: nt * &mu * &null,
            p,
            null,
        })
    }
}
