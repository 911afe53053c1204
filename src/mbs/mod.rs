//! The combined rigid/flexible multibody solver: rigid, massless and reduced flexible bodies,
//! joints, force elements and contact, with statics, linearisation, modes, frequency response
//! and time integration.
//!
//! A [`System`] holds bodies (ground, rigid, massless, flexible Craig–Bampton bodies in the
//! floating frame of reference), markers (named frames fixed on bodies, or the interface nodes
//! of a flexible body), joints (one generic joint with a per-axis lock mask and thin presets:
//! fixed, revolute, universal/cardan, prismatic, spherical; linear spring-dampers on free axes
//! are the joint torques/forces), force elements (translational spring-damper, 6D bushing,
//! point forces/torques with constant, harmonic, tabulated or swept-sine signals, gravity) and
//! penalty contacts of a rigid cylinder (the handle) with spheres/cylinders on bodies. It is
//! assembled once; the analyses borrow it:
//!
//! - [`statics`]: Newton with a backtracking line search on the constrained equilibrium;
//! - [`linearise`]: M, C, K at the equilibrium on independent coordinates (constraints
//!   eliminated by a null-space basis);
//! - [`modes`]: natural frequencies, damping ratios and mode shapes of the assembled system;
//! - [`frf`]: frequency responses (receptance, mobility, accelerance, impedance, apparent mass,
//!   apparent stiffness) by one complex solve per frequency, parallel over frequencies, with
//!   each flexible body's modal coordinates condensed onto its interfaces per frequency;
//! - [`integrate`]: generalised-α (Chung–Hulbert) time integration, index 3 with Lagrange
//!   multipliers and a Lie-group rotation update; flexible bodies with the full
//!   floating-frame inertia of [`ffr`] (Shabana's invariants I1–I9).
//!
//! Model files (TOML, [`model`]) describe all of it; [`run`] executes a model file's analyses
//! (the `modalflex run` command).
//!
//! # Coordinates
//! Every moving body has six coordinates: the position of its centre of mass in world axes
//! (m) and a rotation increment in its own body axes (rad), `R ← R·exp([δθ]×)`. A flexible
//! body's reference frame sits at its centre of mass (the orthonormal elastic modes are
//! mass-orthogonal to the rigid modes, so this frame is a mean-axis frame and the centre of
//! mass does not move with deformation); its elastic coordinates ξ (one per elastic
//! orthonormal mode, √kg·m) come on top, and each interface carries six *interface
//! coordinates* w = X_b ξ (its elastic displacement and small rotation in body axes) through
//! which every element that acts on the interface sees the body. Linear solves eliminate ξ
//! exactly with the diagonal modal block (`solve.rs`), so a flexible body costs
//! O(n_interface²·n_modes), not O((n_interface + n_modes)³).
//!
//! Units: SI everywhere (m, kg, s, N, N·m, rad); frequencies in Hz at every user interface.

// `!(x > 0.0)` is used on purpose throughout `mbs`: it also rejects NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod bodies;
pub mod contact;
pub(crate) mod dense;
pub mod ffr;
pub mod flexible;
pub mod forces;
pub mod frf;
pub mod integrate;
pub mod joints;
pub mod kinematics;
pub mod linearise;
pub mod model;
pub mod modes;
pub mod run;
pub(crate) mod solve;
pub mod statics;
pub mod system;

pub use bodies::{Body, BodyKind, MassProperties, Shape};
pub use contact::{Contact, ContactLaw, ContactShape};
pub use forces::{Bushing, ForceElement, PointLoad, Signal, SpringDamper};
pub use frf::{FrfOptions, FrfQuantity, FrfResult};
pub use integrate::{IntegratorOptions, Transient, TransientOutput};
pub use joints::{Axis, Joint, JointSpring};
pub use linearise::LinearModel;
pub use model::ModelFile;
pub use modes::SystemModes;
pub use statics::{StaticOptions, StaticResult};
pub use system::{MarkerId, State, System, SystemBuilder};

use std::path::PathBuf;

/// The one error type of the multibody module. Messages name the body, marker, joint, force,
/// file or key at fault.
#[derive(Debug, thiserror::Error)]
pub enum MbsError {
    /// A file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// File.
        path: PathBuf,
        /// Underlying error.
        #[source]
        source: std::io::Error,
    },
    /// An output file could not be written (nothing half-written is left behind).
    #[error(transparent)]
    Write(#[from] crate::io::WriteError),
    /// A model file does not parse (unknown key, wrong type, missing key), with its location.
    #[error("{path}: {message}")]
    Parse {
        /// Model file.
        path: PathBuf,
        /// The TOML parser's message (names the key and line).
        message: String,
    },
    /// A name that refers to nothing (body, marker, joint, force, interface).
    #[error("unknown {what} `{name}`{context}")]
    UnknownName {
        /// Kind of thing (`body`, `marker`, …).
        what: &'static str,
        /// The name given.
        name: String,
        /// Where it was used (e.g. " in joint `pivot`").
        context: String,
    },
    /// Two things of one kind share a name.
    #[error("duplicate {what} name `{name}`")]
    DuplicateName {
        /// Kind of thing.
        what: &'static str,
        /// The name.
        name: String,
    },
    /// A physical parameter out of range (non-positive mass, non-SPD inertia, …).
    #[error("{item}: {message}")]
    InvalidParameter {
        /// Item at fault, e.g. "body `m1`" or "joint `mcp`".
        item: String,
        /// What is wrong.
        message: String,
    },
    /// A joint's markers violate its locked axes at assembly.
    #[error("joint `{joint}` is not assembled: {message}")]
    NotAssembled {
        /// Joint name.
        joint: String,
        /// Which axis and by how much.
        message: String,
    },
    /// The static tangent is singular along a free motion that nothing restrains.
    #[error("statics: {motion} is unrestrained (the tangent stiffness is singular there)")]
    Unrestrained {
        /// Description of the free motion, e.g. "body `m2` translation along x".
        motion: String,
    },
    /// Newton did not converge.
    #[error(
        "{analysis} did not converge in {iterations} iterations: residual {residual:e} (tolerance {tolerance:e}){hint}"
    )]
    NoConvergence {
        /// Analysis (`statics`, `time step at t = …`).
        analysis: String,
        /// Iterations done.
        iterations: usize,
        /// Final residual norm (N, N·m).
        residual: f64,
        /// Requested tolerance.
        tolerance: f64,
        /// Extra advice.
        hint: String,
    },
    /// A numerical failure (singular system, failed eigen-solve).
    #[error("numerical failure: {0}")]
    Numerical(String),
    /// A flexible body could not be loaded or reduced.
    #[error("flexible body `{body}`: {message}")]
    Flexible {
        /// Body name.
        body: String,
        /// What failed.
        message: String,
    },
    /// Invalid analysis request.
    #[error("{0}")]
    InvalidInput(String),
}

/// Result alias of the multibody module.
pub type Result<T> = std::result::Result<T, MbsError>;

/// Shorthand for an [`MbsError::InvalidParameter`].
pub(crate) fn invalid(item: impl Into<String>, message: impl Into<String>) -> MbsError {
    MbsError::InvalidParameter {
        item: item.into(),
        message: message.into(),
    }
}
