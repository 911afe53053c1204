//! `modalflex mesh ...` (stub, to be written).
use clap::Subcommand;

#[derive(Subcommand)]
pub enum MeshCommand {
    /// Hollow cylinder along z.
    Tube,
}

pub fn run(_c: MeshCommand) -> anyhow::Result<()> {
    anyhow::bail!("not yet implemented")
}
