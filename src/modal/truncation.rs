//! The modal-truncation study: one mesh, several cutoffs and residual-vector orders, every
//! reduction measured against the unreduced model with the same spiders and damping.
//!
//! Per cutoff f_c: a fresh reduction (timed: spiders, constraint modes, fixed-interface
//! eigen solution, residual vectors, reduced matrices, orthonormal basis; the assembly of K
//! and M is shared and timed once). The orders asked for share the cutoff's constraint modes
//! and eigen solution, and each row's `reduction_s` is what that body alone costs: the shared
//! stages plus its own residual vectors, reduced matrices and orthonormal basis. For each
//! (cutoff, order): the receptance matrix of every free interface DOF (all driving-point and
//! transfer FRFs) over the band against the full model's ([`super::frf::frf_errors`]:
//! normwise headline, entrywise strictest), and the relative frequency error of the body's
//! modes below 0.5 f_c (in the same constraint state as the FRFs) against the full model's.
//!
//! **Recommended basis.** With a target error E, [`recommend`] picks among the rows run the
//! cheapest one whose `max_rel_error` ≤ E: the fewest reduced DOFs (what every later solve
//! pays for), ties broken by the lower cutoff, then the lower order. None meeting E is
//! reported as such — never a silent pick.
use std::path::Path;
use std::time::Instant;

use faer::{Mat, c64};
use serde::Serialize;

use super::build::{BuildError, ReduceOptions, reduce_matrices_orders};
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
    /// Residual-vector orders to run at every cutoff (each 0, 1 or 2, distinct).
    pub residual_orders: Vec<usize>,
    /// Target error for the recommended (cutoff, order), if any (on `max_rel_error`).
    pub target_error: Option<f64>,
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
    /// Residual-vector order (0 = plain Craig–Bampton).
    pub residual_vectors: usize,
    /// Residual vectors kept.
    pub residual_count: usize,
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
    /// Largest relative frequency error of the modes below 0.5 × cutoff; `None` when the
    /// full model has no elastic mode there.
    pub max_freq_rel_error: Option<f64>,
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
    /// The target error asked for.
    pub target_error: Option<f64>,
    /// The recommended row (see the module docs), if a target was given and a row meets it.
    pub recommended: Option<TruncationRow>,
}

/// The cheapest row with `max_rel_error` ≤ `target` (fewest reduced DOFs, then the lower
/// cutoff, then the lower order), or `None` when no row meets it.
pub fn recommend(rows: &[TruncationRow], target: f64) -> Option<&TruncationRow> {
    rows.iter()
        .filter(|r| r.max_rel_error <= target)
        .min_by(|a, b| {
            a.reduced_dofs
                .cmp(&b.reduced_dofs)
                .then(a.cutoff_hz.total_cmp(&b.cutoff_hz))
                .then(a.residual_vectors.cmp(&b.residual_vectors))
        })
}

/// Checks cutoffs, orders and the target before any work.
pub fn check_settings(
    cutoffs_hz: &[f64],
    orders: &[usize],
    target_error: Option<f64>,
) -> Result<(), TruncationError> {
    if cutoffs_hz.is_empty()
        || cutoffs_hz.iter().any(|c| !(c.is_finite() && *c > 0.0))
        || cutoffs_hz.windows(2).any(|w| w[0] >= w[1])
    {
        return Err(TruncationError::Invalid(format!(
            "--cutoffs must be positive, distinct and ascending (Hz), got {}",
            fmt_list(cutoffs_hz)
        )));
    }
    if orders.is_empty() {
        return Err(TruncationError::Invalid(
            "--residual-vectors: give at least one order (0, 1 or 2)".into(),
        ));
    }
    if let Some(&bad) = orders
        .iter()
        .find(|&&o| o > super::craig_bampton::MAX_RESIDUAL_ORDER)
    {
        return Err(TruncationError::Invalid(format!(
            "--residual-vectors: order {bad} is not one of 0 (plain Craig-Bampton), 1, 2"
        )));
    }
    let mut sorted = orders.to_vec();
    sorted.sort_unstable();
    if sorted.windows(2).any(|w| w[0] == w[1]) {
        return Err(TruncationError::Invalid(format!(
            "--residual-vectors: order {} given twice",
            sorted.windows(2).find(|w| w[0] == w[1]).map_or(0, |w| w[0])
        )));
    }
    if let Some(e) = target_error
        && !(e.is_finite() && e > 0.0)
    {
        return Err(TruncationError::Invalid(format!(
            "--target-error must be a positive relative error (e.g. 0.01 for 1 %), got {e}"
        )));
    }
    Ok(())
}

/// Numbers as the user would write them (`{}` of f64 prints 1e-300 as 0.000…1).
pub fn fmt_list(v: &[f64]) -> String {
    v.iter().map(|x| fmt_num(*x)).collect::<Vec<_>>().join(",")
}

/// One number, shortest form for ordinary magnitudes, scientific for extreme ones.
pub fn fmt_num(x: f64) -> String {
    if x != 0.0 && x.is_finite() && !(1e-3..1e7).contains(&x.abs()) {
        format!("{x:e}")
    } else {
        format!("{x}")
    }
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
    check_settings(cut, &setup.residual_orders, setup.target_error)?;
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
            "full model: {} DOFs; FRF at {} frequencies (one sparse symmetric factorisation each)",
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
    let mut rows = Vec::with_capacity(cut.len() * setup.residual_orders.len());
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
            // The FRFs need neither the shapes nor the invariants.
            invariants: false,
            residual_vectors: 0,
            provenance: None,
        };
        let t = Instant::now();
        let bodies = reduce_matrices_orders(
            k.as_ref(),
            m.as_ref(),
            mesh.nodes().to_vec(),
            itfs.clone(),
            None,
            Some(setup.material),
            setup.provenance.clone(),
            &opts,
            &setup.residual_orders,
        )?;
        let all_s = t.elapsed().as_secs_f64();
        // What each body alone costs: the shared stages, its own residual vectors and
        // reduced matrices, and its share of the body-level step (orthonormal basis).
        let shared = bodies.first().map_or(0.0, |b| {
            let t = b.timing();
            t.transform + t.constraint_modes + t.eigen
        });
        let own: Vec<f64> = bodies
            .iter()
            .map(|b| b.timing().residual_vectors + b.timing().reduced)
            .collect();
        let body_level = (all_s - shared - own.iter().sum::<f64>()).max(0.0) / bodies.len() as f64;
        for (body, own_s) in bodies.iter().zip(own) {
            let reduction_s = shared + own_s + body_level;
            let hr: Vec<Mat<c64>> =
                frf::reduced_receptance(body, &fixed, &dofs, &setup.freqs_hz, &setup.damping)?;
            let e = frf::frf_errors(&hr, &hf);
            let fr = body_frequencies(body, &fixed)?;
            let n = ff.iter().filter(|&&f| f < 0.5 * c).count().min(fr.len());
            let max_freq_rel_error = (n > 0).then(|| {
                (0..n)
                    .map(|j| ((fr[j] - ff[j]) / ff[j]).abs())
                    .fold(0.0, f64::max)
            });
            let rv = body.residual_vectors();
            say(
                &setup.eigen,
                &format!(
                    "cutoff {} Hz, {}: {} modes + {} residual vectors, {} DOFs, {reduction_s:.2} s; FRF error max {:.2e} rms {:.2e}; frequency error {} over {n} modes",
                    fmt_num(c),
                    body.basis_name(),
                    body.n_modes(),
                    rv.count,
                    body.n_coordinates(),
                    e.max_rel_error,
                    e.rms_rel_error,
                    max_freq_rel_error.map_or("-".into(), |x| format!("{x:.2e}"))
                ),
            );
            rows.push(TruncationRow {
                cutoff_hz: c,
                residual_vectors: rv.order,
                residual_count: rv.count,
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
    }
    let recommended = setup
        .target_error
        .and_then(|t| recommend(&rows, t).cloned());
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
        target_error: setup.target_error,
        recommended,
    })
}

/// Writes `truncation.csv`: `cutoff_hz,residual_vectors,modes_kept,reduced_dofs,reduction_s,
/// max_rel_error,rms_rel_error,max_freq_rel_error`, one row per (cutoff, order);
/// `max_freq_rel_error` is empty where no full-model mode lies below half the cutoff.
pub fn write_csv(study: &TruncationStudy, path: &Path) -> Result<(), TruncationError> {
    crate::io::write_atomic(path, |w| {
        writeln!(
            w,
            "cutoff_hz,residual_vectors,modes_kept,reduced_dofs,reduction_s,max_rel_error,rms_rel_error,max_freq_rel_error"
        )?;
        for r in &study.rows {
            writeln!(
                w,
                "{},{},{},{},{:.6},{:.6e},{:.6e},{}",
                r.cutoff_hz,
                r.residual_vectors,
                r.modes_kept,
                r.reduced_dofs,
                r.reduction_s,
                r.max_rel_error,
                r.rms_rel_error,
                r.max_freq_rel_error
                    .map_or(String::new(), |x| format!("{x:.6e}"))
            )?;
        }
        Ok(())
    })?;
    Ok(())
}

/// The basis name of an order.
fn basis_of(order: usize) -> String {
    super::craig_bampton::ResidualInfo {
        order,
        ..Default::default()
    }
    .basis()
}

/// One point of a truncation plot.
#[derive(Clone, Debug)]
pub struct StudyPoint {
    /// Cutoff (Hz).
    pub cutoff_hz: f64,
    /// Residual-vector order.
    pub order: usize,
    /// Reduced DOFs.
    pub reduced_dofs: usize,
    /// The headline error (plotted solid).
    pub error: f64,
    /// A stricter error, if any (plotted dashed).
    pub strict_error: Option<f64>,
    /// Reduction time (s).
    pub reduction_s: f64,
    /// Modes kept.
    pub modes: usize,
}

/// What a truncation plot shows: the error against the cutoff and against the reduced DOFs,
/// one line per residual-vector order (log scales), the reduction time against the cutoff, a
/// target error and the recommended point.
#[derive(Clone, Debug)]
pub struct StudyPlot {
    /// Title.
    pub title: String,
    /// Label of the error axis.
    pub error_label: String,
    /// Legend names of the headline and the strict error.
    pub error_names: [String; 2],
    /// The points.
    pub points: Vec<StudyPoint>,
    /// Target error, if any.
    pub target: Option<f64>,
    /// Index of the recommended point, if any.
    pub recommended: Option<usize>,
}

impl StudyPlot {
    /// The plot of a [`TruncationStudy`] (normwise and entrywise FRF errors).
    pub fn of_study(study: &TruncationStudy) -> Self {
        let points: Vec<StudyPoint> = study
            .rows
            .iter()
            .map(|r| StudyPoint {
                cutoff_hz: r.cutoff_hz,
                order: r.residual_vectors,
                reduced_dofs: r.reduced_dofs,
                error: r.max_rel_error,
                strict_error: Some(r.max_entry_error),
                reduction_s: r.reduction_s,
                modes: r.modes_kept,
            })
            .collect();
        let recommended = study.recommended.as_ref().and_then(|rec| {
            study.rows.iter().position(|r| {
                r.cutoff_hz == rec.cutoff_hz && r.residual_vectors == rec.residual_vectors
            })
        });
        StudyPlot {
            title: format!(
                "modal truncation ({}, {} full DOFs)",
                study.damping, study.full_dofs
            ),
            error_label: "FRF relative error".into(),
            error_names: ["normwise max".into(), "entrywise max".into()],
            points,
            target: study.target_error,
            recommended,
        }
    }

    /// Writes the plot as SVG to `svg` and, if given, as PNG to `png` (each atomically).
    pub fn write(&self, svg: &Path, png: Option<&Path>) -> Result<(), TruncationError> {
        crate::biodyn::plot::ensure_fonts();
        let (w, h) = (1500u32, 500u32);
        let err =
            |p: &Path, x: String| TruncationError::Invalid(format!("plot {}: {x}", p.display()));
        let mut out = String::new();
        {
            let root = plotters::prelude::SVGBackend::with_string(&mut out, (w, h));
            self.draw(plotters::prelude::IntoDrawingArea::into_drawing_area(root))
                .map_err(|x| err(svg, x))?;
        }
        crate::io::write_string_atomic(svg, &out)?;
        if let Some(p) = png {
            let mut rgb = vec![0u8; (w * h * 3) as usize];
            {
                let root = plotters::prelude::BitMapBackend::with_buffer(&mut rgb, (w, h));
                self.draw(plotters::prelude::IntoDrawingArea::into_drawing_area(root))
                    .map_err(|x| err(p, x))?;
            }
            crate::biodyn::plot::write_png(p, &rgb, w, h).map_err(|x| err(p, x))?;
        }
        Ok(())
    }

    fn draw<DB: plotters::prelude::DrawingBackend>(
        &self,
        root: plotters::prelude::DrawingArea<DB, plotters::coord::Shift>,
    ) -> Result<(), String> {
        use plotters::prelude::*;
        let e = |x: &dyn std::fmt::Display| x.to_string();
        root.fill(&WHITE).map_err(|x| e(&x))?;
        let root = root
            .titled(&self.title, ("sans-serif", 18))
            .map_err(|x| e(&x))?;
        let panels = root.split_evenly((1, 3));
        let pts = &self.points;
        if pts.is_empty() {
            return Err("no rows".into());
        }
        let mut orders: Vec<usize> = pts.iter().map(|r| r.order).collect();
        orders.sort_unstable();
        orders.dedup();
        let colour = |o: usize| [BLUE, RED, RGBColor(0, 140, 0)][o.min(2)];
        // Log axes cannot show a zero error (a study's reference row): such points are left out.
        let shown = |v: f64| v > 0.0 && v.is_finite();
        let span = |f: &dyn Fn(&StudyPoint) -> f64| {
            let (a, b) = pts
                .iter()
                .map(f)
                .fold((f64::INFINITY, 0.0f64), |(a, b), x| (a.min(x), b.max(x)));
            (a, b.max(a * 1.01))
        };
        let (c0, c1) = span(&|p| p.cutoff_hz);
        let (d0, d1) = span(&|p| p.reduced_dofs as f64);
        let errs: Vec<f64> = pts
            .iter()
            .flat_map(|p| [Some(p.error), p.strict_error])
            .flatten()
            .chain(self.target)
            .filter(|v| shown(*v))
            .collect();
        let lo = errs.iter().cloned().fold(f64::INFINITY, f64::min).min(1.0);
        let hi = errs.iter().cloned().fold(0.0, f64::max).max(lo * 10.0);
        type Pick = fn(&StudyPoint) -> f64;
        let xs: [(&str, Pick, (f64, f64)); 2] = [
            ("cutoff [Hz]", |p| p.cutoff_hz, (c0, c1)),
            ("reduced DOFs", |p| p.reduced_dofs as f64, (d0, d1)),
        ];
        for (panel, (xdesc, xf, (x0, x1))) in panels.iter().zip(xs) {
            let mut ch = ChartBuilder::on(panel)
                .margin(12)
                .x_label_area_size(36)
                .y_label_area_size(70)
                .build_cartesian_2d(
                    (x0 * 0.85..x1 * 1.15).log_scale(),
                    (lo * 0.5..hi * 2.0).log_scale(),
                )
                .map_err(|x| e(&x))?;
            ch.configure_mesh()
                .x_desc(xdesc)
                .y_desc(self.error_label.as_str())
                .draw()
                .map_err(|x| e(&x))?;
            for &o in &orders {
                let col = colour(o);
                let sel: Vec<&StudyPoint> = pts.iter().filter(|p| p.order == o).collect();
                let line: Vec<(f64, f64)> = sel
                    .iter()
                    .filter(|p| shown(p.error))
                    .map(|p| (xf(p), p.error))
                    .collect();
                ch.draw_series(LineSeries::new(line.clone(), col.stroke_width(2)))
                    .map_err(|x| e(&x))?
                    .label(format!("{} ({})", basis_of(o), self.error_names[0]))
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2))
                    });
                ch.draw_series(line.iter().map(|&p| Circle::new(p, 3, col.filled())))
                    .map_err(|x| e(&x))?;
                let strict: Vec<(f64, f64)> = sel
                    .iter()
                    .filter_map(|p| p.strict_error.filter(|v| shown(*v)).map(|v| (xf(p), v)))
                    .collect();
                if !strict.is_empty() {
                    ch.draw_series(DashedLineSeries::new(strict, 6, 4, col.stroke_width(1)))
                        .map_err(|x| e(&x))?
                        .label(format!("{} ({})", basis_of(o), self.error_names[1]))
                        .legend(move |(x, y)| {
                            PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(1))
                        });
                }
            }
            if let Some(t) = self.target {
                ch.draw_series(DashedLineSeries::new(
                    vec![(x0 * 0.85, t), (x1 * 1.15, t)],
                    8,
                    4,
                    BLACK.stroke_width(1),
                ))
                .map_err(|x| e(&x))?
                .label(format!("target {}", fmt_num(t)))
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
            }
            if let Some(p) = self.recommended.and_then(|i| pts.get(i))
                && shown(p.error)
            {
                let at = (xf(p), p.error);
                ch.draw_series(std::iter::once(Circle::new(at, 9, BLACK.stroke_width(2))))
                    .map_err(|x| e(&x))?;
                ch.draw_series(std::iter::once(Text::new(
                    format!(
                        "recommended: {} Hz, {}",
                        fmt_num(p.cutoff_hz),
                        basis_of(p.order)
                    ),
                    (at.0, at.1 * 1.8),
                    ("sans-serif", 12),
                )))
                .map_err(|x| e(&x))?;
            }
            ch.configure_series_labels()
                .position(SeriesLabelPosition::LowerLeft)
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(|x| e(&x))?;
        }
        let tmax = pts
            .iter()
            .map(|p| p.reduction_s)
            .fold(0.0, f64::max)
            .max(1e-3);
        let mut ct = ChartBuilder::on(&panels[2])
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(70)
            .build_cartesian_2d((c0 * 0.85..c1 * 1.15).log_scale(), 0.0..tmax * 1.15)
            .map_err(|x| e(&x))?;
        ct.configure_mesh()
            .x_desc("cutoff [Hz]")
            .y_desc("reduction time [s]")
            .draw()
            .map_err(|x| e(&x))?;
        for &o in &orders {
            let col = colour(o);
            let line: Vec<(f64, f64)> = pts
                .iter()
                .filter(|p| p.order == o)
                .map(|p| (p.cutoff_hz, p.reduction_s))
                .collect();
            ct.draw_series(LineSeries::new(line.clone(), col.stroke_width(2)))
                .map_err(|x| e(&x))?
                .label(basis_of(o))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2))
                });
            ct.draw_series(line.iter().map(|&p| Circle::new(p, 3, col.filled())))
                .map_err(|x| e(&x))?;
        }
        for p in pts.iter().filter(|p| p.order == orders[0]) {
            ct.draw_series(std::iter::once(Text::new(
                format!("{} modes", p.modes),
                (p.cutoff_hz, p.reduction_s + 0.04 * tmax),
                ("sans-serif", 12),
            )))
            .map_err(|x| e(&x))?;
        }
        ct.configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|x| e(&x))?;
        root.present().map_err(|x| e(&x))?;
        Ok(())
    }
}
