//! glTF's core material, the metallic-roughness BRDF: a mix, by `metallic`,
//! of a GGX conductor coloured by baseColor and a GGX dielectric specular
//! layer over a Lambertian base (KHR_materials_ior and KHR_materials_specular
//! set the layer's Fresnel).
//!
//! The specification's Fresnel is Schlick's, F = F0 + (F90 - F0)(1 - wo.wm)^5,
//! per micro-normal. Two things make it energy-conserving here, where the
//! specification's sample code is not:
//! - single-scattering GGX loses the light that bounces between microfacets:
//!   at roughness 1 it keeps only 31% at normal incidence and 56% at 72
//!   degrees (tests/reference/ggx_albedo.json). The specular lobes are scaled by
//!   1 + F0 (1 - E(mu_o)) / E(mu_o) (Turquin 2019), E being the lobe's albedo
//!   at F = 1, which gives a white conductor an albedo of exactly one;
//! - the Lambertian base receives only what the layer does not reflect,
//!   (1 - E_s(mu_o)) (1 - E_s(mu_i)) / (1 - mean E_s) (Kulla and Conty 2017),
//!   which is reciprocal and gives a white dielectric an albedo of one too.
//!
//! Both need the albedo of the GGX lobe per (cos theta_o, roughness):
//! [`AlbedoTable`], computed once by `sss tables` and compiled in.

use std::f32::consts::FRAC_1_PI;
use std::sync::OnceLock;

use std::path::Path;

use glam::{Vec2, Vec3};
use rayon::prelude::*;

use super::sampling::{cosine_hemisphere, cosine_hemisphere_pdf};
use crate::error::{Error, Result};
use crate::io::write_atomically;
use crate::volpath::microfacet::{reflect, Ggx};

/// Nodes of the albedo table in sqrt(cos theta_o) and in roughness.
const MU_NODES: usize = 64;
const ROUGHNESS_NODES: usize = 64;

/// The committed table: `sss tables` writes it, [`AlbedoTable::compute`].
const TABLE_BYTES: &[u8] = include_bytes!("tables/ggx_albedo.bin");

/// The directional albedo of the single-scattering GGX lobe, split by
/// Schlick's weight so that any (F0, F90) is a linear combination:
/// E(F0, F90) = F0 (E1 - S) + F90 S.
pub struct AlbedoTable {
    /// E1[roughness][mu]: the albedo at F = 1.
    e1: Vec<[f32; MU_NODES]>,
    /// S[roughness][mu]: the albedo weighted by (1 - wo.wm)^5.
    s: Vec<[f32; MU_NODES]>,
    /// Per roughness, the cosine-weighted hemispherical means of the four
    /// terms of the compensated layer albedo ([`MetallicRoughness::mean_layer_albedo`]).
    moments: Vec<[f32; 4]>,
}

/// cos theta_o of the table's node `i`: nodes are uniform in sqrt(mu), dense
/// at grazing, where the albedo changes fastest. The first node stays off the
/// horizon, where the lobe is undefined.
fn node_cos(i: usize) -> f32 {
    let t = i as f32 / (MU_NODES - 1) as f32;
    (t * t).max(1e-4)
}

fn node_roughness(j: usize) -> f32 {
    j as f32 / (ROUGHNESS_NODES - 1) as f32
}

/// Linear interpolation in a table row over [`node_cos`].
fn lerp_row(row: &[f32; MU_NODES], cos: f32) -> f32 {
    let t = cos.clamp(0.0, 1.0).sqrt() * (MU_NODES - 1) as f32;
    let i = (t as usize).min(MU_NODES - 2);
    let f = t - i as f32;
    row[i] * (1.0 - f) + row[i + 1] * f
}

impl AlbedoTable {
    fn get() -> &'static AlbedoTable {
        static TABLE: OnceLock<AlbedoTable> = OnceLock::new();
        TABLE.get_or_init(|| AlbedoTable::from_bytes(TABLE_BYTES))
    }

    /// Little-endian f32: all of E1 by rows, then all of S.
    fn from_bytes(bytes: &[u8]) -> AlbedoTable {
        assert_eq!(
            bytes.len(),
            2 * ROUGHNESS_NODES * MU_NODES * 4,
            "ggx_albedo.bin does not match the table's shape"
        );
        let value = |k: usize| f32::from_le_bytes(bytes[4 * k..4 * k + 4].try_into().unwrap());
        let rows = |offset: usize| {
            (0..ROUGHNESS_NODES)
                .map(|j| std::array::from_fn(|i| value(offset + j * MU_NODES + i)))
                .collect()
        };
        AlbedoTable::with_moments(rows(0), rows(ROUGHNESS_NODES * MU_NODES))
    }

    /// The compensated albedo of a lobe with Schlick's (F0, F90) is
    /// (F0 (E1 - S) + F90 S)(1 + F0 (1 - E1) / E1), a polynomial in F0 and
    /// F90 whose four terms' means over the hemisphere (weight 2 mu, midpoint
    /// rule on 512 cosines of the interpolated rows) are tabulated here, so
    /// that any layer's mean albedo costs four products.
    fn with_moments(e1: Vec<[f32; MU_NODES]>, s: Vec<[f32; MU_NODES]>) -> AlbedoTable {
        let n = 512;
        let moments = e1
            .iter()
            .zip(&s)
            .map(|(e1, s)| {
                let mut m = [0.0f64; 4];
                for i in 0..n {
                    let mu = (i as f32 + 0.5) / n as f32;
                    let (e, s) = (lerp_row(e1, mu), lerp_row(s, mu));
                    let loss = (1.0 - e) / e.max(1e-4);
                    let w = f64::from(2.0 * mu / n as f32);
                    for (k, term) in [e - s, s, (e - s) * loss, s * loss].into_iter().enumerate() {
                        m[k] += w * f64::from(term);
                    }
                }
                m.map(|x| x as f32)
            })
            .collect();
        AlbedoTable { e1, s, moments }
    }

    fn to_bytes(&self) -> Vec<u8> {
        self.e1
            .iter()
            .chain(&self.s)
            .flatten()
            .flat_map(|x| x.to_le_bytes())
            .collect()
    }

    /// (E1, S) of node (roughness j, cos i), integrated over a stratified
    /// grid of visible normals. Its estimator G2 / G1(wo) is smooth but for
    /// the long tail of tilted micro-normals, where most of the loss is:
    /// u.x = 1 - (1 - t)^2 crowds the points there, at the disk's rim.
    fn cell(j: usize, i: usize, grid: usize) -> (f32, f32) {
        let ggx = Ggx::from_roughness(node_roughness(j));
        let cos = node_cos(i);
        let wo = Vec3::new((1.0 - cos * cos).max(0.0).sqrt(), 0.0, cos);
        let (mut e1, mut s) = (0.0f64, 0.0f64);
        for a in 0..grid {
            let t = (a as f32 + 0.5) / grid as f32;
            let ux = 1.0 - (1.0 - t) * (1.0 - t);
            let jacobian = f64::from(2.0 * (1.0 - t));
            for b in 0..grid {
                let wm = ggx.sample_visible(wo, Vec2::new(ux, (b as f32 + 0.5) / grid as f32));
                let wi = reflect(wo, wm);
                if wi.z <= 0.0 {
                    continue;
                }
                let weight = jacobian * f64::from(ggx.g2(wo, wi) / ggx.g1(wo));
                e1 += weight;
                s += weight * f64::from((1.0 - wo.dot(wm)).clamp(0.0, 1.0).powi(5));
            }
        }
        let n = (grid * grid) as f64;
        ((e1 / n) as f32, (s / n) as f32)
    }

    /// The whole table, at [`TABLE_GRID`]^2 points per node.
    pub fn compute() -> AlbedoTable {
        let rows: Vec<([f32; MU_NODES], [f32; MU_NODES])> = (0..ROUGHNESS_NODES)
            .into_par_iter()
            .map(|j| {
                let cells: Vec<(f32, f32)> = (0..MU_NODES).map(|i| Self::cell(j, i, TABLE_GRID)).collect();
                (std::array::from_fn(|i| cells[i].0), std::array::from_fn(|i| cells[i].1))
            })
            .collect();
        let (e1, s) = rows.into_iter().unzip();
        AlbedoTable::with_moments(e1, s)
    }

    /// Writes the table where the renderer's build reads it, atomically.
    pub fn write(&self, path: &Path) -> Result<()> {
        write_atomically(path, |tmp| {
            std::fs::write(tmp, self.to_bytes()).map_err(|e| Error::io(tmp, e))
        })
    }

    /// The rows and moments at `roughness`, interpolated between the two nearest.
    fn rows(&self, roughness: f32) -> ([f32; MU_NODES], [f32; MU_NODES], [f32; 4]) {
        let t = roughness.clamp(0.0, 1.0) * (ROUGHNESS_NODES - 1) as f32;
        let j = (t as usize).min(ROUGHNESS_NODES - 2);
        let f = t - j as f32;
        let mix = |table: &[[f32; MU_NODES]]| std::array::from_fn(|i| table[j][i] * (1.0 - f) + table[j + 1][i] * f);
        let moments = std::array::from_fn(|k| self.moments[j][k] * (1.0 - f) + self.moments[j + 1][k] * f);
        (mix(&self.e1), mix(&self.s), moments)
    }
}

/// Points per side of each node's integration grid: 256^2 give about 1e-5.
const TABLE_GRID: usize = 256;

/// One material's BRDF, with its rows of the albedo table.
#[derive(Clone, Debug, PartialEq)]
pub struct MetallicRoughness {
    base_color: Vec3,
    metallic: f32,
    /// glTF's perceptual roughness.
    roughness: f32,
    ggx: Ggx,
    /// Schlick's F0 and F90 of the dielectric layer.
    f0: Vec3,
    f90: f32,
    e1: [f32; MU_NODES],
    s: [f32; MU_NODES],
    /// 1 - 2 int E_s(mu) mu dmu: what the dielectric layer passes to the base
    /// under uniform light, per channel.
    base_share: Vec3,
}

/// A sampled direction, in the local frame, and its f cos / pdf.
#[derive(Clone, Copy, Debug)]
pub struct BrdfSample {
    pub wi: Vec3,
    pub weight: Vec3,
    pub pdf: f32,
}

impl MetallicRoughness {
    /// glTF's factors: baseColorFactor, metallicFactor, roughnessFactor, the
    /// ior (1.5 by default) and KHR_materials_specular's specularFactor and
    /// specularColorFactor (1 and white by default).
    pub fn new(base_color: Vec3, metallic: f32, roughness: f32, ior: f32, specular: f32, specular_color: Vec3) -> Self {
        let r0 = ((ior - 1.0) / (ior + 1.0)).powi(2);
        let f0 = (r0 * specular_color).min(Vec3::ONE) * specular;
        Self::with_layer(base_color, metallic, roughness, f0, specular)
    }

    /// The BRDF of these factors over a dielectric layer of Schlick's (F0, F90).
    fn with_layer(base_color: Vec3, metallic: f32, roughness: f32, f0: Vec3, f90: f32) -> Self {
        let (e1, s, moments) = if metallic > 0.0 || f0 != Vec3::ZERO || f90 > 0.0 {
            AlbedoTable::get().rows(roughness)
        } else {
            ([1.0; MU_NODES], [0.0; MU_NODES], [0.0; 4])
        };
        let [m1, m2, m3, m4] = moments;
        // The mean compensated layer albedo: the same function the base is
        // weighted by, so the two shares add up to one.
        let mean = f0 * m1 + Vec3::splat(f90 * m2) + f0 * f0 * m3 + f0 * (f90 * m4);
        MetallicRoughness {
            base_color,
            metallic,
            roughness,
            ggx: Ggx::from_roughness(roughness),
            f0,
            f90,
            e1,
            s,
            base_share: Vec3::ONE - mean,
        }
    }

    /// The material where its textures give `base_tint` (baseColorTexture
    /// times vertex colours) and scale metallic and roughness
    /// (metallicRoughnessTexture's blue and green): as glTF says, each
    /// multiplies its factor.
    pub fn textured(&self, base_tint: Vec3, metallic_scale: f32, roughness_scale: f32) -> Self {
        if metallic_scale == 1.0 && roughness_scale == 1.0 {
            return MetallicRoughness {
                base_color: self.base_color * base_tint,
                ..self.clone()
            };
        }
        Self::with_layer(
            self.base_color * base_tint,
            self.metallic * metallic_scale,
            self.roughness * roughness_scale,
            self.f0,
            self.f90,
        )
    }

    /// No specular layer and no metal: exactly a Lambertian of baseColor, which
    /// the renderer shades as one.
    pub fn is_lambertian(&self) -> bool {
        self.metallic == 0.0 && self.f0 == Vec3::ZERO && self.f90 == 0.0
    }

    pub fn base_color(&self) -> Vec3 {
        self.base_color
    }

    /// (E1, S) at cos theta_o.
    fn table(&self, cos: f32) -> (f32, f32) {
        (lerp_row(&self.e1, cos), lerp_row(&self.s, cos))
    }

    /// Turquin's multiple-scattering factor for a lobe of reflectance `f0`.
    fn compensation(f0: Vec3, e1: f32) -> Vec3 {
        Vec3::ONE + f0 * ((1.0 - e1) / e1.max(1e-4))
    }

    /// The compensated albedo of a specular lobe with Schlick's (F0, F90).
    fn lobe_albedo(f0: Vec3, f90: f32, (e1, s): (f32, f32)) -> Vec3 {
        ((f0 * (e1 - s) + Vec3::splat(f90 * s)) * Self::compensation(f0, e1)).min(Vec3::ONE)
    }

    /// E_s(mu): the albedo of the dielectric specular layer.
    fn layer_albedo(&self, cos: f32) -> Vec3 {
        Self::lobe_albedo(self.f0, self.f90, self.table(cos))
    }

    /// The albedos of the specular lobes together and of the base, at
    /// cos theta_o, as the tables predict them.
    fn albedos(&self, cos_o: f32) -> (Vec3, Vec3) {
        let table = self.table(cos_o);
        let layer = Self::lobe_albedo(self.f0, self.f90, table);
        let metal = Self::lobe_albedo(self.base_color, 1.0, table);
        let specular = (1.0 - self.metallic) * layer + self.metallic * metal;
        let base = (1.0 - self.metallic) * self.base_color * (Vec3::ONE - layer);
        (specular, base)
    }

    /// The directional albedo at cos theta_o: what a white furnace returns.
    pub fn albedo(&self, cos_o: f32) -> Vec3 {
        let (specular, base) = self.albedos(cos_o);
        specular + base
    }

    /// f(wo, wi) cos(theta_i), in the local frame.
    pub fn eval_cos(&self, wo: Vec3, wi: Vec3) -> Vec3 {
        if wo.z <= 0.0 || wi.z <= 0.0 {
            return Vec3::ZERO;
        }
        let table = self.table(wo.z);
        let mut f = Vec3::ZERO;
        if self.metallic < 1.0 {
            let share = Vec3::select(self.base_share.cmpgt(Vec3::splat(1e-6)), self.base_share, Vec3::ONE);
            let pass = (Vec3::ONE - Self::lobe_albedo(self.f0, self.f90, table))
                * (Vec3::ONE - self.layer_albedo(wi.z))
                / share;
            f += (1.0 - self.metallic) * self.base_color * pass * (FRAC_1_PI * wi.z);
        }
        let wm = (wo + wi).normalize();
        let schlick = (1.0 - wo.dot(wm)).clamp(0.0, 1.0).powi(5);
        let layer = (self.f0 + (self.f90 - self.f0) * schlick) * Self::compensation(self.f0, table.0);
        let metal =
            (self.base_color + (Vec3::ONE - self.base_color) * schlick) * Self::compensation(self.base_color, table.0);
        let fresnel = (1.0 - self.metallic) * layer + self.metallic * metal;
        // f cos_i = D G2 F / (4 cos_o).
        f + fresnel * (self.ggx.d(wm) * self.ggx.g2(wo, wi) / (4.0 * wo.z))
    }

    /// The probability of sampling the specular lobes at cos theta_o: their
    /// share of the albedo.
    fn specular_probability(&self, cos_o: f32) -> f32 {
        let (specular, base) = self.albedos(cos_o);
        let (s, b) = (luminance(specular), luminance(base));
        if s + b > 0.0 {
            s / (s + b)
        } else {
            0.5
        }
    }

    pub fn pdf(&self, wo: Vec3, wi: Vec3) -> f32 {
        if wo.z <= 0.0 || wi.z <= 0.0 {
            return 0.0;
        }
        let p = self.specular_probability(wo.z);
        p * self.ggx.reflection_pdf(wo, wi) + (1.0 - p) * cosine_hemisphere_pdf(wi.z)
    }

    /// Picks a lobe by `u.x`, reused for the lobe's own sample.
    pub fn sample(&self, wo: Vec3, u: Vec2) -> Option<BrdfSample> {
        if wo.z <= 0.0 {
            return None;
        }
        let p = self.specular_probability(wo.z);
        let wi = if u.x < p {
            let u = Vec2::new((u.x / p).min(ONE_MINUS_EPSILON), u.y);
            reflect(wo, self.ggx.sample_visible(wo, u))
        } else {
            let u = Vec2::new(((u.x - p) / (1.0 - p)).min(ONE_MINUS_EPSILON), u.y);
            cosine_hemisphere(u)
        };
        if wi.z <= 0.0 {
            return None;
        }
        let pdf = self.pdf(wo, wi);
        if pdf.is_nan() || pdf <= 0.0 {
            return None;
        }
        Some(BrdfSample {
            wi,
            weight: self.eval_cos(wo, wi) / pdf,
            pdf,
        })
    }
}

/// The largest f32 below one.
const ONE_MINUS_EPSILON: f32 = 1.0 - f32::EPSILON / 2.0;

/// Rec. 709 luminance, the weight of the lobe choice.
fn luminance(c: Vec3) -> f32 {
    c.dot(Vec3::new(0.2126, 0.7152, 0.0722))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    fn spherical(cos_theta: f32, phi: f32) -> Vec3 {
        let sin = (1.0 - cos_theta * cos_theta).max(0.0).sqrt();
        Vec3::new(sin * phi.cos(), sin * phi.sin(), cos_theta)
    }

    /// Mean and standard error of the sampled weight at wo: the directional
    /// albedo by Monte Carlo, independent of the tables' prediction.
    fn sampled_albedo(m: &MetallicRoughness, wo: Vec3, n: usize, seed: u64) -> (Vec3, Vec3) {
        let mut rng = crate::random::stream(seed, 0, 0);
        let (mut sum, mut sum2) = (Vec3::ZERO, Vec3::ZERO);
        for _ in 0..n {
            if let Some(s) = m.sample(wo, Vec2::new(rng.random(), rng.random())) {
                assert!(s.weight.is_finite() && s.weight.min_element() >= 0.0, "{s:?}");
                sum += s.weight;
                sum2 += s.weight * s.weight;
            }
        }
        let mean = sum / n as f32;
        let var = (sum2 / n as f32 - mean * mean).max(Vec3::ZERO);
        (mean, (var / n as f32).powf(0.5))
    }

    /// Textures scale the factors: the textured BRDF is the BRDF of the
    /// scaled factors.
    #[test]
    fn textured_is_the_brdf_of_scaled_factors() {
        let m = MetallicRoughness::new(Vec3::new(0.8, 0.5, 0.2), 0.7, 0.9, 1.4, 0.8, Vec3::new(1.0, 0.9, 0.8));
        let expected = MetallicRoughness::new(
            Vec3::new(0.4, 0.5, 0.02),
            0.35,
            0.27,
            1.4,
            0.8,
            Vec3::new(1.0, 0.9, 0.8),
        );
        let textured = m.textured(Vec3::new(0.5, 1.0, 0.1), 0.5, 0.3);
        assert!((textured.base_color - expected.base_color).abs().max_element() < 1e-6);
        assert!((textured.metallic - expected.metallic).abs() < 1e-6);
        assert!((textured.roughness - expected.roughness).abs() < 1e-6);
        assert!((textured.base_share - expected.base_share).abs().max_element() < 1e-6);
        assert_eq!(m.textured(Vec3::ONE, 1.0, 1.0), m);
    }

    /// The sample weight is f cos / pdf of the direction it returns.
    #[test]
    fn sampling_agrees_with_evaluation() {
        let mut rng = crate::random::stream(3, 0, 0);
        for (metallic, roughness) in [(0.0, 0.3), (1.0, 0.05), (0.5, 0.8), (0.0, 1.0)] {
            let m = MetallicRoughness::new(Vec3::new(0.8, 0.5, 0.2), metallic, roughness, 1.5, 1.0, Vec3::ONE);
            for _ in 0..2000 {
                let wo = spherical(rng.random::<f32>().max(0.02), 1.0);
                let Some(s) = m.sample(wo, Vec2::new(rng.random(), rng.random())) else {
                    continue;
                };
                let direct = m.eval_cos(wo, s.wi) / m.pdf(wo, s.wi);
                assert!((direct - s.weight).abs().max_element() <= 1e-3 * s.weight.max_element().max(1.0));
            }
        }
    }

    /// The pdf integrates to at most one (the specular lobe's reflections below
    /// the horizon are the rest), and to one for the diffuse-only part.
    #[test]
    fn pdf_is_normalised() {
        for (metallic, roughness, cos_o) in [(0.0, 0.5, 0.7), (1.0, 1.0, 0.3), (0.3, 0.2, 0.9)] {
            let m = MetallicRoughness::new(Vec3::splat(0.7), metallic, roughness, 1.5, 1.0, Vec3::ONE);
            let wo = spherical(cos_o, 0.0);
            let n = 1000;
            let mut total = 0.0f64;
            for i in 0..n {
                let t = (i as f64 + 0.5) / n as f64;
                let cos = 1.0 - t * t;
                for j in 0..n {
                    let phi = std::f32::consts::TAU * (j as f32 + 0.5) / n as f32;
                    total += f64::from(m.pdf(wo, spherical(cos as f32, phi))) * 2.0 * t / n as f64
                        * std::f64::consts::TAU
                        / n as f64;
                }
            }
            assert!(
                total <= 1.0 + 3e-3 && total > 0.7,
                "m {metallic}, r {roughness}: {total}"
            );
        }
    }

    /// White furnace per roughness: a white conductor, a white dielectric and
    /// a mix of them return all the light at every angle, within the
    /// table's interpolation and four standard errors. Single-scattering GGX
    /// alone would lose up to 69% at roughness 1.
    #[test]
    fn white_furnace_per_roughness() {
        for roughness in [0.05, 0.25, 0.5, 0.75, 1.0] {
            for metallic in [0.0, 1.0, 0.5] {
                let m = MetallicRoughness::new(Vec3::ONE, metallic, roughness, 1.5, 1.0, Vec3::ONE);
                for cos_o in [0.05, 0.3, 0.7, 1.0] {
                    let wo = spherical(cos_o, 0.4);
                    let (mean, se) = sampled_albedo(&m, wo, 100_000, 11);
                    let predicted = m.albedo(cos_o);
                    assert!((predicted - Vec3::ONE).abs().max_element() < 1e-4, "{predicted}");
                    let tolerance = 4.0 * se.x + 5e-3;
                    assert!(
                        (mean.x - 1.0).abs() < tolerance,
                        "r {roughness}, m {metallic}, cos {cos_o}: albedo {mean} +- {se}"
                    );
                }
            }
        }
    }

    /// A coloured, partly metallic material: the tables' predicted albedo is
    /// the sampled one, so the lobe choice and the base's weight are right.
    #[test]
    fn predicted_albedo_is_the_sampled_one() {
        let m = MetallicRoughness::new(Vec3::new(0.9, 0.4, 0.1), 0.4, 0.6, 1.4, 0.7, Vec3::new(1.0, 0.8, 0.6));
        for cos_o in [0.1, 0.5, 0.95] {
            let (mean, se) = sampled_albedo(&m, spherical(cos_o, 2.0), 200_000, 5);
            let predicted = m.albedo(cos_o);
            assert!(
                (mean - predicted).abs().max_element() < 4.0 * se.max_element() + 3e-3,
                "{mean} vs {predicted}"
            );
        }
    }

    /// The table against an independent quadrature of the same integrals
    /// (bench/eval/ggx_albedo.py, over half-vectors rather than visible
    /// normals). The relative error of E1 is what a white conductor gains or
    /// loses: at most 2e-4 above cos 0.05 today, 5e-3 below.
    #[test]
    fn table_matches_quadrature() {
        let text =
            std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/reference/ggx_albedo.json")).unwrap();
        let reference: serde_json::Value = serde_json::from_str(&text).unwrap();
        for point in reference["points"].as_array().unwrap() {
            let get = |k: &str| point[k].as_f64().unwrap() as f32;
            let (roughness, cos) = (get("roughness"), get("cos_theta_o"));
            let (e1, s, _) = AlbedoTable::get().rows(roughness);
            let (e1, s) = (lerp_row(&e1, cos), lerp_row(&s, cos));
            let relative = (e1 / get("e1") - 1.0).abs();
            // Within 1.2 degrees of the horizon the albedo falls steeply with
            // roughness, between the table's nodes.
            let tolerance = if cos < 0.05 { 5e-3 } else { 1e-3 };
            assert!(
                relative < tolerance,
                "r {roughness}, cos {cos}: E1 {e1} vs {}",
                get("e1")
            );
            assert!(
                (s - get("s")).abs() < 2e-3,
                "r {roughness}, cos {cos}: S {s} vs {}",
                get("s")
            );
        }
    }

    /// The committed table is what the code computes, on a sample of nodes.
    #[test]
    fn committed_table_is_what_the_code_computes() {
        let table = AlbedoTable::get();
        for k in 0..24 {
            let (j, i) = ((k * 37) % ROUGHNESS_NODES, (k * 11) % MU_NODES);
            let (e1, s) = AlbedoTable::cell(j, i, TABLE_GRID);
            assert!(
                (e1 - table.e1[j][i]).abs() < 1e-5 && (s - table.s[j][i]).abs() < 1e-5,
                "node ({j}, {i}): {e1} {s} vs {} {}: run `sss tables`",
                table.e1[j][i],
                table.s[j][i]
            );
        }
    }

    /// With specularFactor 0 and no metal the material is a Lambertian.
    #[test]
    fn no_specular_is_lambertian() {
        let m = MetallicRoughness::new(Vec3::splat(0.5), 0.0, 1.0, 1.5, 0.0, Vec3::ONE);
        assert!(m.is_lambertian());
        let (wo, wi) = (spherical(0.3, 0.0), spherical(0.8, 1.0));
        assert!(
            (m.eval_cos(wo, wi) - Vec3::splat(0.5 * FRAC_1_PI * 0.8))
                .abs()
                .max_element()
                < 1e-6
        );
        assert!(!MetallicRoughness::new(Vec3::splat(0.5), 0.0, 1.0, 1.5, 1.0, Vec3::ONE).is_lambertian());
    }
}
