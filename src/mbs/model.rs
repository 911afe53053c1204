//! Model files (TOML).

/// A model file.
#[derive(Clone, Debug)]
pub struct ModelFile {}
