//! Flexible bodies from Craig–Bampton `.mfb` files (filled in once the `cb` branch lands).

use std::path::Path;
use std::sync::Arc;

use super::bodies::FlexBody;
use super::{MbsError, Result};

/// Loads a flexible body from a `.mfb` file.
pub fn load_mfb(body: &str, path: &Path) -> Result<Arc<FlexBody>> {
    Err(MbsError::Flexible {
        body: body.to_string(),
        message: format!(
            "cannot load {}: `.mfb` support needs the Craig–Bampton module",
            path.display()
        ),
    })
}
