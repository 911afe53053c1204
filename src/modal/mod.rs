//! Modal analysis: the complete eigen solution below a cutoff (block shift-invert Lanczos with
//! a Sturm/inertia proof of completeness). Craig–Bampton reduction will live beside it.

pub mod eigen;
pub(crate) mod lanczos;
pub mod ordering;
pub mod participation;
pub mod shift;
mod spmm;

pub use eigen::{EigenError, EigenOptions, ModeSelection, Modes};
pub use participation::{Participation, participation};
