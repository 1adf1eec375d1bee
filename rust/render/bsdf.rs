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
use crate::volpath::Interface;

/// S_d(w) = F_t(cos theta) / (pi C): the Fresnel-weighted diffuse exit of the
/// paper, normalised by C = 2 int_0^1 F_t(mu) mu dmu (one minus the diffuse
/// Fresnel reflectance) so that all the energy that reaches the exit point
/// leaves it: the exit neither creates nor destroys energy. F_t is the
/// transmittance of the boundary from outside (by reciprocity, the share of a
/// diffuse field inside that leaves along w): Fresnel's for a smooth
/// boundary, tabulated per cosine for a rough one.
#[derive(Clone, Debug, PartialEq)]
pub struct ExitLobe {
    /// Relative index of refraction of the medium (inside over outside).
    pub eta: f64,
    /// F_t at the cosines (i + 0.5) / N, for a rough boundary.
    rough: Option<Vec<f32>>,
    normalisation: f32,
}

/// Cosines at which a rough boundary's transmittance is tabulated, and draws per cosine.
const ROUGH_NODES: usize = 64;
const ROUGH_SAMPLES: usize = 4096;

impl ExitLobe {
    pub fn new(eta: f64, interface: Interface) -> Self {
        let rough = (!interface.is_smooth()).then(|| {
            (0..ROUGH_NODES)
                .map(|i| {
                    let mu = (i as f64 + 0.5) / ROUGH_NODES as f64;
                    interface.transmittance(mu, 1.0 / eta, ROUGH_SAMPLES) as f32
                })
                .collect::<Vec<f32>>()
        });
        let mut lobe = ExitLobe {
            eta,
            rough,
            normalisation: 1.0,
        };
        // Midpoint rule on 4096 cosines: F_t is smooth except at grazing
        // angles, where its weight mu vanishes; the error is far below 1e-6.
        let n = 4096;
        let integral: f64 = (0..n)
            .map(|i| {
                let mu = (i as f64 + 0.5) / n as f64;
                f64::from(lobe.transmittance(mu as f32)) * mu
            })
            .sum::<f64>()
            / n as f64;
        lobe.normalisation = (2.0 * integral) as f32;
        lobe
    }

    /// F_t(cos), linear between the nodes of a rough boundary's table.
    fn transmittance(&self, cos: f32) -> f32 {
        match &self.rough {
            None => (1.0 - fresnel_dielectric(f64::from(cos), 1.0 / self.eta)) as f32,
            Some(table) => {
                let x = (cos.clamp(0.0, 1.0) * ROUGH_NODES as f32 - 0.5).clamp(0.0, (ROUGH_NODES - 1) as f32);
                let i = (x as usize).min(ROUGH_NODES - 2);
                let t = x - i as f32;
                table[i] * (1.0 - t) + table[i + 1] * t
            }
        }
    }

    /// F_t(cos) / C: the lobe divided by its cosine sampling density.
    fn weight(&self, cos: f32) -> f32 {
        self.transmittance(cos) / self.normalisation
    }
}

/// A lobe around the unit normal `n` of the side the path is on.
#[derive(Clone, Copy, Debug)]
pub enum Lobe<'a> {
    Diffuse { albedo: Vec3 },
    Glossy(&'a MetallicRoughness),
    Exit(&'a ExitLobe),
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

    /// The exit lobe integrates to one over the hemisphere for every eta and
    /// roughness (no energy gain, no loss), and is the plain cosine lobe at eta = 1.
    #[test]
    fn exit_lobe_conserves_energy() {
        for (eta, roughness) in [
            (1.0, 0.0),
            (1.33, 0.0),
            (1.5, 0.0),
            (2.0, 0.0),
            (1.33, 0.53),
            (1.5, 1.0),
        ] {
            let exit = ExitLobe::new(eta, Interface::from_roughness(roughness));
            let lobe = Lobe::Exit(&exit);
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
            assert!(
                (mean - 1.0).abs() < 2e-3,
                "eta {eta}, roughness {roughness}: mean weight {mean}"
            );
        }
        assert!((ExitLobe::new(1.0, Interface::SMOOTH).normalisation - 1.0).abs() < 1e-6);
        // Below the surface nothing is emitted.
        let exit = ExitLobe::new(1.5, Interface::SMOOTH);
        assert_eq!(Lobe::Exit(&exit).eval_cos(Vec3::Z, Vec3::Z, -Vec3::Z), Vec3::ZERO);
    }

    /// A rough boundary's exit lobe follows its transmittance: near Fresnel's
    /// at low roughness, flatter towards grazing at high roughness, where
    /// micro-normals tilt towards grazing light.
    #[test]
    fn rough_exit_lobe_follows_the_interface() {
        let smooth = ExitLobe::new(1.33, Interface::SMOOTH);
        let low = ExitLobe::new(1.33, Interface::from_roughness(0.05));
        for cos in [0.3f32, 0.6, 0.95] {
            let (a, b) = (smooth.transmittance(cos), low.transmittance(cos));
            assert!((a - b).abs() < 0.02, "cos {cos}: smooth {a}, roughness 0.05 {b}");
        }
        let rough = ExitLobe::new(1.33, Interface::from_roughness(1.0));
        assert!(rough.transmittance(0.1) > smooth.transmittance(0.1));
    }
}
