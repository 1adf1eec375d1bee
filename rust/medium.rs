//! Medium parameters and their reparameterisation (Vicini et al. 2019, Eqs. 12-16).
//!
//! The model never sees (sigma_t, albedo) directly: similarity theory (Eq. 12) maps
//! the medium to an isotropic one with reduced extinction sigma_t' and reduced
//! albedo alpha', the effective albedo alpha_eff' (Eq. 13, Pharr et al. 2016)
//! makes the albedo perceptually uniform, and the neighbourhood size
//! sigma_n = 2 MAD / sigma_t' (Eqs. 15, 16) scales geometry so that one unit of
//! the local frame is one sigma_n.

use crate::error::{check_range, Error, Result};

/// A homogeneous medium: extinction sigma_t (inverse scene units), single-scattering
/// albedo alpha = sigma_s / sigma_t in [0, 1], Henyey-Greenstein anisotropy g in (-1, 1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Medium {
    pub sigma_t: f64,
    pub albedo: f64,
    pub g: f64,
}

/// Smallest MAD used for sigma_n. Eq. 15 gives MAD = 0 for alpha' = 0, g = 0 (a
/// purely absorbing isotropic medium), which would make the kernel vanish; light
/// there dies at its first vertex, so one hundredth of a reduced mean free path
/// is a neighbourhood as good as any, and it keeps sigma_n finite.
pub const MAD_MIN: f64 = 1e-2;

/// Largest |g| accepted: at |g| -> 1 the reduced extinction goes to zero and
/// similarity theory, and with it sigma_n, breaks down.
pub const G_MAX: f64 = 0.999;

impl Medium {
    /// Validates the parameters: sigma_t > 0 finite, albedo in [0, 1], |g| <= [`G_MAX`].
    pub fn new(sigma_t: f64, albedo: f64, g: f64) -> Result<Self> {
        if !(sigma_t.is_finite() && sigma_t > 0.0) {
            return Err(Error::InvalidParameter {
                name: "sigma_t",
                value: sigma_t,
                expected: "a finite value > 0 (inverse scene units)",
            });
        }
        check_range("albedo", albedo, 0.0, 1.0, "a value in [0, 1]")?;
        check_range("g", g, -G_MAX, G_MAX, "a value in [-0.999, 0.999]")?;
        let medium = Medium { sigma_t, albedo, g };
        if medium.reduced_sigma_t() <= 0.0 {
            return Err(Error::InvalidParameter {
                name: "sigma_t'",
                value: medium.reduced_sigma_t(),
                expected: "a positive reduced extinction",
            });
        }
        Ok(medium)
    }

    /// The medium with the given reduced-space parameters (the dataset's sampling
    /// space): alpha' from alpha_eff' by the inverse of Eq. 13, then alpha from
    /// alpha' and g by the inverse of Eq. 12.
    pub fn from_effective_albedo(sigma_t: f64, albedo_eff: f64, g: f64) -> Result<Self> {
        check_range("alpha_eff'", albedo_eff, 0.0, 1.0, "a value in [0, 1]")?;
        Medium::new(
            sigma_t,
            albedo_from_reduced(reduced_albedo_from_effective(albedo_eff), g),
            g,
        )
    }

    pub fn sigma_s(&self) -> f64 {
        self.albedo * self.sigma_t
    }

    pub fn sigma_a(&self) -> f64 {
        (1.0 - self.albedo) * self.sigma_t
    }

    /// sigma_t' = sigma_a + (1 - g) sigma_s (Eq. 12).
    pub fn reduced_sigma_t(&self) -> f64 {
        self.sigma_a() + (1.0 - self.g) * self.sigma_s()
    }

    /// alpha' = sigma_s' / sigma_t' (Eq. 12).
    pub fn reduced_albedo(&self) -> f64 {
        reduced_albedo(self.albedo, self.g)
    }

    /// alpha_eff' (Eq. 13).
    pub fn effective_albedo(&self) -> f64 {
        effective_albedo(self.reduced_albedo())
    }

    /// Neighbourhood standard deviation sigma_n (Eq. 16), in scene units.
    pub fn sigma_n(&self) -> f64 {
        2.0 * mad(self.reduced_albedo(), self.effective_albedo(), self.g) / self.reduced_sigma_t()
    }
}

/// alpha' = (1 - g) alpha / (1 - g alpha): Eq. 12 divided through by sigma_t.
pub fn reduced_albedo(albedo: f64, g: f64) -> f64 {
    let denominator = 1.0 - g * albedo;
    if denominator <= 0.0 {
        // alpha = 1 and g = 1: no absorption and no reduced scattering; the limit is 1.
        return 1.0;
    }
    (1.0 - g) * albedo / denominator
}

/// Inverse of [`reduced_albedo`] for fixed g: alpha = alpha' / ((1 - g) + g alpha').
pub fn albedo_from_reduced(reduced: f64, g: f64) -> f64 {
    reduced / ((1.0 - g) + g * reduced)
}

/// alpha_eff' = 1 - ln(e^8 + alpha' (1 - e^8)) / 8 (Eq. 13), evaluated in the
/// equivalent form -ln(1 - alpha' (1 - e^-8)) / 8, which does not cancel near alpha' = 1.
pub fn effective_albedo(reduced: f64) -> f64 {
    -(-reduced * (-(-8.0f64).exp_m1())).ln_1p() / 8.0
}

/// Single-scattering albedo from the multiple-scattering colour A, the
/// colour a thick slab of the medium shows (Kulla and Conty 2017, as in the
/// KHR_materials_volume_scatter draft); clamped to [0, 1].
pub fn albedo_from_multiscatter(a: f64) -> f64 {
    let s = 4.09712 + 4.20863 * a - (9.59217 + 41.6808 * a + 17.7126 * a * a).sqrt();
    (1.0 - s * s).clamp(0.0, 1.0)
}

/// Its inverse: A = (1 - s) (1 - 0.139 s) / (1 + 1.17 s), s = sqrt(1 - albedo).
pub fn multiscatter_from_albedo(albedo: f64) -> f64 {
    let s = (1.0 - albedo).max(0.0).sqrt();
    (1.0 - s) * (1.0 - 0.139 * s) / (1.0 + 1.17 * s)
}

/// Inverse of Eq. 13: alpha' = (1 - e^(-8 alpha_eff')) / (1 - e^-8).
pub fn reduced_albedo_from_effective(effective: f64) -> f64 {
    (-8.0 * effective).exp_m1() / (-8.0f64).exp_m1()
}

/// Median absolute deviation of exit distance (Eq. 15) in reduced mean free paths,
/// floored at [`MAD_MIN`].
pub fn mad(reduced: f64, effective: f64, g: f64) -> f64 {
    (0.25 * g + 0.25 * reduced + effective).max(MAD_MIN)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The two Kulla-Conty maps invert each other (to the 6 digits of the
    /// draft's constants), and a white medium shows white.
    #[test]
    fn multiscatter_colour_and_albedo_invert() {
        for albedo in [0.0, 0.3, 0.8, 0.95, 0.999, 1.0] {
            let back = albedo_from_multiscatter(multiscatter_from_albedo(albedo));
            assert!((back - albedo).abs() < 2e-5, "{albedo} -> {back}");
        }
        assert!((multiscatter_from_albedo(1.0) - 1.0).abs() < 1e-12);
        assert_eq!(multiscatter_from_albedo(0.0), 0.0);
    }

    #[test]
    fn known_values() {
        // Eq. 13 maps 0 -> 0 and 1 -> 1, and the literal form agrees with the stable one.
        assert_eq!(effective_albedo(0.0), 0.0);
        assert!((effective_albedo(1.0) - 1.0).abs() < 1e-12);
        for a in [0.1, 0.5, 0.9, 0.99] {
            let literal = 1.0 - (8f64.exp() + a * (1.0 - 8f64.exp())).ln() / 8.0;
            assert!((effective_albedo(a) - literal).abs() < 1e-12);
        }
        // alpha' = 0.5 -> -ln(1 - 0.5 (1 - e^-8)) / 8.
        assert!((effective_albedo(0.5) - 0.086_62).abs() < 1e-4);
        // Similarity theory: g = 0 leaves everything alone; g = 0.5 halves sigma_s.
        let m = Medium::new(2.0, 0.8, 0.0).unwrap();
        assert_eq!(m.reduced_sigma_t(), 2.0);
        assert_eq!(m.reduced_albedo(), 0.8);
        let m = Medium::new(2.0, 0.8, 0.5).unwrap();
        assert!((m.reduced_sigma_t() - (0.4 + 0.8)).abs() < 1e-12);
        assert!((m.reduced_albedo() - 0.8 / 1.2).abs() < 1e-12);
        // sigma_n = 2 MAD / sigma_t' with MAD = g/4 + alpha'/4 + alpha_eff'.
        let expected = 2.0 * (0.125 + 0.25 * m.reduced_albedo() + m.effective_albedo()) / 1.2;
        assert!((m.sigma_n() - expected).abs() < 1e-12);
        // Scaling density by lambda scales sigma_n by 1/lambda.
        let dense = Medium::new(20.0, 0.8, 0.5).unwrap();
        assert!((dense.sigma_n() * 10.0 - m.sigma_n()).abs() < 1e-12);
    }

    #[test]
    fn inverses_round_trip() {
        for i in 0..=100 {
            let x = i as f64 / 100.0;
            assert!((reduced_albedo_from_effective(effective_albedo(x)) - x).abs() < 1e-12);
            assert!((effective_albedo(reduced_albedo_from_effective(x)) - x).abs() < 1e-12);
            for g in [-0.5, 0.0, 0.5, 0.9, 0.99] {
                assert!((albedo_from_reduced(reduced_albedo(x, g), g) - x).abs() < 1e-12);
                assert!((reduced_albedo(albedo_from_reduced(x, g), g) - x).abs() < 1e-12);
                let m = Medium::from_effective_albedo(3.0, x, g).unwrap();
                assert!((m.effective_albedo() - x).abs() < 1e-9, "x={x} g={g}");
            }
        }
    }

    #[test]
    fn invalid_parameters_are_errors() {
        for (s, a, g) in [
            (0.0, 0.5, 0.0),
            (-1.0, 0.5, 0.0),
            (f64::NAN, 0.5, 0.0),
            (f64::INFINITY, 0.5, 0.0),
            (1.0, 1.5, 0.0),
            (1.0, -0.1, 0.0),
            (1.0, 0.5, 1.0),
            (1.0, 0.5, f64::NAN),
        ] {
            assert!(Medium::new(s, a, g).is_err(), "{s} {a} {g}");
        }
        // Extreme but valid media give a finite, positive sigma_n.
        for (s, a, g) in [
            (1e-3, 0.0, 0.0),
            (1e4, 1.0, 0.999),
            (1.0, 1.0, -0.999),
            (1e6, 0.99999, 0.95),
        ] {
            let n = Medium::new(s, a, g).unwrap().sigma_n();
            assert!(n.is_finite() && n > 0.0, "{s} {a} {g}: {n}");
        }
    }
}
