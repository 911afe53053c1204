//! Penalty contact of a rigid cylinder (the handle) with spheres and cylinders on bodies
//! (an interaction-dummy interface of a flexible body is a sphere at its marker).
//!
//! Law (the ADAMS IMPACT form): normal force f = k δᵉ + c_max · step(δ, 0, 0, d_max, 1) · δ̇
//! for penetration δ > 0, zero otherwise, and never negative (lift-off without sticking);
//! step is the cubic step h₀ + (h₁ − h₀) s²(3 − 2s), s = (δ − 0)/(d_max − 0) clamped to [0, 1].
//! Linearised at an equilibrium penetration δ₀ it is a spring k e δ₀^(e−1) and a damper
//! c_max·step(δ₀) along the normal (plus the geometric stiffness of a turning normal).
//!
//! Geometry: the handle is the cylinder of radius R about the z axis of its marker, centred at
//! the marker origin, of length L (infinite if not given; its end faces are not modelled).
//! - Sphere (radius r, centre at its marker): δ = R + r − ρ with ρ the distance of the centre
//!   from the handle axis; the force acts along the radial normal through the centre.
//! - Cylinder (radius r, axis z of its marker, length ℓ, centred): the closest points of the
//!   handle axis and the cylinder's axis segment give ρ and the normal; δ = R + r − ρ, the
//!   force acts at the two closest points (one line of action, so moments balance).
//!   Parallel axes (line contact) use the segment's midpoint.
//!
//! Friction is not modelled (the hand rigs press normally on the handle).

use nalgebra::{SVector, Vector3};

use super::kinematics::Frame;
use super::system::MarkerId;
use super::{Result, invalid};

/// Shape on the other body.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ContactShape {
    /// Sphere of radius r (m) centred at the marker.
    Sphere {
        /// Radius, m.
        radius: f64,
    },
    /// Cylinder of radius r and length ℓ (m) about the marker's z axis, centred.
    Cylinder {
        /// Radius, m.
        radius: f64,
        /// Length, m.
        length: f64,
    },
}

/// Penalty law parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactLaw {
    /// k, N/m^e.
    pub stiffness: f64,
    /// e (≥ 1).
    pub exponent: f64,
    /// c_max, N·s/m.
    pub damping: f64,
    /// d_max, m: penetration at which the full damping is reached.
    pub penetration_depth: f64,
}

impl ContactLaw {
    /// Normal force and its derivatives (f, ∂f/∂δ, ∂f/∂δ̇) at penetration δ and rate δ̇.
    pub fn force(&self, delta: f64, rate: f64) -> (f64, f64, f64) {
        if delta <= 0.0 {
            return (0.0, 0.0, 0.0);
        }
        let s = (delta / self.penetration_depth).min(1.0);
        let (step, dstep) = if delta >= self.penetration_depth {
            (1.0, 0.0)
        } else {
            (
                s * s * (3.0 - 2.0 * s),
                6.0 * s * (1.0 - s) / self.penetration_depth,
            )
        };
        let f = self.stiffness * delta.powf(self.exponent) + self.damping * step * rate;
        if f <= 0.0 {
            return (0.0, 0.0, 0.0);
        }
        let df = self.stiffness * self.exponent * delta.powf(self.exponent - 1.0)
            + self.damping * dstep * rate;
        (f, df, self.damping * step)
    }

    /// Validates; `item` names the contact.
    pub fn validate(&self, item: &str) -> Result<()> {
        if !(self.stiffness.is_finite() && self.stiffness > 0.0) {
            return Err(invalid(item, "contact stiffness must be positive"));
        }
        if !(self.exponent.is_finite() && self.exponent >= 1.0) {
            return Err(invalid(
                item,
                format!("contact exponent must be >= 1, got {}", self.exponent),
            ));
        }
        if !(self.damping.is_finite() && self.damping >= 0.0) {
            return Err(invalid(item, "contact damping must be >= 0"));
        }
        if !(self.penetration_depth.is_finite() && self.penetration_depth > 0.0) {
            return Err(invalid(item, "contact penetration_depth must be positive"));
        }
        Ok(())
    }
}

/// A handle–body contact.
#[derive(Clone, Debug, PartialEq)]
pub struct Contact {
    /// Unique name.
    pub name: String,
    /// Handle marker (cylinder axis = its z axis, centred at its origin).
    pub handle: MarkerId,
    /// Handle radius, m (40 mm handle: 0.02).
    pub handle_radius: f64,
    /// Handle length, m (None: infinite).
    pub handle_length: Option<f64>,
    /// Marker of the other shape.
    pub other: MarkerId,
    /// The other shape.
    pub shape: ContactShape,
    /// Penalty law.
    pub law: ContactLaw,
}

/// Geometry of one contact evaluation.
#[derive(Clone, Copy, Debug)]
pub struct ContactState {
    /// Penetration δ, m (negative: gap).
    pub penetration: f64,
    /// Penetration rate δ̇, m/s.
    pub rate: f64,
    /// Unit normal (world), pointing from the handle towards the other body.
    pub normal: Vector3<f64>,
    /// Point of action on the handle axis side (world), m.
    pub point_handle: Vector3<f64>,
    /// Point of action on the other body (world), m.
    pub point_other: Vector3<f64>,
    /// Normal force, N (≥ 0).
    pub force: f64,
}

impl Contact {
    /// Validates; messages name the contact.
    pub fn validate(&self) -> Result<()> {
        let item = format!("contact `{}`", self.name);
        if !(self.handle_radius.is_finite() && self.handle_radius > 0.0) {
            return Err(invalid(&item, "handle radius must be positive"));
        }
        if let Some(l) = self.handle_length
            && !(l.is_finite() && l > 0.0)
        {
            return Err(invalid(&item, "handle length must be positive"));
        }
        match self.shape {
            ContactShape::Sphere { radius } if !(radius.is_finite() && radius > 0.0) => {
                return Err(invalid(&item, "sphere radius must be positive"));
            }
            ContactShape::Cylinder { radius, length }
                if !(radius.is_finite() && radius > 0.0 && length.is_finite() && length > 0.0) =>
            {
                return Err(invalid(
                    &item,
                    "cylinder radius and length must be positive",
                ));
            }
            _ => {}
        }
        self.law.validate(&item)
    }

    /// Evaluates the contact for marker frames and world velocities
    /// (v_handle = [v; ω], v_other = [v; ω] of the marker origins).
    pub fn evaluate(
        &self,
        handle: &Frame,
        other: &Frame,
        v_handle: &SVector<f64, 6>,
        v_other: &SVector<f64, 6>,
    ) -> ContactState {
        let u = handle.r.column(2).into_owned();
        let (ch, co, r_other) = match self.shape {
            ContactShape::Sphere { radius } => {
                let d = other.p - handle.p;
                let z = d.dot(&u);
                (handle.p + z * u, other.p, radius)
            }
            ContactShape::Cylinder { radius, length } => {
                let w = other.r.column(2).into_owned();
                let (s, t) = closest_line_segment(&handle.p, &u, &other.p, &w, 0.5 * length);
                (handle.p + s * u, other.p + t * w, radius)
            }
        };
        let axial = (ch - handle.p).dot(&u);
        let dvec = co - ch;
        let rho = dvec.norm();
        let outside = self.handle_length.is_some_and(|l| axial.abs() > 0.5 * l);
        let normal = if rho > 0.0 {
            dvec / rho
        } else {
            // Degenerate: centre on the axis; any radial direction.
            let t = if u.x.abs() < 0.9 {
                Vector3::x()
            } else {
                Vector3::y()
            };
            (t - t.dot(&u) * u).normalize()
        };
        let penetration = if outside {
            -1.0
        } else {
            self.handle_radius + r_other - rho
        };
        // Velocities of the material points at the points of action.
        let vh = v_handle.fixed_rows::<3>(0) + v_handle.fixed_rows::<3>(3).cross(&(ch - handle.p));
        let vo = v_other.fixed_rows::<3>(0) + v_other.fixed_rows::<3>(3).cross(&(co - other.p));
        let rate = -normal.dot(&(vo - vh));
        let (force, _, _) = self.law.force(penetration, rate);
        ContactState {
            penetration,
            rate,
            normal,
            point_handle: ch,
            point_other: co,
            force,
        }
    }

    /// Wrenches (world, about the marker origins) on the handle marker and on the other
    /// marker: [f_h; m_h; f_o; m_o].
    pub fn wrenches(
        &self,
        handle: &Frame,
        other: &Frame,
        v_handle: &SVector<f64, 6>,
        v_other: &SVector<f64, 6>,
    ) -> (SVector<f64, 12>, ContactState) {
        let cs = self.evaluate(handle, other, v_handle, v_other);
        let mut w = SVector::<f64, 12>::zeros();
        if cs.force > 0.0 {
            let f = cs.normal * cs.force;
            let mh = (cs.point_handle - handle.p).cross(&(-f));
            let mo = (cs.point_other - other.p).cross(&f);
            w.fixed_rows_mut::<3>(0).copy_from(&(-f));
            w.fixed_rows_mut::<3>(3).copy_from(&mh);
            w.fixed_rows_mut::<3>(6).copy_from(&f);
            w.fixed_rows_mut::<3>(9).copy_from(&mo);
        }
        (w, cs)
    }
}

/// Closest points of the line p + s u (|u| = 1) and the segment q + t w, |t| ≤ half
/// (|w| = 1): returns (s, t). Parallel lines take t at the projection of p, clamped.
pub fn closest_line_segment(
    p: &Vector3<f64>,
    u: &Vector3<f64>,
    q: &Vector3<f64>,
    w: &Vector3<f64>,
    half: f64,
) -> (f64, f64) {
    let r = q - p;
    let b = u.dot(w);
    let den = 1.0 - b * b;
    let t = if den < 1e-12 {
        0.0
    } else {
        // Minimise |r + t w − s u|²: s = r·u + t b, then t = (b r·u − r·w)/(1 − b²).
        ((b * r.dot(u) - r.dot(w)) / den).clamp(-half, half)
    };
    let s = r.dot(u) + t * b;
    (s, t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn law_and_linearisation() {
        let law = ContactLaw {
            stiffness: 1e6,
            exponent: 1.5,
            damping: 20.0,
            penetration_depth: 1e-4,
        };
        let (f, df, dr) = law.force(4e-4, 0.0);
        assert!((f - 1e6 * 4e-4f64.powf(1.5)).abs() < 1e-12);
        assert!((df - 1e6 * 1.5 * 4e-4f64.sqrt()).abs() < 1e-9);
        assert_eq!(dr, 20.0);
        // Ramp: half damping at half depth.
        let (_, _, dr) = law.force(5e-5, 0.0);
        assert!((dr - 10.0).abs() < 1e-12);
        // Separating fast: no pulling force.
        assert_eq!(law.force(1e-6, -10.0).0, 0.0);
        assert_eq!(law.force(-1e-3, 0.0).0, 0.0);
    }

    #[test]
    fn skew_axes_closest_points() {
        // x axis and a segment along y through (0.3, 0, 2): closest at s = 0.3, t = 0.
        let (s, t) = closest_line_segment(
            &Vector3::zeros(),
            &Vector3::x(),
            &Vector3::new(0.3, 0.5, 2.0),
            &Vector3::y(),
            1.0,
        );
        assert!((s - 0.3).abs() < 1e-15 && (t + 0.5).abs() < 1e-15);
    }
}
