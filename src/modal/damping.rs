//! Damping of a reduced body, defined per orthonormal mode (the ADAMS/Flex convention).
//!
//! Every model gives each orthonormalised mode j (eigenvalue λ_j = ω_j², frequency f_j) a
//! modal damping coefficient c_j = 2 ζ_j ω_j (1/s); the body's damping matrix in
//! Craig–Bampton coordinates is C_r = M_r X diag(c_j) Xᵀ M_r (X the M_r-orthonormal basis),
//! so the body is exactly diagonal in the orthonormal coordinates.
//!
//! - [`Damping::ConstantRatio`]: ζ_j = ratio for every elastic mode.
//! - [`Damping::BandTable`]: ζ_j = the ratio of the first band with f_j < `up_to_hz`; modes
//!   above the last limit take the last band's ratio.
//! - [`Damping::Rayleigh`]: C = αM + βK, i.e. c_j = α + βλ_j for *every* mode — the rigid
//!   modes too (c = α), so that C_r = αM_r + βK_r exactly, the Galerkin projection of the
//!   full model's αM + βK. ζ_j = c_j / (2ω_j) is reported for the elastic modes. A
//!   free-floating body should use α = 0 (mass-proportional damping damps rigid motion,
//!   i.e. it acts like dampers to ground).
//! - [`Damping::LossFactor`]: structural damping K → K(1 + iη), frequency domain only;
//!   c_j = 0 (there is no exact time-domain counterpart; ζ = η/2 is the equivalent viscous
//!   ratio at resonance, if a time integrator needs one).
//!
//! For the constant ratio and the band table the rigid modes get c = 0. The default is
//! [`Damping::default`]: a constant ratio of [`DEFAULT_DAMPING_RATIO`], stated in every
//! summary — never the commercial 1 %/10 %/100 % table silently.

use serde::{Deserialize, Serialize};

/// The default modal damping ratio (5 %): a placeholder for soft tissue, to be fitted to
/// measured impedance phase (no finite-element damping ratio of finger tissue was found in
/// the literature read, `notes/hand-anthropometry.md` §3).
pub const DEFAULT_DAMPING_RATIO: f64 = 0.05;

/// One band of a damping table: modes with frequency below `up_to_hz` (and above the
/// previous band's limit) get `ratio`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DampingBand {
    /// Upper frequency limit of the band (Hz, exclusive).
    pub up_to_hz: f64,
    /// Damping ratio ζ of the modes in the band (fraction of critical).
    pub ratio: f64,
}

/// The damping model of a reduced body (see the module docs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "model", rename_all = "snake_case", deny_unknown_fields)]
pub enum Damping {
    /// The same ratio ζ for every elastic mode.
    ConstantRatio {
        /// ζ (fraction of critical, ≥ 0).
        ratio: f64,
    },
    /// Ratios by frequency band (limits ascending).
    BandTable {
        /// The bands.
        bands: Vec<DampingBand>,
    },
    /// Rayleigh damping C = αM + βK.
    Rayleigh {
        /// α (1/s).
        alpha: f64,
        /// β (s).
        beta: f64,
    },
    /// Structural damping K(1 + iη) (frequency domain).
    LossFactor {
        /// η (≥ 0).
        eta: f64,
    },
}

impl Default for Damping {
    fn default() -> Self {
        Damping::ConstantRatio {
            ratio: DEFAULT_DAMPING_RATIO,
        }
    }
}

/// A damping parameter out of range.
#[derive(Debug, thiserror::Error)]
#[error("invalid damping: {0}")]
pub struct DampingError(pub String);

impl Damping {
    /// Checks the parameters: ratios, α, β, η finite and ≥ 0; band limits positive and
    /// strictly ascending, at least one band.
    pub fn validate(&self) -> Result<(), DampingError> {
        let nonneg = |name: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(DampingError(format!(
                    "{name} = {v} must be finite and >= 0"
                )))
            }
        };
        match self {
            Damping::ConstantRatio { ratio } => nonneg("ratio", *ratio),
            Damping::BandTable { bands } => {
                if bands.is_empty() {
                    return Err(DampingError("a band table needs at least one band".into()));
                }
                let mut last = 0.0;
                for b in bands {
                    nonneg("ratio", b.ratio)?;
                    if !(b.up_to_hz.is_finite() && b.up_to_hz > last) {
                        return Err(DampingError(format!(
                            "band limits must be positive, finite and ascending; {} follows {last}",
                            b.up_to_hz
                        )));
                    }
                    last = b.up_to_hz;
                }
                Ok(())
            }
            Damping::Rayleigh { alpha, beta } => {
                nonneg("alpha", *alpha)?;
                nonneg("beta", *beta)
            }
            Damping::LossFactor { eta } => nonneg("eta", *eta),
        }
    }

    /// Modal damping coefficients c_j = 2ζ_jω_j (1/s) for eigenvalues λ_j (rad²/s²); the
    /// first `n_rigid` are rigid modes.
    pub fn coefficients(&self, eigenvalues: &[f64], n_rigid: usize) -> Vec<f64> {
        eigenvalues
            .iter()
            .enumerate()
            .map(|(j, &l)| {
                let w = l.max(0.0).sqrt();
                let rigid = j < n_rigid;
                match self {
                    Damping::ConstantRatio { ratio } if !rigid => 2.0 * ratio * w,
                    Damping::BandTable { bands } if !rigid => {
                        2.0 * band_ratio(bands, w / (2.0 * std::f64::consts::PI)) * w
                    }
                    Damping::Rayleigh { alpha, beta } => alpha + beta * l.max(0.0),
                    _ => 0.0,
                }
            })
            .collect()
    }

    /// Modal damping ratios ζ_j (rigid modes 0; Rayleigh: c_j / 2ω_j; loss factor: 0).
    pub fn ratios(&self, eigenvalues: &[f64], n_rigid: usize) -> Vec<f64> {
        self.coefficients(eigenvalues, n_rigid)
            .iter()
            .zip(eigenvalues)
            .enumerate()
            .map(|(j, (&c, &l))| {
                if j < n_rigid || l <= 0.0 {
                    0.0
                } else {
                    c / (2.0 * l.sqrt())
                }
            })
            .collect()
    }

    /// The structural loss factor η, if this is the loss-factor model.
    pub fn loss_factor(&self) -> Option<f64> {
        match self {
            Damping::LossFactor { eta } => Some(*eta),
            _ => None,
        }
    }

    /// One line for summaries, e.g. "constant modal ratio 0.05".
    pub fn describe(&self) -> String {
        match self {
            Damping::ConstantRatio { ratio } => format!("constant modal damping ratio {ratio}"),
            Damping::BandTable { bands } => {
                let b: Vec<String> = bands
                    .iter()
                    .map(|b| format!("{} below {} Hz", b.ratio, b.up_to_hz))
                    .collect();
                format!(
                    "modal damping table: {} (above: the last ratio)",
                    b.join(", ")
                )
            }
            Damping::Rayleigh { alpha, beta } => {
                format!("Rayleigh damping alpha = {alpha} 1/s, beta = {beta} s")
            }
            Damping::LossFactor { eta } => format!("structural loss factor eta = {eta}"),
        }
    }
}

fn band_ratio(bands: &[DampingBand], f_hz: f64) -> f64 {
    bands
        .iter()
        .find(|b| f_hz < b.up_to_hz)
        .or(bands.last())
        .map_or(0.0, |b| b.ratio)
}
