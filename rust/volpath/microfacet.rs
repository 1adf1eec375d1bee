//! The GGX (Trowbridge-Reitz) microfacet distribution with Smith's
//! height-correlated masking-shadowing, and the sampling of its visible
//! normals (Heitz 2018), as in pbrt-v4's `TrowbridgeReitzDistribution`.
//!
//! Isotropic only, in a local frame whose +z is the macro-surface normal.
//! `alpha` is the slope roughness; glTF's perceptual roughness r maps to
//! alpha = r^2.

use std::f32::consts::{FRAC_1_PI, TAU};

use glam::{Vec2, Vec3};

/// Below this slope roughness the distribution is a mirror in all but name and
/// its density overflows f32; glTF's roughness 0 is clamped to it (pbrt-v4
/// switches to a delta lobe at the same threshold).
pub const MIN_ALPHA: f32 = 1e-3;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ggx {
    alpha: f32,
}

impl Ggx {
    /// From glTF's perceptual roughness in [0, 1].
    pub fn from_roughness(roughness: f32) -> Self {
        Ggx {
            alpha: (roughness * roughness).max(MIN_ALPHA),
        }
    }

    /// D(wm): the density of micro-normals per unit projected area; it
    /// integrates to one against cos(theta_m).
    pub fn d(&self, wm: Vec3) -> f32 {
        let cos2 = wm.z * wm.z;
        if cos2 <= 0.0 {
            return 0.0;
        }
        let a2 = self.alpha * self.alpha;
        // 1 + tan^2 / a^2, times cos^2: the form that stays finite at grazing.
        let denom = cos2 * (a2 - 1.0) + 1.0;
        a2 * FRAC_1_PI / (denom * denom)
    }

    /// Smith's Lambda(w), the masking term's auxiliary function.
    fn lambda(&self, w: Vec3) -> f32 {
        let cos2 = w.z * w.z;
        if cos2 <= 0.0 {
            return f32::INFINITY;
        }
        let tan2 = ((1.0 - cos2) / cos2).max(0.0);
        0.5 * ((1.0 + self.alpha * self.alpha * tan2).sqrt() - 1.0)
    }

    /// G1(w): the fraction of micro-normals visible from w.
    pub fn g1(&self, w: Vec3) -> f32 {
        1.0 / (1.0 + self.lambda(w))
    }

    /// G2(wo, wi), height-correlated.
    pub fn g2(&self, wo: Vec3, wi: Vec3) -> f32 {
        1.0 / (1.0 + self.lambda(wo) + self.lambda(wi))
    }

    /// Samples a micro-normal visible from `wo` (wo.z > 0), with density
    /// G1(wo) max(0, wo.wm) D(wm) / wo.z.
    pub fn sample_visible(&self, wo: Vec3, u: Vec2) -> Vec3 {
        let a = self.alpha;
        // Stretch to the hemisphere configuration (alpha = 1).
        let wh = Vec3::new(a * wo.x, a * wo.y, wo.z).normalize();
        let t1 = if wh.z < 0.99999 {
            Vec3::Z.cross(wh).normalize()
        } else {
            Vec3::X
        };
        let t2 = wh.cross(t1);
        // A uniform disk point, warped onto the visible half of the projection.
        let r = u.x.sqrt();
        let phi = TAU * u.y;
        let px = r * phi.cos();
        let py = r * phi.sin();
        let h = (1.0 - px * px).max(0.0).sqrt();
        let s = 0.5 * (1.0 + wh.z);
        let py = (1.0 - s) * h + s * py;
        let pz = (1.0 - px * px - py * py).max(0.0).sqrt();
        let nh = px * t1 + py * t2 + pz * wh;
        Vec3::new(a * nh.x, a * nh.y, nh.z.max(1e-6)).normalize()
    }

    /// The density of [`Self::sample_visible`] followed by reflection about
    /// wm, per solid angle of wi = reflect(wo, wm): D_wo(wm) / (4 wo.wm).
    pub fn reflection_pdf(&self, wo: Vec3, wi: Vec3) -> f32 {
        if wo.z <= 0.0 || wi.z <= 0.0 {
            return 0.0;
        }
        let wm = (wo + wi).normalize();
        self.g1(wo) * self.d(wm) / (4.0 * wo.z)
    }
}

/// Mirror of `wo` about the micro-normal `wm`.
pub fn reflect(wo: Vec3, wm: Vec3) -> Vec3 {
    2.0 * wo.dot(wm) * wm - wo
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    /// Direction from spherical coordinates about +z.
    fn spherical(cos_theta: f32, phi: f32) -> Vec3 {
        let sin = (1.0 - cos_theta * cos_theta).max(0.0).sqrt();
        Vec3::new(sin * phi.cos(), sin * phi.sin(), cos_theta)
    }

    /// Midpoint quadrature over the upper hemisphere in (cos theta, phi).
    fn hemisphere(n: usize, mut f: impl FnMut(Vec3) -> f64) -> f64 {
        let mut sum = 0.0;
        for i in 0..n {
            // Concentrate nodes near the pole, where smooth lobes peak:
            // cos = 1 - t^4 has density 4 t^3.
            let t = (i as f64 + 0.5) / n as f64;
            let cos = 1.0 - t.powi(4);
            let jac = 4.0 * t.powi(3) / n as f64;
            for j in 0..n {
                let phi = TAU * (j as f32 + 0.5) / n as f32;
                sum += f(spherical(cos as f32, phi)) * jac * (std::f64::consts::TAU / n as f64);
            }
        }
        sum
    }

    /// The projected micro-normal area is the macro-surface's: int D cos = 1.
    #[test]
    fn distribution_is_normalised() {
        for roughness in [0.2, 0.5, 0.8, 1.0] {
            let ggx = Ggx::from_roughness(roughness);
            let total = hemisphere(800, |wm| f64::from(ggx.d(wm) * wm.z));
            assert!((total - 1.0).abs() < 2e-3, "roughness {roughness}: int D cos = {total}");
        }
    }

    /// The visible-normal density integrates to one over the micro-normals,
    /// and the histogram of samples follows it.
    #[test]
    fn visible_normals_follow_their_density() {
        let mut rng = crate::random::stream(7, 1, 0);
        for (roughness, cos_o) in [(0.3, 0.9), (0.6, 0.4), (1.0, 0.1)] {
            let ggx = Ggx::from_roughness(roughness);
            let wo = spherical(cos_o, 0.3);
            let density = |wm: Vec3| ggx.g1(wo) * wo.dot(wm).max(0.0) * ggx.d(wm) / wo.z;
            let total = hemisphere(800, |wm| f64::from(density(wm)));
            assert!((total - 1.0).abs() < 3e-3, "r {roughness}, cos {cos_o}: {total}");
            // Mass in the cone cos(theta_m) > 0.9 and in the half-space
            // x > 0, by sampling and by quadrature.
            let n = 200_000;
            let (mut cone, mut half) = (0usize, 0usize);
            for _ in 0..n {
                let wm = ggx.sample_visible(wo, Vec2::new(rng.random(), rng.random()));
                assert!(wm.is_normalized() && wm.z > 0.0);
                cone += usize::from(wm.z > 0.9);
                half += usize::from(wm.x > 0.0);
            }
            let expect_cone = hemisphere(800, |wm| if wm.z > 0.9 { f64::from(density(wm)) } else { 0.0 });
            let expect_half = hemisphere(800, |wm| if wm.x > 0.0 { f64::from(density(wm)) } else { 0.0 });
            for (count, expect) in [(cone, expect_cone), (half, expect_half)] {
                let p = count as f64 / n as f64;
                let sigma = (expect * (1.0 - expect) / n as f64).sqrt();
                assert!(
                    (p - expect).abs() < 5.0 * sigma + 2e-3,
                    "r {roughness}: {p} vs {expect}"
                );
            }
        }
    }

    /// Masking: G1 is one at normal incidence, falls towards grazing, and
    /// G2 <= min(G1(wo), G1(wi)).
    #[test]
    fn masking_limits() {
        let ggx = Ggx::from_roughness(0.7);
        assert!((ggx.g1(Vec3::Z) - 1.0).abs() < 1e-6);
        let grazing = spherical(0.05, 0.0);
        assert!(ggx.g1(grazing) < 0.5);
        let wi = spherical(0.5, 2.0);
        assert!(ggx.g2(grazing, wi) <= ggx.g1(grazing).min(ggx.g1(wi)) + 1e-6);
        assert_eq!(ggx.g1(Vec3::X), 0.0);
    }
}
