//! `modalflex truncation MESH.msh ...`: the modal-truncation study (see
//! `modalflex::modal::truncation`): `DIR/truncation.csv`, `DIR/truncation.svg` and
//! `DIR/truncation.json` (settings, the extra entrywise errors, full-model timings, load).
use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::Args;
use modalflex::modal::build::sha256_hex;
use modalflex::modal::damping::Damping;
use modalflex::modal::eigen::EigenOptions;
use modalflex::modal::reduced::Provenance;
use modalflex::modal::truncation::{self, TruncationSetup};

use crate::frf_cmd::parse_freqs;
use crate::reduce_cmd::{BodyFlags, progress, read_mesh};

/// Arguments of `modalflex truncation`.
#[derive(Args)]
pub struct TruncationArgs {
    /// Gmsh MSH file.
    pub mesh: PathBuf,
    #[command(flatten)]
    pub body: BodyFlags,
    /// Cutoffs (Hz), ascending, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "250,500,1000,1500,3000")]
    pub cutoffs: Vec<f64>,
    /// Band A:B:STEP (Hz).
    #[arg(long, default_value = "10:500:1")]
    pub freq: String,
    /// Interfaces held in the FRFs (comma-separated); default: all free (free-free body).
    #[arg(long, value_name = "NAME,...", value_delimiter = ',')]
    pub fix: Vec<String>,
    /// Output directory (created if missing).
    #[arg(short = 'o', long = "output", value_name = "DIR")]
    pub output: PathBuf,
}

/// Runs the study.
pub fn run(a: TruncationArgs) -> anyhow::Result<()> {
    let material = a.body.material()?;
    let (specs, patches) = a.body.parsed()?;
    let freqs = parse_freqs(&a.freq)?;
    // Both models need the same damping: a loss factor (default 0.1, stated) or Rayleigh.
    let damping = match (&a.body.damping, &a.body.rayleigh, &a.body.loss_factor) {
        (Some(_), _, _) => bail!(
            "--damping RATIO is modal damping of the reduced body and has no full-model counterpart; the truncation study needs --loss-factor ETA (default 0.1) or --rayleigh ALPHA,BETA"
        ),
        (None, None, None) => Damping::LossFactor { eta: 0.1 },
        _ => a.body.damping_model()?,
    };
    std::fs::create_dir_all(&a.output)
        .with_context(|| format!("cannot create {}", a.output.display()))?;
    let (mesh, bytes) = read_mesh(&a.mesh)?;
    let progress = progress();
    progress(&format!("damping for both models: {}", damping.describe()));
    let setup = TruncationSetup {
        mesh: &mesh,
        material,
        patches,
        interfaces: specs,
        cutoffs_hz: a.cutoffs.clone(),
        freqs_hz: freqs.clone(),
        fixed: a.fix.clone(),
        damping: damping.clone(),
        eigen: EigenOptions {
            progress: Some(progress),
            ..Default::default()
        },
        provenance: Provenance {
            mesh_sha256: sha256_hex(&bytes),
            hash_of: "file".into(),
            source: a.mesh.display().to_string(),
            ..Default::default()
        },
    };
    let load_before = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    let study = truncation::run(&setup).map_err(|e| anyhow::anyhow!("{e}"))?;
    let load_after = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    truncation::write_csv(&study, &a.output.join("truncation.csv"))
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    truncation::write_svg(&study, &a.output.join("truncation.svg"))
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let doc = serde_json::json!({
        "mesh": a.mesh.display().to_string(),
        "material": material,
        "interfaces": a.body.interfaces,
        "patches": a.body.patches,
        "cutoffs_hz": a.cutoffs,
        "band_hz": { "first": freqs[0], "last": freqs[freqs.len() - 1], "count": freqs.len() },
        "fixed": a.fix,
        "damping": damping,
        "definitions": {
            "max_rel_error": "max over the band of ||S dH S||_F / ||S H_full S||_F over all free interface DOFs, S = diag(1/sqrt(max_w |H_full,ii|))",
            "rms_rel_error": "RMS over the band of the same normwise error",
            "max_entry_error": "max over entries i<=j and the band of |dH_ij| / sqrt(|H_full,ii| |H_full,jj|) (local driving points)",
            "max_freq_rel_error": "max |f_reduced - f_full| / f_full over the elastic modes below 0.5 x cutoff, same constraint state as the FRFs",
            "reduction_s": "wall time of one reduction (spiders, constraint modes, fixed-interface eigen solution, reduced matrices, orthonormal basis); the shared assembly is in assemble_s",
        },
        "study": study,
        "loadavg_before": load_before.trim(),
        "loadavg_after": load_after.trim(),
    });
    modalflex::io::write_string_atomic(
        &a.output.join("truncation.json"),
        &(serde_json::to_string_pretty(&doc)? + "\n"),
    )
    .map_err(|e| anyhow::anyhow!("{e}"))?;
    println!(
        "cutoff_hz  modes  dofs  reduction_s  max_rel_error  rms_rel_error  max_freq_rel_error  (entrywise max)"
    );
    for r in &study.rows {
        println!(
            "{:>9}  {:>5}  {:>4}  {:>11.3}  {:>13.3e}  {:>13.3e}  {:>18.3e}  ({:.3e})",
            r.cutoff_hz,
            r.modes_kept,
            r.reduced_dofs,
            r.reduction_s,
            r.max_rel_error,
            r.rms_rel_error,
            r.max_freq_rel_error,
            r.max_entry_error
        );
    }
    eprintln!(
        "wrote {}/truncation.csv, truncation.svg, truncation.json",
        a.output.display()
    );
    Ok(())
}
