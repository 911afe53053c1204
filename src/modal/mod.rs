//! Modal analysis: the complete eigen solution below a cutoff (block shift-invert Lanczos with
//! a Sturm/inertia proof of completeness). Craig–Bampton reduction will live beside it.

pub mod eigen;
