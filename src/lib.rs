//! # modalflex
//!
//! Modally reduced flexible bodies for multibody dynamics, built first for hand-arm vibration
//! research: tetrahedral meshes of wobbling masses, linear-elastic FE assembly (Tet4/Tet10),
//! the complete modal solution below a cutoff with a Sturm-count proof, and the biodynamics
//! toolkit (impedance, apparent mass, lumped finger models, fitting).
//!
//! ## Flexible bodies from meshes, in a script
//!
//! A wobbling mass becomes a Craig–Bampton body with an interface node on the bone and one on
//! an interaction-dummy patch (see [`modal::build`], [`modal::reduced::ReducedBody`]):
//!
//! ```no_run
//! use modalflex::fe::Material;
//! use modalflex::mesh::{ElementOrder, generate::{TubeSpec, tube}};
//! use modalflex::modal::{build::{reduce_mesh, ReduceOptions}, interface::InterfaceSpec, mfb};
//!
//! let mesh = tube(&TubeSpec { outer_diameter: 0.018, inner_diameter: 0.008, length: 0.025,
//!                             size: 0.002, order: ElementOrder::Tet10 })?;
//! let body = reduce_mesh(&mesh, &Material::new(1e5, 0.45, 1050.0)?,
//!     &[("dummy".into(), "sector:-36.87,36.87,0.0095,0.0155".into())],
//!     &[InterfaceSpec::parse("bone=bore:rigid")?, InterfaceSpec::parse("dummy=dummy:rigid")?],
//!     &ReduceOptions::default())?;                       // every mode below 1500 Hz
//! mfb::write(&body, std::path::Path::new("middle.mfb"))?;
//! let stiffer = body.with_material(2e5, 1050.0)?;        // no re-solve (fitting loops)
//! println!("{} modes, {:.2} g, first elastic {:.1} Hz", body.n_modes(), 1e3 * body.mass_kg(),
//!          stiffer.orthonormal_frequencies_hz()[6]);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! Units are SI everywhere (m, kg, s, N, Pa); frequencies are in Hz at every user-facing
//! interface, and variables holding rad/s are called `omega`.

pub mod biodyn;
pub mod fe;
pub mod hand;
pub mod io;
pub mod mbs;
pub mod mesh;
pub mod modal;
