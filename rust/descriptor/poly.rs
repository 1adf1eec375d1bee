//! The degree-3 trivariate polynomial P of the shape descriptor (section 4).
//!
//! Coefficients c_1..c_20 multiply the monomials in the authors' order: by degree,
//! lexicographic within a degree (1, x, y, z, x^2, xy, xz, y^2, yz, z^2, x^3, x^2y,
//! x^2z, xy^2, xyz, xz^2, y^3, y^2z, yz^2, z^3). Index k here is c_{k+1} there.

use glam::{DMat3, DVec3};

/// Number of coefficients of a trivariate cubic.
pub const N_COEFFS: usize = 20;

/// Exponents (of x, y, z) of each monomial, in coefficient order.
pub const EXPONENTS: [[u8; 3]; N_COEFFS] = [
    [0, 0, 0],
    [1, 0, 0],
    [0, 1, 0],
    [0, 0, 1],
    [2, 0, 0],
    [1, 1, 0],
    [1, 0, 1],
    [0, 2, 0],
    [0, 1, 1],
    [0, 0, 2],
    [3, 0, 0],
    [2, 1, 0],
    [2, 0, 1],
    [1, 2, 0],
    [1, 1, 1],
    [1, 0, 2],
    [0, 3, 0],
    [0, 2, 1],
    [0, 1, 2],
    [0, 0, 3],
];

/// Coefficient index of x^a y^b z^c by [a][b][c]; u8::MAX past degree 3.
/// A table, since the translations of every query look indices up in their
/// inner loops.
const INDEX: [[[u8; 4]; 4]; 4] = {
    let mut table = [[[u8::MAX; 4]; 4]; 4];
    let mut k = 0;
    while k < N_COEFFS {
        let [a, b, c] = EXPONENTS[k];
        table[a as usize][b as usize][c as usize] = k as u8;
        k += 1;
    }
    table
};

/// Coefficient index of the monomial q_i q_j, by [i][j] (axes 0-2).
const PAIR: [[usize; 3]; 3] = {
    let mut table = [[0; 3]; 3];
    let mut i = 0;
    while i < 3 {
        let mut j = 0;
        while j < 3 {
            let mut e = [0u8; 3];
            e[i] += 1;
            e[j] += 1;
            table[i][j] = INDEX[e[0] as usize][e[1] as usize][e[2] as usize] as usize;
            j += 1;
        }
        i += 1;
    }
    table
};

/// Coefficient index of the monomial q_i q_j q_k, by [i][j][k].
const TRIPLE: [[[usize; 3]; 3]; 3] = {
    let mut table = [[[0; 3]; 3]; 3];
    let mut i = 0;
    while i < 3 {
        let mut j = 0;
        while j < 3 {
            let mut k = 0;
            while k < 3 {
                let mut e = [0u8; 3];
                e[i] += 1;
                e[j] += 1;
                e[k] += 1;
                table[i][j][k] = INDEX[e[0] as usize][e[1] as usize][e[2] as usize] as usize;
                k += 1;
            }
            j += 1;
        }
        i += 1;
    }
    table
};

/// Orderings of each monomial's variables, d! / (a! b! c!): how many entries
/// of the symmetric tensor of its degree share its coefficient.
const ORDERINGS: [f64; N_COEFFS] = {
    const FACTORIAL: [u32; 4] = [1, 1, 2, 6];
    let mut table = [0.0; N_COEFFS];
    let mut k = 0;
    while k < N_COEFFS {
        let [a, b, c] = EXPONENTS[k];
        let n =
            FACTORIAL[(a + b + c) as usize] / (FACTORIAL[a as usize] * FACTORIAL[b as usize] * FACTORIAL[c as usize]);
        table[k] = n as f64;
        k += 1;
    }
    table
};

/// Coefficient index of x^a y^b z^c (a + b + c <= 3).
#[inline]
fn index_of(e: [u8; 3]) -> usize {
    let k = INDEX[e[0] as usize][e[1] as usize][e[2] as usize];
    debug_assert!(k != u8::MAX, "monomial of degree <= 3");
    usize::from(k)
}

/// The monomials at p, in coefficient order.
#[inline]
pub fn monomials(p: DVec3) -> [f64; N_COEFFS] {
    let (x, y, z) = (p.x, p.y, p.z);
    let (xx, yy, zz) = (x * x, y * y, z * z);
    [
        1.0,
        x,
        y,
        z,
        xx,
        x * y,
        x * z,
        yy,
        y * z,
        zz,
        xx * x,
        xx * y,
        xx * z,
        x * yy,
        x * y * z,
        x * zz,
        yy * y,
        yy * z,
        y * zz,
        zz * z,
    ]
}

/// Partial derivatives of the monomials at p: rows d/dx, d/dy, d/dz.
#[inline]
pub fn monomial_gradients(p: DVec3) -> [[f64; N_COEFFS]; 3] {
    let (x, y, z) = (p.x, p.y, p.z);
    let (xx, yy, zz) = (x * x, y * y, z * z);
    let (xy, xz, yz) = (x * y, x * z, y * z);
    [
        [
            0.0,
            1.0,
            0.0,
            0.0,
            2.0 * x,
            y,
            z,
            0.0,
            0.0,
            0.0,
            3.0 * xx,
            2.0 * xy,
            2.0 * xz,
            yy,
            yz,
            zz,
            0.0,
            0.0,
            0.0,
            0.0,
        ],
        [
            0.0,
            0.0,
            1.0,
            0.0,
            0.0,
            x,
            0.0,
            2.0 * y,
            z,
            0.0,
            0.0,
            xx,
            0.0,
            2.0 * xy,
            xz,
            0.0,
            3.0 * yy,
            2.0 * yz,
            zz,
            0.0,
        ],
        [
            0.0,
            0.0,
            0.0,
            1.0,
            0.0,
            0.0,
            x,
            0.0,
            y,
            2.0 * z,
            0.0,
            0.0,
            xx,
            0.0,
            xy,
            2.0 * xz,
            0.0,
            yy,
            2.0 * yz,
            3.0 * zz,
        ],
    ]
}

/// The mirror y -> -y as a scale of a point (`p * MIRROR`), the map of [`Cubic::mirrored`].
pub const MIRROR: DVec3 = DVec3::new(1.0, -1.0, 1.0);

/// A cubic P(p) = sum_k c_k m_k(p).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cubic(pub [f64; N_COEFFS]);

impl Cubic {
    /// The plane n . p through the origin (for unit n, a descriptor whose
    /// gradient is n everywhere).
    pub fn plane(n: DVec3) -> Cubic {
        let mut c = [0.0; N_COEFFS];
        c[1..4].copy_from_slice(&n.to_array());
        Cubic(c)
    }

    pub fn eval(&self, p: DVec3) -> f64 {
        dot(&self.0, &monomials(p))
    }

    pub fn gradient(&self, p: DVec3) -> DVec3 {
        let [dx, dy, dz] = monomial_gradients(p);
        DVec3::new(dot(&self.0, &dx), dot(&self.0, &dy), dot(&self.0, &dz))
    }

    /// Moves p toward the zero set by `steps` damped Newton steps,
    /// p <- p - P grad P / (|grad P|^2 + damping), each at most `max_step` long:
    /// the learned model's surface steps (jax_train/model.py `project_to_surface`).
    pub fn toward_zero(&self, mut p: DVec3, steps: u32, damping: f64, max_step: f64) -> DVec3 {
        for _ in 0..steps {
            let gradient = self.gradient(p);
            let step = gradient * (self.eval(p) / (gradient.length_squared() + damping));
            let length = (step.length_squared() + 1e-12).sqrt();
            p -= step * (max_step / length).min(1.0);
        }
        p
    }

    /// The same polynomial expressed in another frame: with q = old_from_new * p,
    /// the result R satisfies R(p) = self(q) for all p.
    ///
    /// By degree: each homogeneous part is a symmetric tensor (the
    /// coefficient of a monomial shared among the orderings of its variables),
    /// and the substitution multiplies each of its indices by old_from_new:
    /// about 300 multiply-adds, against 400 to apply a 20 x 20 matrix alone.
    pub fn rotated(&self, old_from_new: DMat3) -> Cubic {
        let cols = old_from_new.to_cols_array_2d();
        // m[i][a]: row i, column a; q_i = sum_a m[i][a] p_a.
        let m: [[f64; 3]; 3] = std::array::from_fn(|i| std::array::from_fn(|a| cols[a][i]));
        let c = &self.0;
        let mut out = [0.0; N_COEFFS];
        out[0] = c[0];
        for a in 0..3 {
            out[1 + a] = (0..3).map(|i| c[1 + i] * m[i][a]).sum();
        }
        // Degree 2: Q' = M^T Q M.
        let q: [[f64; 3]; 3] = std::array::from_fn(|i| std::array::from_fn(|j| c[PAIR[i][j]] / ORDERINGS[PAIR[i][j]]));
        let mq: [[f64; 3]; 3] =
            std::array::from_fn(|a| std::array::from_fn(|j| (0..3).map(|i| m[i][a] * q[i][j]).sum()));
        for a in 0..3 {
            for b in 0..3 {
                out[PAIR[a][b]] += (0..3).map(|j| mq[a][j] * m[j][b]).sum::<f64>();
            }
        }
        // Degree 3: T' = T x_1 M x_2 M x_3 M, one index at a time.
        let t: [[[f64; 3]; 3]; 3] = std::array::from_fn(|i| {
            std::array::from_fn(|j| std::array::from_fn(|k| c[TRIPLE[i][j][k]] / ORDERINGS[TRIPLE[i][j][k]]))
        });
        let t1: [[[f64; 3]; 3]; 3] = std::array::from_fn(|a| {
            std::array::from_fn(|j| std::array::from_fn(|k| (0..3).map(|i| m[i][a] * t[i][j][k]).sum()))
        });
        let t2: [[[f64; 3]; 3]; 3] = std::array::from_fn(|a| {
            std::array::from_fn(|b| std::array::from_fn(|k| (0..3).map(|j| m[j][b] * t1[a][j][k]).sum()))
        });
        for a in 0..3 {
            for b in 0..3 {
                for d in 0..3 {
                    out[TRIPLE[a][b][d]] += (0..3).map(|k| m[k][d] * t2[a][b][k]).sum::<f64>();
                }
            }
        }
        Cubic(out)
    }

    /// The polynomial about another origin: R(p) = self(p + d). Each monomial
    /// (x + d_x)^a (y + d_y)^b (z + d_z)^c expands by the binomial theorem.
    pub fn translated(&self, d: DVec3) -> Cubic {
        const BINOMIAL: [[f64; 4]; 4] = [
            [1.0, 0.0, 0.0, 0.0],
            [1.0, 1.0, 0.0, 0.0],
            [1.0, 2.0, 1.0, 0.0],
            [1.0, 3.0, 3.0, 1.0],
        ];
        // powers[axis][n] = d_axis^n
        let powers = d.to_array().map(|v| [1.0, v, v * v, v * v * v]);
        let term = |axis: usize, n: u8, k: u8| BINOMIAL[n as usize][k as usize] * powers[axis][(n - k) as usize];
        let mut c = [0.0; N_COEFFS];
        for (&ck, &[a, b, e]) in self.0.iter().zip(&EXPONENTS) {
            if ck == 0.0 {
                continue;
            }
            for i in 0..=a {
                let x = ck * term(0, a, i);
                for j in 0..=b {
                    let xy = x * term(1, b, j);
                    for l in 0..=e {
                        c[index_of([i, j, l])] += xy * term(2, e, l);
                    }
                }
            }
        }
        Cubic(c)
    }

    /// The polynomial in coordinates scaled by `s`: R(p) = self(s p) / s, which
    /// keeps R's gradient equal to self's (a degree-d coefficient gains s^(d-1)).
    pub fn scaled(&self, s: f64) -> Cubic {
        let mut c = self.0;
        for (c, e) in c.iter_mut().zip(&EXPONENTS) {
            let degree = e.iter().map(|&p| i32::from(p)).sum::<i32>();
            *c *= s.powi(degree - 1);
        }
        Cubic(c)
    }

    /// The mirror image y -> -y: R(x, y, z) = self(x, -y, z), the coefficients of
    /// odd powers of y negated. In the incident frame the medium scatters the
    /// mirrored shape into the mirrored exits, so a model may be asked about
    /// either (`inference::ask`); the normal-aligned frame maps onto itself.
    pub fn mirrored(&self) -> Cubic {
        let mut c = self.0;
        for (c, e) in c.iter_mut().zip(&EXPONENTS) {
            if e[1] % 2 == 1 {
                *c = -*c;
            }
        }
        Cubic(c)
    }

    pub fn to_f32(&self) -> [f32; N_COEFFS] {
        self.0.map(|c| c as f32)
    }

    pub fn from_f32(c: &[f32; N_COEFFS]) -> Cubic {
        Cubic(c.map(f64::from))
    }
}

#[inline]
fn dot(a: &[f64; N_COEFFS], b: &[f64; N_COEFFS]) -> f64 {
    a.iter().zip(b).map(|(a, b)| a * b).sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_pcg::Pcg64Mcg;

    #[test]
    fn scaling_substitutes_s_p_and_divides_by_s() {
        let mut rng = Pcg64Mcg::seed_from_u64(5);
        let p = Cubic(std::array::from_fn(|_| rng.random_range(-1.0..1.0)));
        let s = 0.37;
        let q = p.scaled(s);
        for _ in 0..10 {
            let x = DVec3::new(rng.random(), rng.random(), rng.random());
            assert!((q.eval(x) - p.eval(s * x) / s).abs() < 1e-12);
        }
    }

    /// Translation is the substitution p -> p + d: exact recovery of random
    /// cubics at random points, and a round trip back to the original.
    #[test]
    fn translation_substitutes_p_plus_d() {
        let mut rng = Pcg64Mcg::seed_from_u64(11);
        for _ in 0..20 {
            let p = Cubic(std::array::from_fn(|_| rng.random_range(-1.0..1.0)));
            let d = DVec3::new(
                rng.random_range(-2.0..2.0),
                rng.random_range(-2.0..2.0),
                rng.random_range(-2.0..2.0),
            );
            let q = p.translated(d);
            for _ in 0..10 {
                let x = DVec3::new(
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                );
                assert!(
                    (q.eval(x) - p.eval(x + d)).abs() < 1e-11,
                    "{} vs {}",
                    q.eval(x),
                    p.eval(x + d)
                );
            }
            let back = q.translated(-d);
            assert!(back.0.iter().zip(&p.0).all(|(a, b)| (a - b).abs() < 1e-10));
        }
    }

    /// The mirror is the substitution y -> -y (the same as the general frame
    /// change by diag(1, -1, 1)), and the surface steps commute with it: a
    /// model asked about the mirrored shape lands on the mirrored surface.
    #[test]
    fn mirror_substitutes_minus_y_and_commutes_with_the_surface_steps() {
        let mut rng = Pcg64Mcg::seed_from_u64(9);
        let p = Cubic(std::array::from_fn(|_| rng.random_range(-1.0..1.0)));
        let m = p.mirrored();
        let by_frame = p.rotated(DMat3::from_diagonal(MIRROR));
        assert!(m.0.iter().zip(&by_frame.0).all(|(a, b)| (a - b).abs() < 1e-12));
        assert_eq!(m.mirrored(), p);
        for _ in 0..10 {
            let x = 4.0 * DVec3::new(rng.random(), rng.random(), rng.random()) - 2.0;
            assert!((m.eval(x) - p.eval(x * MIRROR)).abs() < 1e-12);
            let stepped = p.toward_zero(x * MIRROR, 8, 0.1, 1.0) * MIRROR;
            assert!((m.toward_zero(x, 8, 0.1, 1.0) - stepped).length() < 1e-12);
        }
    }

    fn random_rotation(rng: &mut Pcg64Mcg) -> DMat3 {
        let axis = DVec3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        DMat3::from_axis_angle(axis.normalize(), rng.random_range(0.0..std::f64::consts::TAU))
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let mut rng = Pcg64Mcg::seed_from_u64(1);
        let p = Cubic(std::array::from_fn(|_| rng.random_range(-1.0..1.0)));
        for _ in 0..100 {
            let x = DVec3::new(
                rng.random_range(-2.0..2.0),
                rng.random_range(-2.0..2.0),
                rng.random_range(-2.0..2.0),
            );
            let h = 1e-6;
            let fd = DVec3::new(
                p.eval(x + DVec3::X * h) - p.eval(x - DVec3::X * h),
                p.eval(x + DVec3::Y * h) - p.eval(x - DVec3::Y * h),
                p.eval(x + DVec3::Z * h) - p.eval(x - DVec3::Z * h),
            ) / (2.0 * h);
            assert!((fd - p.gradient(x)).length() < 1e-6);
        }
    }

    /// The frame change agrees with brute-force re-evaluation to 1e-10 (f64).
    #[test]
    fn rotation_matches_reevaluation() {
        let mut rng = Pcg64Mcg::seed_from_u64(2);
        for _ in 0..50 {
            let p = Cubic(std::array::from_fn(|_| rng.random_range(-1.0..1.0)));
            let old_from_new = random_rotation(&mut rng);
            let r = p.rotated(old_from_new);
            for _ in 0..50 {
                let x = DVec3::new(
                    rng.random_range(-3.0..3.0),
                    rng.random_range(-3.0..3.0),
                    rng.random_range(-3.0..3.0),
                );
                let err = (r.eval(x) - p.eval(old_from_new * x)).abs();
                assert!(err <= 1e-10, "error {err}");
            }
            // Rotating back recovers the coefficients.
            let back = r.rotated(old_from_new.transpose());
            for (a, b) in back.0.iter().zip(&p.0) {
                assert!((a - b).abs() <= 1e-10);
            }
        }
    }

    #[test]
    fn identity_and_axis_permutation() {
        let c: [f64; N_COEFFS] = std::array::from_fn(|k| k as f64 + 1.0);
        let same = Cubic(c).rotated(DMat3::IDENTITY).0;
        assert!(
            same.iter().zip(&c).all(|(a, b)| (a - b).abs() <= 1e-14 * b.abs()),
            "{same:?}"
        );
        // Swapping x and y maps the coefficient of x^2 y to that of x y^2.
        let swap = DMat3::from_cols(DVec3::Y, DVec3::X, DVec3::Z);
        let mut e = [0.0; N_COEFFS];
        e[index_of([2, 1, 0])] = 1.0;
        let s = Cubic(e).rotated(swap);
        assert_eq!(s.0[index_of([1, 2, 0])], 1.0);
        assert_eq!(s.0.iter().filter(|&&v| v != 0.0).count(), 1);
    }
}
