//! Emitters and their sampling for next-event estimation: emissive triangles
//! (area lights), the environment (constant or an importance-sampled
//! equirectangular map) and KHR_lights_punctual lights.
//!
//! One light is chosen per estimate with probability proportional to an
//! estimate of its power (pbrt-v4's `PowerLightSampler`), so a dim
//! environment does not steal samples from a bright lamp.

use std::f32::consts::PI;

use glam::{Vec2, Vec3};

use super::accel::SceneGeometry;
use super::sampling::{
    direction_to_equirect, equirect_to_direction, uniform_sphere, uniform_triangle, Distribution1D, Distribution2D,
    UNIFORM_SPHERE_PDF,
};
use super::scene::{Environment, PunctualLight, Scene};

/// Luminance of linear sRGB (Rec. 709 weights).
pub fn luminance(c: Vec3) -> f32 {
    c.dot(Vec3::new(0.2126, 0.7152, 0.0722))
}

/// Incident light from one sampled emitter.
#[derive(Clone, Copy, Debug)]
pub struct LightSample {
    /// Unit direction from the shading point to the light.
    pub wi: Vec3,
    /// The point on the light (for the shadow ray), or None for lights at infinity.
    pub point: Option<Vec3>,
    /// Incident radiance (or, for delta lights, intensity / d^2 or irradiance).
    pub radiance: Vec3,
    /// Solid-angle density including the selection probability; for delta
    /// lights the selection probability alone.
    pub pdf: f32,
    pub delta: bool,
}

enum Light {
    /// A triangle emitting `radiance` from its front, with its area and unit
    /// normal: every light sample and pdf needs them. (Meshes hold no
    /// degenerate faces: `TriangleMesh::new` drops them.)
    Triangle {
        vertices: [Vec3; 3],
        normal: Vec3,
        area: f32,
        radiance: Vec3,
        /// The scene object and its face, where an emissive texture varies
        /// the radiance over the triangle.
        textured: Option<(usize, u32)>,
    },
    Environment,
    Punctual(PunctualLight),
}

/// The environment as a light: what it emits, and for a map the density
/// directions are drawn from (texel luminance times sin(theta)); a constant
/// environment is sampled uniformly.
struct EnvironmentLight {
    environment: Environment,
    distribution: Option<Distribution2D>,
}

impl EnvironmentLight {
    /// None when the environment emits nothing.
    fn new(environment: &Environment) -> Option<Self> {
        let distribution = match environment {
            Environment::Constant(c) => {
                if c.max_element() <= 0.0 {
                    return None;
                }
                None
            }
            Environment::Map {
                width, height, texels, ..
            } => {
                let weights: Vec<f32> = texels
                    .iter()
                    .enumerate()
                    .map(|(i, &t)| {
                        let theta = PI * ((i / width) as f32 + 0.5) / *height as f32;
                        luminance(t) * theta.sin()
                    })
                    .collect();
                Some(Distribution2D::new(&weights, *width, *height)?)
            }
        };
        Some(EnvironmentLight {
            environment: environment.clone(),
            distribution,
        })
    }

    /// Solid-angle density of [`Self::sample`] for direction `d`.
    fn pdf(&self, d: Vec3) -> f32 {
        let Some(distribution) = &self.distribution else {
            return UNIFORM_SPHERE_PDF;
        };
        let p = direction_to_equirect(d);
        let sin_theta = (PI * p.y).sin();
        if sin_theta <= 0.0 {
            0.0
        } else {
            distribution.pdf(p) / (2.0 * PI * PI * sin_theta)
        }
    }

    fn sample(&self, u: Vec2) -> (Vec3, f32) {
        let Some(distribution) = &self.distribution else {
            return (uniform_sphere(u), UNIFORM_SPHERE_PDF);
        };
        let (p, map_pdf) = distribution.sample(u);
        let (d, sin_theta) = equirect_to_direction(p);
        let pdf = if sin_theta <= 0.0 {
            0.0
        } else {
            map_pdf / (2.0 * PI * PI * sin_theta)
        };
        (d, pdf)
    }

    /// Mean luminance over the sphere (for the power estimate).
    fn mean_radiance(&self) -> f32 {
        match (&self.environment, &self.distribution) {
            (
                Environment::Map {
                    width,
                    height,
                    strength,
                    ..
                },
                Some(distribution),
            ) => {
                // The weights are luminance * sin(theta); a texel spans
                // (2 pi / w)(pi / h) sin(theta) of the sphere's 4 pi.
                distribution.total() as f32 * strength * PI / (2.0 * (width * height) as f32)
            }
            (environment, _) => luminance(environment.radiance(Vec3::Y)),
        }
    }
}

/// Every emitter of a scene and the distribution one is chosen from.
pub struct Lights {
    lights: Vec<Light>,
    environment: Option<EnvironmentLight>,
    selection: Option<Distribution1D>,
    /// Light index of each emissive face of the merged mesh.
    light_of_face: std::collections::HashMap<usize, usize>,
    environment_index: Option<usize>,
}

impl Lights {
    pub fn new(scene: &Scene, geometry: &SceneGeometry) -> Self {
        // Directional lights and the environment deliver power over the
        // cross-section of the scene's bounding sphere.
        let (_, scene_radius) = geometry.bounding_sphere();
        let mut lights = Vec::new();
        let mut power = Vec::new();
        let mut light_of_face = std::collections::HashMap::new();
        for (index, object) in scene.objects.iter().enumerate() {
            let material = &scene.materials[object.material];
            let radiance = material.emission;
            if radiance.max_element() <= 0.0 {
                continue;
            }
            let offset = geometry.face_offset(index) as usize;
            for face in 0..object.mesh.indices.len() {
                light_of_face.insert(offset + face, lights.len());
                let area = object.mesh.triangle_area(face) as f32;
                power.push(PI * area * luminance(radiance));
                // A textured emitter is chosen by its factor's power: the
                // choice need only be positive wherever the light may be.
                lights.push(Light::Triangle {
                    vertices: object.mesh.triangle(face),
                    normal: object.mesh.face_normal(face),
                    area,
                    radiance,
                    textured: material.textures.emissive.map(|_| (index, face as u32)),
                });
            }
        }
        let environment = scene.environment.as_ref().and_then(EnvironmentLight::new);
        let environment_index = environment.as_ref().map(|e| {
            power.push(PI * scene_radius * scene_radius * 4.0 * PI * e.mean_radiance());
            lights.push(Light::Environment);
            lights.len() - 1
        });
        for &light in &scene.punctual_lights {
            power.push(match light {
                PunctualLight::Point { intensity, .. } => 4.0 * PI * luminance(intensity),
                PunctualLight::Spot {
                    intensity,
                    inner_cone,
                    outer_cone,
                    ..
                } => 2.0 * PI * luminance(intensity) * (1.0 - 0.5 * (inner_cone.cos() + outer_cone.cos())),
                PunctualLight::Directional { irradiance, .. } => {
                    PI * scene_radius * scene_radius * luminance(irradiance)
                }
            });
            lights.push(Light::Punctual(light));
        }
        Lights {
            selection: Distribution1D::new(&power),
            lights,
            environment,
            light_of_face,
            environment_index,
        }
    }

    /// Radiance seen along a ray that leaves the scene in direction `d`.
    pub fn environment_radiance(&self, d: Vec3) -> Vec3 {
        self.environment
            .as_ref()
            .map_or(Vec3::ZERO, |e| e.environment.radiance(d))
    }

    /// The density with which [`Self::sample`] would pick direction `d` toward the environment.
    pub fn environment_pdf(&self, d: Vec3) -> f32 {
        match (&self.environment, self.environment_index, &self.selection) {
            (Some(e), Some(i), Some(s)) => s.pmf(i) * e.pdf(d),
            _ => 0.0,
        }
    }

    /// The density with which [`Self::sample`] from `from` would reach `point`
    /// on merged-mesh face `face` (with unit normal `normal`).
    pub fn triangle_pdf(&self, face: usize, from: Vec3, point: Vec3, normal: Vec3) -> f32 {
        let (Some(&i), Some(s)) = (self.light_of_face.get(&face), &self.selection) else {
            return 0.0;
        };
        let Light::Triangle { area, .. } = self.lights[i] else {
            return 0.0;
        };
        let to = point - from;
        let distance2 = to.length_squared();
        let cos = normal.dot(-to.normalize()).abs();
        if cos <= 0.0 || area <= 0.0 {
            return 0.0;
        }
        s.pmf(i) * distance2 / (cos * area)
    }

    /// One light sample for a shading point at `point` of `scene` (the scene
    /// the lights were made from); None when it has no emitter that can be
    /// sampled or the sample carries nothing.
    pub fn sample(&self, scene: &Scene, point: Vec3, u_select: f32, u: Vec2) -> Option<LightSample> {
        let selection = self.selection.as_ref()?;
        let (index, _) = selection.sample(u_select);
        let select = selection.pmf(index);
        let sample = match &self.lights[index] {
            Light::Triangle {
                vertices,
                normal,
                area,
                radiance,
                textured,
            } => {
                let [b1, b2] = uniform_triangle(u);
                let [a, b, c] = *vertices;
                let p = a * (1.0 - b1 - b2) + b * b1 + c * b2;
                let to = p - point;
                let distance2 = to.length_squared();
                let wi = to / distance2.sqrt();
                let cos = -normal.dot(wi);
                // One-sided emitters: light leaves the front face only.
                if cos <= 0.0 || distance2 <= 0.0 {
                    return None;
                }
                LightSample {
                    wi,
                    point: Some(p),
                    radiance: textured.map_or(*radiance, |(object, face)| scene.emission(object, face, [b1, b2])),
                    pdf: select * distance2 / (cos * *area),
                    delta: false,
                }
            }
            Light::Environment => {
                let environment = self.environment.as_ref()?;
                let (wi, pdf) = environment.sample(u);
                if pdf <= 0.0 {
                    return None;
                }
                LightSample {
                    wi,
                    point: None,
                    radiance: environment.environment.radiance(wi),
                    pdf: select * pdf,
                    delta: false,
                }
            }
            Light::Punctual(PunctualLight::Point { position, intensity }) => {
                let to = *position - point;
                let distance2 = to.length_squared();
                LightSample {
                    wi: to / distance2.sqrt(),
                    point: Some(*position),
                    radiance: *intensity / distance2,
                    pdf: select,
                    delta: true,
                }
            }
            Light::Punctual(PunctualLight::Spot {
                position,
                direction,
                intensity,
                inner_cone,
                outer_cone,
            }) => {
                let to = *position - point;
                let distance2 = to.length_squared();
                let wi = to / distance2.sqrt();
                // glTF's smooth step between the cone angles, on cosines.
                let cos = direction.dot(-wi);
                let (cos_outer, cos_inner) = (outer_cone.cos(), inner_cone.cos());
                let falloff = ((cos - cos_outer) / (cos_inner - cos_outer).max(1e-4)).clamp(0.0, 1.0);
                let falloff = falloff * falloff;
                LightSample {
                    wi,
                    point: Some(*position),
                    radiance: *intensity * falloff / distance2,
                    pdf: select,
                    delta: true,
                }
            }
            Light::Punctual(PunctualLight::Directional { direction, irradiance }) => LightSample {
                wi: -*direction,
                point: None,
                radiance: *irradiance,
                pdf: select,
                delta: true,
            },
        };
        (sample.pdf > 0.0 && sample.radiance.max_element() > 0.0 && sample.wi.is_finite()).then_some(sample)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::TriangleMesh;
    use crate::render::scene::{Camera, Material, MaterialTextures, Object, Surface, VertexAttributes};
    use crate::render::texture::{Encoding, Filter, Image, Sampler, TextureRef, Wrap};

    fn halton(i: u32, base: u32) -> f32 {
        let (mut f, mut r, mut i) = (1.0, 0.0, i);
        while i > 0 {
            f /= base as f32;
            r += f * (i % base) as f32;
            i /= base;
        }
        r
    }

    /// The map's density integrates to one over the sphere, and what `sample`
    /// returns is what `pdf` says (the MIS weights depend on both agreeing).
    #[test]
    fn environment_map_density_is_normalised_and_consistent() {
        let (width, height) = (16, 8);
        let texels = (0..width * height)
            .map(|i| Vec3::new(1.0 + (i % 7) as f32, 0.5, (i % 3) as f32))
            .collect();
        let light = EnvironmentLight::new(&Environment::Map {
            width,
            height,
            texels,
            strength: 2.0,
        })
        .unwrap();
        let n = 200_000;
        let integral: f64 = (0..n)
            .map(|i| f64::from(light.pdf(uniform_sphere(Vec2::new(halton(i, 2), halton(i, 3))))))
            .sum::<f64>()
            * 4.0
            * std::f64::consts::PI
            / f64::from(n);
        assert!((integral - 1.0).abs() < 0.01, "{integral}");
        for i in 1..200 {
            let (d, pdf) = light.sample(Vec2::new(halton(i, 2), halton(i, 3)));
            assert!((pdf - light.pdf(d)).abs() <= 2e-3 * pdf, "{pdf} vs {}", light.pdf(d));
        }
    }

    /// A quad at y = 2 facing down, emitting radiance 3 (times `textures`'
    /// emissive texture over `images`, read through TEXCOORD_0 = `uv`).
    fn lamp(textures: MaterialTextures, uv: Vec<Vec2>, images: Vec<Image>) -> Scene {
        let positions = vec![
            Vec3::new(-1.0, 2.0, -1.0),
            Vec3::new(1.0, 2.0, -1.0),
            Vec3::new(1.0, 2.0, 1.0),
            Vec3::new(-1.0, 2.0, 1.0),
        ];
        let quad = TriangleMesh::new("quad", positions, vec![[0, 1, 2], [0, 2, 3]], None).unwrap();
        Scene {
            source: "quad".into(),
            camera: Camera {
                world_from_camera: glam::Affine3A::IDENTITY,
                yfov: 1.0,
                aspect_ratio: None,
            },
            objects: vec![Object {
                name: "quad".into(),
                mesh: quad,
                material: 0,
                attributes: VertexAttributes {
                    texcoords: vec![uv],
                    ..Default::default()
                },
            }],
            materials: vec![Material {
                name: "lamp".into(),
                emission: Vec3::splat(3.0),
                surface: Surface::Diffuse { albedo: Vec3::ZERO },
                textures,
            }],
            environment: None,
            punctual_lights: Vec::new(),
            images,
        }
    }

    /// An emissive quad: the density of a light sample equals what
    /// `triangle_pdf` reports for the same point, as MIS needs.
    #[test]
    fn area_light_sample_and_pdf_agree() {
        let scene = lamp(MaterialTextures::default(), Vec::new(), Vec::new());
        let geometry = SceneGeometry::new(&scene);
        let lights = Lights::new(&scene, &geometry);
        let from = Vec3::new(0.3, 0.0, 0.2);
        for i in 1..100 {
            let s = lights
                .sample(&scene, from, halton(i, 5), Vec2::new(halton(i, 2), halton(i, 3)))
                .expect("the quad faces down, toward the point");
            let hit = geometry.intersect(from, s.wi, f32::INFINITY).unwrap();
            let face = (geometry.face_offset(hit.object) + hit.face) as usize;
            let pdf = lights.triangle_pdf(face, from, hit.point, hit.normal);
            assert!((pdf - s.pdf).abs() < 1e-3 * s.pdf, "{pdf} vs {}", s.pdf);
            assert_eq!(s.radiance, Vec3::splat(3.0));
        }
    }

    /// An emissive texture varies the radiance of light samples over the
    /// triangle: the irradiance that light sampling estimates at a point
    /// below a half-bright quad is the one a quadrature over the quad gives.
    #[test]
    fn textured_emitters_are_sampled_with_their_texture() {
        let texture = TextureRef {
            image: 0,
            sampler: Sampler {
                wrap: [Wrap::ClampToEdge; 2],
                filter: Filter::Nearest,
            },
            encoding: Encoding::Linear,
            texcoord: 0,
            transform: glam::Affine2::IDENTITY,
        };
        let textures = MaterialTextures {
            emissive: Some(texture),
            ..Default::default()
        };
        // u = (x + 1) / 2 over the quad's corners (in the order of `lamp`).
        let uv = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]
            .map(Vec2::from)
            .to_vec();
        // x < 0 emits fully, x > 0 a fifth.
        let halves = Image {
            name: "halves".into(),
            width: 2,
            height: 1,
            texels: vec![[255; 4], [51, 51, 51, 255]],
        };
        let scene = lamp(textures, uv, vec![halves]);
        let geometry = SceneGeometry::new(&scene);
        let lights = Lights::new(&scene, &geometry);
        let from = Vec3::new(0.5, 0.0, 0.2);
        let n = 20_000;
        let sampled: f64 = (1..=n)
            .filter_map(|i| lights.sample(&scene, from, halton(i, 5), Vec2::new(halton(i, 2), halton(i, 3))))
            .map(|s| f64::from(s.radiance.x * s.wi.y / s.pdf))
            .sum::<f64>()
            / n as f64;
        // Midpoint rule over the quad: L cos cos' / r^2 dA.
        let m = 400;
        let mut exact = 0.0f64;
        for a in 0..m {
            for b in 0..m {
                let p = Vec3::new(
                    -1.0 + (2.0 * a as f32 + 1.0) / m as f32,
                    2.0,
                    -1.0 + (2.0 * b as f32 + 1.0) / m as f32,
                );
                let to = p - from;
                let r2 = to.length_squared();
                let cos = to.y / r2.sqrt();
                let radiance = if p.x < 0.0 { 3.0 } else { 0.6 };
                exact += f64::from(radiance * cos * cos / r2) * 4.0 / (m * m) as f64;
            }
        }
        assert!((sampled - exact).abs() < 5e-3 * exact, "{sampled} vs {exact}");
    }
}
