//! The `modalflex` command line: a thin layer over the library (see `modalflex --help`).

mod biodyn_cmd;
mod compare_cmd;
mod frf_cmd;
mod hand_cmd;
mod mesh_cmd;
mod modes_cmd;
mod reduce_cmd;
mod run_cmd;
mod truncation_cmd;

use clap::{Parser, Subcommand};

/// Parses a point `X,Y,Z` (m): exactly three finite numbers (`--about`, `--cavity-min/max`).
pub(crate) fn parse_point(s: &str) -> Result<[f64; 3], String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|t| t.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| format!("`{s}`: {e}"))?;
    match v[..] {
        [x, y, z] if v.iter().all(|c| c.is_finite()) => Ok([x, y, z]),
        _ => Err(format!("`{s}`: expected three finite numbers x,y,z")),
    }
}
use std::process::ExitCode;

/// Modally reduced flexible bodies for multibody hand-arm vibration models.
/// All inputs and outputs are SI (m, kg, s, N, Pa); frequencies are in Hz.
#[derive(Parser)]
#[command(name = "modalflex", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Generate a tetrahedral mesh (tube or box) and write it as Gmsh MSH 4.1.
    #[command(subcommand)]
    Mesh(mesh_cmd::MeshCommand),
    /// Assemble K and M of a mesh and compute all modes below a cutoff (or the N lowest).
    Modes(modes_cmd::ModesArgs),
    /// Natural frequencies and apparent mass of a lumped 1-, 2- or 3-phalanx finger model.
    Phalanx(biodyn_cmd::PhalanxArgs),
    /// Fit a lumped phalanx model to a measured apparent mass (bounded Nelder–Mead).
    Fit(biodyn_cmd::FitArgs),
    /// H1 estimate of the apparent mass from force and acceleration time signals.
    H1(biodyn_cmd::H1Args),
    /// The main job: the rigid and the flexible hand model on the middle-finger impedance rig.
    Compare(compare_cmd::CompareArgs),
    /// The hand model: list its parameters, export it as a multibody model.
    #[command(subcommand)]
    Hand(hand_cmd::HandCommand),
    /// Craig–Bampton reduction of a mesh (or a matrix bundle) with interface nodes: writes a
    /// reduced flexible body (.mfb).
    Reduce(reduce_cmd::ReduceArgs),
    /// Print a reduced body (.mfb): interfaces, modes, mass properties, damping.
    Inspect(reduce_cmd::InspectArgs),
    /// Write the constraint, fixed-interface and orthonormal modes of a body as VTU.
    Vtu(reduce_cmd::VtuArgs),
    /// Interface receptances of a body, or of its unreduced FE model (--full).
    Frf(frf_cmd::FrfArgs),
    /// Modal-truncation study: reductions at several cutoffs against the full model.
    Truncation(truncation_cmd::TruncationArgs),
    /// Run a multibody model file: statics, modes, frequency response, transient.
    Run(run_cmd::RunArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Mesh(c) => mesh_cmd::run(c),
        Command::Modes(a) => modes_cmd::run(a),
        Command::Phalanx(a) => biodyn_cmd::run_phalanx(a),
        Command::Fit(a) => biodyn_cmd::run_fit(a),
        Command::H1(a) => biodyn_cmd::run_h1(a),
        Command::Compare(a) => compare_cmd::run(a),
        Command::Hand(c) => hand_cmd::run(c),
        Command::Reduce(a) => reduce_cmd::run_reduce(a),
        Command::Inspect(a) => reduce_cmd::run_inspect(a),
        Command::Vtu(a) => reduce_cmd::run_vtu(a),
        Command::Frf(a) => frf_cmd::run(a),
        Command::Truncation(a) => truncation_cmd::run(a),
        Command::Run(a) => run_cmd::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", error_chain(&e));
            ExitCode::from(1)
        }
    }
}

/// The error and its causes joined by ": ", each said once: many library errors already
/// print their cause (`cannot read F: Is a directory`), and a context that names a file is
/// dropped when the next message starts with it (`d.csv` then `d.csv:5:2: …`), also inside
/// one message.
fn error_chain(e: &anyhow::Error) -> String {
    let mut parts: Vec<String> = Vec::new();
    for cause in e.chain() {
        let mut c = cause.to_string();
        // One message that names its file twice (`d.csv: d.csv:5:2: …`, a wrapper that
        // prefixes the file to an error that already starts with it).
        if let Some((head, rest)) = c.split_once(": ")
            && !head.is_empty()
            && rest.starts_with(head)
        {
            c = rest.to_string();
        }
        if parts.iter().any(|p| p.contains(&c)) {
            continue;
        }
        match parts.last_mut() {
            Some(last) if c.starts_with(last.as_str()) => *last = c,
            _ => parts.push(c),
        }
    }
    parts.join(": ")
}
