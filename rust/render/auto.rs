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
//!   and where the far side is beyond the kernel (past about 2 sigma_n) the
//!   cubic describes a half-space, so light that would cross the part is
//!   lost: a part under a few diffusion lengths 1 / sqrt(3 sigma_a sigma_t'),
//!   or under a few transport mean free paths 1 / sigma_t' when it barely
//!   absorbs (diffuse transmission 1 / (1 + 0.75 sigma_t' t));
//! - **the descriptor**: how far the cubic's coefficients lie from the training
//!   set's mean, in its standard deviations.
//!
//! Each query then draws its method with that probability. The expected image
//! is the mixture of the two methods with weights that vary continuously over
//! the surface, so a smooth object that crosses a threshold shows no seam.

use super::sss::{ETA_RANGE, G_RANGE};
use crate::medium::Medium;

/// Cost of one learned query in scattering events of the walk inside a mesh,
/// measured on the project's scenes with the native backend (one event:
/// 0.3 us). The networks and the projection take 5 us, 16 events; the fits
/// at the entry add 20-40 us per query at 16 spp and 5-13 us at 64 spp, as
/// their cells fill, so a render of some hundred spp pays about as much
/// again.
pub const LEARNED_COST_EVENTS: f64 = 32.0;

/// The walk's expected events, as a multiple of the model's cost, over which
/// the medium's ramp rises from 0 (below: the walk is cheaper and exact) to 1.
const COST_RAMP: (f64, f64) = (1.0, 4.0);

/// Thickness along the refracted ray, in sigma_n, over which the thickness
/// ramp rises from 0 to 1.
const THICKNESS_RAMP: (f64, f64) = (0.2, 0.5);

/// Optical thickness along the refracted ray, in mean free paths, over which
/// the optical thickness ramp rises from 0 to 1.
const OPTICAL_RAMP: (f64, f64) = (2.0, 8.0);

/// Thickness in sigma_n over which the far side leaves the cubic's view (the
/// kernel's cut-off is 3 sigma_n): 1 below, 0 above.
const FAR_SIDE_RAMP: (f64, f64) = (1.5, 3.0);

/// Thickness over which the part becomes opaque, in units of the shorter of
/// the diffusion length L and [`OPAQUE_FREE_PATHS`] transport mean free paths:
/// diffuse transmission falls as about exp(-t / L), from 47% to 14% over the
/// ramp, and without absorption as 1 / (1 + 0.75 sigma_t' t), 8% at 2 units.
/// At 1.5 to 4 diffusion lengths the soap scene sent half its queries to the
/// walk, for twice the time and no change in its mean (both within 0.5% of
/// volpath).
const OPAQUE_RAMP: (f64, f64) = (0.75, 2.0);

/// Transport mean free paths per unit of the opacity ramp.
const OPAQUE_FREE_PATHS: f64 = 8.0;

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
    /// The lengths thicknesses are measured in (scene units): sigma_n, the mean
    /// free path, and the opacity length (see [`OPAQUE_RAMP`]).
    sigma_n: f64,
    free_path: f64,
    opacity_length: f64,
}

impl ChannelChoice {
    /// `walk_resolves`: whether the walk inside the mesh can run at all
    /// ([`crate::volpath::MeshBoundary::check_resolves`]); where it cannot,
    /// every query asks the model.
    pub fn new(medium: &Medium, eta: f64, walk_resolves: bool) -> Self {
        let lengths = |prior| ChannelChoice {
            prior,
            walk_resolves,
            sigma_n: medium.sigma_n(),
            free_path: 1.0 / medium.sigma_t,
            opacity_length: (1.0 / (3.0 * medium.sigma_a() * medium.reduced_sigma_t()).sqrt())
                .min(OPAQUE_FREE_PATHS / medium.reduced_sigma_t()),
        };
        if !walk_resolves {
            return lengths(1.0);
        }
        let in_domain = (G_RANGE.0..=G_RANGE.1).contains(&medium.g) && (ETA_RANGE.0..=ETA_RANGE.1).contains(&eta);
        let prior = if in_domain {
            let ratio = walk_events(medium) / LEARNED_COST_EVENTS;
            smoothstep(ratio.ln(), (COST_RAMP.0.ln(), COST_RAMP.1.ln()))
        } else {
            0.0
        };
        lengths(prior)
    }

    /// The probability of the first stage: the medium and the `thickness`
    /// along the refracted ray (scene units).
    pub fn with_thickness(&self, thickness: f64) -> f64 {
        if !self.walk_resolves {
            return 1.0;
        }
        let kernels = thickness / self.sigma_n;
        let far_side_seen = 1.0 - smoothstep(kernels, FAR_SIDE_RAMP);
        let opaque = smoothstep(thickness / self.opacity_length, OPAQUE_RAMP);
        // Either keeps the model right: 1 - (1 - a)(1 - b), continuous in both.
        let crossing_ok = 1.0 - (1.0 - far_side_seen) * (1.0 - opaque);
        self.prior
            * smoothstep(kernels, THICKNESS_RAMP)
            * smoothstep(thickness / self.free_path, OPTICAL_RAMP)
            * crossing_ok
    }

    /// The probability of the second stage, for a query that passed the
    /// first: 1 while every coefficient of its cubic is within
    /// `FEATURE_RAMP.0` standard deviations of the training mean (`max_abs_z`),
    /// 0 past `FEATURE_RAMP.1`.
    pub fn with_descriptor(&self, max_abs_z: f64) -> f64 {
        if !self.walk_resolves {
            return 1.0;
        }
        1.0 - smoothstep(max_abs_z, FEATURE_RAMP)
    }

    /// Whether the model and the descriptors are needed at all.
    pub fn uses_model(&self) -> bool {
        self.prior > 0.0
    }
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

    /// Thin parts go to the walk; so do parts whose far side the cubic cannot
    /// see while light still crosses them; opaque parts, and parts the kernel
    /// sees across, stay with the model.
    #[test]
    fn thickness_decides_between_kernel_view_and_transmission() {
        // A backlit lens's medium: sigma_n 0.0054, opacity length 0.02 (8 / sigma_t').
        let clear = ChannelChoice::new(&Medium::new(400.0, 0.999, 0.0).unwrap(), 1.33, true);
        assert_eq!(clear.prior, 1.0);
        assert_eq!(clear.with_thickness(0.0005), 0.0, "thinner than 0.2 sigma_n");
        let crossed = clear.with_thickness(0.02);
        assert!(crossed < 0.2, "3.7 sigma_n, 8 transport free paths: {crossed}");
        assert_eq!(clear.with_thickness(0.5), 1.0, "opaque");
        // The taper's medium: sigma_n 0.14, opacity length 0.4: seen across up to 1.5 sigma_n.
        let taper = ChannelChoice::new(&Medium::new(400.0, 0.99999, 0.95).unwrap(), 1.5, true);
        assert_eq!(taper.with_thickness(0.2), 1.0);
        assert!(taper.with_thickness(0.4) < 0.2, "{}", taper.with_thickness(0.4));
    }

    /// No seams: every ramp is continuous, with a bounded slope.
    #[test]
    fn ramps_are_continuous() {
        for ramp in [
            COST_RAMP,
            THICKNESS_RAMP,
            OPTICAL_RAMP,
            FAR_SIDE_RAMP,
            OPAQUE_RAMP,
            FEATURE_RAMP,
        ] {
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
        let albedos = (0..20000).map(|i| 0.5 + 0.4999 * f64::from(i) / 20000.0);
        let priors: Vec<f64> = albedos
            .map(|a| ChannelChoice::new(&Medium::new(1.0, a, 0.0).unwrap(), 1.33, true).prior)
            .collect();
        assert!(priors.windows(2).all(|w| (w[1] - w[0]).abs() < 0.02));
        assert_eq!(priors[0], 0.0);
        assert_eq!(*priors.last().unwrap(), 1.0);
    }
}
