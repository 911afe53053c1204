//! `modalflex run MODEL.toml [-o DIR]`: runs a multibody model file's analyses (see
//! `docs/model-format.md`) and writes `DIR/frf.csv` + `DIR/frf.svg`, `DIR/transient.csv` and
//! `DIR/summary.json`.

use std::path::PathBuf;

use anyhow::Context;

/// Arguments of `modalflex run`.
#[derive(clap::Args)]
pub struct RunArgs {
    /// Model file (TOML, see docs/model-format.md).
    pub model: PathBuf,
    /// Output folder (default: `<model name>-out` in the current folder).
    #[arg(short = 'o', long = "out")]
    pub out: Option<PathBuf>,
}

/// Runs the command.
pub fn run(a: RunArgs) -> anyhow::Result<()> {
    let out = a.out.clone().unwrap_or_else(|| {
        let stem = a
            .model
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "model".into());
        PathBuf::from(format!("{stem}-out"))
    });
    let s = modalflex::mbs::run::run_file(&a.model, &out)
        .with_context(|| format!("running {}", a.model.display()))?;
    println!(
        "{}: {} bodies, {} DOFs; analyses {}; results in {}",
        a.model.display(),
        s["bodies"],
        s["dofs"],
        s["analysis"],
        out.display()
    );
    if let Some(st) = s.get("statics") {
        println!(
            "statics: residual {} after {} iterations",
            st["residual"], st["iterations"]
        );
    }
    if let Some(m) = s.get("modes") {
        println!("natural frequencies (Hz): {}", m["frequencies_hz"]);
    }
    Ok(())
}
