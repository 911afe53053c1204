//! `modalflex hand params | build`: the hand model's parameters and its multibody export
//! (issue #6), thin wrappers over `modalflex::hand`.

use anyhow::Result;
use clap::Subcommand;
use modalflex::hand::HandParams;
use std::path::PathBuf;

/// Subcommands of `modalflex hand`.
#[derive(Subcommand)]
pub enum HandCommand {
    /// List every parameter of a hand parameter file with its value and unit, and the count.
    Params {
        /// Parameter file (TOML); default: the shipped `models/hand/default.toml`.
        file: Option<PathBuf>,
    },
}

/// Runs a `modalflex hand` subcommand.
pub fn run(cmd: HandCommand) -> Result<()> {
    match cmd {
        HandCommand::Params { file } => {
            let p = load(file.as_deref())?;
            println!("# {}", p.source());
            print!("{}", p.listing());
            Ok(())
        }
    }
}

/// The parameters of `file`, or the shipped defaults.
pub fn load(file: Option<&std::path::Path>) -> Result<HandParams> {
    Ok(match file {
        Some(f) => HandParams::from_file(f)?,
        None => HandParams::defaults(),
    })
}
