//! # Flexible wobbling masses of a middle finger, from anthropometric sizes, in a script
//!
//! **Build and run**
//! ```sh
//! cargo run --release --example finger_bodies                 # writes target/finger_bodies/*.mfb
//! cargo run --release --example finger_bodies -- --youngs 2e5 --size 0.002 --out DIR
//! ```
//!
//! **What it computes.** The proximal, middle and distal wobbling masses of a middle finger
//! (digit III) as soft-tissue tubes around the bone: each is meshed (curved Tet10), gets a bone
//! interface on its bore (rigid spider) and one interaction-dummy patch on its outer surface
//! (rigid spider on a 73.74° sector, 6 mm long, centred, facing +x), and is reduced by
//! Craig–Bampton with every fixed-interface mode below 1500 Hz (the cutoff of the hand paper's
//! ADAMS/Flex bodies). It writes three `.mfb` files and prints a summary table — what the
//! paper could not script ("the adjustment of the material or geometry properties of the
//! flexible wobbling mass requires the manual generation of the modally reduced body").
//!
//! **Sizes** (see `notes/hand-anthropometry.md`):
//! - lengths: Buryanov & Kotiuk 2010, *Int. J. Morphol.* 28(3):755, Table I, digit III
//!   interarticular bone lengths: proximal 44.63 mm, middle 26.33 mm, distal 17.40 mm, plus
//!   the 3.95 mm axial tip soft tissue for the distal segment;
//! - breadth: Hsiao et al. 2015 (US firefighters, men), middle-digit breadth at the first
//!   knuckle 22.4 mm, used as the proximal outer diameter; the middle and distal diameters
//!   taper to 0.9 and 0.8 of it (an assumption, not a measurement);
//! - bores (bone diameters): 9, 8 and 6 mm — assumptions (no bone-width table was read; the
//!   notes suggest ~9 mm for the proximal shaft). Treat them as parameters to fit.
//!
//! **Material**: E = 0.1 MPa (in vivo finger tissue 0.07–0.2 MPa), ν = 0.45, ρ = 1050 kg/m³;
//! damping: the stated default constant modal ratio 0.05.
//!
//! **What to look at.** The table: mesh size, modes kept (equal to the Sturm count below
//! 1500 Hz), reduced DOFs, mass against the hollow-cylinder closed form, the first elastic
//! frequencies with the bone held and free-free, and the reduction time. The `.mfb` files
//! load with `modalflex inspect`, `modalflex vtu` and `modalflex frf`.
//! `tests/finger_bodies.rs` runs a coarse, stiff version and checks these headline numbers.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::time::Instant;

use modalflex::fe::Material;
use modalflex::mesh::ElementOrder;
use modalflex::mesh::generate::{TubeSpec, tube};
use modalflex::modal::build::{ReduceOptions, reduce_mesh};
use modalflex::modal::interface::InterfaceSpec;
use modalflex::modal::mfb;

/// One finger segment's wobbling mass (m).
#[derive(Clone, Copy, Debug)]
pub struct Segment {
    /// Segment name.
    pub name: &'static str,
    /// Tube length (m).
    pub length: f64,
    /// Outer diameter (m).
    pub outer_diameter: f64,
    /// Bore (bone) diameter (m).
    pub bore_diameter: f64,
}

/// The middle finger's three segments (sizes and sources in the module docs).
pub fn middle_finger() -> [Segment; 3] {
    let breadth = 0.0224; // Hsiao et al. 2015, middle digit, men
    [
        Segment {
            name: "proximal",
            length: 0.04463,
            outer_diameter: breadth,
            bore_diameter: 0.009,
        },
        Segment {
            name: "middle",
            length: 0.02633,
            outer_diameter: 0.9 * breadth,
            bore_diameter: 0.008,
        },
        Segment {
            name: "distal",
            length: 0.01740 + 0.00395,
            outer_diameter: 0.8 * breadth,
            bore_diameter: 0.006,
        },
    ]
}

/// Settings of a run.
#[derive(Clone, Debug)]
pub struct Settings {
    /// Target element size (m).
    pub size: f64,
    /// Young's modulus (Pa).
    pub youngs: f64,
    /// Poisson's ratio.
    pub poisson: f64,
    /// Density (kg/m³).
    pub density: f64,
    /// Cutoff (Hz).
    pub max_freq_hz: f64,
    /// Output folder for the `.mfb` files.
    pub out: PathBuf,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            size: 0.003,
            youngs: 1.0e5,
            poisson: 0.45,
            density: 1050.0,
            max_freq_hz: 1500.0,
            out: PathBuf::from("target/finger_bodies"),
        }
    }
}

/// One row of the summary table.
#[derive(Clone, Debug)]
pub struct Row {
    /// Segment.
    pub segment: Segment,
    /// Mesh nodes.
    pub nodes: usize,
    /// Fixed-interface modes kept.
    pub modes: usize,
    /// Sturm count below the cutoff.
    pub sturm_count: Option<usize>,
    /// Reduced DOFs.
    pub reduced_dofs: usize,
    /// Body mass (kg).
    pub mass_kg: f64,
    /// ρπ(R² − r²)L (kg).
    pub mass_closed_form_kg: f64,
    /// First fixed-interface (bone and dummy held) frequency (Hz).
    pub first_fixed_hz: f64,
    /// First elastic free-free frequency (Hz).
    pub first_free_hz: f64,
    /// Reduction wall time (s), meshing excluded.
    pub reduce_s: f64,
    /// Written file.
    pub file: PathBuf,
}

/// Meshes, reduces and writes the three bodies.
pub fn build(s: &Settings) -> Result<Vec<Row>, Box<dyn std::error::Error>> {
    std::fs::create_dir_all(&s.out)?;
    let material = Material::new(s.youngs, s.poisson, s.density)?;
    let mut rows = Vec::new();
    for seg in middle_finger() {
        let mesh = tube(&TubeSpec {
            outer_diameter: seg.outer_diameter,
            inner_diameter: seg.bore_diameter,
            length: seg.length,
            size: s.size,
            order: ElementOrder::Tet10,
        })?;
        // The interaction dummy: ±36.87° about +x, 6 mm long, centred.
        let (z0, z1) = (0.5 * seg.length - 0.003, 0.5 * seg.length + 0.003);
        let patch = format!("sector:-36.87,36.87,{z0},{z1}");
        let t = Instant::now();
        let body = reduce_mesh(
            &mesh,
            &material,
            &[("dummy".to_string(), patch)],
            &[
                InterfaceSpec::parse("bone=bore:rigid")?,
                InterfaceSpec::parse("dummy=dummy:rigid")?,
            ],
            &ReduceOptions {
                max_freq_hz: s.max_freq_hz,
                ..Default::default()
            },
        )?;
        let reduce_s = t.elapsed().as_secs_f64();
        let file = s.out.join(format!("{}.mfb", seg.name));
        mfb::write(&body, &file)?;
        let (ro, ri) = (0.5 * seg.outer_diameter, 0.5 * seg.bore_diameter);
        rows.push(Row {
            segment: seg,
            nodes: mesh.n_nodes(),
            modes: body.n_modes(),
            sturm_count: body.sturm_count(),
            reduced_dofs: body.n_coordinates(),
            mass_kg: body.mass_kg(),
            mass_closed_form_kg: s.density
                * std::f64::consts::PI
                * (ro * ro - ri * ri)
                * seg.length,
            first_fixed_hz: body
                .fixed_interface_frequencies_hz()
                .first()
                .copied()
                .unwrap_or(f64::NAN),
            first_free_hz: body
                .orthonormal_frequencies_hz()
                .get(body.n_rigid())
                .copied()
                .unwrap_or(f64::NAN),
            reduce_s,
            file,
        });
    }
    Ok(rows)
}

/// The summary table as text.
pub fn table(rows: &[Row], s: &Settings) -> String {
    let mut t = format!(
        "middle finger wobbling masses: E = {} Pa, nu = {}, rho = {} kg/m^3, Tet10 size {} m, modes below {} Hz\n",
        s.youngs, s.poisson, s.density, s.size, s.max_freq_hz
    );
    t += "segment   L_mm   OD_mm  bore_mm  nodes  modes  sturm  dofs   mass_g  closed_g  first_fixed_hz  first_free_hz  reduce_s  file\n";
    for r in rows {
        t += &format!(
            "{:<8} {:>6.2} {:>6.2} {:>7.2} {:>6} {:>6} {:>6} {:>5} {:>8.3} {:>9.3} {:>15.1} {:>14.1} {:>9.2}  {}\n",
            r.segment.name,
            1e3 * r.segment.length,
            1e3 * r.segment.outer_diameter,
            1e3 * r.segment.bore_diameter,
            r.nodes,
            r.modes,
            r.sturm_count.map_or("-".into(), |c| c.to_string()),
            r.reduced_dofs,
            1e3 * r.mass_kg,
            1e3 * r.mass_closed_form_kg,
            r.first_fixed_hz,
            r.first_free_hz,
            r.reduce_s,
            r.file.display()
        );
    }
    t
}

fn arg(args: &[String], name: &str) -> Option<String> {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1).cloned())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let mut s = Settings::default();
    if let Some(v) = arg(&args, "--youngs") {
        s.youngs = v.parse()?;
    }
    if let Some(v) = arg(&args, "--size") {
        s.size = v.parse()?;
    }
    if let Some(v) = arg(&args, "--out") {
        s.out = PathBuf::from(v);
    }
    let rows = build(&s)?;
    print!("{}", table(&rows, &s));
    let _ = Path::new(&s.out);
    Ok(())
}
