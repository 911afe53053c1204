//! # The full-model reference of the truncation study: symmetric sweep against complex LU
//!
//! **Build and run**
//! ```sh
//! cargo run --release --example full_frf                          # shipped mesh, 10:500:10 Hz
//! cargo run --release --example full_frf -- MESH.msh --freq 10:500:10 --youngs 1e6 --lu 50
//! ```
//!
//! **What it computes.** The unreduced FE model of a wobbling mass with the truncation study's
//! spiders (bone on the bore, interaction dummy on the shipped sector patch, both rigid), the
//! bone held, a structural loss factor 0.1, and the 6 × 6 receptance of the dummy at every
//! frequency — the reference every reduced body is measured against — twice in one run: by
//! the symmetric-indefinite sweep `FullModel::receptance` (the real symmetric equivalent of
//! the complex symmetric dynamic stiffness, supernodal LBLᵀ, one symbolic analysis) and by the
//! complex sparse LU with partial pivoting it replaced (`receptance_lu`, one symbolic analysis
//! too), on the first `--lu N` frequencies (default all). Both run one frequency per rayon
//! task. It prints the wall time of each, the per-frequency cost and their ratio, and the
//! largest entrywise and normwise difference between the two.
use std::time::Instant;

use modalflex::fe::{AssemblyPlan, DofMap, Material};
use modalflex::mesh::gmsh;
use modalflex::modal::damping::Damping;
use modalflex::modal::frf::{FullModel, frf_errors};
use modalflex::modal::interface::{self, InterfaceSpec, SetSource};

fn arg<'a>(args: &'a [String], key: &str) -> Option<&'a str> {
    args.iter()
        .position(|a| a == key)
        .and_then(|i| args.get(i + 1))
        .map(|s| s.as_str())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let path = args
        .get(1)
        .filter(|a| !a.starts_with("--"))
        .map(|s| s.as_str())
        .unwrap_or("meshes/middle-phalanx-tet10.msh");
    let youngs: f64 = arg(&args, "--youngs").unwrap_or("1e6").parse()?;
    let band: Vec<f64> = arg(&args, "--freq")
        .unwrap_or("10:500:10")
        .split(':')
        .map(|v| v.parse())
        .collect::<Result<_, _>>()?;
    let [f0, f1, df] = band[..] else {
        return Err("--freq START:STOP:STEP".into());
    };
    let freqs: Vec<f64> = (0..)
        .map(|i| f0 + df * i as f64)
        .take_while(|&f| f <= f1 + 1e-9 * df)
        .collect();
    let n_lu: usize = arg(&args, "--lu")
        .map(|v| v.parse())
        .transpose()?
        .unwrap_or(freqs.len())
        .min(freqs.len());

    let text = std::fs::read_to_string(path)?;
    let (mesh, _) = gmsh::parse_msh(&text, path).map_err(|e| e.to_string())?;
    let mat = Material::new(youngs, 0.45, 1050.0)?;
    let patches = vec![(
        "dummy".to_string(),
        "sector:-36.87,36.87,0.0095,0.0155".to_string(),
    )];
    let specs: Vec<InterfaceSpec> = ["bone=bore:rigid", "dummy=dummy:rigid"]
        .iter()
        .map(|t| InterfaceSpec::parse(t))
        .collect::<Result<_, _>>()?;
    let itfs = interface::resolve(&SetSource::from_mesh(&mesh), &patches, &specs)?;
    let (k, m) = AssemblyPlan::new(&mesh, &DofMap::all_free(mesh.n_nodes()))?.assemble(&mat)?;
    let full = FullModel::new(k.as_ref(), m.as_ref(), mesh.nodes(), &itfs)?;
    let dofs: Vec<usize> = (6..12).collect();
    let damping = Damping::LossFactor { eta: 0.1 };
    println!(
        "{path}: {} DOFs with the spiders ({} held out with the bone), {} frequencies {f0}..{f1} Hz, E = {youngs} Pa, eta = 0.1",
        full.n_dofs(),
        6,
        freqs.len()
    );

    let t = Instant::now();
    let sweep = full.receptance(&[0], &dofs, &freqs, &damping)?;
    let sweep_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let lu = full.receptance_lu(&[0], &dofs, &freqs[..n_lu], &damping)?;
    let lu_s = t.elapsed().as_secs_f64();

    let d = frf_errors(&sweep[..n_lu], &lu);
    let per_sweep = sweep_s / freqs.len() as f64;
    let per_lu = lu_s / n_lu as f64;
    println!(
        "symmetric sweep: {sweep_s:.2} s for {} frequencies ({per_sweep:.3} s each, wall, 2 in parallel)",
        freqs.len()
    );
    println!("complex LU:      {lu_s:.2} s for {n_lu} frequencies ({per_lu:.3} s each)");
    println!(
        "ratio per frequency (LU / sweep): {:.2}",
        per_lu / per_sweep
    );
    println!(
        "difference: entrywise max {:.2e}, normwise max {:.2e}",
        d.max_entry_error, d.max_rel_error
    );
    Ok(())
}
