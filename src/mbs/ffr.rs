//! Floating-frame-of-reference (FFR) inertia of a flexible body with the full coupling of
//! rigid motion and deformation, written in Shabana's inertia invariants (Shabana, *Dynamics of
//! Multibody Systems*, 3rd ed., Cambridge 2005, ch. 5: §5.4 kinetic energy and mass matrix in
//! the invariants, §5.5 the quadratic velocity vector; the same nine invariants as the
//! ADAMS/Flex modal neutral file). The derivation below follows Shabana's, in the coordinates
//! of this solver.
//!
//! # Kinematics
//! A material point with undeformed position x (mesh frame, measured from the body frame
//! origin, which is the undeformed centre of mass) is at r = R + A s, s = x + u,
//! u = Σ_j φ_j(x) ξ_j, with R the frame origin (world), A the frame rotation (body → world),
//! φ_j the elastic orthonormal modes (1/√kg) and ξ_j their coordinates (√kg·m). With the
//! body-axis angular velocity ω: ṙ = Ṙ + A(ω × s + u̇), and the generalised velocities of the
//! body are [Ṙ (world); ω (body); ξ̇].
//!
//! # Invariants (about the frame origin)
//! I1 = ∫ρ, I2 = ∫ρx (≈ 0: the origin is the centre of mass), I3_j = ∫ρφ_j, I4_j = ∫ρ x × φ_j
//! (I3 = I4 = 0 to rounding: cb's elastic modes are mass-orthogonal to the rigid ones, the
//! linear mean-axis conditions), I5_jk = ∫ρ φ_j × φ_k, I6 = I, I7 = ∫ρ x̃ᵀx̃, I8_j = ∫ρ x̃φ̃_j,
//! I9_jk = ∫ρ φ̃_jᵀφ̃_k. cb gives them about the mesh origin; [`FfrInertia::new`] shifts
//! them to the centre of mass c: I2' = I2 − I1c, I4'_j = I4_j − c × I3_j,
//! I7' = I7 + (I1|c|² − 2c·I2)·1 − (I1 ccᵀ − I2cᵀ − cI2ᵀ),
//! I8'_j = I8_j − I3_j cᵀ + (c·I3_j)·1; I3, I5, I6, I9 do not depend on the origin.
//!
//! # Mass matrix (Shabana eq. 5.100 in these coordinates)
//! With S = ∫ρ s = I2 + Σ_j I3_j ξ_j and P_j = Σ_k I9_jk ξ_k:
//! - m_RR = I1·1, m_Rω = −A S̃, m_Rξ_j = A I3_j;
//! - m_ωω = J(ξ) = ∫ρ s̃ᵀs̃ = I7 − Σ_j ξ_j (I8_j + I8_jᵀ) + Σ_j ξ_j P_j;
//! - m_ωξ_j = ∫ρ s̃ φ_j = I4_j + Σ_k ξ_k I5_kj =: μ_j;
//! - m_ξξ = I6 = 1 (the elastic stiffness is diag λ_j, the damping diag 2ζ_jω_j).
//!
//! # Equations of motion and the quadratic velocity vector
//! From d'Alembert's principle ∫ρ δrᵀ(r̈ − g) = δW_elements with
//! δr = δR + A(δθ × s + Σ φ_j δξ_j) and
//! Aᵀr̈ = AᵀR̈ + ω̇ × s + ω × (ω × s) + 2ω × u̇ + ü, the generalised inertia forces are
//! M(ξ)·[R̈; ω̇; ξ̈] + h(ω, ξ, ξ̇) with (Shabana §5.5, Q_v = −h)
//! - h_R = A(ω × (ω × S) + 2ω × Ṡ), Ṡ = Σ_j I3_j ξ̇_j;
//! - h_ω = ω × (J ω) + 2 W ω, W = ∫ρ s̃ᵀ u̇̃ = Σ_j ξ̇_j (P_jᵀ − I8_j);
//! - h_ξ_j = ∫ρ φ_j·(ω × (ω × s) + 2ω × u̇) = ωᵀ(I8_j − P_j)ω + 2 Σ_k ξ̇_k ω·I5_kj
//!   (centrifugal: the ωᵀI8_jω load and the spin softening −ωᵀI9_jkω ξ_k; Coriolis),
//!
//! and gravity g contributes Q_R = I1 g, Q_ω = S × Aᵀg, Q_ξ_j = I3_j·Aᵀg. The kinetic energy is
//! T = ½ I1|Ṙ|² + Ṙ·A(ω × S + Ṡ) + ½ωᵀJω + ω·Σ_j μ_j ξ̇_j + ½|ξ̇|², the linear momentum
//! p = I1 Ṙ + A(ω × S + Ṡ) and the angular momentum about the world origin
//! H = R × p + A(S × AᵀṘ + Jω + Σ_j μ_j ξ̇_j).
//!
//! At rest (ω = 0, ξ̇ = 0, ξ = 0) M is block-diagonal [I1·1, J_c, 1] (I3 = I4 = 0) and h
//! vanishes with its derivatives, so the linearisation at rest is exactly the Craig–Bampton
//! superelement; statics and `linearise` use that undeformed mass matrix.
//!
//! Cost per evaluation: P_j, Σ_k I5_jk ξ_k and Σ_k I5_jk ξ̇_k in one pass over the upper
//! triangle of the invariants (I9_kj = I9_jkᵀ, I5_kj = −I5_jk), about 6·n² memory reads and
//! 15·n²/2 multiply-adds per body for n elastic modes.

use std::sync::Arc;

use nalgebra::{Matrix3, SMatrix, Vector3};

use crate::modal::reduced::{InertiaInvariants, ReducedBody};

/// The invariants of one flexible body about its frame origin (the undeformed centre of
/// mass), with I5 and I9 read from the reduced body's [`InertiaInvariants`].
pub struct FfrInertia {
    /// Number of elastic modes n.
    pub n_modes: usize,
    /// I1, kg.
    pub mass: f64,
    /// I2 about the frame origin, kg·m (zero to rounding).
    pub s0: Vector3<f64>,
    /// I3_j, √kg.
    pub i3: Vec<Vector3<f64>>,
    /// I4_j about the frame origin, √kg·m.
    pub i4: Vec<Vector3<f64>>,
    /// I7 about the frame origin (the inertia tensor about the centre of mass), kg·m².
    pub i7: Matrix3<f64>,
    /// I8_j about the frame origin, √kg·m.
    pub i8: Vec<Matrix3<f64>>,
    rb: Arc<ReducedBody>,
}

impl std::fmt::Debug for FfrInertia {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FfrInertia")
            .field("n_modes", &self.n_modes)
            .field("mass", &self.mass)
            .finish_non_exhaustive()
    }
}

/// Deformation-dependent quantities of one body at (ξ, ξ̇).
#[derive(Clone, Debug)]
pub struct FfrTerms {
    /// S = ∫ρ s (kg·m, body axes).
    pub s: Vector3<f64>,
    /// Ṡ (kg·m/s).
    pub sdot: Vector3<f64>,
    /// J(ξ) = ∫ρ s̃ᵀs̃ (kg·m²).
    pub j: Matrix3<f64>,
    /// W = ∫ρ s̃ᵀ u̇̃ (kg·m²/s).
    pub w: Matrix3<f64>,
    /// μ_j = ∫ρ s × φ_j (rotation–deformation mass coupling, √kg·m).
    pub mu: Vec<Vector3<f64>>,
    /// P_j = Σ_k I9_jk ξ_k.
    pub p: Vec<Matrix3<f64>>,
    /// Z_j = Σ_k I5_jk ξ̇_k.
    pub z: Vec<Vector3<f64>>,
}

/// Generalised inertia (minus gravity) forces of one body: frame translation (world), frame
/// rotation (body axes), elastic coordinates.
#[derive(Clone, Debug)]
pub struct FfrForces {
    /// On R (N, world).
    pub f_r: Vector3<f64>,
    /// On θ (N·m, body axes).
    pub f_theta: Vector3<f64>,
    /// On ξ_j (N·m/√kg·m … i.e. √kg·m/s²).
    pub f_xi: Vec<f64>,
}

/// Tangent pieces of one body for a Newton iteration matrix β'M + γ'C + K: the frame 6 × 6
/// blocks and the frame–elastic coupling columns/rows (6 × n each), the K diagonal on ξ.
#[derive(Clone, Debug)]
pub struct FfrTangent {
    /// Frame mass block [[I1·1, −AS̃], [S̃Aᵀ, J]].
    pub m_ff: SMatrix<f64, 6, 6>,
    /// Frame velocity block ∂h/∂[Ṙ; ω] (frame rows).
    pub c_ff: SMatrix<f64, 6, 6>,
    /// Frame rows, ξ columns: mass [A I3_j; μ_j] (6 × n, column-major per mode).
    pub m_fx: Vec<[f64; 6]>,
    /// Frame rows, ξ̇ columns: ∂h/∂ξ̇_j = [2A(ω × I3_j); 2(P_jᵀ − I8_j)ω].
    pub c_fx: Vec<[f64; 6]>,
    /// ξ rows, frame columns: mass [I3_jᵀAᵀ, μ_jᵀ].
    pub m_xf: Vec<[f64; 6]>,
    /// ξ rows, frame velocity columns: [0, ωᵀ(B + Bᵀ) − 2Z_jᵀ], B = I8_j − P_j.
    pub c_xf: Vec<[f64; 6]>,
    /// ∂h_ξ_j/∂ξ_j = −ωᵀI9_jjω (spin softening, diagonal part).
    pub k_xx: Vec<f64>,
}

fn v3(a: [f64; 3]) -> Vector3<f64> {
    Vector3::new(a[0], a[1], a[2])
}

fn m3(a: [[f64; 3]; 3]) -> Matrix3<f64> {
    Matrix3::from_fn(|r, c| a[r][c])
}

impl FfrInertia {
    /// The invariants of `rb` shifted to `com` (the body frame origin, mesh frame, m).
    /// `None` with the reason when the reduced body has none (no shape moments: lumped or
    /// rotational-DOF mass, a matrix bundle without shapes) or they do not match `n_modes`.
    pub fn new(
        rb: Arc<ReducedBody>,
        com: Vector3<f64>,
        n_modes: usize,
    ) -> std::result::Result<Self, String> {
        let inv = rb.inertia_invariants().ok_or_else(|| {
            "the reduced body carries no inertia invariants (its mass matrix was not of the consistent form m ⊗ I3, or it was reduced without shapes)".to_string()
        })?;
        if inv.n_modes != n_modes {
            return Err(format!(
                "the invariants have {} elastic modes, the body {n_modes}",
                inv.n_modes
            ));
        }
        let c = com;
        let i1 = inv.i1;
        let i2 = v3(inv.i2);
        let i3: Vec<Vector3<f64>> = inv.i3.iter().map(|a| v3(*a)).collect();
        let i4 = inv
            .i4
            .iter()
            .zip(&i3)
            .map(|(a, i3j)| v3(*a) - c.cross(i3j))
            .collect();
        let i7 = m3(inv.i7) + Matrix3::identity() * (i1 * c.norm_squared() - 2.0 * c.dot(&i2))
            - (i1 * c * c.transpose() - i2 * c.transpose() - c * i2.transpose());
        let i8 = inv
            .i8
            .iter()
            .zip(&i3)
            .map(|(a, i3j)| m3(*a) - i3j * c.transpose() + Matrix3::identity() * c.dot(i3j))
            .collect();
        Ok(Self {
            n_modes,
            mass: i1,
            s0: i2 - i1 * c,
            i3,
            i4,
            i7: 0.5 * (i7 + i7.transpose()),
            i8,
            rb,
        })
    }

    fn inv(&self) -> &InertiaInvariants {
        self.rb
            .inertia_invariants()
            .expect("checked at construction")
    }

    /// The deformation-dependent terms at (ξ, ξ̇) (this body's slices).
    pub fn terms(&self, xi: &[f64], xi_dot: &[f64]) -> FfrTerms {
        let n = self.n_modes;
        let inv = self.inv();
        let mut p = vec![Matrix3::zeros(); n];
        let mut y = vec![Vector3::zeros(); n];
        let mut z = vec![Vector3::zeros(); n];
        for j in 0..n {
            let (xj, dj) = (xi[j], xi_dot[j]);
            let mut pj = [0.0; 9];
            let (mut yj, mut zj) = ([0.0; 3], [0.0; 3]);
            for k in j..n {
                let o = j * n + k;
                let g = &inv.i9[9 * o..9 * o + 9];
                let e = &inv.i5[3 * o..3 * o + 3];
                let (xk, dk) = (xi[k], xi_dot[k]);
                for a in 0..9 {
                    pj[a] += g[a] * xk;
                }
                for a in 0..3 {
                    yj[a] += e[a] * xk;
                    zj[a] += e[a] * dk;
                }
                if k != j {
                    // I9_kj = I9_jkᵀ, I5_kj = −I5_jk.
                    let pk = &mut p[k];
                    for a in 0..3 {
                        for b in 0..3 {
                            pk[(a, b)] += g[3 * b + a] * xj;
                        }
                    }
                    for a in 0..3 {
                        y[k][a] -= e[a] * xj;
                        z[k][a] -= e[a] * dj;
                    }
                }
            }
            for a in 0..3 {
                for b in 0..3 {
                    p[j][(a, b)] += pj[3 * a + b];
                }
                y[j][a] += yj[a];
                z[j][a] += zj[a];
            }
        }
        let mut s = self.s0;
        let mut sdot = Vector3::zeros();
        let mut j = self.i7;
        let mut w = Matrix3::zeros();
        for k in 0..n {
            s += self.i3[k] * xi[k];
            sdot += self.i3[k] * xi_dot[k];
            j += xi[k] * (p[k] - self.i8[k] - self.i8[k].transpose());
            w += xi_dot[k] * (p[k].transpose() - self.i8[k]);
        }
        let mu = (0..n).map(|k| self.i4[k] - y[k]).collect();
        FfrTerms {
            s,
            sdot,
            j: 0.5 * (j + j.transpose()),
            w,
            mu,
            p,
            z,
        }
    }

    /// Generalised inertia forces minus gravity, for accelerations (R̈ world, ω̇ body, ξ̈),
    /// rotation `a` (body → world), body angular velocity `omega`, gravity `g` (world).
    #[allow(clippy::too_many_arguments)]
    pub fn forces(
        &self,
        t: &FfrTerms,
        a: &Matrix3<f64>,
        omega: &Vector3<f64>,
        rdd: &Vector3<f64>,
        wdot: &Vector3<f64>,
        xidd: &[f64],
        g: &Vector3<f64>,
    ) -> FfrForces {
        let n = self.n_modes;
        let w = omega;
        let mut u3 = Vector3::zeros();
        let mut mu_dd = Vector3::zeros();
        for ((i3, mu), x) in self.i3.iter().zip(&t.mu).zip(&xidd[..n]) {
            u3 += i3 * *x;
            mu_dd += mu * *x;
        }
        let f_r = self.mass * (rdd - g)
            + a * (wdot.cross(&t.s) + u3 + w.cross(&w.cross(&t.s)) + 2.0 * w.cross(&t.sdot));
        let ab = a.transpose() * (rdd - g);
        let f_theta = t.s.cross(&ab) + t.j * wdot + mu_dd + w.cross(&(t.j * w)) + 2.0 * (t.w * w);
        let f_xi = (0..n)
            .map(|k| {
                self.i3[k].dot(&ab)
                    + t.mu[k].dot(wdot)
                    + xidd[k]
                    + w.dot(&((self.i8[k] - t.p[k]) * w))
                    - 2.0 * w.dot(&t.z[k])
            })
            .collect();
        FfrForces { f_r, f_theta, f_xi }
    }

    /// The tangent pieces at the current terms (see [`FfrTangent`]). Left out (they only
    /// slow the Newton convergence, the residual is exact): the stiffness-like derivatives
    /// other than the spin-softening diagonal (∂M/∂ξ·acceleration, ∂h/∂ξ off the diagonal,
    /// the rotation dependence of A) and the mode–mode Coriolis block ∂h_ξ/∂ξ̇ = 2ω·I5,
    /// which would make the modal block non-diagonal; in a step they are O(hω) and
    /// O((hω)²) against the mass terms (about five Newton iterations per step at hω ≈ 0.01).
    pub fn tangent(&self, t: &FfrTerms, a: &Matrix3<f64>, omega: &Vector3<f64>) -> FfrTangent {
        let n = self.n_modes;
        let w = omega;
        let inv = self.inv();
        let mut m_ff = SMatrix::<f64, 6, 6>::zeros();
        let mut c_ff = SMatrix::<f64, 6, 6>::zeros();
        let as_ = -(a * t.s.cross_matrix());
        let sat = t.s.cross_matrix() * a.transpose();
        // d/dω [ω × (ω × S) + 2ω × Ṡ] = ωSᵀ + (ω·S)·1 − 2Sωᵀ − 2[Ṡ]×.
        let dr = a
            * (w * t.s.transpose() + Matrix3::identity() * w.dot(&t.s)
                - 2.0 * t.s * w.transpose()
                - 2.0 * t.sdot.cross_matrix());
        let dth = w.cross_matrix() * t.j - (t.j * w).cross_matrix() + 2.0 * t.w;
        for r in 0..3 {
            m_ff[(r, r)] = self.mass;
            for c in 0..3 {
                m_ff[(r, 3 + c)] = as_[(r, c)];
                m_ff[(3 + r, c)] = sat[(r, c)];
                m_ff[(3 + r, 3 + c)] = t.j[(r, c)];
                c_ff[(r, 3 + c)] = dr[(r, c)];
                c_ff[(3 + r, 3 + c)] = dth[(r, c)];
            }
        }
        let mut m_fx = Vec::with_capacity(n);
        let mut c_fx = Vec::with_capacity(n);
        let mut m_xf = Vec::with_capacity(n);
        let mut c_xf = Vec::with_capacity(n);
        let mut k_xx = Vec::with_capacity(n);
        let at = a.transpose();
        for k in 0..n {
            let ai3 = a * self.i3[k];
            let top = a * (2.0 * w.cross(&self.i3[k]));
            let bot = 2.0 * ((t.p[k].transpose() - self.i8[k]) * w);
            m_fx.push([ai3[0], ai3[1], ai3[2], t.mu[k][0], t.mu[k][1], t.mu[k][2]]);
            c_fx.push([top[0], top[1], top[2], bot[0], bot[1], bot[2]]);
            let i3a = at.transpose() * self.i3[k]; // (I3ᵀAᵀ)ᵀ = A I3
            m_xf.push([i3a[0], i3a[1], i3a[2], t.mu[k][0], t.mu[k][1], t.mu[k][2]]);
            let b = self.i8[k] - t.p[k];
            let cw = (b + b.transpose()) * w - 2.0 * t.z[k];
            c_xf.push([0.0, 0.0, 0.0, cw[0], cw[1], cw[2]]);
            let o = 9 * (k * n + k);
            let g = &inv.i9[o..o + 9];
            let mut q = 0.0;
            for r in 0..3 {
                for c in 0..3 {
                    q += w[r] * g[3 * r + c] * w[c];
                }
            }
            k_xx.push(-q);
        }
        FfrTangent {
            m_ff,
            c_ff,
            m_fx,
            c_fx,
            m_xf,
            c_xf,
            k_xx,
        }
    }

    /// Kinetic energy (J) for frame velocity `v` (world), `omega` (body), ξ̇.
    pub fn kinetic_energy(
        &self,
        t: &FfrTerms,
        a: &Matrix3<f64>,
        v: &Vector3<f64>,
        omega: &Vector3<f64>,
        xi_dot: &[f64],
    ) -> f64 {
        let mut e = 0.5 * self.mass * v.norm_squared()
            + v.dot(&(a * (omega.cross(&t.s) + t.sdot)))
            + 0.5 * omega.dot(&(t.j * omega));
        for (k, d) in xi_dot.iter().enumerate() {
            e += omega.dot(&t.mu[k]) * d + 0.5 * d * d;
        }
        e
    }

    /// Linear momentum (N·s, world) and angular momentum about the world origin (N·m·s).
    pub fn momenta(
        &self,
        t: &FfrTerms,
        r: &Vector3<f64>,
        a: &Matrix3<f64>,
        v: &Vector3<f64>,
        omega: &Vector3<f64>,
        xi_dot: &[f64],
    ) -> (Vector3<f64>, Vector3<f64>) {
        let p = self.mass * v + a * (omega.cross(&t.s) + t.sdot);
        let mut hb = t.s.cross(&(a.transpose() * v)) + t.j * omega;
        for (k, d) in xi_dot.iter().enumerate() {
            hb += t.mu[k] * *d;
        }
        (p, r.cross(&p) + a * hb)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mbs::bodies::{Body, BodyKind, ReducedSource};
    use crate::mbs::integrate::{IntegratorOptions, integrate};
    use crate::mbs::system::SystemBuilder;
    use crate::mesh::ElementOrder;
    use crate::mesh::generate::{TubeSpec, tube};
    use crate::modal::build::{ReduceOptions, reduce_mesh};
    use crate::modal::interface::InterfaceSpec;
    use nalgebra::Isometry3;

    fn body() -> ReducedBody {
        let mesh = tube(&TubeSpec {
            outer_diameter: 0.018,
            inner_diameter: 0.008,
            length: 0.025,
            size: 0.005,
            order: ElementOrder::Tet4,
        })
        .unwrap();
        reduce_mesh(
            &mesh,
            &crate::fe::Material::new(1.0e6, 0.45, 1050.0).unwrap(),
            &[("dummy".into(), "sector:-50,50,0.006,0.019".into())],
            &[
                InterfaceSpec::parse("bone=bore:rigid").unwrap(),
                InterfaceSpec::parse("dummy=dummy:rigid").unwrap(),
            ],
            &ReduceOptions {
                max_freq_hz: 2500.0,
                ..Default::default()
            },
        )
        .unwrap()
    }

    #[test]
    fn invariants_about_the_centre_of_mass_and_the_half_pass() {
        let rb = body();
        let fb = crate::mbs::flexible::from_reduced("tube", &rb, "test").unwrap();
        let fi = fb.ffr_inertia().unwrap();
        let n = fi.n_modes;
        assert_eq!(n, fb.n_modes());
        // About the centre of mass: I2 = 0, I7 = the inertia about the centre of mass, and the
        // mean-axis conditions I3 = I4 = 0 (to rounding).
        let (m, jc) = (fb.mass.mass, fb.mass.inertia);
        let l = 0.025;
        assert!(fi.s0.norm() < 1e-12 * m * l, "{:?}", fi.s0);
        assert!((fi.i7 - jc).norm() < 1e-10 * jc.norm(), "{} vs {jc}", fi.i7);
        let sq = m.sqrt();
        for k in 0..n {
            assert!(fi.i3[k].norm() < 1e-10 * sq, "I3_{k} {:?}", fi.i3[k]);
            assert!(fi.i4[k].norm() < 1e-10 * sq * l, "I4_{k} {:?}", fi.i4[k]);
        }
        // The one-pass upper-triangle sums equal the full double sums over cb's accessors.
        let inv = rb.inertia_invariants().unwrap();
        let xi: Vec<f64> = (0..n).map(|k| 1e-4 * ((k as f64) * 0.7).sin()).collect();
        let xd: Vec<f64> = (0..n).map(|k| 1e-2 * ((k as f64) * 1.3).cos()).collect();
        let t = fi.terms(&xi, &xd);
        let mut jq = Matrix3::zeros();
        for j in 0..n {
            let mut p = Matrix3::zeros();
            let (mut y, mut z) = (Vector3::zeros(), Vector3::zeros());
            for k in 0..n {
                p += m3(inv.i9(j, k)) * xi[k];
                y += v3(inv.i5(k, j)) * xi[k];
                z += v3(inv.i5(j, k)) * xd[k];
            }
            let scale = m3(inv.i9(j, j)).norm().max(1e-300);
            assert!((p - t.p[j]).norm() < 1e-12 * scale * 1e-4 * n as f64);
            assert!((t.mu[j] - (fi.i4[j] + y)).norm() < 1e-15 + 1e-12 * y.norm());
            assert!((t.z[j] - z).norm() < 1e-15 + 1e-12 * z.norm());
            jq += xi[j] * p;
        }
        let mut j2 = fi.i7;
        for (x, i8) in xi.iter().zip(&fi.i8) {
            j2 -= *x * (i8 + i8.transpose());
        }
        j2 += jq;
        assert!((t.j - j2).norm() < 1e-12 * jc.norm());
    }

    #[test]
    fn a_body_without_invariants_falls_back_to_partial_coupling_with_a_note() {
        let rb = body();
        let mut fb = crate::mbs::flexible::from_reduced("tube", &rb, "test").unwrap();
        fb.reduced = ReducedSource(None);
        assert!(fb.ffr_inertia().is_err());
        let mut b = SystemBuilder::new();
        b.add_body(Body {
            name: "tube".into(),
            kind: BodyKind::Flexible(Arc::new(fb)),
            placement: Isometry3::identity(),
        })
        .unwrap();
        let sys = b.build().unwrap();
        let mut st = sys.initial_state();
        st.w[1] = Vector3::new(0.0, 0.0, 10.0);
        let opts = IntegratorOptions {
            duration_s: 2e-4,
            step_s: 1e-4,
            ..Default::default()
        };
        let tr = integrate(&sys, &st, &opts, &[]).unwrap();
        assert_eq!(tr.notes.len(), 1);
        assert!(
            tr.notes[0].contains("`tube`") && tr.notes[0].contains("partial"),
            "{:?}",
            tr.notes
        );
    }
}
