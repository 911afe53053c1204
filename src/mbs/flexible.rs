//! Flexible bodies from Craig–Bampton reductions (`modal::ReducedBody`, `.mfb` files, or a
//! `ReductionSpec` embedded in a model and reduced on `run` or taken from a cache whose
//! provenance matches).
//!
//! The solver's [`FlexBody`] keeps, from the orthonormal basis X of the reduced body
//! (q = Xξ, XᵀM_rX = I, XᵀK_rX = diag λ): the elastic columns' interface rows Φ (the first
//! 6·n_i rows of X for columns 6..n_r), their eigenvalues λ_j and damping coefficients
//! c_j = 2ζ_jω_j, the loss factor, and the mass properties. The six rigid columns are the
//! motion of the mean-axis frame (the body's centre-of-mass frame), so at rest the floating
//! frame body and the CB superelement are the same linear system (tests `mbs_flexible`).
//! The rigid-mode part of Rayleigh damping (α, which damps rigid motion) is not applied to
//! the frame: use α = 0 for a floating body (the `cb` docs recommend the same).

use std::path::Path;
use std::sync::{Arc, OnceLock};

use faer::Mat;
use nalgebra::{Matrix3, Vector3};

use super::bodies::{FlexBody, MassProperties, ReducedSource};
use super::{MbsError, Result};
use crate::modal::reduced::ReducedBody;

/// Converts a reduced body; `body` names it in errors, `source` describes where it came from.
/// The solver keeps a copy of the reduced body (when it has shape moments) for the full
/// floating-frame inertia of time integration, computed from its invariants on first use;
/// [`from_reduced_arc`] shares it instead of copying.
pub fn from_reduced(body: &str, rb: &ReducedBody, source: &str) -> Result<FlexBody> {
    let keep = rb.shape_moments().map(|_| Arc::new(rb.clone()));
    convert(body, rb, source, keep)
}

/// As [`from_reduced`], sharing the reduced body (no copy).
pub fn from_reduced_arc(body: &str, rb: Arc<ReducedBody>, source: &str) -> Result<FlexBody> {
    let keep = rb.shape_moments().map(|_| rb.clone());
    convert(body, &rb, source, keep)
}

fn convert(
    body: &str,
    rb: &ReducedBody,
    source: &str,
    keep: Option<Arc<ReducedBody>>,
) -> Result<FlexBody> {
    let err = |m: String| MbsError::Flexible {
        body: body.to_string(),
        message: m,
    };
    if rb.n_rigid() != 6 {
        return Err(err(format!(
            "the reduced body has {} rigid modes; a floating body needs 6 (was it reduced from a grounded model?)",
            rb.n_rigid()
        )));
    }
    let itfs = rb.interfaces();
    if itfs.is_empty() {
        return Err(err("the reduced body has no interfaces".into()));
    }
    let nb = 6 * itfs.len();
    let x = rb.orthonormal_basis();
    let lam_all = rb.orthonormal_eigenvalues();
    let c_all = rb.modal_damping_coefficients();
    let nr = lam_all.len();
    let ne = nr - 6;
    let phi = Mat::from_fn(nb, ne, |i, j| x[(i, 6 + j)]);
    let lambda: Vec<f64> = lam_all[6..].to_vec();
    if let Some(j) = lambda.iter().position(|l| !(*l > 0.0)) {
        return Err(err(format!(
            "elastic orthonormal eigenvalue #{j} is {} (not positive)",
            lambda[j]
        )));
    }
    let zeta: Vec<f64> = (0..ne)
        .map(|j| c_all[6 + j] / (2.0 * lambda[j].sqrt()))
        .collect();
    let com = rb.center_of_mass();
    let j = rb.inertia_about_com();
    Ok(FlexBody {
        mass: MassProperties {
            mass: rb.mass_kg(),
            com: Vector3::from(com),
            inertia: Matrix3::from_fn(|a, b| 0.5 * (j[a][b] + j[b][a])),
        },
        interface_names: itfs.iter().map(|i| i.name.clone()).collect(),
        interface_positions: itfs.iter().map(|i| Vector3::from(i.position)).collect(),
        lambda,
        zeta,
        loss_factor: rb.loss_factor(),
        phi,
        source: source.to_string(),
        reduced: ReducedSource(keep),
        ffr: OnceLock::new(),
    })
}

/// Loads a flexible body from a `.mfb` file.
pub fn load_mfb(body: &str, path: &Path) -> Result<Arc<FlexBody>> {
    let rb = crate::modal::mfb::read(
        path,
        &crate::modal::mfb::ReadOptions {
            shapes: false,
            verify: true,
        },
    )
    .map_err(|e| MbsError::Flexible {
        body: body.to_string(),
        message: format!("cannot read {}: {e}", path.display()),
    })?;
    Ok(Arc::new(from_reduced_arc(
        body,
        Arc::new(rb),
        &path.display().to_string(),
    )?))
}
