//! Isotropic linear-elastic material.

use super::FeError;
use serde::{Deserialize, Serialize};

/// Isotropic linear-elastic material: Young's modulus E (Pa), Poisson's ratio ν (–),
/// density ρ (kg/m³).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Material {
    /// Young's modulus E in Pa (> 0).
    pub youngs_modulus: f64,
    /// Poisson's ratio ν (-1 < ν < 0.5).
    pub poisson_ratio: f64,
    /// Mass density ρ in kg/m³ (> 0).
    pub density: f64,
}

impl Material {
    /// Builds a material after checking E > 0, ρ > 0 and -1 < ν < 0.5 (all finite).
    pub fn new(youngs_modulus: f64, poisson_ratio: f64, density: f64) -> Result<Self, FeError> {
        let m = Material {
            youngs_modulus,
            poisson_ratio,
            density,
        };
        m.validate()?;
        Ok(m)
    }

    /// Checks the physical ranges of the parameters.
    pub fn validate(&self) -> Result<(), FeError> {
        let bad = |name, value, reason| {
            Err(FeError::InvalidMaterial {
                name,
                value,
                reason,
            })
        };
        if !(self.youngs_modulus.is_finite() && self.youngs_modulus > 0.0) {
            return bad(
                "youngs",
                self.youngs_modulus,
                "Young's modulus must be positive and finite (Pa)",
            );
        }
        if !(self.density.is_finite() && self.density > 0.0) {
            return bad(
                "density",
                self.density,
                "density must be positive and finite (kg/m^3)",
            );
        }
        if !self.poisson_ratio.is_finite() || self.poisson_ratio >= 0.5 {
            return bad(
                "poisson",
                self.poisson_ratio,
                "Poisson's ratio must be below 0.5 (0.5 is incompressible and not representable by a displacement formulation)",
            );
        }
        if self.poisson_ratio <= -1.0 {
            return bad(
                "poisson",
                self.poisson_ratio,
                "Poisson's ratio must be above -1",
            );
        }
        Ok(())
    }

    /// Shear modulus G = E / (2(1+ν)) in Pa.
    pub fn shear_modulus(&self) -> f64 {
        self.youngs_modulus / (2.0 * (1.0 + self.poisson_ratio))
    }

    /// First Lamé parameter λ = Eν / ((1+ν)(1-2ν)) in Pa.
    pub fn lame_lambda(&self) -> f64 {
        let nu = self.poisson_ratio;
        self.youngs_modulus * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))
    }
}
