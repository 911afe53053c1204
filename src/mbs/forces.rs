//! Force elements: translational spring-damper along the line between two markers, 6D
//! bushing (diagonal per marker axis or full 6×6), point forces and torques with constant,
//! harmonic, tabulated or swept-sine signals. Gravity is a system setting.

use nalgebra::{SMatrix, SVector, Vector3};
use std::f64::consts::PI;

use super::system::MarkerId;
use super::{Result, invalid};

/// A scalar time signal (unit of the load it scales).
#[derive(Clone, Debug, PartialEq)]
pub enum Signal {
    /// Constant value.
    Constant(f64),
    /// A sin(2π f t + φ).
    Harmonic {
        /// Amplitude.
        amplitude: f64,
        /// Frequency, Hz.
        freq_hz: f64,
        /// Phase, degrees.
        phase_deg: f64,
    },
    /// Linear interpolation in a table (held constant outside it).
    Table {
        /// Strictly increasing times, s.
        t_s: Vec<f64>,
        /// Values.
        values: Vec<f64>,
    },
    /// Linear sine sweep A sin(2π(f₀ t + (f₁ − f₀) t²/(2T))) for 0 ≤ t ≤ T, zero after.
    Chirp {
        /// Amplitude.
        amplitude: f64,
        /// Start frequency, Hz.
        f0_hz: f64,
        /// End frequency, Hz.
        f1_hz: f64,
        /// Sweep duration T, s.
        duration_s: f64,
    },
}

impl Signal {
    /// Value at time t (s).
    pub fn value(&self, t: f64) -> f64 {
        match self {
            Signal::Constant(v) => *v,
            Signal::Harmonic {
                amplitude,
                freq_hz,
                phase_deg,
            } => amplitude * (2.0 * PI * freq_hz * t + phase_deg.to_radians()).sin(),
            Signal::Table { t_s, values } => {
                if t <= t_s[0] {
                    return values[0];
                }
                let n = t_s.len();
                if t >= t_s[n - 1] {
                    return values[n - 1];
                }
                let i = t_s.partition_point(|x| *x <= t);
                let (t0, t1) = (t_s[i - 1], t_s[i]);
                values[i - 1] + (values[i] - values[i - 1]) * (t - t0) / (t1 - t0)
            }
            Signal::Chirp {
                amplitude,
                f0_hz,
                f1_hz,
                duration_s,
            } => {
                if t < 0.0 || t > *duration_s {
                    0.0
                } else {
                    let ph = f0_hz * t + (f1_hz - f0_hz) * t * t / (2.0 * duration_s);
                    amplitude * (2.0 * PI * ph).sin()
                }
            }
        }
    }

    /// The value at t = 0 that holds in the static equilibrium: constants only (harmonic,
    /// swept and tabulated signals are dynamic loads and do not enter statics, except a table's
    /// first value).
    pub fn static_value(&self) -> f64 {
        match self {
            Signal::Constant(v) => *v,
            Signal::Table { values, .. } => values[0],
            _ => 0.0,
        }
    }

    /// Validates the parameters; `item` names the load.
    pub fn validate(&self, item: &str) -> Result<()> {
        let fin = |v: f64, what: &str| -> Result<()> {
            if v.is_finite() {
                Ok(())
            } else {
                Err(invalid(item, format!("{what} is not finite")))
            }
        };
        match self {
            Signal::Constant(v) => fin(*v, "value"),
            Signal::Harmonic {
                amplitude,
                freq_hz,
                phase_deg,
            } => {
                fin(*amplitude, "amplitude")?;
                fin(*phase_deg, "phase_deg")?;
                if !(freq_hz.is_finite() && *freq_hz > 0.0) {
                    return Err(invalid(
                        item,
                        format!("freq_hz must be positive, got {freq_hz}"),
                    ));
                }
                Ok(())
            }
            Signal::Table { t_s, values } => {
                if t_s.is_empty() || t_s.len() != values.len() {
                    return Err(invalid(
                        item,
                        format!(
                            "table needs equally many (>= 1) times and values, got {} and {}",
                            t_s.len(),
                            values.len()
                        ),
                    ));
                }
                for k in 0..t_s.len() {
                    fin(t_s[k], "table time")?;
                    fin(values[k], "table value")?;
                    if k > 0 && t_s[k] <= t_s[k - 1] {
                        return Err(invalid(
                            item,
                            format!("table times must increase strictly (entry #{k})"),
                        ));
                    }
                }
                Ok(())
            }
            Signal::Chirp {
                amplitude,
                f0_hz,
                f1_hz,
                duration_s,
            } => {
                fin(*amplitude, "amplitude")?;
                if !(*f0_hz >= 0.0 && *f1_hz > 0.0 && *duration_s > 0.0) {
                    return Err(invalid(
                        item,
                        "chirp needs f0_hz >= 0, f1_hz > 0 and duration_s > 0",
                    ));
                }
                Ok(())
            }
        }
    }
}

/// Translational spring-damper along the line between two marker origins:
/// tension f = k (l − l₀) + c l̇ pulls the markers together (l > 0 required).
#[derive(Clone, Debug, PartialEq)]
pub struct SpringDamper {
    /// Unique name.
    pub name: String,
    /// First marker.
    pub i: MarkerId,
    /// Second marker.
    pub j: MarkerId,
    /// Stiffness, N/m.
    pub stiffness: f64,
    /// Damping, N·s/m.
    pub damping: f64,
    /// Free length l₀, m (None: the length at assembly).
    pub free_length: Option<f64>,
}

/// 6D bushing: f_s = −K (s − s₀) − C ṡ on the relative coordinates s of marker j in marker i
/// (translations in i's axes, Bryant angles), K and C 6×6 (diagonal or full).
#[derive(Clone, Debug, PartialEq)]
pub struct Bushing {
    /// Unique name.
    pub name: String,
    /// Marker i (A).
    pub i: MarkerId,
    /// Marker j (B).
    pub j: MarkerId,
    /// Stiffness, N/m (translations), N·m/rad (rotations), cross terms accordingly.
    pub stiffness: SMatrix<f64, 6, 6>,
    /// Damping, N·s/m, N·m·s/rad.
    pub damping: SMatrix<f64, 6, 6>,
    /// Neutral relative coordinates s₀ (None: the assembly position, i.e. unloaded there).
    pub neutral: Option<SVector<f64, 6>>,
}

impl Bushing {
    /// A bushing with diagonal stiffness and damping per marker axis
    /// [x, y, z, rx, ry, rz].
    pub fn diagonal(name: &str, i: MarkerId, j: MarkerId, k: [f64; 6], c: [f64; 6]) -> Self {
        Self {
            name: name.to_string(),
            i,
            j,
            stiffness: SMatrix::from_diagonal(&SVector::from(k)),
            damping: SMatrix::from_diagonal(&SVector::from(c)),
            neutral: None,
        }
    }
}

/// Frame in which a point load's direction is given.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LoadFrame {
    /// Fixed world direction.
    World,
    /// Direction fixed in the marker (a follower load).
    Marker,
}

/// A point force (N) or torque (N·m) at a marker: signal(t) × direction.
#[derive(Clone, Debug, PartialEq)]
pub struct PointLoad {
    /// Unique name.
    pub name: String,
    /// Marker it acts on.
    pub marker: MarkerId,
    /// Direction (scaled by the signal; need not be unit).
    pub direction: Vector3<f64>,
    /// Torque instead of force.
    pub torque: bool,
    /// Frame of `direction`.
    pub frame: LoadFrame,
    /// Time signal.
    pub signal: Signal,
}

/// A force element.
#[derive(Clone, Debug, PartialEq)]
pub enum ForceElement {
    /// Translational spring-damper.
    SpringDamper(SpringDamper),
    /// 6D bushing.
    Bushing(Bushing),
    /// Point force or torque.
    Load(PointLoad),
}

impl ForceElement {
    /// Element name.
    pub fn name(&self) -> &str {
        match self {
            ForceElement::SpringDamper(s) => &s.name,
            ForceElement::Bushing(b) => &b.name,
            ForceElement::Load(l) => &l.name,
        }
    }

    /// Validates values; messages name the element.
    pub fn validate(&self) -> Result<()> {
        let item = format!("force `{}`", self.name());
        match self {
            ForceElement::SpringDamper(s) => {
                for (w, v) in [("stiffness", s.stiffness), ("damping", s.damping)] {
                    if !(v.is_finite() && v >= 0.0) {
                        return Err(invalid(item, format!("{w} must be >= 0, got {v}")));
                    }
                }
                if let Some(l) = s.free_length
                    && !(l.is_finite() && l >= 0.0)
                {
                    return Err(invalid(item, format!("free_length must be >= 0, got {l}")));
                }
                Ok(())
            }
            ForceElement::Bushing(b) => {
                for (w, m) in [("stiffness", &b.stiffness), ("damping", &b.damping)] {
                    if !m.iter().all(|v| v.is_finite()) {
                        return Err(invalid(item, format!("{w} matrix is not finite")));
                    }
                    if (m - m.transpose()).abs().max() > 1e-12 * m.abs().max().max(1e-300) {
                        return Err(invalid(item, format!("{w} matrix must be symmetric")));
                    }
                    let ev = m.symmetric_eigenvalues();
                    if ev.min() < -1e-12 * m.abs().max() {
                        return Err(invalid(
                            item,
                            format!("{w} matrix must be positive semi-definite"),
                        ));
                    }
                }
                Ok(())
            }
            ForceElement::Load(l) => {
                if !l.direction.iter().all(|v| v.is_finite()) {
                    return Err(invalid(item, "direction is not finite"));
                }
                l.signal.validate(&item)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn signals() {
        let t = Signal::Table {
            t_s: vec![0.0, 1.0, 3.0],
            values: vec![0.0, 2.0, 0.0],
        };
        assert_eq!(t.value(0.5), 1.0);
        assert_eq!(t.value(2.0), 1.0);
        assert_eq!(t.value(9.0), 0.0);
        let h = Signal::Harmonic {
            amplitude: 2.0,
            freq_hz: 1.0,
            phase_deg: 90.0,
        };
        assert!((h.value(0.0) - 2.0).abs() < 1e-15);
        let c = Signal::Chirp {
            amplitude: 1.0,
            f0_hz: 10.0,
            f1_hz: 20.0,
            duration_s: 1.0,
        };
        // Instantaneous frequency f0 + (f1 - f0) t / T: zero crossings every 1/(2f).
        assert!(c.value(0.0).abs() < 1e-15 && c.value(2.0) == 0.0);
        let bad = Signal::Table {
            t_s: vec![0.0, 0.0],
            values: vec![1.0, 2.0],
        };
        assert!(
            bad.validate("force `f`")
                .unwrap_err()
                .to_string()
                .contains("force `f`")
        );
    }
}
