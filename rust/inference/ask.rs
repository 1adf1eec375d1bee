//! Asking the model for exits: the one sequence that the renderer and
//! `sss trace --model` share. Per query, the features of its cubic (or of the
//! cubic's mirror image), the feature and absorption nets, the decoder, the
//! exit scaled about the entry by the scale net's exp(log_scale) where the
//! model has one, mirrored back where the mirror image was asked about, and
//! the model's surface steps onto the query's own P = 0.
//!
//! The mirror y -> -y is the medium's one exact symmetry left in the incident
//! frame ([`Cubic::mirrored`]): the mirrored shape scatters light into the
//! mirrored exits. The networks hold it only as well as they learned it, so
//! their answer for a cubic and their mirrored answer for its mirror image err
//! differently; asking about either at random averages the two errors, and
//! since each query draws one exit anyway, it costs no network work.

use glam::{DVec3, Vec2};
use rand::Rng;
use rayon::prelude::*;

use super::{BssrdfModel, EXIT, LATENT, Z};
use crate::dataset::FEATURES;
use crate::descriptor::{Cubic, MIRROR, N_COEFFS};
use crate::error::Result;
use crate::random::standard_normals;

/// One query of the model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ask {
    /// The descriptor in the scaled incident frame.
    pub poly: Cubic,
    /// The material features: alpha_eff', g and 2 (eta - 1.25).
    pub material: [f32; 3],
    /// Ask about the mirror image of `poly` and mirror the exit back.
    pub mirrored: bool,
    /// The decoder's draw z ~ N(0, I).
    pub z: [f32; Z],
}

impl Ask {
    /// A query of `poly` with the mirror (probability 1/2) and z drawn from `rng`.
    pub fn draw(poly: Cubic, material: [f32; 3], rng: &mut impl Rng) -> Ask {
        let mirrored = rng.random();
        let mut z = [0.0; Z];
        for pair in z.chunks_exact_mut(2) {
            pair.copy_from_slice(&standard_normals(Vec2::new(rng.random(), rng.random())));
        }
        Ask {
            poly,
            material,
            mirrored,
            z,
        }
    }

    /// The raw features the model is asked about, the coefficients clamped to
    /// `range` where one is given; and whether any coefficient was clamped.
    fn features(&self, range: Option<&[(f32, f32)]>) -> ([f32; FEATURES.len()], bool) {
        let asked = if self.mirrored { self.poly.mirrored() } else { self.poly };
        let mut row = [0.0; FEATURES.len()];
        row[..N_COEFFS].copy_from_slice(&asked.to_f32());
        row[N_COEFFS..].copy_from_slice(&self.material);
        let mut clamped = false;
        if let Some(range) = range {
            for (f, &(lo, hi)) in row[..N_COEFFS].iter_mut().zip(range) {
                let inside = f.clamp(lo, hi);
                clamped |= inside != *f;
                *f = inside;
            }
        }
        (row, clamped)
    }
}

/// The model's answers to a batch of [`Ask`]s, in their order.
#[derive(Debug, Default)]
pub struct Answers {
    /// Exits in the scaled incident frame after the surface steps, unchecked:
    /// a non-finite one is the caller's to count.
    pub local: Vec<DVec3>,
    /// Absorption probabilities as the absorption net gives them (unclamped).
    pub absorption: Vec<f32>,
    /// Whether the query's coefficients were clamped to the training range.
    pub clamped: Vec<bool>,
}

/// Runs `model` on `asks` in one batch; `range` clamps each coefficient
/// feature (the model's training range, [`super::ModelFiles::training_range`]).
pub fn answer(model: &mut dyn BssrdfModel, asks: &[Ask], range: Option<&[(f32, f32)]>) -> Result<Answers> {
    let n = asks.len();
    let mut features = vec![0.0; n * FEATURES.len()];
    let mut clamped = vec![false; n];
    features
        .par_chunks_exact_mut(FEATURES.len())
        .zip(clamped.par_iter_mut())
        .zip(asks)
        .for_each(|((row, clamped), ask)| {
            let (asked, c) = ask.features(range);
            row.copy_from_slice(&asked);
            *clamped = c;
        });
    let z: Vec<f32> = asks.iter().flat_map(|ask| ask.z).collect();
    let (mut latent, mut absorption, mut exit) = (vec![0.0; n * LATENT], vec![0.0; n], vec![0.0; n * EXIT]);
    model.shade(&features, &mut latent, &mut absorption)?;
    model.decode(&latent, &z, &mut exit)?;
    let log_scale = if model.rescales() {
        let mut log_scale = vec![0.0; n];
        model.log_scale(&features, &latent, &mut log_scale)?;
        Some(log_scale)
    } else {
        None
    };
    let surface = model.surface();
    let local = exit
        .par_chunks_exact(EXIT)
        .zip(asks)
        .enumerate()
        .map(|(i, (e, ask))| {
            let mut decoded = DVec3::new(f64::from(e[0]), f64::from(e[1]), f64::from(e[2]));
            if let Some(log_scale) = &log_scale {
                decoded *= f64::from(log_scale[i]).exp();
            }
            surface.apply(&ask.poly, if ask.mirrored { decoded * MIRROR } else { decoded })
        })
        .collect();
    Ok(Answers {
        local,
        absorption,
        clamped,
    })
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_pcg::Pcg64Mcg;

    use super::*;
    use crate::inference::SurfaceSteps;

    /// A cubic with every coefficient nonzero, so its mirror image differs from it.
    fn asymmetric() -> Cubic {
        Cubic(std::array::from_fn(|k| {
            0.1 + 0.05 * k as f64 * if k % 3 == 0 { -1.0 } else { 1.0 }
        }))
    }

    /// A fake model that remembers the features it was asked about and puts
    /// its exit at `exit(features)`, its absorption at 0.25, and its log
    /// scale at `log_scale(features)` where it has one.
    struct Fake {
        exit: fn(&[f32]) -> [f32; 3],
        surface: SurfaceSteps,
        asked: Vec<f32>,
        log_scale: Option<fn(&[f32]) -> f32>,
    }

    impl BssrdfModel for Fake {
        fn shade(&mut self, features: &[f32], latent: &mut [f32], absorption: &mut [f32]) -> Result<()> {
            self.asked = features.to_vec();
            for (l, f) in latent
                .chunks_exact_mut(LATENT)
                .zip(features.chunks_exact(FEATURES.len()))
            {
                l[..3].copy_from_slice(&(self.exit)(f));
            }
            absorption.fill(0.25);
            Ok(())
        }

        fn decode(&mut self, latent: &[f32], _z: &[f32], exit: &mut [f32]) -> Result<()> {
            for (e, l) in exit.chunks_exact_mut(EXIT).zip(latent.chunks_exact(LATENT)) {
                e.copy_from_slice(&l[..3]);
            }
            Ok(())
        }

        fn rescales(&self) -> bool {
            self.log_scale.is_some()
        }

        fn log_scale(&mut self, features: &[f32], _latent: &[f32], log_scale: &mut [f32]) -> Result<()> {
            let f = self.log_scale.expect("asked only when it rescales");
            for (s, row) in log_scale.iter_mut().zip(features.chunks_exact(FEATURES.len())) {
                *s = f(row);
            }
            Ok(())
        }

        fn surface(&self) -> SurfaceSteps {
            self.surface
        }

        fn name(&self) -> &'static str {
            "fake"
        }

        fn macs(&self) -> [usize; 2] {
            [0, 0]
        }
    }

    fn ask(poly: Cubic, mirrored: bool) -> Ask {
        Ask {
            poly,
            material: [0.5, 0.3, -0.1],
            mirrored,
            z: [0.0; Z],
        }
    }

    /// A decoded exit as the decoder's f32 output carries it.
    fn decoded(p: [f32; 3]) -> DVec3 {
        DVec3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]))
    }

    #[test]
    fn a_mirrored_ask_shows_the_mirror_image_and_mirrors_the_exit_back() {
        // A model blind to the mirror answers the same exit for everything: the
        // mirrored asks must come back mirrored, the features must be the
        // mirror image's.
        let mut model = Fake {
            exit: |_| [0.3, 0.5, -0.2],
            surface: SurfaceSteps::default(),
            asked: Vec::new(),
            log_scale: None,
        };
        let poly = asymmetric();
        let answers = answer(&mut model, &[ask(poly, false), ask(poly, true)], None).unwrap();
        assert_eq!(answers.local[0], decoded([0.3, 0.5, -0.2]));
        assert_eq!(answers.local[1], decoded([0.3, -0.5, -0.2]));
        let rows: Vec<&[f32]> = model.asked.chunks_exact(FEATURES.len()).collect();
        assert_eq!(rows[0][..N_COEFFS], poly.to_f32());
        assert_eq!(rows[1][..N_COEFFS], poly.mirrored().to_f32());
        assert_ne!(rows[0][..N_COEFFS], rows[1][..N_COEFFS]);
        assert!(rows.iter().all(|r| r[N_COEFFS..] == [0.5, 0.3, -0.1]));
        assert_eq!(answers.absorption, [0.25, 0.25]);
    }

    #[test]
    fn an_equivariant_model_answers_the_same_either_way_after_the_surface_steps() {
        // A model that holds the symmetry exactly (its exit's y follows the
        // coefficient of y, odd under the mirror) gives one answer whether
        // asked about the cubic or its mirror image, surface steps on the
        // query's own cubic included; stepping on the mirror image would not.
        const Y: usize = 2;
        let mut model = Fake {
            exit: |f| [0.4, 2.0 * f[Y], 0.1],
            surface: SurfaceSteps {
                steps: 8,
                damping: 0.1,
                max_step: 1.0,
            },
            asked: Vec::new(),
            log_scale: None,
        };
        let poly = asymmetric();
        assert_eq!(poly.mirrored().0[Y], -poly.0[Y]);
        let answers = answer(&mut model, &[ask(poly, false), ask(poly, true)], None).unwrap();
        let [plain, mirrored] = [answers.local[0], answers.local[1]];
        assert!((plain - mirrored).length() < 1e-12, "{plain} against {mirrored}");
        let start = decoded([0.4, 2.0 * poly.0[Y] as f32, 0.1]);
        assert!(poly.eval(plain).abs() < 0.1 * poly.eval(start).abs());
        let wrong = model.surface.apply(&poly.mirrored(), start);
        assert!(
            (wrong - plain).length() > 1e-3,
            "the mirror image's steps land at {wrong} too"
        );
    }

    #[test]
    fn the_scale_nets_factor_scales_the_exit_about_the_entry_before_the_mirror_and_the_steps() {
        // The log scale is the asked features' (here their coefficient of y,
        // odd under the mirror, so the two asks get different factors); the
        // factor multiplies the decoded exit, the mirror flips it back, and
        // the steps start from the scaled exit.
        const Y: usize = 2;
        let surface = SurfaceSteps {
            steps: 8,
            damping: 0.1,
            max_step: 1.0,
        };
        let mut model = Fake {
            exit: |_| [0.3, 0.5, -0.2],
            surface,
            asked: Vec::new(),
            log_scale: Some(|f| f[Y]),
        };
        let poly = asymmetric();
        let answers = answer(&mut model, &[ask(poly, false), ask(poly, true)], None).unwrap();
        let decoded = decoded([0.3, 0.5, -0.2]);
        let plain = decoded * f64::from(poly.to_f32()[Y]).exp();
        let mirrored = decoded * f64::from(poly.mirrored().to_f32()[Y]).exp() * MIRROR;
        assert_eq!(answers.local[0], surface.apply(&poly, plain));
        assert_eq!(answers.local[1], surface.apply(&poly, mirrored));
        assert!((plain.length() / decoded.length() - (0.1f64 + 0.1).exp()).abs() < 1e-6);
        // Without a scale net the exits are the decoder's, bit for bit.
        model.log_scale = None;
        let unscaled = answer(&mut model, &[ask(poly, false)], None).unwrap();
        assert_eq!(unscaled.local[0], surface.apply(&poly, decoded));
    }

    #[test]
    fn clamping_touches_only_the_coefficients_of_the_asked_cubic_and_flags_the_rows() {
        // The range of the coefficient of y (odd under the mirror) is one-sided,
        // so clamping the query's cubic before mirroring it would differ from
        // clamping the mirror image that the model is asked about.
        const Y: usize = 2;
        let mut model = Fake {
            exit: |_| [0.0; 3],
            surface: SurfaceSteps::default(),
            asked: Vec::new(),
            log_scale: None,
        };
        let mut range = vec![(-1.0f32, 1.0f32); N_COEFFS];
        range[Y] = (0.0, 1.0);
        let mut poly = Cubic([0.01; N_COEFFS]);
        poly.0[Y] = 0.3;
        let answers = answer(&mut model, &[ask(poly, false), ask(poly, true)], Some(&range)).unwrap();
        assert_eq!(answers.clamped, [false, true]);
        let rows: Vec<&[f32]> = model.asked.chunks_exact(FEATURES.len()).collect();
        assert_eq!(rows[0][..N_COEFFS], poly.to_f32());
        let mut expected = poly.mirrored().to_f32();
        expected[Y] = 0.0;
        assert_eq!(rows[1][..N_COEFFS], expected);
        assert!(rows.iter().all(|r| r[N_COEFFS..] == [0.5, 0.3, -0.1]));
    }

    #[test]
    fn a_draw_takes_the_mirror_then_two_box_muller_pairs() {
        // The order the renderer has always drawn in (its images depend on it):
        // the mirror's bool, then four uniforms as two pairs.
        let mut rng = Pcg64Mcg::seed_from_u64(11);
        let mut same = rng.clone();
        for _ in 0..100 {
            let ask = Ask::draw(asymmetric(), [0.5, 0.3, 0.0], &mut rng);
            let mirrored: bool = same.random();
            let [a, b] = standard_normals(Vec2::new(same.random(), same.random()));
            let [c, d] = standard_normals(Vec2::new(same.random(), same.random()));
            assert_eq!((ask.mirrored, ask.z), (mirrored, [a, b, c, d]));
        }
    }

    #[test]
    fn draws_mirror_half_the_asks_and_give_standard_normal_z() {
        // 40 000 draws: the mirrored share's standard error is 0.0025, the
        // z mean's 0.005 and the z variance's 0.0071; 5 of them each.
        let mut rng = Pcg64Mcg::seed_from_u64(7);
        let asks: Vec<Ask> = (0..40_000)
            .map(|_| Ask::draw(asymmetric(), [0.5, 0.3, 0.0], &mut rng))
            .collect();
        let share = asks.iter().filter(|a| a.mirrored).count() as f64 / asks.len() as f64;
        assert!((share - 0.5).abs() < 5.0 * 0.0025, "mirrored share {share}");
        for k in 0..Z {
            let z: Vec<f64> = asks.iter().map(|a| f64::from(a.z[k])).collect();
            let mean = z.iter().sum::<f64>() / z.len() as f64;
            let variance = z.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / z.len() as f64;
            assert!(mean.abs() < 5.0 * 0.005, "z[{k}] mean {mean}");
            assert!((variance - 1.0).abs() < 5.0 * 0.0071, "z[{k}] variance {variance}");
        }
    }
}
