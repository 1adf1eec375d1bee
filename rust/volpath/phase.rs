//! Henyey-Greenstein phase function (pbrt-v4 conventions: `w` is the propagation
//! direction, and g > 0 scatters forward, along `w`).

use glam::DVec3;

use crate::descriptor::frame_from_z;

/// p(cos theta) = (1 - g^2) / (4 pi (1 + g^2 - 2 g cos theta)^(3/2)).
pub fn hg_pdf(cos_theta: f64, g: f64) -> f64 {
    let denom = 1.0 + g * g - 2.0 * g * cos_theta;
    (1.0 - g * g) / (4.0 * std::f64::consts::PI * denom * denom.sqrt())
}

/// cos theta of a sample of the HG distribution, by inverting its CDF.
pub fn hg_sample_cos(g: f64, u: f64) -> f64 {
    if g.abs() < 1e-3 {
        return 1.0 - 2.0 * u;
    }
    let s = (1.0 - g * g) / (1.0 + g - 2.0 * g * u);
    ((1.0 + g * g - s * s) / (2.0 * g)).clamp(-1.0, 1.0)
}

/// A new propagation direction scattered from `w` (unit).
pub fn hg_sample(w: DVec3, g: f64, u: [f64; 2]) -> DVec3 {
    let cos_theta = hg_sample_cos(g, u[0]);
    let sin_theta = (1.0 - cos_theta * cos_theta).max(0.0).sqrt();
    let phi = std::f64::consts::TAU * u[1];
    let frame = frame_from_z(w);
    (frame * DVec3::new(sin_theta * phi.cos(), sin_theta * phi.sin(), cos_theta)).normalize()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_pcg::Pcg64Mcg;

    /// Chi-square test of sampled cos theta against the pdf in 20 bins.
    #[test]
    fn samples_follow_the_pdf() {
        let mut rng = Pcg64Mcg::seed_from_u64(1);
        for g in [-0.5, 0.0, 0.3, 0.9, 0.99] {
            let n = 200_000;
            let bins = 20;
            let mut counts = vec![0usize; bins];
            for _ in 0..n {
                let c = hg_sample_cos(g, rng.random());
                counts[(((c + 1.0) / 2.0 * bins as f64) as usize).min(bins - 1)] += 1;
            }
            let mut chi2 = 0.0;
            for (i, &count) in counts.iter().enumerate() {
                // Expected mass of the bin from the CDF of 2 pi p(c), integrated in
                // closed form: (1 - g^2) / 2g [(1 + g^2 - 2gc)^(-1/2) - 1 / (1 + g)].
                let (a, b) = (
                    -1.0 + 2.0 * i as f64 / bins as f64,
                    -1.0 + 2.0 * (i + 1) as f64 / bins as f64,
                );
                let cdf = |c: f64| {
                    if g == 0.0 {
                        (c + 1.0) / 2.0
                    } else {
                        (1.0 - g * g) / (2.0 * g) * ((1.0 + g * g - 2.0 * g * c).powf(-0.5) - 1.0 / (1.0 + g))
                    }
                };
                let expected = (cdf(b) - cdf(a)) * n as f64;
                chi2 += (count as f64 - expected).powi(2) / expected;
            }
            // 19 degrees of freedom: P(chi2 > 43.8) = 0.001.
            assert!(chi2 < 43.8, "g = {g}: chi2 = {chi2}");
        }
    }

    /// The pdf integrates to one over the sphere (midpoint rule, 10^6 cells).
    #[test]
    fn pdf_is_normalised() {
        for g in [-0.5, 0.0, 0.9] {
            let n = 1_000_000;
            let total: f64 = (0..n)
                .map(|i| {
                    2.0 * std::f64::consts::PI * hg_pdf(-1.0 + 2.0 * (i as f64 + 0.5) / n as f64, g) * 2.0 / n as f64
                })
                .sum();
            assert!((total - 1.0).abs() < 1e-6, "g = {g}: {total}");
        }
    }

    #[test]
    fn mean_cosine_is_g() {
        let mut rng = Pcg64Mcg::seed_from_u64(2);
        let w = DVec3::new(0.3, -0.2, 0.9).normalize();
        for g in [-0.5, 0.0, 0.9] {
            let n = 100_000;
            let mean: f64 = (0..n)
                .map(|_| hg_sample(w, g, [rng.random(), rng.random()]).dot(w))
                .sum::<f64>()
                / n as f64;
            // Var(cos) <= 1, so 5 / sqrt(n) bounds 5 standard errors.
            assert!((mean - g).abs() < 5.0 / (n as f64).sqrt(), "g = {g}: mean cos {mean}");
        }
    }
}
