//! Relative kinematics of two marker frames: the six relative coordinates every joint,
//! joint spring and bushing is written in, with their exact first derivative and a numerical
//! second derivative (for the geometric stiffness of loaded joints).
//!
//! For markers A (world pose p_A, R_A) and B the relative coordinates are
//! s = [d; α, β, γ] with d = R_Aᵀ(p_B − p_A) (B's origin in A's axes, m) and the Bryant
//! (Cardan x-y-z) angles of R_Aᵀ R_B = R_x(α) R_y(β) R_z(γ) (rad). Bryant angles make the
//! generic joint exact for every preset: locking β, γ leaves a hinge about x; locking γ leaves
//! a cardan whose first axis is A's x and whose second axis is B's y (R_x(α)R_y(β) is exactly
//! a universal joint); locking α, β leaves a hinge about z, and so on.
//!
//! Perturbations of a marker are δp (world, m) and δφ (world, rad) with p ← p + δp and
//! R ← exp([δφ]×)·R. With δ = [δp_A, δφ_A, δp_B, δφ_B]:
//! - δd = R_Aᵀ(δp_B − δp_A + [p_B − p_A]× δφ_A);
//! - the relative rotation changes by δψ = R_Bᵀ(δφ_B − δφ_A) in B's axes, and the body-frame
//!   angular velocity of R_x(α)R_y(β)R_z(γ) is E·(α̇, β̇, γ̇) with
//!   E = [[cβcγ, sγ, 0], [−cβsγ, cγ, 0], [sβ, 0, 1]], so δ(α, β, γ) = E⁻¹ δψ (singular at
//!   β = ±90°, the gimbal lock of a cardan).

use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

/// A world-frame pose of a marker: origin (m) and rotation (columns = marker axes in world).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Frame {
    /// Origin in world coordinates, m.
    pub p: Vector3<f64>,
    /// Rotation matrix from marker axes to world axes.
    pub r: Matrix3<f64>,
}

impl Frame {
    /// The identity frame at the world origin.
    pub fn identity() -> Self {
        Self {
            p: Vector3::zeros(),
            r: Matrix3::identity(),
        }
    }

    /// Applies a perturbation (δp, δφ) in the convention of this module.
    pub fn perturbed(&self, dp: &Vector3<f64>, dphi: &Vector3<f64>) -> Self {
        Self {
            p: self.p + dp,
            r: exp_so3(dphi) * self.r,
        }
    }
}

/// Rotation matrix exp([v]×) (Rodrigues).
pub fn exp_so3(v: &Vector3<f64>) -> Matrix3<f64> {
    nalgebra::Rotation3::new(*v).into_inner()
}

/// Skew matrix [v]× with [v]× u = v × u.
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    v.cross_matrix()
}

/// Bryant angles (α, β, γ) of `r` = R_x(α) R_y(β) R_z(γ), β ∈ [−π/2, π/2].
pub fn bryant_angles(r: &Matrix3<f64>) -> Vector3<f64> {
    let sb = r[(0, 2)].clamp(-1.0, 1.0);
    let beta = sb.asin();
    let alpha = (-r[(1, 2)]).atan2(r[(2, 2)]);
    let gamma = (-r[(0, 1)]).atan2(r[(0, 0)]);
    Vector3::new(alpha, beta, gamma)
}

/// Rotation R_x(α) R_y(β) R_z(γ) from Bryant angles.
pub fn from_bryant(a: &Vector3<f64>) -> Matrix3<f64> {
    let rx = nalgebra::Rotation3::from_axis_angle(&Vector3::x_axis(), a.x);
    let ry = nalgebra::Rotation3::from_axis_angle(&Vector3::y_axis(), a.y);
    let rz = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), a.z);
    (rx * ry * rz).into_inner()
}

/// E(β, γ): body angular velocity = E · Bryant-angle rates (see the module docs).
pub fn bryant_rate_matrix(a: &Vector3<f64>) -> Matrix3<f64> {
    let (sb, cb) = a.y.sin_cos();
    let (sg, cg) = a.z.sin_cos();
    Matrix3::new(cb * cg, sg, 0.0, -cb * sg, cg, 0.0, sb, 0.0, 1.0)
}

/// Inverse of [`bryant_rate_matrix`] in closed form (det E = cos β).
pub fn bryant_rate_inverse(a: &Vector3<f64>) -> Matrix3<f64> {
    let (sb, cb) = a.y.sin_cos();
    let (sg, cg) = a.z.sin_cos();
    // Rows: α̇ = (cγ ω_x − sγ ω_y)/cβ; β̇ = sγ ω_x + cγ ω_y; γ̇ = ω_z − sβ α̇.
    let t = sb / cb;
    Matrix3::new(cg / cb, -sg / cb, 0.0, sg, cg, 0.0, -t * cg, t * sg, 1.0)
}

/// Relative coordinates of B with respect to A and their Jacobian.
#[derive(Clone, Debug)]
pub struct Relative {
    /// s = [d_x, d_y, d_z, α, β, γ] (m, rad).
    pub s: SVector<f64, 6>,
    /// ∂s/∂[δp_A, δφ_A, δp_B, δφ_B] (6 × 12).
    pub j: SMatrix<f64, 6, 12>,
    /// cos β (the distance from gimbal lock; Jacobian rows of α, γ scale with 1/cos β).
    pub cos_beta: f64,
}

/// Relative coordinates and Jacobian of marker frame `b` in marker frame `a`.
pub fn relative(a: &Frame, b: &Frame) -> Relative {
    let delta = b.p - a.p;
    let rat = a.r.transpose();
    let d = rat * delta;
    let rrel = rat * b.r;
    let ang = bryant_angles(&rrel);
    let einv = bryant_rate_inverse(&ang);
    let mut j = SMatrix::<f64, 6, 12>::zeros();
    let sk = skew(&delta);
    let jd_phia = rat * sk;
    let g = einv * b.r.transpose();
    for r in 0..3 {
        for c in 0..3 {
            j[(r, c)] = -rat[(r, c)];
            j[(r, 3 + c)] = jd_phia[(r, c)];
            j[(r, 6 + c)] = rat[(r, c)];
            j[(3 + r, 3 + c)] = -g[(r, c)];
            j[(3 + r, 9 + c)] = g[(r, c)];
        }
    }
    let mut s = SVector::<f64, 6>::zeros();
    s.fixed_rows_mut::<3>(0).copy_from(&d);
    s.fixed_rows_mut::<3>(3).copy_from(&ang);
    Relative {
        s,
        j,
        cos_beta: ang.y.cos(),
    }
}

/// Perturbs the pair (a, b) along coordinate k of δ = [δp_A, δφ_A, δp_B, δφ_B] by h.
pub fn perturb_pair(a: &Frame, b: &Frame, k: usize, h: f64) -> (Frame, Frame) {
    let mut v = Vector3::zeros();
    v[k % 3] = h;
    let z = Vector3::zeros();
    match k / 3 {
        0 => (a.perturbed(&v, &z), *b),
        1 => (a.perturbed(&z, &v), *b),
        2 => (*a, b.perturbed(&v, &z)),
        _ => (*a, b.perturbed(&z, &v)),
    }
}

/// ∂(Jᵀ μ)/∂δ (12 × 12) at fixed μ, by central differences of the exact Jacobian (step
/// 1e-6 m / rad; truncation error O(h²) ≈ 1e-12 relative). This is the geometric stiffness of
/// a loaded joint, spring or bushing whose force in relative coordinates is μ.
pub fn relative_hessian(a: &Frame, b: &Frame, mu: &SVector<f64, 6>) -> SMatrix<f64, 12, 12> {
    let h = 1e-6;
    let mut out = SMatrix::<f64, 12, 12>::zeros();
    if mu.iter().all(|v| *v == 0.0) {
        return out;
    }
    for k in 0..12 {
        let (ap, bp) = perturb_pair(a, b, k, h);
        let (am, bm) = perturb_pair(a, b, k, -h);
        let fp = relative(&ap, &bp).j.transpose() * mu;
        let fm = relative(&am, &bm).j.transpose() * mu;
        let col = (fp - fm) / (2.0 * h);
        out.set_column(k, &col);
    }
    out
}

/// Relative velocity ṡ = J · [v_A, ω_A, v_B, ω_B] (world linear velocities of the marker
/// origins and world angular velocities).
pub fn relative_rate(
    rel: &Relative,
    va: &SVector<f64, 6>,
    vb: &SVector<f64, 6>,
) -> SVector<f64, 6> {
    let mut v = SVector::<f64, 12>::zeros();
    v.fixed_rows_mut::<6>(0).copy_from(va);
    v.fixed_rows_mut::<6>(6).copy_from(vb);
    rel.j * v
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frames() -> (Frame, Frame) {
        let a = Frame {
            p: Vector3::new(0.1, -0.2, 0.3),
            r: from_bryant(&Vector3::new(0.3, -0.4, 0.7)),
        };
        let b = Frame {
            p: Vector3::new(0.15, 0.05, 0.2),
            r: from_bryant(&Vector3::new(-0.2, 0.5, 1.1)),
        };
        (a, b)
    }

    #[test]
    fn bryant_round_trip() {
        let v = Vector3::new(0.3, -1.2, 2.5);
        let r = from_bryant(&v);
        assert!((bryant_angles(&r) - v).norm() < 1e-14);
        let e = bryant_rate_matrix(&v);
        assert!((e * bryant_rate_inverse(&v) - Matrix3::identity()).norm() < 1e-13);
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let (a, b) = frames();
        let r0 = relative(&a, &b);
        let h = 1e-7;
        for k in 0..12 {
            let (ap, bp) = perturb_pair(&a, &b, k, h);
            let (am, bm) = perturb_pair(&a, &b, k, -h);
            let fd = (relative(&ap, &bp).s - relative(&am, &bm).s) / (2.0 * h);
            let err = (fd - r0.j.column(k)).norm();
            assert!(err < 1e-7, "column {k}: {err}");
        }
    }
}
