//! Linear solves with flexible bodies condensed exactly through their diagonal modal block.
//!
//! A flexible body's elastic coordinates ξ enter the rest of the system only through its
//! interface coordinates w = Φξ (6 per interface). Written on y (the other unknowns, e.g.
//! body coordinates and multipliers, or independent coordinates after a null-space
//! projection) the full system is
//!
//! ```text
//! [ A_yy          A_yw Φ       ] [y]   [b_y]
//! [ Φᵀ A_wy   D + Φᵀ A_ww Φ    ] [ξ] = [b_ξ]
//! ```
//!
//! with D diagonal (λ_j in statics, β' + γ'·2ζ_jω_j + λ_j in a time step,
//! λ_j(1 + iη) − ω² + 2iζ_jω_jω at frequency ω). With the interface force F = A_wy y + A_ww w
//! it becomes ξ = D⁻¹(b_ξ − ΦᵀF), hence w = ΦD⁻¹b_ξ − H F with the interface receptance
//! H = Φ D⁻¹ Φᵀ (n_w × n_w, O(n_w²·n_modes) to form), and the small hybrid system
//!
//! ```text
//! [ A    −Bᵀ ] [y]   [ b_y      ]
//! [ B     H  ] [F] = [ Φ D⁻¹ b_ξ ]        (B = the rows of y that are w)
//! ```
//!
//! which needs no inverse of H (it is singular at the fixed-interface resonances of an
//! undamped body) and no inverse of D beyond its diagonal. This is exact: the tests compare it
//! with a dense solve of the full system to 1e-10.

use faer::Mat;
use faer::traits::ComplexField;

/// Scalars of the solves: f64 (statics, time steps) and c64 (frequency response).
pub(crate) trait Scalar:
    ComplexField
    + Copy
    + From<f64>
    + std::ops::Add<Output = Self>
    + std::ops::Sub<Output = Self>
    + std::ops::Mul<Output = Self>
    + std::ops::Div<Output = Self>
    + std::ops::Neg<Output = Self>
    + std::ops::AddAssign
    + std::ops::SubAssign
    + Send
    + Sync
{
    /// Modulus.
    fn mag(&self) -> f64;
}
impl Scalar for f64 {
    fn mag(&self) -> f64 {
        self.abs()
    }
}
impl Scalar for faer::c64 {
    fn mag(&self) -> f64 {
        self.norm()
    }
}

/// Where a body's interface coordinates w are in the unknowns y.
pub(crate) enum Coupling {
    /// w are the listed rows of y (Lagrange-multiplier form).
    Rows(Vec<usize>),
    /// w = B y with a dense B (n_w × n_y), e.g. the interface rows of a null-space basis.
    Dense(Mat<f64>),
}

impl Coupling {
    fn len(&self) -> usize {
        match self {
            Coupling::Rows(r) => r.len(),
            Coupling::Dense(b) => b.nrows(),
        }
    }
}

/// One flexible body in a structured solve.
pub(crate) struct FlexBlock<'a, T> {
    /// Φ (n_w × n_modes).
    pub phi: &'a Mat<f64>,
    /// Diagonal D (n_modes).
    pub d: Vec<T>,
    /// How this body's w coordinates sit in y.
    pub couple: Coupling,
    /// Offset of this body's ξ in the concatenated ξ vector.
    pub xi_off: usize,
    /// Direct coupling of ξ with six rows/columns of y (the body's frame coordinates in a
    /// time step with the full floating-frame inertia), if any.
    pub frame: Option<FrameCoupling>,
}

/// Frame rows of y receive L ξ, ξ rows receive R y_f (y_f = y[off..off + 6]).
pub(crate) struct FrameCoupling {
    /// Index of the first of the six frame coordinates in y.
    pub off: usize,
    /// L: 6 × n_modes.
    pub l: Mat<f64>,
    /// R: n_modes × 6.
    pub r: Mat<f64>,
}

/// H = Φ D⁻¹ Φᵀ.
pub(crate) fn receptance<T: Scalar>(phi: &Mat<f64>, d: &[T]) -> Mat<T> {
    let (nw, ne) = (phi.nrows(), phi.ncols());
    let inv: Vec<T> = d.iter().map(|v| T::from(1.0) / *v).collect();
    let mut h = Mat::<T>::zeros(nw, nw);
    for i in 0..nw {
        for j in 0..=i {
            let mut s = T::from(0.0);
            for k in 0..ne {
                let p = phi[(i, k)] * phi[(j, k)];
                if p != 0.0 {
                    s += inv[k] * T::from(p);
                }
            }
            h[(i, j)] = s;
            h[(j, i)] = s;
        }
    }
    h
}

/// Solves the hybrid system for given A (n_y × n_y), flexible blocks and right-hand sides.
/// With a [`FrameCoupling`], ξ = D⁻¹(b_ξ − ΦᵀF − R y_f), so the frame rows gain
/// −L D⁻¹ R on y_f, −L D⁻¹ Φᵀ on F and −L D⁻¹ b_ξ on the right; the F rows gain Φ D⁻¹ R on
/// y_f — still exact, O(6·n_modes·(6 + n_w)) more per body;
/// `b_y` must already have the w rows folded into `b_xi` (see [`fold_w_rows`]).
/// `h` optionally supplies precomputed receptances per block. Returns (y, ξ), or `None` if
/// the system is numerically singular.
pub(crate) fn solve_hybrid<T: Scalar>(
    a: &Mat<T>,
    flex: &[FlexBlock<'_, T>],
    b_y: &[T],
    b_xi: &[T],
    h: Option<&[Mat<T>]>,
) -> Option<(Vec<T>, Vec<T>)> {
    let ny = a.nrows();
    let nw: usize = flex.iter().map(|f| f.couple.len()).sum();
    let n = ny + nw;
    let mut s = Mat::<T>::zeros(n, n);
    for j in 0..ny {
        for i in 0..ny {
            s[(i, j)] = a[(i, j)];
        }
    }
    let mut rhs = Mat::<T>::zeros(n, 1);
    for i in 0..ny {
        rhs[(i, 0)] = b_y[i];
    }
    let mut off = ny;
    for (bi, f) in flex.iter().enumerate() {
        let nb = f.couple.len();
        let hb;
        let hr = match h {
            Some(hs) => &hs[bi],
            None => {
                hb = receptance(f.phi, &f.d);
                &hb
            }
        };
        match &f.couple {
            Coupling::Rows(rows) => {
                for (k, &row) in rows.iter().enumerate() {
                    s[(row, off + k)] = T::from(-1.0);
                    s[(off + k, row)] = T::from(1.0);
                }
            }
            Coupling::Dense(b) => {
                for k in 0..nb {
                    for j in 0..ny {
                        let v = b[(k, j)];
                        if v != 0.0 {
                            s[(j, off + k)] = T::from(-v);
                            s[(off + k, j)] = T::from(v);
                        }
                    }
                }
            }
        }
        for i in 0..nb {
            for j in 0..nb {
                s[(off + i, off + j)] = hr[(i, j)];
            }
        }
        let ne = f.phi.ncols();
        if let Some(fc) = &f.frame {
            let o = fc.off;
            for a in 0..6 {
                for k in 0..ne {
                    let lk = T::from(fc.l[(a, k)]) / f.d[k];
                    if fc.l[(a, k)] == 0.0 {
                        continue;
                    }
                    for b in 0..6 {
                        s[(o + a, o + b)] -= lk * T::from(fc.r[(k, b)]);
                    }
                    for i in 0..nb {
                        s[(o + a, off + i)] -= lk * T::from(f.phi[(i, k)]);
                    }
                    rhs[(o + a, 0)] -= lk * b_xi[f.xi_off + k];
                }
            }
            for i in 0..nb {
                for k in 0..ne {
                    let p = f.phi[(i, k)];
                    if p == 0.0 {
                        continue;
                    }
                    let pk = T::from(p) / f.d[k];
                    for b in 0..6 {
                        s[(off + i, o + b)] += pk * T::from(fc.r[(k, b)]);
                    }
                }
            }
        }
        // Φ D⁻¹ b_ξ.
        for i in 0..nb {
            let mut acc = T::from(0.0);
            for k in 0..ne {
                let p = f.phi[(i, k)];
                if p != 0.0 {
                    acc += T::from(p) * b_xi[f.xi_off + k] / f.d[k];
                }
            }
            rhs[(off + i, 0)] = acc;
        }
        off += nb;
    }
    let sol = super::dense::solve(s, rhs)?;
    let y: Vec<T> = (0..ny).map(|i| sol[(i, 0)]).collect();
    let n_xi: usize = flex
        .iter()
        .map(|f| f.xi_off + f.phi.ncols())
        .max()
        .unwrap_or(0);
    let mut xi = vec![T::from(0.0); n_xi.max(b_xi.len())];
    let mut off = ny;
    for f in flex {
        let nb = f.couple.len();
        for k in 0..f.phi.ncols() {
            let mut acc = b_xi[f.xi_off + k];
            for i in 0..nb {
                let p = f.phi[(i, k)];
                if p != 0.0 {
                    acc -= T::from(p) * sol[(off + i, 0)];
                }
            }
            if let Some(fc) = &f.frame {
                for b in 0..6 {
                    acc -= T::from(fc.r[(k, b)]) * sol[(fc.off + b, 0)];
                }
            }
            xi[f.xi_off + k] = acc / f.d[k];
        }
        off += nb;
    }
    Some((y, xi))
}

/// Moves the w rows of a right-hand side on x into b_ξ (b_ξ += Φᵀ b_w) and zeros them.
pub(crate) fn fold_w_rows<T: Scalar>(
    b_x: &mut [T],
    b_xi: &mut [T],
    phi: &Mat<f64>,
    w_off: usize,
    xi_off: usize,
) {
    let (nw, ne) = (phi.nrows(), phi.ncols());
    for k in 0..ne {
        let mut acc = T::from(0.0);
        for i in 0..nw {
            let p = phi[(i, k)];
            if p != 0.0 {
                acc += T::from(p) * b_x[w_off + i];
            }
        }
        b_xi[xi_off + k] += acc;
    }
    for v in &mut b_x[w_off..w_off + nw] {
        *v = T::from(0.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hybrid_equals_dense() {
        // y: 4 unknowns, rows 2..4 are w of one body with 5 modes.
        let ny = 4;
        let phi = Mat::from_fn(2, 5, |i, k| ((i + 1) as f64 * 0.3 + k as f64 * 0.17).sin());
        let d: Vec<f64> = (0..5).map(|k| 3.0 + k as f64).collect();
        let a = Mat::from_fn(ny, ny, |i, j| {
            if i == j {
                5.0
            } else {
                0.3 / (1.0 + i as f64 + j as f64)
            }
        });
        let by = vec![1.0, -2.0, 0.5, 0.25];
        let bxi = vec![0.1, 0.2, -0.3, 0.0, 0.4];
        // Dense system on (y0, y1, ξ) with w = Φξ.
        let nu = 2 + 5;
        let t = Mat::from_fn(ny, nu, |i, j| {
            if i < 2 {
                if i == j { 1.0 } else { 0.0 }
            } else if j >= 2 {
                phi[(i - 2, j - 2)]
            } else {
                0.0
            }
        });
        let mut full = t.transpose() * &a * &t;
        for k in 0..5 {
            full[(2 + k, 2 + k)] += d[k];
        }
        let mut rhs = Mat::zeros(nu, 1);
        let by_t = t.transpose() * Mat::from_fn(ny, 1, |i, _| by[i]);
        for i in 0..nu {
            rhs[(i, 0)] = by_t[(i, 0)] + if i >= 2 { bxi[i - 2] } else { 0.0 };
        }
        let u = crate::mbs::dense::solve(full, rhs).unwrap();
        let (mut bx, mut bx2) = (by.clone(), bxi.clone());
        fold_w_rows(&mut bx, &mut bx2, &phi, 2, 0);
        let blk = FlexBlock {
            phi: &phi,
            d: d.clone(),
            couple: Coupling::Rows(vec![2, 3]),
            xi_off: 0,
            frame: None,
        };
        let (y, xi) = solve_hybrid(&a, &[blk], &bx, &bx2, None).unwrap();
        assert!((y[0] - u[(0, 0)]).abs() < 1e-13 && (y[1] - u[(1, 0)]).abs() < 1e-13);
        for k in 0..5 {
            assert!((xi[k] - u[(2 + k, 0)]).abs() < 1e-13);
        }
        // w rows of y equal Φξ.
        for i in 0..2 {
            let w: f64 = (0..5).map(|k| phi[(i, k)] * xi[k]).sum();
            assert!((y[2 + i] - w).abs() < 1e-13);
        }
    }

    #[test]
    fn hybrid_with_frame_coupling_equals_dense() {
        // y: 6 frame unknowns (0..6) + 2 w rows (6, 7); 4 modes; L, R non-symmetric.
        let ny = 8;
        let ne = 4;
        let phi = Mat::from_fn(2, ne, |i, k| {
            ((i + 2) as f64 * 0.41 + k as f64 * 0.23).cos()
        });
        let d: Vec<f64> = (0..ne).map(|k| 4.0 + 0.5 * k as f64).collect();
        let a = Mat::from_fn(ny, ny, |i, j| {
            if i == j {
                6.0 + i as f64
            } else {
                0.2 / (1.0 + i as f64 + 2.0 * j as f64)
            }
        });
        let l = Mat::from_fn(6, ne, |i, k| 0.1 * ((i * 3 + k) as f64).sin());
        let r = Mat::from_fn(ne, 6, |k, i| 0.07 * ((i + 5 * k) as f64).cos());
        let by: Vec<f64> = (0..ny).map(|i| 0.3 * i as f64 - 1.0).collect();
        let bxi: Vec<f64> = (0..ne).map(|k| 0.2 - 0.1 * k as f64).collect();
        // Dense on (y0..y5, ξ) with w = Φξ.
        let nu = 6 + ne;
        let t = Mat::from_fn(ny, nu, |i, j| {
            if i < 6 {
                if i == j { 1.0 } else { 0.0 }
            } else if j >= 6 {
                phi[(i - 6, j - 6)]
            } else {
                0.0
            }
        });
        let mut full = t.transpose() * &a * &t;
        for k in 0..ne {
            full[(6 + k, 6 + k)] += d[k];
            for i in 0..6 {
                full[(i, 6 + k)] += l[(i, k)];
                full[(6 + k, i)] += r[(k, i)];
            }
        }
        let by_t = t.transpose() * Mat::from_fn(ny, 1, |i, _| by[i]);
        let rhs = Mat::from_fn(nu, 1, |i, _| {
            by_t[(i, 0)] + if i >= 6 { bxi[i - 6] } else { 0.0 }
        });
        let u = crate::mbs::dense::solve(full, rhs).unwrap();
        let (mut bx, mut bx2) = (by.clone(), bxi.clone());
        fold_w_rows(&mut bx, &mut bx2, &phi, 6, 0);
        let blk = FlexBlock {
            phi: &phi,
            d,
            couple: Coupling::Rows(vec![6, 7]),
            xi_off: 0,
            frame: Some(FrameCoupling { off: 0, l, r }),
        };
        let (y, xi) = solve_hybrid(&a, &[blk], &bx, &bx2, None).unwrap();
        for i in 0..6 {
            assert!(
                (y[i] - u[(i, 0)]).abs() < 1e-13,
                "{i}: {} {}",
                y[i],
                u[(i, 0)]
            );
        }
        for k in 0..ne {
            assert!((xi[k] - u[(6 + k, 0)]).abs() < 1e-13);
        }
    }
}
