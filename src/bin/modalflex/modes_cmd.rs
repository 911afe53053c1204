//! `modalflex modes ...` (stub, to be written).
use clap::Args;

#[derive(Args)]
pub struct ModesArgs {
    /// Mesh file.
    pub mesh: std::path::PathBuf,
}

pub fn run(_a: ModesArgs) -> anyhow::Result<()> {
    anyhow::bail!("not yet implemented")
}
