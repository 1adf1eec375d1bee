//! The dielectric interface at a medium's boundary, crossed by sampling.
//!
//! Smooth: the exact Fresnel reflectance decides between the mirror direction
//! and Snell's refraction. Rough (glTF's roughnessFactor on a transmissive or
//! scattering material): a GGX microfacet surface, each crossing reflecting
//! off or refracting through one micro-normal drawn from those visible to the
//! incident direction (Walter et al. 2007, sampled as Heitz 2018), and kept
//! with the shadowing probability G2 / G1.
//!
//! That single-scattering surface loses the light that leaves a micro-normal
//! towards the wrong side of the macro-surface or that the micro-surface
//! shadows: per crossing, averaged over incident cosines, 0.4% at roughness
//! 0.1, 4% at 0.5 and 22% at 1 (into index 1.4). Light inside an object meets
//! its boundary many times, so that loss would compound. Instead, a lost
//! draw is drawn again: the crossing samples the single-scattering lobe
//! divided by its own albedo, the energy compensation Turquin et al. (2019)
//! give for dielectrics, so that the interface neither loses nor makes
//! light. Every choice is drawn by Russian roulette, so every path that goes
//! on has weight one.

use glam::{DVec3, Vec2};
use rand::Rng;

use super::fresnel::{fresnel_dielectric, reflect, refract};
use super::microfacet::Ggx;
use crate::descriptor::frame_from_z;

/// What happens to a ray at the interface.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Crossing {
    /// Back to the incident side along this unit direction.
    Reflected(DVec3),
    /// Into the other side along this unit direction.
    Refracted(DVec3),
    /// Lost to the micro-surface (rough interfaces only).
    Lost,
}

/// Draws of the single-scattering micro-surface per crossing before the
/// light counts as lost: at the largest loss (roughness 1, grazing) a few.
const MAX_DRAWS: usize = 64;

#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Interface {
    /// None for a smooth interface.
    ggx: Option<Ggx>,
}

impl Interface {
    pub const SMOOTH: Interface = Interface { ggx: None };

    /// From glTF's perceptual roughness in [0, 1]; 0 is smooth.
    pub fn from_roughness(roughness: f64) -> Self {
        Interface {
            ggx: (roughness > 0.0).then(|| Ggx::from_roughness(roughness as f32)),
        }
    }

    pub fn is_smooth(&self) -> bool {
        self.ggx.is_none()
    }

    /// Samples the fate of unit propagation direction `d` at a surface whose
    /// unit normal `n` faces it (d . n < 0); `eta` is the ratio of indices,
    /// incident side over transmitted side. `uniform` draws the random
    /// numbers in [0, 1): one for a smooth interface, four per draw of the
    /// micro-surface for a rough one.
    pub fn sample(&self, d: DVec3, n: DVec3, eta: f64, mut uniform: impl FnMut() -> f64) -> Crossing {
        let Some(ggx) = self.ggx else {
            return if uniform() < fresnel_dielectric(-d.dot(n), eta) {
                Crossing::Reflected(reflect(d, n))
            } else {
                // Fresnel < 1 here, so the refraction exists.
                Crossing::Refracted(refract(d, n, eta).unwrap_or(d))
            };
        };
        let world_from_local = frame_from_z(n);
        let wo = world_from_local.transpose() * -d;
        if wo.z <= 0.0 {
            return Crossing::Lost;
        }
        for _ in 0..MAX_DRAWS {
            if let Some((wi, reflected)) = single_scattering(&ggx, wo, eta, &mut uniform) {
                let wi = (world_from_local * wi).normalize();
                return if reflected {
                    Crossing::Reflected(wi)
                } else {
                    Crossing::Refracted(wi)
                };
            }
        }
        Crossing::Lost
    }

    /// The fraction of light arriving from outside with cosine `cos` (to the
    /// outward normal) that the interface lets in, at index ratio `eta`
    /// (outside over inside), by `samples` stratified draws of
    /// [`Self::sample`]; exact for a smooth interface.
    pub fn transmittance(&self, cos: f64, eta: f64, samples: usize) -> f64 {
        if self.is_smooth() {
            return 1.0 - fresnel_dielectric(cos, eta);
        }
        let d = -DVec3::new((1.0 - cos * cos).max(0.0).sqrt(), 0.0, cos);
        let side = (samples as f64).sqrt().ceil() as usize;
        let mut rng = crate::random::stream(0x51ab_2d0f, cos.to_bits(), eta.to_bits());
        let mut refracted = 0usize;
        for i in 0..side * side {
            // A stratified micro-normal; the lobe and shadowing draws random.
            let cell = [(i % side) as f64, (i / side) as f64];
            let mut draw = 0;
            let crossing = self.sample(d, DVec3::Z, eta, || {
                draw += 1;
                match draw {
                    2 => (cell[0] + rng.random::<f64>()) / side as f64,
                    3 => (cell[1] + rng.random::<f64>()) / side as f64,
                    _ => rng.random::<f64>(),
                }
            });
            refracted += matches!(crossing, Crossing::Refracted(_)) as usize;
        }
        refracted as f64 / (side * side) as f64
    }
}

/// One crossing of the single-scattering micro-surface, from local `wo`
/// (+z the incident side): the new local direction and whether it reflected,
/// or None where the micro-surface loses it.
fn single_scattering(ggx: &Ggx, wo: DVec3, eta: f64, uniform: &mut impl FnMut() -> f64) -> Option<(DVec3, bool)> {
    let u_lobe = uniform();
    let u_normal = Vec2::new(uniform() as f32, uniform() as f32);
    let wm = ggx.sample_visible(wo.as_vec3(), u_normal).as_dvec3().normalize();
    let cos_m = wo.dot(wm).max(0.0);
    let (wi, reflected) = if u_lobe < fresnel_dielectric(cos_m, eta) {
        (reflect(-wo, wm), true)
    } else {
        (refract(-wo, wm, eta)?, false)
    };
    if (wi.z > 0.0) != reflected || wi.z == 0.0 {
        return None;
    }
    let shadowing = f64::from(ggx.g2(wo.as_vec3(), wi.as_vec3()) / ggx.g1(wo.as_vec3()));
    (uniform() < shadowing).then_some((wi, reflected))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// A near-smooth rough interface reproduces Fresnel's split and the smooth
    /// directions.
    #[test]
    fn low_roughness_approaches_the_smooth_interface() {
        let rough = Interface::from_roughness(0.05);
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(3);
        for (cos, eta) in [(0.9f64, 1.0 / 1.5), (0.5, 1.0 / 1.33), (0.95, 1.33)] {
            let d = -DVec3::new((1.0 - cos * cos).sqrt(), 0.0, cos);
            let (mut reflected, mut astray, n) = (0usize, 0usize, 40_000);
            for _ in 0..n {
                let smooth = match rough.sample(d, DVec3::Z, eta, || rng.random()) {
                    Crossing::Reflected(w) => {
                        reflected += 1;
                        w.distance(reflect(d, DVec3::Z))
                    }
                    Crossing::Refracted(w) => w.distance(refract(d, DVec3::Z, eta).unwrap()),
                    Crossing::Lost => 0.0,
                };
                // GGX's long tail sends a few crossings far from the mirror.
                astray += (smooth > 0.05) as usize;
            }
            assert!(astray < n / 100, "cos {cos} eta {eta}: {astray} of {n} astray");
            let f = fresnel_dielectric(cos, eta);
            let measured = reflected as f64 / n as f64;
            let se = (f * (1.0 - f) / n as f64).sqrt();
            assert!(
                (measured - f).abs() < 4.0 * se + 2e-3,
                "cos {cos} eta {eta}: {measured} vs {f}"
            );
        }
    }

    /// Every crossing goes to its own side, and none is lost at any roughness,
    /// although the single-scattering surface alone loses up to a fifth.
    #[test]
    fn rough_crossings_keep_their_sides_and_lose_nothing() {
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(5);
        let n = DVec3::new(0.2, -0.3, 0.9).normalize();
        let frame = frame_from_z(n);
        for (roughness, eta) in [(0.1, 1.0 / 1.4), (0.5, 1.4), (1.0, 1.0 / 1.4), (1.0, 1.4)] {
            let interface = Interface::from_roughness(roughness);
            let ggx = Ggx::from_roughness(roughness as f32);
            let (mut single_lost, draws) = (0usize, 20_000);
            for i in 0..draws {
                // Incident directions spread over the hemisphere facing n.
                let cos = (i as f64 + 0.5) / draws as f64;
                let phi = 2.0 * std::f64::consts::PI * rng.random::<f64>();
                let sin = (1.0 - cos * cos).sqrt();
                let wo = DVec3::new(sin * phi.cos(), sin * phi.sin(), cos);
                let d = -(frame * wo);
                match interface.sample(d, n, eta, || rng.random()) {
                    Crossing::Reflected(w) => assert!(w.dot(n) > 0.0 && (w.length() - 1.0).abs() < 1e-9),
                    Crossing::Refracted(w) => assert!(w.dot(n) < 0.0 && (w.length() - 1.0).abs() < 1e-9),
                    Crossing::Lost => panic!("roughness {roughness}, eta {eta}: lost at cos {cos}"),
                }
                single_lost += single_scattering(&ggx, wo, eta, &mut || rng.random()).is_none() as usize;
            }
            let loss = single_lost as f64 / draws as f64;
            if roughness == 1.0 && eta < 1.0 {
                assert!(loss > 0.15, "the single-scattering loss {loss} that is compensated");
            }
        }
    }

    /// The tabulated transmittance is Fresnel's for a smooth interface and,
    /// for a rough one, the refracted share of its own samples.
    #[test]
    fn transmittance_matches_sampling() {
        let smooth = Interface::SMOOTH;
        assert_eq!(
            smooth.transmittance(0.7, 1.0 / 1.5, 16),
            1.0 - fresnel_dielectric(0.7, 1.0 / 1.5)
        );
        let rough = Interface::from_roughness(0.6);
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(8);
        for cos in [0.2, 0.9] {
            let t = rough.transmittance(cos, 1.0 / 1.33, 16_384);
            let d = -DVec3::new((1.0 - cos * cos).sqrt(), 0.0, cos);
            let n = 40_000;
            let refracted = (0..n)
                .filter(|_| {
                    matches!(
                        rough.sample(d, DVec3::Z, 1.0 / 1.33, || rng.random()),
                        Crossing::Refracted(_)
                    )
                })
                .count();
            let measured = refracted as f64 / n as f64;
            let se = (t * (1.0 - t) / n as f64).sqrt();
            assert!((measured - t).abs() < 4.0 * se + 2e-3, "cos {cos}: {measured} vs {t}");
        }
    }
}
