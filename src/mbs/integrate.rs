//! Time integration (generalised-α) — see `integrate` docs once implemented.

/// Integrator settings.
#[derive(Clone, Debug)]
pub struct IntegratorOptions {}

/// A transient result.
#[derive(Clone, Debug)]
pub struct Transient {}

/// A transient output definition.
#[derive(Clone, Debug)]
pub struct TransientOutput {}
