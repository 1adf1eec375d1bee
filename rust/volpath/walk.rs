//! The medium core: one path of the volumetric random walk.
//!
//! Exponential free flights in a homogeneous medium, Henyey-Greenstein
//! scattering, Russian roulette by the albedo at every scattering vertex (so
//! every recorded exit has weight one), and a dielectric boundary
//! ([`Interface`]): smooth, it reflects with the exact Fresnel probability
//! (total internal reflection included) and otherwise refracts out; rough, it
//! does so off GGX micro-normals. Internal reflections record nothing; a path
//! that leaves without having scattered is dropped, as in the paper.

use glam::DVec3;
use rand::Rng;

use super::boundary::{Boundary, Flight};
use super::fresnel::refract;
use super::interface::{Crossing, Interface};
use super::phase::hg_sample;
use crate::error::{check_range, Error, Result};

/// Scattering vertices (and, separately, internal reflections) after which a
/// path is abandoned and reported as capped.
pub const MAX_BOUNCES: u32 = 10_000;

/// The medium as the walk sees it, in the boundary's own length unit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WalkMedium {
    /// Extinction per unit length of the boundary's coordinates.
    pub sigma_t: f64,
    pub albedo: f64,
    pub g: f64,
    /// Relative index of refraction, medium over outside (1 = index matched).
    pub eta: f64,
    /// The boundary's micro-surface (smooth unless [`Self::with_roughness`]).
    pub interface: Interface,
}

impl WalkMedium {
    /// Validates the parameters (eta in [1, 4], the others as [`crate::medium::Medium`]).
    pub fn new(sigma_t: f64, albedo: f64, g: f64, eta: f64) -> Result<Self> {
        let m = crate::medium::Medium::new(sigma_t, albedo, g)?;
        check_range("eta", eta, 1.0, 4.0, "a relative index of refraction in [1, 4]")?;
        Ok(WalkMedium {
            sigma_t: m.sigma_t,
            albedo: m.albedo,
            g: m.g,
            eta,
            interface: Interface::SMOOTH,
        })
    }

    /// The same medium behind a GGX boundary of glTF perceptual `roughness`
    /// (in [0, 1]; 0 is smooth).
    pub fn with_roughness(self, roughness: f64) -> Result<Self> {
        check_range("roughness", roughness, 0.0, 1.0, "a glTF roughness in [0, 1]")?;
        Ok(WalkMedium {
            interface: Interface::from_roughness(roughness),
            ..self
        })
    }
}

/// How one path ended.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PathOutcome {
    /// Refracted out at `position` (outward unit normal `normal`) with
    /// outgoing direction `direction`.
    Exit {
        position: DVec3,
        normal: DVec3,
        direction: DVec3,
        bounces: u32,
    },
    /// Killed by Russian roulette: absorbed at a scattering vertex, or lost
    /// to a rough boundary's micro-surface.
    Absorbed { bounces: u32 },
    /// Left the medium without scattering: the training set drops these, a
    /// renderer continues them as specular transmission through the object.
    Unscattered {
        position: DVec3,
        normal: DVec3,
        direction: DVec3,
    },
    /// Hit [`MAX_BOUNCES`].
    Capped,
    /// Found itself outside the medium (broken geometry or lost precision).
    Leaked,
}

/// Refracts an incident propagation direction `d` into the medium through a
/// surface with outward unit normal `n` (d . n < 0): Snell's law, no Fresnel
/// reflection (the BSSRDF's entry term is applied by its caller).
pub fn enter(d: DVec3, n: DVec3, eta: f64) -> Result<DVec3> {
    if d.dot(n) >= 0.0 {
        return Err(Error::Other(format!(
            "incident direction {d} does not point into the surface (normal {n})"
        )));
    }
    // Going into the denser side, Snell always has a solution.
    Ok(refract(d, n, 1.0 / eta).expect("refraction into a denser medium"))
}

/// Runs one path from `start` (strictly inside) along unit `direction`.
pub fn trace_path<B: Boundary, R: Rng>(
    boundary: &B,
    medium: &WalkMedium,
    start: DVec3,
    direction: DVec3,
    rng: &mut R,
) -> PathOutcome {
    let (mut p, mut d) = (start, direction);
    let (mut bounces, mut reflections) = (0u32, 0u32);
    loop {
        // Free flight: t = -ln(1 - u) / sigma_t, finite since 1 - u is in (0, 1].
        let t = -(1.0 - rng.random::<f64>()).ln() / medium.sigma_t;
        match boundary.exit(p, d, t) {
            Flight::Leaked => return PathOutcome::Leaked,
            Flight::Crossing(hit) => {
                let out = match medium.interface.sample(d, -hit.normal, medium.eta, || rng.random()) {
                    Crossing::Reflected(reflected) => {
                        reflections += 1;
                        if reflections > MAX_BOUNCES {
                            return PathOutcome::Capped;
                        }
                        d = reflected;
                        p = hit.inside;
                        continue;
                    }
                    Crossing::Refracted(out) => out,
                    Crossing::Lost => return PathOutcome::Absorbed { bounces },
                };
                if bounces == 0 {
                    return PathOutcome::Unscattered {
                        position: hit.point,
                        normal: hit.normal,
                        direction: out,
                    };
                }
                return PathOutcome::Exit {
                    position: hit.point,
                    normal: hit.normal,
                    direction: out,
                    bounces,
                };
            }
            Flight::Inside(t) => {
                p += d * t;
                bounces += 1;
                if bounces > MAX_BOUNCES {
                    return PathOutcome::Capped;
                }
                if rng.random::<f64>() >= medium.albedo {
                    return PathOutcome::Absorbed { bounces };
                }
                d = hg_sample(d, medium.g, [rng.random(), rng.random()]);
            }
        }
    }
}
