//! The hand model: anthropometric parameters, the 32-body hand and the
//! middle-finger impedance rig, built as multibody models for the rigid and the flexible
//! (Craig–Bampton) wobbling-mass variants.
//!
//! Arrows point down the pipeline: `hand` builds `mbs` models; `mbs` never imports `hand`.

pub mod build;
pub mod compare;
pub mod geometry;
pub mod grip;
pub mod params;
pub mod population;

pub use params::{HandParams, ParamError, ParamSpec, schema};
