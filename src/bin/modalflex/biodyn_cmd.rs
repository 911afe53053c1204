//! `modalflex phalanx|fit|h1` (stub, to be written).
use clap::Args;

#[derive(Args)]
pub struct PhalanxArgs {
    /// Parameter file.
    pub params: std::path::PathBuf,
}
#[derive(Args)]
pub struct FitArgs {
    /// Parameter file.
    pub params: std::path::PathBuf,
}
#[derive(Args)]
pub struct H1Args {
    /// Signals file.
    pub signals: std::path::PathBuf,
}

pub fn run_phalanx(_a: PhalanxArgs) -> anyhow::Result<()> {
    anyhow::bail!("not yet implemented")
}
pub fn run_fit(_a: FitArgs) -> anyhow::Result<()> {
    anyhow::bail!("not yet implemented")
}
pub fn run_h1(_a: H1Args) -> anyhow::Result<()> {
    anyhow::bail!("not yet implemented")
}
