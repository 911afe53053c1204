//! `modalflex modes MESH.msh ...`: read a mesh, assemble K and M, compute every mode below a
//! cutoff (or the N lowest) with the inertia proof, print a table and write what was asked.
//!
//! Everything that can fail on bad input (mesh file, set names, material, solver options) is
//! checked before the first output file is written; every output is written atomically.
use anyhow::{Context, bail};
use clap::Args;
use faer::sparse::SparseColMat;
use modalflex::fe::{AssemblyPlan, DofMap, Material, element::mesh_volume, write_matrix_market};
use modalflex::mesh::{TetMesh, gmsh, vtk};
use modalflex::modal::eigen::{self, EigenOptions, ModeSelection, Modes};
use modalflex::modal::ordering::FillOrdering;
use modalflex::modal::{Participation, participation};
use serde_json::json;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

/// Arguments of `modalflex modes` (SI units; frequencies in Hz).
#[derive(Args)]
pub struct ModesArgs {
    /// Gmsh MSH file (4.1 or 2.2 ASCII) with Tet4 or Tet10 volumes.
    pub mesh: PathBuf,
    /// Young's modulus E (Pa). The default is a soft-tissue value.
    #[arg(long, default_value_t = 1.0e6, allow_negative_numbers = true)]
    pub youngs: f64,
    /// Poisson's ratio ν (−1 < ν < 0.5).
    #[arg(long, default_value_t = 0.45, allow_negative_numbers = true)]
    pub poisson: f64,
    /// Density ρ (kg/m³).
    #[arg(long, default_value_t = 1050.0, allow_negative_numbers = true)]
    pub density: f64,
    /// Clamp every node of this named node set (physical group); repeat for several sets.
    /// Without --fix the body is free-free (six rigid modes at ~0 Hz).
    #[arg(long = "fix", value_name = "SET")]
    pub fix: Vec<String>,
    /// Every mode below this frequency (Hz), proved complete by an inertia count.
    /// The default when neither --max-freq nor --count is given: 1500 Hz.
    #[arg(long, conflicts_with = "count", allow_negative_numbers = true)]
    pub max_freq: Option<f64>,
    /// The N lowest modes instead of a cutoff. A count that ends inside a cluster of equal
    /// frequencies (the paired bending modes of a tube) is reported (a warning line on stdout
    /// and the JSON key `cluster_beyond_count`), with the count that keeps the whole cluster.
    #[arg(long)]
    pub count: Option<usize>,
    /// Write a JSON summary (frequencies, inertia count, timings) to this file.
    #[arg(long, value_name = "OUT.json")]
    pub json: Option<PathBuf>,
    /// Write K.mtx and M.mtx (Matrix Market, free DOFs) and dofs.csv into this directory;
    /// without --fix also nodes.csv and sets/ (a bundle for `reduce --matrices`).
    #[arg(long, value_name = "DIR")]
    pub export_matrices: Option<PathBuf>,
    /// Write the mesh with mode shapes as point data (ParaView VTU).
    #[arg(long, value_name = "OUT.vtu")]
    pub vtu: Option<PathBuf>,
    /// Number of lowest modes written to --vtu (all when larger than the number found).
    #[arg(long, default_value_t = 30)]
    pub vtu_modes: usize,
    /// Point (m) the base rotations of the effective-inertia report turn about, as X,Y,Z.
    /// Default: the mean of the fixed nodes' coordinates (of all nodes without --fix).
    #[arg(long, value_name = "X,Y,Z", allow_hyphen_values = true)]
    pub about: Option<String>,
    /// Lanczos block size.
    #[arg(long, default_value_t = EigenOptions::default().block_size)]
    pub block_size: usize,
    /// Target number of new modes per shift when many modes are wanted (spectrum slicing).
    #[arg(long, default_value_t = EigenOptions::default().slice_modes)]
    pub slice_modes: usize,
    /// Lanczos convergence tolerance: a Ritz pair converges when the Lanczos bound on the
    /// residual of the shift-invert operator is below TOL·|θ|, θ = 1/(λ − σ). Every returned
    /// mode must also pass the true-residual test ‖Kφ − λMφ‖/(‖Kφ‖ + |λ|‖Mφ‖) ≤ 1e-6.
    #[arg(long, default_value_t = EigenOptions::default().tol)]
    pub tol: f64,
    /// Fill-reducing ordering of the sparse LDLT factorisations: `nd` (METIS nested
    /// dissection of the node graph) or `amd` (faer's minimum degree on the DOF graph).
    #[arg(long, default_value = "nd", value_parser = ["nd", "amd"])]
    pub ordering: String,
    /// Do not print the table of modes (the summary line is still printed).
    #[arg(long)]
    pub quiet: bool,
}

/// Runs the command: check the options, read the mesh, assemble, solve, then report and
/// write what was asked.
pub fn run(a: ModesArgs) -> anyhow::Result<()> {
    let opts = Options::check(&a)?;
    let model = read_model(&a, &opts)?;
    let matrices = assemble(&model, &opts.material)?;
    let solved = solve(&a, &opts, &matrices)?;
    let effective = effective_masses(&model, &matrices, &solved, &opts)?;
    print_report(&a, &opts, &solved, &effective)?;
    write_outputs(&a, &opts, &model, &matrices, &solved, &effective)
}

/// The options of a run, checked before any work (a typo costs no assembly).
struct Options {
    material: Material,
    selection: ModeSelection,
    /// `--about` (m), when given.
    about: Option<[f64; 3]>,
    eigen: EigenOptions,
}

impl Options {
    /// Checks every option and that every output location is writable.
    fn check(a: &ModesArgs) -> anyhow::Result<Self> {
        let material = Material::new(a.youngs, a.poisson, a.density)
            .map_err(|e| anyhow::anyhow!("{e}"))
            .context("invalid material (--youngs, --poisson, --density)")?;
        let selection = match (a.max_freq, a.count) {
            (_, Some(0)) => bail!("--count must be at least 1"),
            (_, Some(n)) => ModeSelection::Lowest { count: n },
            (Some(f), None) if !(f.is_finite() && f > 0.0) => {
                bail!("--max-freq must be a positive number of Hz, got {f}")
            }
            (Some(f), None) if !eigen::hz_to_lambda(f).is_finite() => {
                bail!("--max-freq {f:e} Hz is too large: (2 pi f)^2 overflows to infinity")
            }
            (Some(f), None) => ModeSelection::BelowFrequency { max_hz: f },
            (None, None) => ModeSelection::BelowFrequency { max_hz: 1500.0 },
        };
        if a.block_size == 0 {
            bail!("--block-size must be at least 1");
        }
        if a.slice_modes < 2 {
            bail!("--slice-modes must be at least 2");
        }
        let about = a
            .about
            .as_deref()
            .map(|t| {
                crate::parse_point(t)
                    .map_err(|e| anyhow::anyhow!("--about {e}; expected X,Y,Z in m"))
            })
            .transpose()?;
        for out in [&a.json, &a.vtu].into_iter().flatten() {
            check_parent(out)?;
        }
        if let Some(dir) = &a.export_matrices {
            check_output_dir(dir)?;
        }
        let eigen = EigenOptions {
            block_size: a.block_size,
            slice_modes: a.slice_modes,
            tol: a.tol,
            ordering: if a.ordering == "amd" {
                FillOrdering::Amd
            } else {
                FillOrdering::NestedDissection
            },
            progress: Some(Arc::new(progress)),
            ..Default::default()
        };
        Ok(Options {
            material,
            selection,
            about,
            eigen,
        })
    }
}

/// Progress and warnings go to stderr; the results to stdout.
fn progress(msg: &str) {
    eprintln!("{msg}");
}

/// The mesh, its free DOFs and its volume.
struct Model {
    mesh: TetMesh,
    dofmap: DofMap,
    /// m³.
    volume: f64,
    /// Time to read the mesh (s).
    t_read: f64,
}

/// Reads the mesh and fixes the `--fix` sets; refuses a model with no free DOF or fewer free
/// DOFs than `--count`.
fn read_model(a: &ModesArgs, opts: &Options) -> anyhow::Result<Model> {
    let t0 = Instant::now();
    progress(&format!("reading {}", a.mesh.display()));
    let bytes =
        std::fs::read(&a.mesh).with_context(|| format!("cannot read {}", a.mesh.display()))?;
    let (mesh, report) = gmsh::parse_msh(
        &String::from_utf8_lossy(&bytes),
        &a.mesh.display().to_string(),
    )
    .map_err(|e| anyhow::anyhow!("{e}"))?;
    progress(&format!("{}: {report}", a.mesh.display()));
    let t_read = t0.elapsed().as_secs_f64();

    let names: Vec<&str> = a.fix.iter().map(String::as_str).collect();
    let dofmap = DofMap::fixing_sets(&mesh, &names)
        .map_err(|e| anyhow::anyhow!("{e}"))
        .with_context(|| format!("--fix in {}", a.mesh.display()))?;
    if dofmap.n_free() == 0 {
        bail!(
            "--fix {} fixes every node of {}: no free DOF left",
            a.fix.join(" --fix "),
            a.mesh.display()
        );
    }
    if let ModeSelection::Lowest { count } = opts.selection
        && count > dofmap.n_free()
    {
        bail!(
            "--count {count} exceeds the {} free DOFs of the model",
            dofmap.n_free()
        );
    }
    let volume = mesh_volume(&mesh).map_err(|e| anyhow::anyhow!("{e}"))?;
    progress(&format!(
        "{} nodes, {} {:?} elements, {} free DOFs, volume {:.6e} m^3, mass {:.6e} kg",
        mesh.n_nodes(),
        mesh.n_elements(),
        mesh.order(),
        dofmap.n_free(),
        volume,
        volume * opts.material.density
    ));
    Ok(Model {
        mesh,
        dofmap,
        volume,
        t_read,
    })
}

/// K (N/m) and M (kg) over the free DOFs.
struct Matrices {
    k: SparseColMat<usize, f64>,
    m: SparseColMat<usize, f64>,
    /// Time to plan and assemble (s).
    t_assemble: f64,
}

fn assemble(model: &Model, material: &Material) -> anyhow::Result<Matrices> {
    let t1 = Instant::now();
    let plan = AssemblyPlan::new(&model.mesh, &model.dofmap).map_err(|e| anyhow::anyhow!("{e}"))?;
    let (k, m) = plan
        .assemble(material)
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let t_assemble = t1.elapsed().as_secs_f64();
    progress(&format!(
        "assembled K and M: {} non-zeros each ({t_assemble:.2} s)",
        plan.nnz()
    ));
    Ok(Matrices { k, m, t_assemble })
}

/// The modes and the time the solve took (s).
struct Solved {
    modes: Modes,
    t_eigen: f64,
}

/// Solves the eigenproblem; prints the time split.
fn solve(a: &ModesArgs, opts: &Options, mats: &Matrices) -> anyhow::Result<Solved> {
    let t2 = Instant::now();
    let modes = eigen::solve(
        mats.k.as_ref(),
        mats.m.as_ref(),
        opts.selection,
        &opts.eigen,
    )
    .with_context(|| format!("modal analysis of {}", a.mesh.display()))?;
    let t_eigen = t2.elapsed().as_secs_f64();
    let tm = &modes.stats.time;
    progress(&format!(
        "eigen time split (s): analysis {:.3}, factorisations {:.3}, solves {:.3}, orthogonalisation {:.3}, Rayleigh-Ritz {:.3}, refinement and residuals {:.3}; total {:.3}",
        tm.analysis_s,
        tm.factorize_s,
        tm.solve_s,
        tm.orthogonalize_s,
        tm.rayleigh_ritz_s,
        tm.refine_s,
        tm.total_s
    ));
    Ok(Solved { modes, t_eigen })
}

/// Effective masses and inertias for rigid base motions about `about` (default: the mean
/// of the fixed nodes): how much of what moves with the clamped sets these modes carry (the
/// measure of what the truncation keeps).
struct Effective {
    part: Participation,
    /// Point the rotations turn about (m).
    about: [f64; 3],
    /// Effective mass/inertia the modes carry, per base motion.
    captured: Vec<f64>,
}

fn effective_masses(
    model: &Model,
    mats: &Matrices,
    solved: &Solved,
    opts: &Options,
) -> anyhow::Result<Effective> {
    let about = opts
        .about
        .unwrap_or_else(|| mean_position(&model.mesh, &model.dofmap));
    let influence = model
        .dofmap
        .rigid_influence(model.mesh.nodes(), about)
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let part = participation(
        mats.m.as_ref(),
        solved.modes.shapes.as_ref(),
        influence.as_ref(),
        opts.eigen.par,
    )?;
    let captured = part.captured_mass();
    Ok(Effective {
        part,
        about,
        captured,
    })
}

/// The table of modes (unless `--quiet`), the summary line, a cut cluster, and the
/// effective masses and inertias, on stdout.
fn print_report(
    a: &ModesArgs,
    opts: &Options,
    solved: &Solved,
    eff: &Effective,
) -> anyhow::Result<()> {
    let (modes, t_eigen) = (&solved.modes, solved.t_eigen);
    let mut out = std::io::stdout().lock();
    if !a.quiet {
        writeln!(out, "{:>6}  {:>14}", "mode", "frequency_hz")?;
        for (i, f) in modes.frequencies_hz().iter().enumerate() {
            writeln!(out, "{:>6}  {:>14.6}", i + 1, f)?;
        }
    }
    match (opts.selection, modes.sturm_count) {
        (ModeSelection::BelowFrequency { max_hz }, Some(nu)) => writeln!(
            out,
            "found {} of {nu} modes below {max_hz} Hz (inertia count); eigen {t_eigen:.2} s, {} shifts, {} factorisations, max relative residual {:.1e} (backward error {:.1e})",
            modes.len(),
            modes.stats.shifts_hz.len(),
            modes.stats.factorizations,
            modes.stats.max_relative_residual,
            modes.stats.max_backward_error
        )?,
        _ => writeln!(
            out,
            "found the {} lowest modes (complete below {:.6} Hz by inertia count); eigen {t_eigen:.2} s, max relative residual {:.1e} (backward error {:.1e})",
            modes.len(),
            modes.verified_below_hz,
            modes.stats.max_relative_residual,
            modes.stats.max_backward_error
        )?,
    }
    if let (ModeSelection::Lowest { count }, c @ 1..) =
        (opts.selection, modes.stats.cluster_beyond_count)
    {
        writeln!(
            out,
            "warning: --count {count} cuts a cluster of equal frequencies: {c} more mode(s) at {:.6} Hz belong to it (which member is kept is arbitrary); use --count {} to keep the whole cluster",
            modes.frequencies_hz().last().copied().unwrap_or(0.0),
            count + c
        )?;
    }
    let (part, captured, about) = (&eff.part, &eff.captured, eff.about);
    let share = |c: usize| 100.0 * captured[c] / part.moving_mass[c].max(f64::MIN_POSITIVE);
    let base = if a.fix.is_empty() {
        "a rigid motion (free body: the rigid modes carry it all)"
    } else {
        "the fixed sets"
    };
    writeln!(
        out,
        "effective mass of these modes (base translation): x {:.2} %, y {:.2} %, z {:.2} % of the {:.4e} kg that moves with {base}",
        share(0),
        share(1),
        share(2),
        part.moving_mass[0],
    )?;
    writeln!(
        out,
        "effective inertia (base rotation about ({:.4e}, {:.4e}, {:.4e}) m): x {:.2} %, y {:.2} %, z {:.2} % of {:.4e}, {:.4e}, {:.4e} kg m^2",
        about[0],
        about[1],
        about[2],
        share(3),
        share(4),
        share(5),
        part.moving_mass[3],
        part.moving_mass[4],
        part.moving_mass[5],
    )?;
    Ok(())
}

/// Writes what was asked (`--export-matrices`, `--vtu`, `--json`), each file atomically.
fn write_outputs(
    a: &ModesArgs,
    opts: &Options,
    model: &Model,
    mats: &Matrices,
    solved: &Solved,
    eff: &Effective,
) -> anyhow::Result<()> {
    if let Some(dir) = &a.export_matrices {
        write_matrices(dir, model, mats)?;
    }
    if let Some(path) = &a.vtu {
        write_mode_shapes(&model.mesh, &model.dofmap, &solved.modes, a.vtu_modes, path)?;
        eprintln!("wrote {}", path.display());
    }
    if let Some(path) = &a.json {
        let text =
            serde_json::to_string_pretty(&json_summary(a, opts, model, mats, solved, eff))? + "\n";
        modalflex::io::write_string_atomic(path, &text).map_err(|e| anyhow::anyhow!("{e}"))?;
        eprintln!("wrote {}", path.display());
    }
    Ok(())
}

/// `--export-matrices DIR`: K.mtx, M.mtx (Matrix Market, free DOFs) and dofs.csv.
fn write_matrices(dir: &Path, model: &Model, mats: &Matrices) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir)
        .with_context(|| format!("cannot create directory {}", dir.display()))?;
    write_matrix_market(mats.k.as_ref(), &dir.join("K.mtx")).map_err(|e| anyhow::anyhow!("{e}"))?;
    write_matrix_market(mats.m.as_ref(), &dir.join("M.mtx")).map_err(|e| anyhow::anyhow!("{e}"))?;
    model
        .dofmap
        .write_csv(&dir.join("dofs.csv"))
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    if model.dofmap.n_fixed() == 0 {
        // Free-free: a complete matrix bundle for `reduce --matrices`.
        modalflex::modal::bundle::write_nodes_and_sets(dir, &model.mesh)
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        eprintln!(
            "wrote {}/K.mtx, M.mtx, dofs.csv, nodes.csv, sets/",
            dir.display()
        );
    } else {
        eprintln!("wrote {}/K.mtx, M.mtx, dofs.csv", dir.display());
    }
    Ok(())
}

/// The `--json` document (its keys are a public contract: scripts read them).
fn json_summary(
    a: &ModesArgs,
    opts: &Options,
    model: &Model,
    mats: &Matrices,
    solved: &Solved,
    eff: &Effective,
) -> serde_json::Value {
    let (mesh, material, selection) = (&model.mesh, &opts.material, opts.selection);
    let (modes, part, captured) = (&solved.modes, &eff.part, &eff.captured);
    json!({
        "mesh": a.mesh.display().to_string(),
        "element_order": match mesh.order() { modalflex::mesh::ElementOrder::Tet4 => 1, modalflex::mesh::ElementOrder::Tet10 => 2 },
        "nodes": mesh.n_nodes(),
        "elements": mesh.n_elements(),
        "dofs": model.dofmap.n_free(),
        "fixed_sets": a.fix,
        "material": {
            "youngs_modulus_pa": material.youngs_modulus,
            "poisson_ratio": material.poisson_ratio,
            "density_kg_m3": material.density,
        },
        "volume_m3": model.volume,
        "mass_kg": model.volume * material.density,
        "max_freq_hz": match selection { ModeSelection::BelowFrequency { max_hz } => Some(max_hz), _ => None },
        "count": match selection { ModeSelection::Lowest { count } => Some(count), _ => None },
        "frequencies_hz": modes.frequencies_hz(),
        "sturm_count": modes.sturm_count,
        "cluster_beyond_count": modes.stats.cluster_beyond_count,
        "verified_below_hz": modes.verified_below_hz,
        "timing_s": { "read": model.t_read, "assemble": mats.t_assemble, "eigen": solved.t_eigen },
        "eigen": modes.stats,
        "participation_factors": per_direction(&part.factors, 0),
        "effective_mass_kg": per_direction(&part.effective_mass, 0),
        "effective_mass_captured_kg": xyz(&captured[..3]),
        "moving_mass_kg": xyz(&part.moving_mass[..3]),
        "rotation_point_m": eff.about,
        "rotation_participation_factors": per_direction(&part.factors, 3),
        "effective_inertia_kg_m2": per_direction(&part.effective_mass, 3),
        "effective_inertia_captured_kg_m2": xyz(&captured[3..]),
        "moving_inertia_kg_m2": xyz(&part.moving_mass[3..]),
    })
}

/// Columns first..first+3 of a modes × 6 matrix as a JSON object of per-mode arrays `x`, `y`,
/// `z`.
fn per_direction(a: &faer::Mat<f64>, first: usize) -> serde_json::Value {
    let col = |c: usize| {
        (0..a.nrows())
            .map(|i| a[(i, first + c)])
            .collect::<Vec<f64>>()
    };
    json!({ "x": col(0), "y": col(1), "z": col(2) })
}

/// Three values as a JSON object `{x, y, z}`.
fn xyz(v: &[f64]) -> serde_json::Value {
    json!({ "x": v[0], "y": v[1], "z": v[2] })
}

/// Mean coordinates (m) of the fixed nodes, or of all nodes when none is fixed.
fn mean_position(mesh: &TetMesh, dofmap: &DofMap) -> [f64; 3] {
    let fixed: Vec<usize> = (0..mesh.n_nodes())
        .filter(|&n| dofmap.is_node_fixed(n))
        .collect();
    let nodes: Vec<usize> = if fixed.is_empty() {
        (0..mesh.n_nodes()).collect()
    } else {
        fixed
    };
    let mut c = [0.0; 3];
    for &n in &nodes {
        for (ci, x) in c.iter_mut().zip(mesh.nodes()[n]) {
            *ci += x / nodes.len() as f64;
        }
    }
    c
}

/// The directory `path` is in (`.` for a bare file name).
fn parent_dir(path: &Path) -> &Path {
    path.parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."))
}

/// The directory an output goes to must exist (checked before any work is done).
pub fn check_parent(path: &Path) -> anyhow::Result<()> {
    let parent = parent_dir(path);
    if !parent.is_dir() {
        bail!(
            "cannot write {}: directory {} does not exist",
            path.display(),
            parent.display()
        );
    }
    Ok(())
}

/// A directory outputs go to: an existing directory, or a new one whose parent exists
/// (checked before any work is done; it is created when the files are written).
fn check_output_dir(dir: &Path) -> anyhow::Result<()> {
    if dir.exists() {
        if !dir.is_dir() {
            bail!(
                "--export-matrices {}: exists and is not a directory",
                dir.display()
            );
        }
        return Ok(());
    }
    let parent = parent_dir(dir);
    if !parent.is_dir() {
        bail!(
            "--export-matrices {}: cannot create it, directory {} does not exist",
            dir.display(),
            parent.display()
        );
    }
    Ok(())
}

/// Writes the mesh with the `limit` lowest mode shapes (full nodal vectors, fixed nodes 0,
/// M-normalised: 1/√kg) as VTU point data named "mode N (F Hz)".
fn write_mode_shapes(
    mesh: &TetMesh,
    dofmap: &DofMap,
    modes: &Modes,
    limit: usize,
    path: &Path,
) -> anyhow::Result<()> {
    let freqs = modes.frequencies_hz();
    let count = modes.len().min(limit);
    let mut names = Vec::with_capacity(count);
    let mut fields = Vec::with_capacity(count);
    for (j, f) in freqs.iter().enumerate().take(count) {
        let col: Vec<f64> = modes.shapes.col(j).iter().copied().collect();
        fields.push(dofmap.to_full(&col).map_err(|e| anyhow::anyhow!("{e}"))?);
        names.push(format!("mode {} ({f:.3} Hz)", j + 1));
    }
    let data: Vec<vtk::PointData<'_>> = names
        .iter()
        .zip(&fields)
        .map(|(n, f)| vtk::PointData::new(n, 3, f))
        .collect();
    vtk::write_vtu(mesh, &data, path).map_err(|e| anyhow::anyhow!("{e}"))?;
    if modes.len() > count {
        eprintln!(
            "--vtu holds the {count} lowest of {} modes (--vtu-modes)",
            modes.len()
        );
    }
    Ok(())
}
