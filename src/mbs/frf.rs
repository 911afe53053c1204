//! Frequency response of the linearised system: a force (or torque) on any marker along any
//! direction in, the displacement (or rotation) of any marker along any direction out, as
//! receptance x/F, mobility v/F, accelerance a/F and their inverses impedance F/v, apparent
//! mass F/a and apparent stiffness F/x (the `biodyn` kinds). One complex solve per frequency,
//! parallel over frequencies (rayon; the small dense kernels run sequentially inside).
//!
//! Each flexible body is condensed per frequency onto its interface coordinates through its
//! exactly diagonal modal block d_j(ω) = λ_j(1 + iη) − ω² + 2iζ_jω_jω (`solve.rs`), costing
//! O(n_w²·n_modes) per body and frequency. Why the orthonormal modal coordinates and not the
//! CB coordinates: the damping of the `.mfb` is defined per orthonormal mode, so in CB
//! coordinates the modal block K_qq − ω²I + iωC_qq is dense; in the orthonormal coordinates
//! it is diagonal with the damping included, and the condensation is exact.
//! [`frf_dense`] solves the plain dense system on all coordinates instead (the reference of
//! the tests).

use std::f64::consts::PI;

use faer::{Mat, c64};
use nalgebra::Vector3;
use rayon::prelude::*;

use super::linearise::LinearModel;
use super::solve::{Coupling, FlexBlock, fold_w_rows, solve_hybrid};
use super::system::{MarkerId, System};
use super::{MbsError, Result};
use crate::biodyn::{FrequencyResponse, ResponseKind};

/// The quantity of a frequency response.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrfQuantity {
    /// x/F, m/N.
    Receptance,
    /// v/F, m/(N·s).
    Mobility,
    /// a/F, 1/kg.
    Accelerance,
    /// F/v, N·s/m.
    Impedance,
    /// F/a, kg.
    ApparentMass,
    /// F/x, N/m.
    ApparentStiffness,
}

impl FrfQuantity {
    /// All quantities.
    pub const ALL: [FrfQuantity; 6] = [
        FrfQuantity::Receptance,
        FrfQuantity::Mobility,
        FrfQuantity::Accelerance,
        FrfQuantity::Impedance,
        FrfQuantity::ApparentMass,
        FrfQuantity::ApparentStiffness,
    ];
    /// Name in model files.
    pub fn name(self) -> &'static str {
        match self {
            FrfQuantity::Receptance => "receptance",
            FrfQuantity::Mobility => "mobility",
            FrfQuantity::Accelerance => "accelerance",
            FrfQuantity::Impedance => "impedance",
            FrfQuantity::ApparentMass => "apparent_mass",
            FrfQuantity::ApparentStiffness => "apparent_stiffness",
        }
    }
    /// SI unit for a translational output and force input.
    pub fn unit(self) -> &'static str {
        match self {
            FrfQuantity::Receptance => "m/N",
            FrfQuantity::Mobility => "m/(N*s)",
            FrfQuantity::Accelerance => "1/kg",
            FrfQuantity::Impedance => "N*s/m",
            FrfQuantity::ApparentMass => "kg",
            FrfQuantity::ApparentStiffness => "N/m",
        }
    }
    /// Parses [`FrfQuantity::name`].
    pub fn from_name(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|q| q.name() == s)
    }
}

/// An input or output point: marker, world direction, translation or rotation.
#[derive(Clone, Debug, PartialEq)]
pub struct Probe {
    /// Marker.
    pub marker: MarkerId,
    /// World direction (normalised by the solver).
    pub direction: Vector3<f64>,
    /// Torque in / rotation out instead of force / displacement.
    pub rotational: bool,
}

/// What to compute.
#[derive(Clone, Debug)]
pub struct FrfOptions {
    /// Force input.
    pub input: Probe,
    /// Response output.
    pub output: Probe,
    /// Frequencies, Hz (> 0).
    pub freqs_hz: Vec<f64>,
}

/// A computed frequency response (stored as receptance; every quantity derives from it).
#[derive(Clone, Debug)]
pub struct FrfResult {
    /// Frequencies, Hz.
    pub freqs_hz: Vec<f64>,
    /// Receptance x/F (m/N; rad/(N·m) etc. for rotational probes).
    pub receptance: Vec<c64>,
}

impl FrfResult {
    /// Values of a quantity: mobility = iωH, accelerance = −ω²H, impedance = 1/mobility,
    /// apparent mass = 1/accelerance, apparent stiffness = 1/H.
    pub fn quantity(&self, q: FrfQuantity) -> Vec<c64> {
        self.freqs_hz
            .iter()
            .zip(&self.receptance)
            .map(|(f, h)| {
                let w = 2.0 * PI * f;
                let jw = c64::new(0.0, w);
                let one = c64::new(1.0, 0.0);
                match q {
                    FrfQuantity::Receptance => *h,
                    FrfQuantity::Mobility => jw * h,
                    FrfQuantity::Accelerance => h * (-w * w),
                    FrfQuantity::Impedance => one / (jw * h),
                    FrfQuantity::ApparentMass => one / (h * (-w * w)),
                    FrfQuantity::ApparentStiffness => one / h,
                }
            })
            .collect()
    }

    /// As a `biodyn` response (impedance, apparent mass or apparent stiffness).
    pub fn response(&self, kind: ResponseKind) -> Result<FrequencyResponse> {
        let q = match kind {
            ResponseKind::Impedance => FrfQuantity::Impedance,
            ResponseKind::ApparentMass => FrfQuantity::ApparentMass,
            ResponseKind::ApparentStiffness => FrfQuantity::ApparentStiffness,
        };
        FrequencyResponse::new(kind, self.freqs_hz.clone(), self.quantity(q))
            .map_err(|e| MbsError::Numerical(e.to_string()))
    }
}

fn check(opts: &FrfOptions) -> Result<()> {
    if opts.freqs_hz.is_empty() {
        return Err(MbsError::InvalidInput(
            "frequency response: no frequencies".into(),
        ));
    }
    if let Some(f) = opts.freqs_hz.iter().find(|f| !(f.is_finite() && **f > 0.0)) {
        return Err(MbsError::InvalidInput(format!(
            "frequency response: frequencies must be positive, got {f} Hz"
        )));
    }
    for (w, p) in [("input", &opts.input), ("output", &opts.output)] {
        if !(p.direction.norm() > 0.0 && p.direction.iter().all(|v| v.is_finite())) {
            return Err(MbsError::InvalidInput(format!(
                "frequency response: {w} direction must be a non-zero vector"
            )));
        }
    }
    Ok(())
}

/// Condensed frequency response (the production path).
pub fn frf(sys: &System, lin: &LinearModel, opts: &FrfOptions) -> Result<FrfResult> {
    check(opts)?;
    let din = opts.input.direction.normalize();
    let dout = opts.output.direction.normalize();
    let mut bx = lin.marker_functional(sys, opts.input.marker, &din, opts.input.rotational);
    let lout = lin.marker_functional(sys, opts.output.marker, &dout, opts.output.rotational);
    let mut bxi = vec![0.0; lin.n_xi];
    for f in &lin.flex {
        fold_w_rows(&mut bx, &mut bxi, &f.phi, f.w_off, f.xi_off);
    }
    let null = &lin.null;
    let ny = null.ncols();
    let by: Vec<f64> = (0..ny)
        .map(|j| (0..sys.n_x).map(|i| null[(i, j)] * bx[i]).sum())
        .collect();
    let cy: Vec<f64> = (0..ny)
        .map(|j| (0..sys.n_x).map(|i| null[(i, j)] * lout[i]).sum())
        .collect();
    let mut couples = Vec::new();
    let mut r0 = 0;
    for f in &lin.flex {
        let nw = f.phi.nrows();
        couples.push(Mat::from_fn(nw, ny, |i, j| lin.en[(r0 + i, j)]));
        r0 += nw;
    }
    let by_c: Vec<c64> = by.iter().map(|v| c64::new(*v, 0.0)).collect();
    let bxi_c: Vec<c64> = bxi.iter().map(|v| c64::new(*v, 0.0)).collect();
    let values: Vec<Result<c64>> = opts
        .freqs_hz
        .par_iter()
        .map(|&fhz| {
            let w = 2.0 * PI * fhz;
            let a = Mat::from_fn(ny, ny, |i, j| {
                c64::new(lin.k_red[(i, j)] - w * w * lin.m_red[(i, j)], w * lin.c_red[(i, j)])
            });
            let blocks: Vec<FlexBlock<'_, c64>> = lin
                .flex
                .iter()
                .zip(&couples)
                .map(|(f, b)| FlexBlock {
                    phi: &f.phi,
                    d: modal_diagonal(&f.lambda, &f.zeta, f.loss, w),
                    couple: Coupling::Dense(b.clone()),
                    xi_off: f.xi_off,
                })
                .collect();
            let (y, _) = solve_hybrid(&a, &blocks, &by_c, &bxi_c, None).ok_or_else(|| {
                MbsError::Numerical(format!(
                    "the dynamic stiffness is singular at {fhz} Hz (an undamped resonance, or an unrestrained motion)"
                ))
            })?;
            Ok(y.iter().zip(&cy).map(|(a, b)| a * *b).sum())
        })
        .collect();
    let receptance = values.into_iter().collect::<Result<Vec<_>>>()?;
    Ok(FrfResult {
        freqs_hz: opts.freqs_hz.clone(),
        receptance,
    })
}

/// d_j(ω) = λ_j(1 + iη) − ω² + 2iζ_j√λ_j ω.
pub(crate) fn modal_diagonal(lambda: &[f64], zeta: &[f64], eta: f64, w: f64) -> Vec<c64> {
    lambda
        .iter()
        .zip(zeta)
        .map(|(l, z)| c64::new(l - w * w, l * eta + 2.0 * z * l.sqrt() * w))
        .collect()
}

/// Reference frequency response: a plain dense complex solve of the full system on all
/// independent coordinates (modal coordinates explicit).
pub fn frf_dense(sys: &System, lin: &LinearModel, opts: &FrfOptions) -> Result<FrfResult> {
    check(opts)?;
    let dm = lin.dense(sys)?;
    let din = opts.input.direction.normalize();
    let dout = opts.output.direction.normalize();
    let bx = lin.marker_functional(sys, opts.input.marker, &din, opts.input.rotational);
    let lout = lin.marker_functional(sys, opts.output.marker, &dout, opts.output.rotational);
    let pn = &dm.p * &dm.null;
    let nz = pn.ncols();
    let b: Vec<f64> = (0..nz)
        .map(|j| (0..sys.n_x).map(|i| pn[(i, j)] * bx[i]).sum())
        .collect();
    let c: Vec<f64> = (0..nz)
        .map(|j| (0..sys.n_x).map(|i| pn[(i, j)] * lout[i]).sum())
        .collect();
    let mut out = Vec::with_capacity(opts.freqs_hz.len());
    for &fhz in &opts.freqs_hz {
        let w = 2.0 * PI * fhz;
        let z = Mat::from_fn(nz, nz, |i, j| {
            c64::new(
                dm.k[(i, j)] - w * w * dm.m[(i, j)],
                dm.k_loss[(i, j)] + w * dm.c[(i, j)],
            )
        });
        let rhs = Mat::from_fn(nz, 1, |i, _| c64::new(b[i], 0.0));
        let x = super::dense::solve(z, rhs).ok_or_else(|| {
            MbsError::Numerical(format!("singular dynamic stiffness at {fhz} Hz"))
        })?;
        out.push((0..nz).map(|i| x[(i, 0)] * c[i]).sum());
    }
    Ok(FrfResult {
        freqs_hz: opts.freqs_hz.clone(),
        receptance: out,
    })
}
