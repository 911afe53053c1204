//! Quadrature rules on the reference tetrahedron {ξ, η, ζ ≥ 0, ξ + η + ζ ≤ 1}.
//!
//! Every rule's weights sum to the reference volume 1/6, so `Σ w_q f(x_q) ≈ ∫ f dξ dη dζ`
//! and an element integral is `Σ w_q f(x_q) det J(x_q)`. The point sets are symmetric orbits
//! in barycentric coordinates (L0, L1, L2, L3) with (ξ, η, ζ) = (L1, L2, L3):
//! - a 4-orbit `[a, a, a, 1 − 3a]` (4 points),
//! - a 6-orbit `[b, b, ½ − b, ½ − b]` (6 points).
//!
//! Sources of the coefficients:
//! - [`TET_1`]: centroid rule (degree 1).
//! - [`TET_4`]: the classical 4-point rule, a = (5 − √5)/20 (degree 2); e.g. Zienkiewicz &
//!   Taylor, *The Finite Element Method*, Vol. 1, Table 5.4.
//! - [`TET_11_KEAST`]: P. Keast, "Moderate-degree tetrahedral quadrature formulas",
//!   CMAME 55 (1986) 339–348, rule #4 (degree 4, one negative weight at the centroid).
//! - [`TET_14`]: the positive 14-point degree-5 rule (two 4-orbits and one 6-orbit), as given
//!   by N. Walkington, "Quadrature on simplices of arbitrary dimension" (CMU, 2000) and used
//!   e.g. by libMesh's `QGauss` FIFTH order on tets (also Keast's rule #6 family).
//!
//! The unit tests check every rule against the exact monomial integrals
//! ∫ ξ^a η^b ζ^c = a! b! c! / (a + b + c + 3)! for all a + b + c ≤ degree, and that each
//! fails for some monomial of degree + 1.

/// A quadrature rule on the reference tetrahedron: points (ξ, η, ζ) and weights summing to 1/6.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TetRule {
    /// Short human-readable name (used in reports and benchmarks).
    pub name: &'static str,
    /// Polynomial degree integrated exactly: every monomial ξ^a η^b ζ^c with a + b + c ≤ degree.
    pub degree: usize,
    /// Quadrature points in reference coordinates (ξ, η, ζ).
    pub points: &'static [[f64; 3]],
    /// Weights, one per point; they sum to 1/6 (the reference volume).
    pub weights: &'static [f64],
}

impl TetRule {
    /// Number of quadrature points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// True if the rule has no points (never for the rules of this module).
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// True if every weight is positive (a positive rule keeps a mass matrix positive definite
    /// for any element shape).
    pub fn is_positive(&self) -> bool {
        self.weights.iter().all(|&w| w > 0.0)
    }

    /// Applies the rule to `f` on the reference tetrahedron: `Σ w_q f(x_q)`.
    pub fn integrate<F: FnMut([f64; 3]) -> f64>(&self, mut f: F) -> f64 {
        self.points
            .iter()
            .zip(self.weights)
            .map(|(&p, &w)| w * f(p))
            .sum()
    }
}

/// Reference coordinates of a 4-orbit `[a, a, a, 1 − 3a]` (barycentric L0 = 1 − 3a first).
const fn orbit4(a: f64) -> [[f64; 3]; 4] {
    let b = 1.0 - 3.0 * a;
    [[a, a, a], [b, a, a], [a, b, a], [a, a, b]]
}

/// Reference coordinates of the 6-orbit of barycentric `[b, b, c, c]` with c = ½ − b.
const fn orbit6(b: f64) -> [[f64; 3]; 6] {
    let c = 0.5 - b;
    // (L1, L2, L3) for the 6 distinct permutations of {b, b, c, c} over (L0..L3).
    [
        [b, c, c],
        [c, b, c],
        [c, c, b],
        [c, b, b],
        [b, c, b],
        [b, b, c],
    ]
}

/// Concatenates orbit point lists into one fixed-size array at compile time.
const fn concat<const N: usize>(parts: &[&[[f64; 3]]]) -> [[f64; 3]; N] {
    let mut out = [[0.0; 3]; N];
    let mut k = 0;
    let mut p = 0;
    while p < parts.len() {
        let mut i = 0;
        while i < parts[p].len() {
            out[k] = parts[p][i];
            k += 1;
            i += 1;
        }
        p += 1;
    }
    assert!(k == N, "orbit sizes do not add up");
    out
}

static P1: [[f64; 3]; 1] = [[0.25, 0.25, 0.25]];
static W1: [f64; 1] = [1.0 / 6.0];

/// Centroid rule, 1 point, degree 1 (exact for the constant-strain Tet4 stiffness).
pub const TET_1: TetRule = TetRule {
    name: "tet1",
    degree: 1,
    points: &P1,
    weights: &W1,
};

/// a = (5 − √5)/20.
const A4: f64 = 0.138_196_601_125_010_5;
static P4: [[f64; 3]; 4] = orbit4(A4);
static W4: [f64; 4] = [1.0 / 24.0; 4];

/// Classical 4-point rule, degree 2 (exact for the Tet4 consistent mass and the straight
/// Tet10 stiffness).
pub const TET_4: TetRule = TetRule {
    name: "tet4",
    degree: 2,
    points: &P4,
    weights: &W4,
};

// Keast (1986) rule #4 (weights in the 1/6 normalisation): centroid weight −74/5625,
// 4-orbit a = 1/14, 6-orbit b = (1 + √(5/14))/4.
const K11_A: f64 = 1.0 / 14.0;
const K11_B: f64 = 0.399_403_576_166_799_2;
static P11: [[f64; 3]; 11] = concat::<11>(&[&P1, &orbit4(K11_A), &orbit6(K11_B)]);
static W11: [f64; 11] = [
    -74.0 / 5625.0,
    343.0 / 45000.0,
    343.0 / 45000.0,
    343.0 / 45000.0,
    343.0 / 45000.0,
    56.0 / 2250.0,
    56.0 / 2250.0,
    56.0 / 2250.0,
    56.0 / 2250.0,
    56.0 / 2250.0,
    56.0 / 2250.0,
];

/// Keast's 11-point rule, degree 4, with a negative centroid weight (kept for comparison
/// with other codes; prefer [`TET_14`]).
pub const TET_11_KEAST: TetRule = TetRule {
    name: "keast11",
    degree: 4,
    points: &P11,
    weights: &W11,
};

// Walkington's 14-point degree-5 rule (libMesh QGauss FIFTH on Tet).
const W14_A1: f64 = 0.310_885_919_263_300_6;
const W14_A2: f64 = 0.092_735_250_310_891_23;
const W14_B: f64 = 0.454_496_295_874_350_35;
const W14_W1: f64 = 0.018_781_320_953_002_642;
const W14_W2: f64 = 0.012_248_840_519_393_658;
const W14_W3: f64 = 0.007_091_003_462_846_912;
static P14: [[f64; 3]; 14] = concat::<14>(&[&orbit4(W14_A1), &orbit4(W14_A2), &orbit6(W14_B)]);
static W14: [f64; 14] = [
    W14_W1, W14_W1, W14_W1, W14_W1, W14_W2, W14_W2, W14_W2, W14_W2, W14_W3, W14_W3, W14_W3, W14_W3,
    W14_W3, W14_W3,
];

/// Positive 14-point rule, degree 5 (Walkington 2000). The default for Tet10 stiffness and
/// mass: exact on straight Tet10 (mass integrand degree 4) and the best small positive rule
/// for curved ones, whose det J is cubic.
pub const TET_14: TetRule = TetRule {
    name: "walkington14",
    degree: 5,
    points: &P14,
    weights: &W14,
};

/// All rules of this module, lowest degree first.
pub const ALL_RULES: [TetRule; 4] = [TET_1, TET_4, TET_11_KEAST, TET_14];

#[cfg(test)]
mod tests {
    use super::*;

    fn fact(n: u32) -> f64 {
        (1..=n).map(f64::from).product()
    }

    /// ∫ ξ^a η^b ζ^c over the reference tet = a! b! c! / (a+b+c+3)!.
    fn exact(a: u32, b: u32, c: u32) -> f64 {
        fact(a) * fact(b) * fact(c) / fact(a + b + c + 3)
    }

    /// Largest relative error over all monomials of total degree exactly `d`.
    fn max_err_of_degree(rule: &TetRule, d: u32) -> f64 {
        let mut worst: f64 = 0.0;
        for a in 0..=d {
            for b in 0..=d - a {
                let c = d - a - b;
                let q = rule
                    .integrate(|p| p[0].powi(a as i32) * p[1].powi(b as i32) * p[2].powi(c as i32));
                let e = exact(a, b, c);
                worst = worst.max(((q - e) / e).abs());
            }
        }
        worst
    }

    #[test]
    fn rules_are_exact_to_their_degree_and_not_beyond() {
        for rule in ALL_RULES {
            assert_eq!(rule.points.len(), rule.weights.len(), "{}", rule.name);
            let wsum: f64 = rule.weights.iter().sum();
            assert!(
                (wsum - 1.0 / 6.0).abs() < 1e-15,
                "{}: weight sum {wsum}",
                rule.name
            );
            for d in 0..=rule.degree as u32 {
                let e = max_err_of_degree(&rule, d);
                assert!(e < 1e-13, "{} degree {d}: relative error {e:e}", rule.name);
            }
            // Teeth: some monomial of degree + 1 is not integrated exactly.
            let e = max_err_of_degree(&rule, rule.degree as u32 + 1);
            assert!(
                e > 1e-6,
                "{} unexpectedly exact at degree {}",
                rule.name,
                rule.degree + 1
            );
        }
    }

    #[test]
    fn points_inside_and_positivity() {
        for rule in ALL_RULES {
            for p in rule.points {
                assert!(
                    p.iter().all(|&x| x > 0.0) && p[0] + p[1] + p[2] < 1.0,
                    "{}",
                    rule.name
                );
            }
        }
        assert!(TET_1.is_positive() && TET_4.is_positive() && TET_14.is_positive());
        assert!(!TET_11_KEAST.is_positive());
        assert_eq!(TET_14.len(), 14);
        assert_eq!(TET_11_KEAST.len(), 11);
    }

    #[test]
    fn points_are_distinct() {
        for rule in ALL_RULES {
            for i in 0..rule.len() {
                for j in 0..i {
                    let d: f64 = (0..3)
                        .map(|k| (rule.points[i][k] - rule.points[j][k]).abs())
                        .sum();
                    assert!(d > 1e-3, "{}: points {i} and {j} coincide", rule.name);
                }
            }
        }
    }
}
