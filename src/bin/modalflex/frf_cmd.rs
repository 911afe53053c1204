//! `modalflex frf BODY.mfb ...`: interface receptances of a reduced body, or (`--full`) of the
//! unreduced FE model it was made from, with the same spiders and damping.
use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, bail};
use clap::Args;
use faer::{Mat, c64};
use modalflex::fe::{AssemblyPlan, DofMap};
use modalflex::modal::build::{mesh_sha256, sha256_hex};
use modalflex::modal::damping::Damping;
use modalflex::modal::frf::{self, FullModel};
use modalflex::modal::mfb::{self, ReadOptions};

use crate::reduce_cmd::{check_parent, read_mesh};

/// Arguments of `modalflex frf`.
#[derive(Args)]
pub struct FrfArgs {
    /// The body file.
    pub body: PathBuf,
    /// Interfaces held (their 6 DOFs zero), comma-separated names; the others are free.
    #[arg(long, value_name = "NAME,...", value_delimiter = ',')]
    pub fix: Vec<String>,
    /// Unit force (x y z, N) or moment (rx ry rz, N·m) at interface NAME.
    #[arg(long, value_name = "NAME:DIR")]
    pub drive: String,
    /// Further response DOFs (columns NAME_DIR_re, NAME_DIR_im).
    #[arg(long = "response", value_name = "NAME:DIR")]
    pub responses: Vec<String>,
    /// Frequencies A:B:STEP (Hz).
    #[arg(long, value_name = "A:B:STEP")]
    pub freq: String,
    /// Replace the body's damping by a structural loss factor η (K → K(1 + iη)): the exact
    /// counterpart of the same damping on the full model.
    #[arg(long, value_name = "ETA", allow_negative_numbers = true)]
    pub loss_factor: Option<f64>,
    /// Compute from the unreduced FE model (the mesh of the body's provenance, or --mesh).
    #[arg(long)]
    pub full: bool,
    /// The mesh for --full (must be the body's mesh: its SHA-256 is checked).
    #[arg(long, value_name = "FILE", requires = "full")]
    pub mesh: Option<PathBuf>,
    /// Output CSV: freq_hz,re,im then NAME_DIR_re,NAME_DIR_im per --response.
    #[arg(short = 'o', long = "output", value_name = "FRF.csv")]
    pub output: PathBuf,
}

/// Parses `A:B:STEP` (Hz) into the frequencies A, A + STEP, … ≤ B.
pub fn parse_freqs(text: &str) -> anyhow::Result<Vec<f64>> {
    let v: Vec<f64> = text
        .split(':')
        .map(|t| t.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| anyhow::anyhow!("--freq {text}: {e}; expected A:B:STEP in Hz"))?;
    let [a, b, s] = v[..] else {
        bail!("--freq {text}: expected three numbers A:B:STEP (Hz)");
    };
    if !(a.is_finite() && b.is_finite() && s.is_finite() && a >= 0.0 && b >= a && s > 0.0) {
        bail!("--freq {text}: need 0 <= A <= B and STEP > 0 (Hz)");
    }
    let n = ((b - a) / s + 1e-9).floor() as usize + 1;
    if n > 1_000_000 {
        bail!("--freq {text}: {n} frequencies is too many");
    }
    Ok((0..n).map(|i| a + s * i as f64).collect())
}

/// Runs `modalflex frf`.
pub fn run(a: FrfArgs) -> anyhow::Result<()> {
    check_parent(&a.output)?;
    let freqs = parse_freqs(&a.freq)?;
    let body = mfb::read(
        &a.body,
        &ReadOptions {
            shapes: false,
            verify: true,
        },
    )
    .map_err(|e| anyhow::anyhow!("{e}"))?;
    let itfs = body.interfaces();
    let fixed = frf::interface_indices(itfs, &a.fix).map_err(|e| anyhow::anyhow!("--fix: {e}"))?;
    let mut dofs =
        vec![frf::parse_dof(itfs, &a.drive).map_err(|e| anyhow::anyhow!("--drive {e}"))?];
    for r in &a.responses {
        dofs.push(frf::parse_dof(itfs, r).map_err(|e| anyhow::anyhow!("--response {e}"))?);
    }
    let damping = match a.loss_factor {
        Some(eta) => Damping::LossFactor { eta },
        None => body.damping().clone(),
    };
    damping
        .validate()
        .map_err(|e| anyhow::anyhow!("--loss-factor: {e}"))?;
    let t0 = Instant::now();
    let reduced = frf::reduced_receptance(&body, &fixed, &dofs, &freqs, &damping)
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let h = if a.full {
        let mesh_path = match &a.mesh {
            Some(p) => p.clone(),
            None => PathBuf::from(&body.provenance().source),
        };
        let material = body.material().ok_or_else(|| {
            anyhow::anyhow!("--full needs the body's material; this body came from a matrix bundle")
        })?;
        let (mesh, bytes) = read_mesh(&mesh_path)
            .with_context(|| "--full needs the body's mesh (give --mesh FILE)")?;
        let want = &body.provenance().mesh_sha256;
        let ok = match body.provenance().hash_of.as_str() {
            "file" => &sha256_hex(&bytes) == want,
            "nodes_elements" => &mesh_sha256(&mesh) == want,
            _ => false,
        };
        if !ok {
            bail!(
                "{} is not the mesh this body was reduced from (SHA-256 differs from the body's provenance)",
                mesh_path.display()
            );
        }
        let (k, m) = AssemblyPlan::new(&mesh, &DofMap::all_free(mesh.n_nodes()))
            .and_then(|p| p.assemble(&material))
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let full = FullModel::new(k.as_ref(), m.as_ref(), mesh.nodes(), itfs)
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        eprintln!(
            "full model: {} DOFs, {} frequencies (one sparse symmetric factorisation each)",
            full.n_dofs(),
            freqs.len()
        );
        let hf = full
            .receptance(&fixed, &dofs, &freqs, &damping)
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let e = frf::frf_errors(&reduced, &hf);
        eprintln!(
            "reduced body vs full model over these DOFs: normwise max {:.3e} rms {:.3e}; entrywise max {:.3e} rms {:.3e}",
            e.max_rel_error, e.rms_rel_error, e.max_entry_error, e.rms_entry_error
        );
        hf
    } else {
        reduced
    };
    eprintln!(
        "{} frequencies in {:.2} s; damping: {}",
        freqs.len(),
        t0.elapsed().as_secs_f64(),
        damping.describe()
    );
    // Never write NaN or ∞ rows (a singular response is an error naming its frequency).
    for (f, m) in freqs.iter().zip(&h) {
        if (0..m.nrows()).any(|j| !(m[(j, 0)].re.is_finite() && m[(j, 0)].im.is_finite())) {
            bail!("the receptance at {f} Hz is not finite; nothing written");
        }
    }
    write_csv(&a, &freqs, &h)?;
    eprintln!("wrote {}", a.output.display());
    Ok(())
}

fn write_csv(a: &FrfArgs, freqs: &[f64], h: &[Mat<c64>]) -> anyhow::Result<()> {
    modalflex::io::write_atomic(&a.output, |w: &mut dyn Write| {
        write!(w, "freq_hz,re,im")?;
        for r in &a.responses {
            let col = r.replace(':', "_");
            write!(w, ",{col}_re,{col}_im")?;
        }
        writeln!(w)?;
        for (f, m) in freqs.iter().zip(h) {
            write!(w, "{f},{:e},{:e}", m[(0, 0)].re, m[(0, 0)].im)?;
            for j in 1..m.nrows() {
                // Response j to the unit load at the drive DOF.
                write!(w, ",{:e},{:e}", m[(j, 0)].re, m[(j, 0)].im)?;
            }
            writeln!(w)?;
        }
        Ok(())
    })
    .map_err(|e| anyhow::anyhow!("{e}"))
}
