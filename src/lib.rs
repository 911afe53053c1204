//! # modalflex
//!
//! Modally reduced flexible bodies for multibody dynamics, built first for hand-arm vibration
//! research: tetrahedral meshes of wobbling masses, linear-elastic FE assembly (Tet4/Tet10),
//! the complete modal solution below a cutoff with a Sturm-count proof, and the biodynamics
//! toolkit (impedance, apparent mass, lumped finger models, fitting).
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
