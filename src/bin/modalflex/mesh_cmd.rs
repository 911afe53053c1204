//! `modalflex mesh tube|box|check`: generate a tetrahedral mesh and write it as Gmsh MSH 4.1
//! (or VTU when the output ends in `.vtu`), or check an existing MSH file.
use anyhow::Context;
use clap::{Args, Subcommand};
use modalflex::mesh::generate::{
    BoxCavitySpec, BoxSpec, TubeSpec, box_mesh, box_with_cavity, tube,
};
use modalflex::mesh::{ElementOrder, TetMesh, gmsh, quality, vtk};
// writeln! instead of println!: a closed pipe (`| head`) is then an error, not a panic.
use std::io::Write;
use std::path::{Path, PathBuf};

/// The `modalflex mesh` subcommands.
#[derive(Subcommand)]
pub enum MeshCommand {
    /// Hollow circular cylinder along z (z from 0 to length), centred on x = y = 0.
    /// Sets: bore, outer, ends, volume.
    Tube(TubeArgs),
    /// Box [0, lx] × [0, ly] × [0, lz]. Sets: xmin, xmax, ymin, ymax, zmin, zmax, volume.
    Box(BoxArgs),
    /// Read a Gmsh MSH file (4.1 or 2.2 ASCII) and print its quality report and sets.
    Check(CheckArgs),
}

/// Arguments of `modalflex mesh tube` (lengths in m).
#[derive(Args)]
pub struct TubeArgs {
    /// Outer diameter (m).
    #[arg(long)]
    outer_diameter: f64,
    /// Inner (bore) diameter (m).
    #[arg(long)]
    inner_diameter: f64,
    /// Length along z (m).
    #[arg(long)]
    length: f64,
    /// Target element size (m).
    #[arg(long)]
    size: f64,
    /// Element order: 1 (Tet4) or 2 (Tet10).
    #[arg(long, default_value_t = 2)]
    order: usize,
    /// Output file: .msh (Gmsh MSH 4.1 ASCII) or .vtu (ParaView).
    #[arg(short, long)]
    output: PathBuf,
}

/// Arguments of `modalflex mesh box` (lengths in m).
#[derive(Args)]
pub struct BoxArgs {
    /// Edge length along x (m).
    #[arg(long)]
    lx: f64,
    /// Edge length along y (m).
    #[arg(long)]
    ly: f64,
    /// Edge length along z (m).
    #[arg(long)]
    lz: f64,
    /// Target element size (m).
    #[arg(long)]
    size: f64,
    /// Element order: 1 (Tet4) or 2 (Tet10).
    #[arg(long, default_value_t = 2)]
    order: usize,
    /// Optional box-shaped cavity: minimum corner `x,y,z` (m). Adds the set `cavity`.
    #[arg(long, value_parser = crate::parse_point, requires = "cavity_max")]
    cavity_min: Option<[f64; 3]>,
    /// Optional box-shaped cavity: maximum corner `x,y,z` (m).
    #[arg(long, value_parser = crate::parse_point, requires = "cavity_min")]
    cavity_max: Option<[f64; 3]>,
    /// Output file: .msh (Gmsh MSH 4.1 ASCII) or .vtu (ParaView).
    #[arg(short, long)]
    output: PathBuf,
}

/// Arguments of `modalflex mesh check`.
#[derive(Args)]
pub struct CheckArgs {
    /// Gmsh MSH file to read.
    file: PathBuf,
}

/// Runs a `modalflex mesh` subcommand.
pub fn run(c: MeshCommand) -> anyhow::Result<()> {
    match c {
        MeshCommand::Tube(a) => {
            let order = ElementOrder::from_degree(a.order).context("--order")?;
            let spec = TubeSpec {
                outer_diameter: a.outer_diameter,
                inner_diameter: a.inner_diameter,
                length: a.length,
                size: a.size,
                order,
            };
            let mesh = tube(&spec).context("cannot generate the tube mesh")?;
            finish(&mesh, &a.output)
        }
        MeshCommand::Box(a) => {
            let order = ElementOrder::from_degree(a.order).context("--order")?;
            let spec = BoxSpec {
                lx: a.lx,
                ly: a.ly,
                lz: a.lz,
                size: a.size,
                order,
            };
            let mesh = match (a.cavity_min, a.cavity_max) {
                (Some(lo), Some(hi)) => box_with_cavity(&BoxCavitySpec {
                    outer: spec,
                    cavity_min: lo,
                    cavity_max: hi,
                }),
                _ => box_mesh(&spec),
            }
            .context("cannot generate the box mesh")?;
            finish(&mesh, &a.output)
        }
        MeshCommand::Check(a) => {
            let text = std::fs::read(&a.file)
                .with_context(|| format!("cannot read {}", a.file.display()))?;
            let (mesh, report) = gmsh::parse_msh(
                &String::from_utf8_lossy(&text),
                &a.file.display().to_string(),
            )?;
            writeln!(std::io::stdout(), "{}: {report}", a.file.display())?;
            print_summary(&mesh).with_context(|| format!("in {}", a.file.display()))
        }
    }
}

/// Parses `x,y,z` (three numbers separated by commas).
fn print_summary(mesh: &TetMesh) -> anyhow::Result<()> {
    let q = quality::quality(mesh)?;
    quality::check_midside_nodes(mesh, 0.25)?;
    let mut out = std::io::stdout().lock();
    writeln!(out, "{q}")?;
    for (name, nodes) in mesh.node_sets() {
        let faces = mesh
            .face_sets()
            .get(name)
            .map(|f| format!(", {} faces", f.len() / mesh.order().nodes_per_face()))
            .unwrap_or_default();
        let els = mesh
            .element_sets()
            .get(name)
            .map(|e| format!(", {} elements", e.len()))
            .unwrap_or_default();
        writeln!(out, "set {name:<10} {} nodes{faces}{els}", nodes.len())?;
    }
    Ok(())
}

fn finish(mesh: &TetMesh, output: &Path) -> anyhow::Result<()> {
    print_summary(mesh)?;
    let is_vtu = output
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("vtu"));
    if is_vtu {
        vtk::write_vtu(mesh, &[], output)
    } else {
        gmsh::write_msh41(mesh, output)
    }
    // The error already names the file and its cause; the plain message avoids repeating the
    // cause, which anyhow's `{:#}` would print again from the source chain.
    .map_err(|e| anyhow::anyhow!("{e}"))?;

    writeln!(std::io::stdout(), "wrote {}", output.display())?;
    Ok(())
}
