//! The modal-truncation study: one mesh, several cutoffs, every reduction measured against
//! the unreduced model with the same spiders and damping.
//!
//! Per cutoff f_c: a fresh reduction (timed: spiders, constraint modes, fixed-interface
//! eigen solution, reduced matrices, orthonormal basis; the assembly of K and M is shared and
//! timed once), the receptance matrix of every free interface DOF (all driving-point and
//! transfer FRFs) over the band against the full model's ([`super::frf::frf_errors`]:
//! normwise headline, entrywise strictest), and the relative frequency error of the body's
//! modes below 0.5 f_c (in the same constraint state as the FRFs) against the full model's.
use std::path::Path;
use std::time::Instant;

use faer::{Mat, c64};
use serde::Serialize;

use super::build::{BuildError, ReduceOptions, reduce_matrices};
use super::damping::Damping;
use super::eigen::{self, EigenOptions, ModeSelection, lambda_to_hz};
use super::frf::{self, FrfError, FullModel};
use super::interface::{self, InterfaceSpec, SetSource};
use super::reduced::{Provenance, ReducedBody, dense_generalized_eigen};
use crate::fe::{AssemblyPlan, DofMap, Material};
use crate::mesh::TetMesh;

/// Errors of the study.
#[derive(Debug, thiserror::Error)]
pub enum TruncationError {
    /// Setting up or reducing.
    #[error(transparent)]
    Build(#[from] BuildError),
    /// FRFs.
    #[error(transparent)]
    Frf(#[from] FrfError),
    /// Eigen solution of the full model.
    #[error(transparent)]
    Eigen(#[from] eigen::EigenError),
    /// Bad settings.
    #[error("{0}")]
    Invalid(String),
    /// Writing outputs.
    #[error(transparent)]
    Write(#[from] crate::io::WriteError),
}

/// What to study.
pub struct TruncationSetup<'a> {
    /// The mesh.
    pub mesh: &'a TetMesh,
    /// Its material.
    pub material: Material,
    /// Patches (name → selector).
    pub patches: Vec<(String, String)>,
    /// Interfaces.
    pub interfaces: Vec<InterfaceSpec>,
    /// Cutoffs (Hz), ascending.
    pub cutoffs_hz: Vec<f64>,
    /// Band (Hz).
    pub freqs_hz: Vec<f64>,
    /// Interfaces held in the FRFs and frequency comparison (names).
    pub fixed: Vec<String>,
    /// Damping for both models (loss factor or Rayleigh).
    pub damping: Damping,
    /// Eigen options (progress lines go to its `progress`).
    pub eigen: EigenOptions,
    /// Provenance of the mesh.
    pub provenance: Provenance,
}

/// One row of `truncation.csv` (plus the extra JSON columns).
#[derive(Clone, Debug, Serialize)]
pub struct TruncationRow {
    /// Cutoff (Hz).
    pub cutoff_hz: f64,
    /// Fixed-interface modes kept.
    pub modes_kept: usize,
    /// Reduced DOFs.
    pub reduced_dofs: usize,
    /// Wall time of the reduction (s).
    pub reduction_s: f64,
    /// Largest normwise FRF error over the band.
    pub max_rel_error: f64,
    /// RMS normwise FRF error over the band.
    pub rms_rel_error: f64,
    /// Largest relative frequency error of the modes below 0.5 × cutoff.
    pub max_freq_rel_error: f64,
    /// Entrywise FRF errors (max, rms).
    pub max_entry_error: f64,
    /// RMS entrywise error.
    pub rms_entry_error: f64,
    /// Number of modes compared for `max_freq_rel_error`.
    pub modes_compared: usize,
}

/// The result.
#[derive(Clone, Debug, Serialize)]
pub struct TruncationStudy {
    /// Rows by cutoff.
    pub rows: Vec<TruncationRow>,
    /// DOFs of the full spidered model.
    pub full_dofs: usize,
    /// Assembly of K and M (s), shared by all reductions.
    pub assemble_s: f64,
    /// The full-model FRF (s).
    pub full_frf_s: f64,
    /// The full-model eigen solution (s).
    pub full_eigen_s: f64,
    /// Full-model elastic frequencies below 0.5 × the largest cutoff (Hz).
    pub full_frequencies_hz: Vec<f64>,
    /// Interface DOFs in the FRF matrix (`NAME:DIR`).
    pub dofs: Vec<String>,
    /// Damping description.
    pub damping: String,
    /// Held interfaces.
    pub fixed: Vec<String>,
}

fn say(opts: &EigenOptions, msg: &str) {
    if let Some(p) = &opts.progress {
        p(msg);
    }
}

/// Elastic frequencies (Hz) of `body` with the interfaces `fixed` held.
fn body_frequencies(body: &ReducedBody, fixed: &[usize]) -> Result<Vec<f64>, TruncationError> {
    if fixed.is_empty() {
        return Ok(body.orthonormal_frequencies_hz()[body.n_rigid()..].to_vec());
    }
    let free: Vec<usize> = (0..body.n_coordinates())
        .filter(|&c| c >= body.n_boundary() || !fixed.contains(&(c / 6)))
        .collect();
    let sl = |a: faer::MatRef<'_, f64>| {
        Mat::<f64>::from_fn(free.len(), free.len(), |i, j| a[(free[i], free[j])])
    };
    let (l, _) = dense_generalized_eigen(
        sl(body.stiffness_matrix()).as_ref(),
        sl(body.mass_matrix()).as_ref(),
    )
    .map_err(|e| TruncationError::Invalid(e.to_string()))?;
    Ok(l.iter().map(|&x| lambda_to_hz(x)).collect())
}

/// Runs the study.
pub fn run(setup: &TruncationSetup<'_>) -> Result<TruncationStudy, TruncationError> {
    let cut = &setup.cutoffs_hz;
    if cut.is_empty()
        || cut.iter().any(|c| !(c.is_finite() && *c > 0.0))
        || cut.windows(2).any(|w| w[0] >= w[1])
    {
        return Err(TruncationError::Invalid(format!(
            "cutoffs must be positive and ascending, got {cut:?}"
        )));
    }
    if setup.freqs_hz.is_empty() {
        return Err(TruncationError::Invalid("no frequencies".into()));
    }
    let mesh = setup.mesh;
    let itfs = interface::resolve(
        &SetSource::from_mesh(mesh),
        &setup.patches,
        &setup.interfaces,
    )
    .map_err(BuildError::from)?;
    let fixed = frf::interface_indices(&itfs, &setup.fixed)?;
    let t = Instant::now();
    let (k, m) = AssemblyPlan::new(mesh, &DofMap::all_free(mesh.n_nodes()))
        .and_then(|p| p.assemble(&setup.material))
        .map_err(BuildError::from)?;
    let assemble_s = t.elapsed().as_secs_f64();
    let full = FullModel::new(k.as_ref(), m.as_ref(), mesh.nodes(), &itfs)?;
    let dofs: Vec<usize> = (0..6 * itfs.len())
        .filter(|d| !fixed.contains(&(d / 6)))
        .collect();
    let dof_names: Vec<String> = dofs
        .iter()
        .map(|&d| format!("{}:{}", itfs[d / 6].name, frf::DIRECTIONS[d % 6]))
        .collect();
    say(
        &setup.eigen,
        &format!(
            "full model: {} DOFs; FRF at {} frequencies (one sparse complex LU each)",
            full.n_dofs(),
            setup.freqs_hz.len()
        ),
    );
    let t = Instant::now();
    let hf = full.receptance(&fixed, &dofs, &setup.freqs_hz, &setup.damping)?;
    let full_frf_s = t.elapsed().as_secs_f64();
    say(&setup.eigen, &format!("full-model FRF: {full_frf_s:.1} s"));
    let t = Instant::now();
    let top = 0.5 * cut[cut.len() - 1];
    let (kh, mh, _) = full.held(&fixed)?;
    let fm = eigen::solve(
        kh.as_ref(),
        mh.as_ref(),
        ModeSelection::BelowFrequency { max_hz: top },
        &EigenOptions {
            progress: None,
            ..setup.eigen.clone()
        },
    )?;
    let full_eigen_s = t.elapsed().as_secs_f64();
    let skip = if fixed.is_empty() { 6.min(fm.len()) } else { 0 };
    let ff: Vec<f64> = fm.frequencies_hz()[skip..].to_vec();
    say(
        &setup.eigen,
        &format!(
            "full-model modes below {top} Hz: {} elastic ({full_eigen_s:.1} s)",
            ff.len()
        ),
    );
    let mut rows = Vec::with_capacity(cut.len());
    for &c in cut {
        let opts = ReduceOptions {
            max_freq_hz: c,
            damping: setup.damping.clone(),
            eigen: EigenOptions {
                progress: None,
                ..setup.eigen.clone()
            },
            keep_shapes: false,
            refine: true,
            invariants: true,
            provenance: None,
        };
        let t = Instant::now();
        let body = reduce_matrices(
            k.as_ref(),
            m.as_ref(),
            mesh.nodes().to_vec(),
            itfs.clone(),
            None,
            Some(setup.material),
            setup.provenance.clone(),
            &opts,
        )?;
        let reduction_s = t.elapsed().as_secs_f64();
        let hr: Vec<Mat<c64>> =
            frf::reduced_receptance(&body, &fixed, &dofs, &setup.freqs_hz, &setup.damping)?;
        let e = frf::frf_errors(&hr, &hf);
        let fr = body_frequencies(&body, &fixed)?;
        let n = ff.iter().filter(|&&f| f < 0.5 * c).count().min(fr.len());
        let max_freq_rel_error = (0..n)
            .map(|j| ((fr[j] - ff[j]) / ff[j]).abs())
            .fold(0.0, f64::max);
        say(
            &setup.eigen,
            &format!(
                "cutoff {c} Hz: {} modes, {} DOFs, {reduction_s:.2} s; FRF error max {:.2e} rms {:.2e}; frequency error {:.2e} over {n} modes",
                body.n_modes(),
                body.n_coordinates(),
                e.max_rel_error,
                e.rms_rel_error,
                max_freq_rel_error
            ),
        );
        rows.push(TruncationRow {
            cutoff_hz: c,
            modes_kept: body.n_modes(),
            reduced_dofs: body.n_coordinates(),
            reduction_s,
            max_rel_error: e.max_rel_error,
            rms_rel_error: e.rms_rel_error,
            max_freq_rel_error,
            max_entry_error: e.max_entry_error,
            rms_entry_error: e.rms_entry_error,
            modes_compared: n,
        });
    }
    Ok(TruncationStudy {
        rows,
        full_dofs: full.n_dofs(),
        assemble_s,
        full_frf_s,
        full_eigen_s,
        full_frequencies_hz: ff,
        dofs: dof_names,
        damping: setup.damping.describe(),
        fixed: setup.fixed.clone(),
    })
}

/// Writes `truncation.csv`: `cutoff_hz,modes_kept,reduced_dofs,reduction_s,max_rel_error,
/// rms_rel_error,max_freq_rel_error`, one row per cutoff.
pub fn write_csv(study: &TruncationStudy, path: &Path) -> Result<(), TruncationError> {
    crate::io::write_atomic(path, |w| {
        writeln!(
            w,
            "cutoff_hz,modes_kept,reduced_dofs,reduction_s,max_rel_error,rms_rel_error,max_freq_rel_error"
        )?;
        for r in &study.rows {
            writeln!(
                w,
                "{},{},{},{:.6},{:.6e},{:.6e},{:.6e}",
                r.cutoff_hz,
                r.modes_kept,
                r.reduced_dofs,
                r.reduction_s,
                r.max_rel_error,
                r.rms_rel_error,
                r.max_freq_rel_error
            )?;
        }
        Ok(())
    })?;
    Ok(())
}

/// Writes `truncation.svg`: errors (log) against cutoff (left) and reduction time and
/// reduced DOFs against cutoff (right).
pub fn write_svg(study: &TruncationStudy, path: &Path) -> Result<(), TruncationError> {
    use plotters::prelude::*;
    // Text is laid out with the embedded font (no system fonts needed).
    crate::biodyn::plot::ensure_fonts();
    let e = |x: &dyn std::fmt::Display| TruncationError::Invalid(format!("plot: {x}"));
    let mut out = String::new();
    {
        let root = SVGBackend::with_string(&mut out, (1100, 480)).into_drawing_area();
        root.fill(&WHITE).map_err(|x| e(&x))?;
        let root = root
            .titled(
                &format!(
                    "modal truncation ({}, {} full DOFs)",
                    study.damping, study.full_dofs
                ),
                ("sans-serif", 18),
            )
            .map_err(|x| e(&x))?;
        let (left, right) = root.split_horizontally(560);
        let c0 = study.rows[0].cutoff_hz;
        let c1 = study.rows[study.rows.len() - 1].cutoff_hz.max(c0 * 1.01);
        let pos = |v: f64| v.max(1e-12);
        let lo = study
            .rows
            .iter()
            .flat_map(|r| {
                [
                    r.max_rel_error,
                    r.rms_rel_error,
                    r.max_freq_rel_error,
                    r.max_entry_error,
                ]
            })
            .map(pos)
            .fold(f64::INFINITY, f64::min);
        let hi = study
            .rows
            .iter()
            .flat_map(|r| [r.max_rel_error, r.max_freq_rel_error, r.max_entry_error])
            .map(pos)
            .fold(0.0, f64::max);
        let mut ch = ChartBuilder::on(&left)
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(70)
            .build_cartesian_2d(
                (c0 * 0.9..c1 * 1.1).log_scale(),
                (lo * 0.5..hi * 2.0).log_scale(),
            )
            .map_err(|x| e(&x))?;
        ch.configure_mesh()
            .x_desc("cutoff [Hz]")
            .y_desc("relative error")
            .draw()
            .map_err(|x| e(&x))?;
        type Pick = fn(&TruncationRow) -> f64;
        let series: [(&str, Pick, RGBColor); 4] = [
            ("FRF max (normwise)", |r| r.max_rel_error, BLUE),
            ("FRF rms (normwise)", |r| r.rms_rel_error, CYAN),
            ("FRF max (entrywise)", |r| r.max_entry_error, MAGENTA),
            (
                "frequency max (< 0.5 cutoff)",
                |r| r.max_freq_rel_error,
                RED,
            ),
        ];
        for (name, f, col) in series {
            let pts: Vec<(f64, f64)> = study
                .rows
                .iter()
                .map(|r| (r.cutoff_hz, pos(f(r))))
                .collect();
            ch.draw_series(LineSeries::new(pts.clone(), col.stroke_width(2)))
                .map_err(|x| e(&x))?
                .label(name)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2))
                });
            ch.draw_series(pts.iter().map(|&p| Circle::new(p, 3, col.filled())))
                .map_err(|x| e(&x))?;
        }
        ch.configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|x| e(&x))?;
        let tmax = study
            .rows
            .iter()
            .map(|r| r.reduction_s)
            .fold(0.0, f64::max)
            .max(1e-3);
        let mut ct = ChartBuilder::on(&right)
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(70)
            .build_cartesian_2d((c0 * 0.9..c1 * 1.1).log_scale(), 0.0..tmax * 1.15)
            .map_err(|x| e(&x))?;
        ct.configure_mesh()
            .x_desc("cutoff [Hz]")
            .y_desc("reduction time [s]")
            .draw()
            .map_err(|x| e(&x))?;
        let pts: Vec<(f64, f64)> = study
            .rows
            .iter()
            .map(|r| (r.cutoff_hz, r.reduction_s))
            .collect();
        ct.draw_series(LineSeries::new(pts.clone(), BLACK.stroke_width(2)))
            .map_err(|x| e(&x))?
            .label("reduction time");
        for (r, p) in study.rows.iter().zip(&pts) {
            ct.draw_series(std::iter::once(Circle::new(*p, 3, BLACK.filled())))
                .map_err(|x| e(&x))?;
            ct.draw_series(std::iter::once(Text::new(
                format!("{} modes", r.modes_kept),
                (p.0, p.1 + 0.04 * tmax),
                ("sans-serif", 12),
            )))
            .map_err(|x| e(&x))?;
        }
        root.present().map_err(|x| e(&x))?;
    }
    crate::io::write_string_atomic(path, &out)?;
    Ok(())
}
