//! `auto`: per query, the learned model where it is in its domain and cheaper
//! than the walk, the walk inside the mesh everywhere else.
//!
//! The walk is exact but its cost grows with the number of scattering events;
//! the model costs about the same at every query but is only as good as its
//! training domain. So the choice is a probability of asking the model, the
//! product of one smooth ramp per signal the query already has:
//!
//! - **the medium** (per channel): g and eta inside the training ranges, and
//!   the walk's expected length against the model's cost ([`walk_events`]);
//! - **the thickness** along the refracted ray, in units of sigma_n and in
//!   mean free paths: the model saw few shapes thinner than its kernel, and
//!   in a few mean free paths light is mostly unscattered or scattered once,
//!   where walks are short. Slabs under 0.5 sigma_n and 4 mean free paths are
//!   where it errs most against adding-doubling (up to 0.48 in reflectance);
//! - **the descriptor**: how far the cubic's coefficients lie from the training
//!   set's mean, in its standard deviations.
//!
//! Each query then draws its method with that probability. The expected image
//! is the mixture of the two methods with weights that vary continuously over
//! the surface, so a smooth object that crosses a threshold shows no seam.

use super::sss::{ETA_RANGE, G_RANGE};
use crate::medium::Medium;

/// Cost of one learned query (fit re-centring, networks, projection) in
/// scattering events of the walk inside a mesh, measured on the project's
/// scenes with the native backend: about 5 us against 0.3 us.
pub const LEARNED_COST_EVENTS: f64 = 16.0;

/// The walk's expected events, as a multiple of the model's cost, over which
/// the medium's ramp rises from 0 (below: the walk is cheaper and exact) to 1.
const COST_RAMP: (f64, f64) = (1.0, 4.0);

/// Thickness along the refracted ray, in sigma_n, over which the thickness
/// ramp rises from 0 to 1.
const THICKNESS_RAMP: (f64, f64) = (0.2, 0.5);

/// Optical thickness along the refracted ray, in mean free paths, over which
/// the optical thickness ramp rises from 0 to 1.
const OPTICAL_RAMP: (f64, f64) = (2.0, 8.0);

/// Largest |z-score| of the descriptor's coefficients over which the
/// descriptor ramp falls from 1 to 0.
const FEATURE_RAMP: (f64, f64) = (4.0, 6.0);

/// Expected scattering events of a walk that enters a half-space of `medium`:
/// each event absorbs with probability 1 - albedo, so the absorbed fraction
/// A is (1 - albedo) E[N]. A is about one minus the effective albedo
/// alpha_eff' (Eq. 13), so E[N] = (1 - alpha_eff') / (1 - albedo); infinite
/// without absorption, where only the object's size bounds the walk.
pub fn walk_events(medium: &Medium) -> f64 {
    let absorption = 1.0 - medium.albedo;
    if absorption <= 0.0 {
        return f64::INFINITY;
    }
    (1.0 - medium.effective_albedo()) / absorption
}

/// 0 below `lo`, 1 above `hi`, smooth (C1) between.
fn smoothstep(x: f64, (lo, hi): (f64, f64)) -> f64 {
    let t = ((x - lo) / (hi - lo)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// What `auto` decides for a channel before any query.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChannelChoice {
    /// The medium's ramp: the largest probability any query of the channel can have.
    pub prior: f64,
    /// Whether the walk can run at all; where it cannot, every query asks the model.
    walk_resolves: bool,
}

impl ChannelChoice {
    /// `walk_resolves`: whether the walk inside the mesh can run at all
    /// ([`crate::volpath::MeshBoundary::check_resolves`]); where it cannot,
    /// every query asks the model.
    pub fn new(medium: &Medium, eta: f64, walk_resolves: bool) -> Self {
        if !walk_resolves {
            return ChannelChoice {
                prior: 1.0,
                walk_resolves,
            };
        }
        let in_domain = (G_RANGE.0..=G_RANGE.1).contains(&medium.g) && (ETA_RANGE.0..=ETA_RANGE.1).contains(&eta);
        let prior = if in_domain {
            let ratio = walk_events(medium) / LEARNED_COST_EVENTS;
            smoothstep(ratio.ln(), (COST_RAMP.0.ln(), COST_RAMP.1.ln()))
        } else {
            0.0
        };
        ChannelChoice { prior, walk_resolves }
    }

    /// The probability of the first stage: the medium and the thickness along
    /// the refracted ray, in units of sigma_n and in mean free paths.
    pub fn with_thickness(&self, sigma_n: f64, optical: f64) -> f64 {
        if !self.walk_resolves {
            return 1.0;
        }
        self.prior * smoothstep(sigma_n, THICKNESS_RAMP) * smoothstep(optical, OPTICAL_RAMP)
    }

    /// Whether the walk can run; where it cannot, the model answers every query.
    pub fn walk_resolves(&self) -> bool {
        self.walk_resolves
    }

    /// Whether the model and the descriptors are needed at all.
    pub fn uses_model(&self) -> bool {
        self.prior > 0.0
    }
}

/// The descriptor's factor: 1 while every coefficient is within
/// `FEATURE_RAMP.0` standard deviations of the training mean, 0 past `FEATURE_RAMP.1`.
pub fn descriptor_factor(max_abs_z: f64) -> f64 {
    1.0 - smoothstep(max_abs_z, FEATURE_RAMP)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn walk_events_match_their_limits() {
        // Without scattering every walk is absorbed at its first event.
        let black = Medium::new(1.0, 0.0, 0.0).unwrap();
        assert!((walk_events(&black) - 1.0).abs() < 1e-3, "{}", walk_events(&black));
        // Lower absorption means longer walks, without bound.
        let values: Vec<f64> = [0.5, 0.9, 0.99, 0.999]
            .iter()
            .map(|&a| walk_events(&Medium::new(1.0, a, 0.0).unwrap()))
            .collect();
        assert!(values.windows(2).all(|w| w[1] > w[0]), "{values:?}");
        assert!(walk_events(&Medium::new(1.0, 1.0, 0.0).unwrap()).is_infinite());
    }

    #[test]
    fn media_outside_the_training_ranges_go_to_the_walk() {
        let dense = Medium::new(1.0, 0.9999, 0.5).unwrap();
        assert_eq!(ChannelChoice::new(&dense, 1.33, true).prior, 1.0);
        assert_eq!(ChannelChoice::new(&dense, 2.0, true).prior, 0.0);
        let backward = Medium::new(1.0, 0.9999, -0.3).unwrap();
        assert_eq!(ChannelChoice::new(&backward, 1.33, true).prior, 0.0);
        // Unless the walk cannot run.
        assert_eq!(ChannelChoice::new(&backward, 1.33, false).prior, 1.0);
        // Short walks are cheaper than the model: the walk, exact, wins.
        let absorbing = Medium::new(1.0, 0.5, 0.0).unwrap();
        assert_eq!(ChannelChoice::new(&absorbing, 1.33, true).prior, 0.0);
    }

    /// No seams: every ramp is continuous, with a bounded slope.
    #[test]
    fn ramps_are_continuous() {
        for ramp in [COST_RAMP, THICKNESS_RAMP, OPTICAL_RAMP, FEATURE_RAMP] {
            let slope_bound = 1.5 / (ramp.1 - ramp.0);
            let h = 1e-4;
            let mut x = ramp.0 - 1.0;
            while x < ramp.1 + 1.0 {
                let jump = (smoothstep(x + h, ramp) - smoothstep(x, ramp)).abs();
                assert!(jump <= slope_bound * h * (1.0 + 1e-6), "jump {jump} at {x}");
                x += h;
            }
            assert_eq!(smoothstep(ramp.0, ramp), 0.0);
            assert_eq!(smoothstep(ramp.1, ramp), 1.0);
        }
        let albedos = (0..2000).map(|i| 0.5 + 0.4999 * f64::from(i) / 2000.0);
        let priors: Vec<f64> = albedos
            .map(|a| ChannelChoice::new(&Medium::new(1.0, a, 0.0).unwrap(), 1.33, true).prior)
            .collect();
        assert!(priors.windows(2).all(|w| (w[1] - w[0]).abs() < 0.02));
        assert_eq!(priors[0], 0.0);
        assert_eq!(*priors.last().unwrap(), 1.0);
    }
}
