//! Modal analysis: the complete eigen solution below a cutoff (block shift-invert Lanczos with
//! a Sturm/inertia proof of completeness), and Craig–Bampton flexible bodies built on it:
//! interfaces with spiders ([`interface`]), the reduction ([`craig_bampton`]), the reduced
//! body with its orthonormal basis, damping, mass properties and inertia invariants
//! ([`reduced`], [`damping`]).

pub mod build;
pub mod bundle;
pub mod craig_bampton;
pub mod damping;
pub mod eigen;
pub mod frf;
pub mod interface;
pub(crate) mod lanczos;
pub mod mfb;
pub mod ordering;
pub mod participation;
pub mod reduced;
pub mod shift;
mod spmm;
pub mod truncation;

pub use craig_bampton::{CbError, CbOptions};
pub use damping::Damping;
pub use eigen::{EigenError, EigenOptions, ModeSelection, Modes};
pub use interface::{InterfaceInfo, InterfaceSpec, Spider};
pub use participation::{Participation, participation};
pub use reduced::ReducedBody;
