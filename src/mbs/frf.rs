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

impl FrfOptions {
    /// A driving-point response: force and response at the same probe, at `freqs_hz` (Hz).
    pub fn driving_point(probe: Probe, freqs_hz: Vec<f64>) -> Self {
        FrfOptions {
            input: probe.clone(),
            output: probe,
            freqs_hz,
        }
    }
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

/// Per-body data of the condensed solve, prepared once per sweep.
struct BodyCond<'a> {
    phi: &'a Mat<f64>,
    lambda: &'a [f64],
    zeta: &'a [f64],
    loss: f64,
    xi_off: usize,
    /// Products Φ_ik Φ_jk for the pairs i ≥ j (n_pairs × n_modes).
    pairs: Mat<f64>,
    pair_idx: Vec<(usize, usize)>,
    /// y index of each interface coordinate when it is a plain coordinate of y.
    rows: Option<Vec<usize>>,
    /// Interface rows of N (n_w × n_y).
    b: Mat<f64>,
}

impl BodyCond<'_> {
    /// Interface receptances for a chunk of frequencies (rad/s) as pair values (n_pairs × 2·n_ω:
    /// real parts, then imaginary parts), by one matrix product of the pair products with the
    /// modal factors 1/d_j(ω) — the O(n_w²·n_modes) work of every frequency in one GEMM.
    fn receptances(&self, omegas: &[f64]) -> Mat<f64> {
        let ne = self.lambda.len();
        let nf = omegas.len();
        let mut g = Mat::<f64>::zeros(ne, 2 * nf);
        for (c, &w) in omegas.iter().enumerate() {
            let d = modal_diagonal(self.lambda, self.zeta, self.loss, w);
            for k in 0..ne {
                let v = c64::new(1.0, 0.0) / d[k];
                g[(k, c)] = v.re;
                g[(k, nf + c)] = v.im;
            }
        }
        let mut out = Mat::<f64>::zeros(self.pairs.nrows(), 2 * nf);
        faer::linalg::matmul::matmul(
            out.as_mut(),
            faer::Accum::Replace,
            self.pairs.as_ref(),
            g.as_ref(),
            1.0,
            faer::Par::Seq,
        );
        out
    }

    /// H (n_w × n_w) of frequency `c` of a chunk of `nf` from [`Self::receptances`].
    fn receptance_at(&self, hp: &Mat<f64>, c: usize, nf: usize) -> Mat<c64> {
        let nw = self.phi.nrows();
        let mut h = Mat::<c64>::zeros(nw, nw);
        for (p, &(i, j)) in self.pair_idx.iter().enumerate() {
            let v = c64::new(hp[(p, c)], hp[(p, nf + c)]);
            h[(i, j)] = v;
            h[(j, i)] = v;
        }
        h
    }
}

/// Condensed frequency response (the production path). Per frequency and flexible body: the
/// interface receptance H = Φ diag(1/d_j) Φᵀ (O(n_w²·n_modes), from precomputed pair products),
/// its inverse, the interface dynamic stiffness D_bb = H⁻¹ (n_w³), added to the dynamic
/// stiffness on the independent coordinates y, then one LU of the small system. Where H is
/// numerically singular (at a fixed-interface resonance of an undamped body) that frequency is
/// solved in the hybrid form of `solve.rs` instead, which needs no inverse of H.
pub fn frf(sys: &System, lin: &LinearModel, opts: &FrfOptions) -> Result<FrfResult> {
    let (by, cy, bxi) = projected_probes(sys, lin, opts)?;
    let h = condensed(lin, &[(by, bxi)], &[cy], &opts.freqs_hz)?;
    Ok(FrfResult {
        freqs_hz: opts.freqs_hz.clone(),
        receptance: h.iter().map(|m| m[(0, 0)]).collect(),
    })
}

/// The receptance matrix between `probes` (each both an input and an output): per
/// frequency H (n × n, m/N or rad/N·m), H[(i, j)] the response along probe i to a unit load
/// along probe j — [`frf`] for every pair, with one dynamic stiffness and one LU per
/// frequency for all of them.
pub fn frf_matrix(
    sys: &System,
    lin: &LinearModel,
    probes: &[Probe],
    freqs_hz: &[f64],
) -> Result<Vec<Mat<c64>>> {
    let mut inputs = Vec::with_capacity(probes.len());
    let mut outputs = Vec::with_capacity(probes.len());
    for p in probes {
        let (by, cy, bxi) = projected_probes(
            sys,
            lin,
            &FrfOptions {
                input: p.clone(),
                output: p.clone(),
                freqs_hz: freqs_hz.to_vec(),
            },
        )?;
        inputs.push((by, bxi));
        outputs.push(cy);
    }
    condensed(lin, &inputs, &outputs, freqs_hz)
}

/// The condensed solve of [`frf`] for several inputs ((b_y, b_ξ) each) and outputs (c_y
/// each): per frequency the n_out × n_in receptances.
fn condensed(
    lin: &LinearModel,
    inputs: &[(Vec<f64>, Vec<f64>)],
    outputs: &[Vec<f64>],
    freqs_hz: &[f64],
) -> Result<Vec<Mat<c64>>> {
    let ny = lin.null.ncols();
    let mut bodies = Vec::new();
    let mut r0 = 0;
    for f in &lin.flex {
        let (nw, ne) = (f.phi.nrows(), f.phi.ncols());
        let b = Mat::from_fn(nw, ny, |i, j| lin.en[(r0 + i, j)]);
        r0 += nw;
        // Plain rows: each interface row of N is a unit vector.
        let rows: Option<Vec<usize>> = (0..nw)
            .map(|i| {
                let nz: Vec<usize> = (0..ny).filter(|&j| b[(i, j)] != 0.0).collect();
                (nz.len() == 1 && b[(i, nz[0])] == 1.0).then(|| nz[0])
            })
            .collect();
        let pair_idx: Vec<(usize, usize)> =
            (0..nw).flat_map(|i| (0..=i).map(move |j| (i, j))).collect();
        let pairs = Mat::from_fn(pair_idx.len(), ne, |p, k| {
            let (i, j) = pair_idx[p];
            f.phi[(i, k)] * f.phi[(j, k)]
        });
        bodies.push(BodyCond {
            phi: &f.phi,
            lambda: &f.lambda,
            zeta: &f.zeta,
            loss: f.loss,
            xi_off: f.xi_off,
            pairs,
            pair_idx,
            rows,
            b,
        });
    }
    // Chunks of frequencies in parallel; inside a chunk one GEMM per body gives all
    // receptances, then each frequency is one small LU (faer sequential inside rayon).
    let chunks: Vec<&[f64]> = freqs_hz.chunks(24).collect();
    let per_chunk: Vec<Result<Vec<Mat<c64>>>> = chunks
        .par_iter()
        .map(|chunk| {
            let omegas: Vec<f64> = chunk.iter().map(|f| 2.0 * PI * f).collect();
            let hps: Vec<Mat<f64>> = bodies.iter().map(|bc| bc.receptances(&omegas)).collect();
            chunk
                .iter()
                .enumerate()
                .map(|(ci, &fhz)| {
                    one_frequency(lin, &bodies, &hps, ci, chunk.len(), fhz, inputs, outputs)
                })
                .collect::<Result<Vec<Mat<c64>>>>()
        })
        .collect();
    let mut h = Vec::with_capacity(freqs_hz.len());
    for r in per_chunk {
        h.extend(r?);
    }
    Ok(h)
}

/// One frequency of [`condensed`]: the small system with each body's D_bb = H⁻¹ (one LU for
/// every input), or the hybrid form where H is singular. Returns the n_out × n_in receptances.
#[allow(clippy::too_many_arguments)]
fn one_frequency(
    lin: &LinearModel,
    bodies: &[BodyCond<'_>],
    hps: &[Mat<f64>],
    ci: usize,
    nf: usize,
    fhz: f64,
    inputs: &[(Vec<f64>, Vec<f64>)],
    outputs: &[Vec<f64>],
) -> Result<Mat<c64>> {
    let ny = lin.null.ncols();
    let n_in = inputs.len();
    let w = 2.0 * PI * fhz;
    let singular = || {
        MbsError::Numerical(format!(
            "the dynamic stiffness is singular at {fhz} Hz (an undamped resonance, or an unrestrained motion)"
        ))
    };
    let mut s = Mat::from_fn(ny, ny, |i, j| {
        c64::new(
            lin.k_red[(i, j)] - w * w * lin.m_red[(i, j)],
            w * lin.c_red[(i, j)],
        )
    });
    let mut rhs = Mat::from_fn(ny, n_in, |i, c| c64::new(inputs[c].0[i], 0.0));
    let mut hybrid = false;
    for (bc, hp) in bodies.iter().zip(hps) {
        let d = modal_diagonal(bc.lambda, bc.zeta, bc.loss, w);
        let h = bc.receptance_at(hp, ci, nf);
        let nw = h.nrows();
        let Some(lu) = super::dense::lu(h) else {
            hybrid = true;
            break;
        };
        let mut dbb = Mat::<c64>::identity(nw, nw);
        lu.solve_in_place(dbb.as_mut());
        // Load on the body's modal coordinates: F = D_bb Φ D⁻¹ b_ξ enters y as Bᵀ F.
        let extra: Vec<Option<Vec<c64>>> = inputs
            .iter()
            .map(|(_, bxi)| {
                bxi.iter().any(|v| *v != 0.0).then(|| {
                    let g: Vec<c64> = (0..nw)
                        .map(|i| {
                            (0..bc.phi.ncols())
                                .map(|k| c64::new(bc.phi[(i, k)] * bxi[bc.xi_off + k], 0.0) / d[k])
                                .sum()
                        })
                        .collect();
                    (0..nw)
                        .map(|i| (0..nw).map(|j| dbb[(i, j)] * g[j]).sum())
                        .collect()
                })
            })
            .collect();
        match &bc.rows {
            Some(rows) => {
                for i in 0..nw {
                    for j in 0..nw {
                        s[(rows[i], rows[j])] += dbb[(i, j)];
                    }
                    for (c, e) in extra.iter().enumerate() {
                        if let Some(e) = e {
                            rhs[(rows[i], c)] += e[i];
                        }
                    }
                }
            }
            None => {
                let bcx = Mat::from_fn(nw, ny, |i, j| c64::new(bc.b[(i, j)], 0.0));
                let t = &dbb * &bcx;
                s += bcx.transpose() * &t;
                for (c, e) in extra.iter().enumerate() {
                    if let Some(e) = e {
                        for j in 0..ny {
                            rhs[(j, c)] += (0..nw).map(|i| e[i] * bc.b[(i, j)]).sum::<c64>();
                        }
                    }
                }
            }
        }
    }
    let y: Mat<c64> = if hybrid {
        let couples: Vec<&Mat<f64>> = bodies.iter().map(|bc| &bc.b).collect();
        let mut y = Mat::<c64>::zeros(ny, n_in);
        for (c, (by, bxi)) in inputs.iter().enumerate() {
            let yc = hybrid_at(lin, &couples, w, by, bxi).ok_or_else(singular)?;
            for (i, v) in yc.into_iter().enumerate() {
                y[(i, c)] = v;
            }
        }
        y
    } else {
        let lu = super::dense::lu(s).ok_or_else(singular)?;
        lu.solve_in_place(rhs.as_mut());
        rhs
    };
    Ok(Mat::from_fn(outputs.len(), n_in, |o, c| {
        (0..ny).map(|i| y[(i, c)] * outputs[o][i]).sum()
    }))
}

/// The hybrid condensed solve for every frequency (no inverse of the interface receptance);
/// slower than [`frf`], kept as a second reference in the tests.
pub fn frf_hybrid(sys: &System, lin: &LinearModel, opts: &FrfOptions) -> Result<FrfResult> {
    let (by, cy, bxi) = projected_probes(sys, lin, opts)?;
    let ny = lin.null.ncols();
    let mut couples = Vec::new();
    let mut r0 = 0;
    for f in &lin.flex {
        let nw = f.phi.nrows();
        couples.push(Mat::from_fn(nw, ny, |i, j| lin.en[(r0 + i, j)]));
        r0 += nw;
    }
    let refs: Vec<&Mat<f64>> = couples.iter().collect();
    let mut out = Vec::with_capacity(opts.freqs_hz.len());
    for &fhz in &opts.freqs_hz {
        let y = hybrid_at(lin, &refs, 2.0 * PI * fhz, &by, &bxi).ok_or_else(|| {
            MbsError::Numerical(format!("singular dynamic stiffness at {fhz} Hz"))
        })?;
        out.push(y.iter().zip(&cy).map(|(a, b)| a * *b).sum());
    }
    Ok(FrfResult {
        freqs_hz: opts.freqs_hz.clone(),
        receptance: out,
    })
}

/// Input functional b_y = Nᵀb_x (interface rows folded into b_ξ), output functional c_y = Nᵀℓ,
/// and b_ξ.
fn projected_probes(
    sys: &System,
    lin: &LinearModel,
    opts: &FrfOptions,
) -> Result<(Vec<f64>, Vec<f64>, Vec<f64>)> {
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
    let proj = |v: &[f64]| -> Vec<f64> {
        (0..ny)
            .map(|j| (0..sys.n_x).map(|i| null[(i, j)] * v[i]).sum())
            .collect()
    };
    Ok((proj(&bx), proj(&lout), bxi))
}

/// One frequency in the hybrid form (`solve.rs`): y, or `None` if singular.
fn hybrid_at(
    lin: &LinearModel,
    couples: &[&Mat<f64>],
    w: f64,
    by: &[f64],
    bxi: &[f64],
) -> Option<Vec<c64>> {
    let ny = lin.null.ncols();
    let a = Mat::from_fn(ny, ny, |i, j| {
        c64::new(
            lin.k_red[(i, j)] - w * w * lin.m_red[(i, j)],
            w * lin.c_red[(i, j)],
        )
    });
    let blocks: Vec<FlexBlock<'_, c64>> = lin
        .flex
        .iter()
        .zip(couples)
        .map(|(f, b)| FlexBlock {
            phi: &f.phi,
            d: modal_diagonal(&f.lambda, &f.zeta, f.loss, w),
            couple: Coupling::Dense((*b).clone()),
            xi_off: f.xi_off,
            frame: None,
        })
        .collect();
    let by_c: Vec<c64> = by.iter().map(|v| c64::new(*v, 0.0)).collect();
    let bxi_c: Vec<c64> = bxi.iter().map(|v| c64::new(*v, 0.0)).collect();
    solve_hybrid(&a, &blocks, &by_c, &bxi_c, None).map(|r| r.0)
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
