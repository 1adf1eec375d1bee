//! The non-delta lobes a path vertex samples and next-event estimation
//! evaluates: Lambertian reflection, glTF's metallic-roughness BRDF, and the
//! directional exit term S_d of the BSSRDF (Eq. 9), a cosine lobe weighted by
//! the boundary's Fresnel transmittance.

use std::f32::consts::FRAC_1_PI;

use glam::{Vec2, Vec3};

use super::metallic_roughness::MetallicRoughness;
use super::sampling::{cosine_hemisphere, cosine_hemisphere_pdf};
use crate::descriptor::frame_from_z;
use crate::volpath::fresnel::fresnel_dielectric;

/// S_d(w) = F_t(cos theta) / (pi C): the Fresnel-weighted diffuse exit of the
/// paper, normalised by C = 1 - 2 int_0^1 F(mu) mu dmu (one minus the diffuse
/// Fresnel reflectance) so that all the energy that reaches the exit point
/// leaves it: the exit neither creates nor destroys energy.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ExitLobe {
    /// Relative index of refraction of the medium (inside over outside).
    pub eta: f64,
    normalisation: f32,
}

impl ExitLobe {
    pub fn new(eta: f64) -> Self {
        // Midpoint rule on 4096 cosines: F is smooth except at grazing angles,
        // where its weight mu vanishes; the error is far below 1e-6.
        let n = 4096;
        let integral: f64 = (0..n)
            .map(|i| {
                let mu = (i as f64 + 0.5) / n as f64;
                fresnel_dielectric(mu, 1.0 / eta) * mu
            })
            .sum::<f64>()
            / n as f64;
        ExitLobe {
            eta,
            normalisation: (1.0 - 2.0 * integral) as f32,
        }
    }

    /// F_t(cos) / C: the lobe divided by its cosine sampling density.
    fn weight(&self, cos: f32) -> f32 {
        (1.0 - fresnel_dielectric(f64::from(cos), 1.0 / self.eta)) as f32 / self.normalisation
    }
}

/// A lobe around the unit normal `n` of the side the path is on.
#[derive(Clone, Copy, Debug)]
pub enum Lobe<'a> {
    Diffuse { albedo: Vec3 },
    Glossy(&'a MetallicRoughness),
    Exit(ExitLobe),
}

/// A sampled direction and the weight f cos / pdf it carries.
#[derive(Clone, Copy, Debug)]
pub struct LobeSample {
    pub wi: Vec3,
    pub weight: Vec3,
    pub pdf: f32,
}

impl Lobe<'_> {
    /// f(wo, wi) cos(theta_i) for unit `wo` (towards the viewer) and `wi`;
    /// zero below the surface.
    pub fn eval_cos(&self, n: Vec3, wo: Vec3, wi: Vec3) -> Vec3 {
        let cos = n.dot(wi);
        if cos <= 0.0 {
            return Vec3::ZERO;
        }
        match self {
            Lobe::Diffuse { albedo } => *albedo * (FRAC_1_PI * cos),
            Lobe::Glossy(brdf) => {
                let to_local = frame_from_z(n.as_dvec3()).as_mat3().transpose();
                brdf.eval_cos(to_local * wo, to_local * wi)
            }
            Lobe::Exit(lobe) => Vec3::splat(lobe.weight(cos) * FRAC_1_PI * cos),
        }
    }

    pub fn pdf(&self, n: Vec3, wo: Vec3, wi: Vec3) -> f32 {
        match self {
            Lobe::Glossy(brdf) => {
                let to_local = frame_from_z(n.as_dvec3()).as_mat3().transpose();
                brdf.pdf(to_local * wo, to_local * wi)
            }
            _ => cosine_hemisphere_pdf(n.dot(wi)),
        }
    }

    pub fn sample(&self, n: Vec3, wo: Vec3, u: Vec2) -> Option<LobeSample> {
        let to_world = frame_from_z(n.as_dvec3()).as_mat3();
        let (local, weight, pdf) = match self {
            Lobe::Glossy(brdf) => {
                let s = brdf.sample(to_world.transpose() * wo, u)?;
                (s.wi, s.weight, s.pdf)
            }
            Lobe::Diffuse { albedo } => sample_cosine(u, |_| *albedo)?,
            Lobe::Exit(lobe) => sample_cosine(u, |cos| Vec3::splat(lobe.weight(cos)))?,
        };
        Some(LobeSample {
            wi: (to_world * local).normalize(),
            weight,
            pdf,
        })
    }
}

/// A cosine-distributed local direction, the weight of a lobe proportional to
/// `weight(cos) cos / pi`, and its pdf.
fn sample_cosine(u: Vec2, weight: impl Fn(f32) -> Vec3) -> Option<(Vec3, Vec3, f32)> {
    let local = cosine_hemisphere(u);
    let cos = local.z;
    (cos > 0.0).then(|| (local, weight(cos), cosine_hemisphere_pdf(cos)))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The exit lobe integrates to one over the hemisphere for every eta (no
    /// energy gain, no loss), and is the plain cosine lobe at eta = 1.
    #[test]
    fn exit_lobe_conserves_energy() {
        for eta in [1.0, 1.33, 1.5, 2.0] {
            let lobe = Lobe::Exit(ExitLobe::new(eta));
            let n = Vec3::new(0.3, 0.4, -0.5).normalize();
            let mut sum = 0.0f64;
            let samples = 200_000;
            for i in 0..samples {
                let u = Vec2::new((i as f32 + 0.5) / samples as f32, (i as f32 * 0.618_034).fract());
                let s = lobe.sample(n, n, u).unwrap();
                sum += f64::from(s.weight.x);
                let direct = lobe.eval_cos(n, n, s.wi).x / lobe.pdf(n, n, s.wi);
                assert!((direct - s.weight.x).abs() < 1e-3 * s.weight.x.max(1.0));
            }
            let mean = sum / samples as f64;
            assert!((mean - 1.0).abs() < 2e-3, "eta {eta}: mean weight {mean}");
        }
        assert!((ExitLobe::new(1.0).normalisation - 1.0).abs() < 1e-6);
        // Below the surface nothing is emitted.
        assert_eq!(
            Lobe::Exit(ExitLobe::new(1.5)).eval_cos(Vec3::Z, Vec3::Z, -Vec3::Z),
            Vec3::ZERO
        );
    }
}
