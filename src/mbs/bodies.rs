//! Bodies: ground, rigid bodies (mass and inertia given, or from a shape and a density),
//! massless bodies (coupling dummies, a handle without inertia) and flexible bodies (a
//! Craig–Bampton body in the floating frame of reference, see [`FlexBody`]).

use nalgebra::{Isometry3, Matrix3, Vector3};
use std::f64::consts::PI;
use std::sync::{Arc, OnceLock};

use super::ffr::FfrInertia;
use super::{Result, invalid};
use crate::modal::reduced::ReducedBody;

/// Mass properties: mass (kg), centre of mass in body axes (m), inertia about the centre of
/// mass in body axes (kg·m²).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MassProperties {
    /// Mass, kg.
    pub mass: f64,
    /// Centre of mass in the body frame, m.
    pub com: Vector3<f64>,
    /// Inertia tensor about the centre of mass, body axes, kg·m².
    pub inertia: Matrix3<f64>,
}

impl MassProperties {
    /// Checks mass > 0, finite values, a symmetric positive-definite inertia that satisfies the
    /// triangle inequalities of principal moments (I₁ + I₂ ≥ I₃); `item` names the body.
    pub fn validate(&self, item: &str) -> Result<()> {
        if !(self.mass.is_finite() && self.mass > 0.0) {
            return Err(invalid(
                item,
                format!("mass must be positive, got {} kg", self.mass),
            ));
        }
        if !self.com.iter().all(|v| v.is_finite()) {
            return Err(invalid(item, "centre of mass is not finite"));
        }
        let j = &self.inertia;
        let asym = (j - j.transpose()).abs().max();
        if !j.iter().all(|v| v.is_finite()) || asym > 1e-12 * j.abs().max().max(1e-300) {
            return Err(invalid(
                item,
                "inertia tensor must be finite and symmetric (kg·m²)",
            ));
        }
        let ev = j.symmetric_eigenvalues();
        let mut e: Vec<f64> = ev.iter().copied().collect();
        e.sort_by(f64::total_cmp);
        if !(e[0] > 0.0) {
            return Err(invalid(
                item,
                format!(
                    "inertia tensor is not positive definite (principal moments {:e}, {:e}, {:e} kg·m²)",
                    e[0], e[1], e[2]
                ),
            ));
        }
        if e[0] + e[1] < e[2] * (1.0 - 1e-9) {
            return Err(invalid(
                item,
                format!(
                    "principal moments {:e}, {:e}, {:e} kg·m² violate I1 + I2 >= I3 (no real body has them)",
                    e[0], e[1], e[2]
                ),
            ));
        }
        Ok(())
    }
}

/// Simple solid shapes for mass properties from a density. Each is centred at the body frame
/// origin; cylinders and tubes have their axis along body z.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    /// Solid cylinder of radius r and length L (m).
    Cylinder {
        /// Radius, m.
        radius: f64,
        /// Length along z, m.
        length: f64,
    },
    /// Tube (hollow cylinder) with outer and inner radius and length (m).
    Tube {
        /// Outer radius, m.
        outer_radius: f64,
        /// Inner (bore) radius, m.
        inner_radius: f64,
        /// Length along z, m.
        length: f64,
    },
    /// Box with edge lengths along x, y, z (m).
    Box {
        /// Edge lengths, m.
        size: [f64; 3],
    },
    /// Solid sphere of radius r (m).
    Sphere {
        /// Radius, m.
        radius: f64,
    },
}

impl Shape {
    /// Volume, m³.
    pub fn volume(&self) -> f64 {
        match *self {
            Shape::Cylinder { radius, length } => PI * radius * radius * length,
            Shape::Tube {
                outer_radius,
                inner_radius,
                length,
            } => PI * (outer_radius.powi(2) - inner_radius.powi(2)) * length,
            Shape::Box { size } => size[0] * size[1] * size[2],
            Shape::Sphere { radius } => 4.0 / 3.0 * PI * radius.powi(3),
        }
    }

    /// Mass properties for a uniform density (kg/m³); `item` names the body for errors.
    /// Formulas: cylinder I_zz = m r²/2, I_xx = m(3r² + L²)/12; tube I_zz = m(r_o² + r_i²)/2,
    /// I_xx = m(3(r_o² + r_i²) + L²)/12; box I_xx = m(l_y² + l_z²)/12; sphere 2/5 m r².
    pub fn mass_properties(&self, density: f64, item: &str) -> Result<MassProperties> {
        let pos = |v: f64, what: &str| -> Result<()> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(invalid(item, format!("{what} must be positive, got {v}")))
            }
        };
        pos(density, "density (kg/m^3)")?;
        let inertia = match *self {
            Shape::Cylinder { radius, length } => {
                pos(radius, "cylinder radius (m)")?;
                pos(length, "cylinder length (m)")?;
                let m = density * self.volume();
                let t = m * (3.0 * radius * radius + length * length) / 12.0;
                Matrix3::from_diagonal(&Vector3::new(t, t, m * radius * radius / 2.0))
            }
            Shape::Tube {
                outer_radius,
                inner_radius,
                length,
            } => {
                pos(outer_radius, "tube outer radius (m)")?;
                pos(length, "tube length (m)")?;
                if !(inner_radius >= 0.0 && inner_radius < outer_radius) {
                    return Err(invalid(
                        item,
                        format!(
                            "tube inner radius {inner_radius} m must lie in [0, outer radius {outer_radius} m)"
                        ),
                    ));
                }
                let m = density * self.volume();
                let r2 = outer_radius.powi(2) + inner_radius.powi(2);
                let t = m * (3.0 * r2 + length * length) / 12.0;
                Matrix3::from_diagonal(&Vector3::new(t, t, m * r2 / 2.0))
            }
            Shape::Box { size } => {
                for (k, s) in size.iter().enumerate() {
                    pos(*s, &format!("box edge {}", ["x", "y", "z"][k]))?;
                }
                let m = density * self.volume();
                let [a, b, c] = size;
                Matrix3::from_diagonal(&Vector3::new(
                    m * (b * b + c * c) / 12.0,
                    m * (a * a + c * c) / 12.0,
                    m * (a * a + b * b) / 12.0,
                ))
            }
            Shape::Sphere { radius } => {
                pos(radius, "sphere radius (m)")?;
                let m = density * self.volume();
                Matrix3::from_diagonal_element(0.4 * m * radius * radius)
            }
        };
        Ok(MassProperties {
            mass: density * self.volume(),
            com: Vector3::zeros(),
            inertia,
        })
    }
}

/// A Craig–Bampton body in the floating frame of reference, reduced to what the solver
/// needs (built from a `modal::ReducedBody` by [`super::flexible::from_reduced`]).
///
/// The frame sits at the body's centre of mass with the mesh axes. Its six rigid motions are
/// those of a rigid body with [`FlexBody::mass`]; the elastic coordinates ξ_j are the elastic
/// orthonormal modes (X ᵀ M_r X = I, Xᵀ K_r X = diag λ), mass-orthogonal to the rigid modes,
/// so the frame is a mean-axis frame: translation-elastic and rotation-elastic inertia
/// coupling vanish at the undeformed state (Shabana's invariants I³ = I⁴ = 0), and linearised
/// at rest the body is exactly the CB superelement.
///
/// Time integration uses the full floating-frame inertia (deformation-dependent inertia,
/// centrifugal and Coriolis coupling: invariants I1–I9, see [`super::ffr`]) computed on
/// first use from the reduced body's invariants ([`FlexBody::ffr_inertia`]). A body without
/// invariants (lumped or rotational-DOF mass, a bundle without shapes) falls back to the
/// partial coupling (rigid inertia of the frame + unit modal mass), and the transient says
/// so.
#[derive(Clone, Debug)]
pub struct FlexBody {
    /// Mass properties of the undeformed body in mesh axes (centre of mass in the mesh frame).
    pub mass: MassProperties,
    /// Interface names, in CB order.
    pub interface_names: Vec<String>,
    /// Interface node positions in the mesh frame, m.
    pub interface_positions: Vec<Vector3<f64>>,
    /// Eigenvalues λ_j of the elastic orthonormal modes, rad²/s².
    pub lambda: Vec<f64>,
    /// Viscous modal damping ratio ζ_j of each elastic mode.
    pub zeta: Vec<f64>,
    /// Structural loss factor η (frequency domain only: λ → λ(1 + iη)).
    pub loss_factor: Option<f64>,
    /// Interface rows of the elastic modes: 6·n_interfaces × n_elastic (row 6i..6i+3 the
    /// translation of interface i in mesh axes, 6i+3..6i+6 its small rotation), per unit ξ.
    pub phi: faer::Mat<f64>,
    /// Where the body came from (file, cache), for reports.
    pub source: String,
    /// The reduced body whose invariants give the full floating-frame inertia.
    pub(crate) reduced: ReducedSource,
    /// The floating-frame inertia, computed on first use (or why there is none).
    pub(crate) ffr: OnceLock<std::result::Result<Arc<FfrInertia>, String>>,
}

/// The reduced body a [`FlexBody`] keeps for its invariants (printed as a summary).
#[derive(Clone, Default)]
pub(crate) struct ReducedSource(pub Option<Arc<ReducedBody>>);

impl std::fmt::Debug for ReducedSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.0 {
            Some(rb) => write!(f, "ReducedBody({} coordinates)", rb.n_coordinates()),
            None => write!(f, "None"),
        }
    }
}

impl FlexBody {
    /// Number of elastic coordinates.
    pub fn n_modes(&self) -> usize {
        self.lambda.len()
    }
    /// Number of interfaces.
    pub fn n_interfaces(&self) -> usize {
        self.interface_names.len()
    }
    /// The full floating-frame inertia (computed on first use from the reduced body's
    /// invariants, which may take seconds for thousands of modes), or why there is none.
    pub fn ffr_inertia(&self) -> std::result::Result<&FfrInertia, &str> {
        self.ffr
            .get_or_init(|| match &self.reduced.0 {
                Some(rb) => {
                    FfrInertia::new(rb.clone(), self.mass.com, self.n_modes()).map(Arc::new)
                }
                None => Err("the body was not built from a reduced body with invariants".into()),
            })
            .as_ref()
            .map(|a| a.as_ref())
            .map_err(|e| e.as_str())
    }

    /// Checks shapes and values; `item` names the body.
    pub fn validate(&self, item: &str) -> Result<()> {
        self.mass.validate(item)?;
        let (ni, ne) = (self.n_interfaces(), self.n_modes());
        if self.interface_positions.len() != ni || ni == 0 {
            return Err(invalid(
                item,
                "a flexible body needs at least one interface",
            ));
        }
        if self.phi.nrows() != 6 * ni || self.phi.ncols() != ne || self.zeta.len() != ne {
            return Err(invalid(
                item,
                format!(
                    "inconsistent modal data: phi {}x{}, {} eigenvalues, {} damping ratios, {} interfaces",
                    self.phi.nrows(),
                    self.phi.ncols(),
                    ne,
                    self.zeta.len(),
                    ni
                ),
            ));
        }
        if let Some(j) = self
            .lambda
            .iter()
            .position(|l| !(l.is_finite() && *l > 0.0))
        {
            return Err(invalid(
                item,
                format!(
                    "elastic eigenvalue #{j} = {} must be positive",
                    self.lambda[j]
                ),
            ));
        }
        if let Some(j) = self.zeta.iter().position(|z| !(z.is_finite() && *z >= 0.0)) {
            return Err(invalid(
                item,
                format!("damping ratio of mode #{j} = {} must be >= 0", self.zeta[j]),
            ));
        }
        if let Some(eta) = self.loss_factor
            && !(eta.is_finite() && eta >= 0.0)
        {
            return Err(invalid(item, format!("loss factor {eta} must be >= 0")));
        }
        Ok(())
    }
}

/// What a body is.
#[derive(Clone, Debug)]
pub enum BodyKind {
    /// The fixed world (exactly one, index 0).
    Ground,
    /// A rigid body with its mass properties.
    Rigid(MassProperties),
    /// A massless body (no inertia at all): its motion is set by the elements on it. Allowed
    /// only where something restrains every motion (coupling dummies, a handle without
    /// inertia rigidly fixed to a finger).
    Massless,
    /// A flexible body.
    Flexible(Arc<FlexBody>),
}

/// A body: name, kind and initial placement of its body frame in world.
#[derive(Clone, Debug)]
pub struct Body {
    /// Unique name.
    pub name: String,
    /// Kind and mass data.
    pub kind: BodyKind,
    /// Initial pose of the body frame (for flexible bodies: the mesh frame) in world.
    pub placement: Isometry3<f64>,
}

impl Body {
    /// Centre of mass in the body frame (zero for ground and massless bodies).
    pub fn com(&self) -> Vector3<f64> {
        match &self.kind {
            BodyKind::Rigid(mp) => mp.com,
            BodyKind::Flexible(f) => f.mass.com,
            _ => Vector3::zeros(),
        }
    }
    /// Mass and inertia about the centre of mass (zero for ground and massless bodies).
    pub fn mass_inertia(&self) -> (f64, Matrix3<f64>) {
        match &self.kind {
            BodyKind::Rigid(mp) => (mp.mass, mp.inertia),
            BodyKind::Flexible(f) => (f.mass.mass, f.mass.inertia),
            _ => (0.0, Matrix3::zeros()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shape_mass_properties() {
        let c = Shape::Cylinder {
            radius: 0.01,
            length: 0.1,
        }
        .mass_properties(1000.0, "c")
        .unwrap();
        let m = 1000.0 * PI * 1e-4 * 0.1;
        assert!((c.mass - m).abs() < 1e-15);
        assert!((c.inertia[(2, 2)] - m * 1e-4 / 2.0).abs() < 1e-18);
        // A tube with zero bore is the cylinder.
        let t = Shape::Tube {
            outer_radius: 0.01,
            inner_radius: 0.0,
            length: 0.1,
        }
        .mass_properties(1000.0, "t")
        .unwrap();
        assert!((t.inertia - c.inertia).norm() < 1e-18);
        let e = Shape::Tube {
            outer_radius: 0.01,
            inner_radius: 0.02,
            length: 0.1,
        }
        .mass_properties(1000.0, "body `w`")
        .unwrap_err()
        .to_string();
        assert!(e.contains("body `w`") && e.contains("inner radius"), "{e}");
    }

    #[test]
    fn bad_mass_and_inertia_named() {
        let mut mp = MassProperties {
            mass: -1.0,
            com: Vector3::zeros(),
            inertia: Matrix3::identity(),
        };
        let e = mp.validate("body `m1`").unwrap_err().to_string();
        assert!(
            e.contains("body `m1`") && e.contains("mass must be positive"),
            "{e}"
        );
        mp.mass = 1.0;
        mp.inertia = Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, 1.0));
        let e = mp.validate("body `m1`").unwrap_err().to_string();
        assert!(e.contains("not positive definite"), "{e}");
        mp.inertia = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, 3.0));
        let e = mp.validate("body `m1`").unwrap_err().to_string();
        assert!(e.contains("I1 + I2 >= I3"), "{e}");
    }
}
