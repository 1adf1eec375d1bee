//! Uniform-by-area sampling of points (with normals) on a triangle mesh.

use glam::Vec3;

use super::mesh::TriangleMesh;

/// A point on the surface: position, unit shading normal (interpolated vertex
/// normals) and the face it lies on.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SurfaceSample {
    pub position: Vec3,
    pub normal: Vec3,
    pub face: u32,
    /// Barycentric weights of vertices 1 and 2 of `face`.
    pub barycentric: [f32; 2],
}

/// Draws surface points with density 1 / A: a face with probability proportional
/// to its area, then a uniform point in it.
#[derive(Clone, Debug)]
pub struct SurfaceSampler {
    /// Normalised cumulative area, cdf[i] = (area of faces 0..=i) / A.
    cdf: Vec<f64>,
    area: f64,
}

impl SurfaceSampler {
    pub fn new(mesh: &TriangleMesh) -> Self {
        let mut running = 0.0;
        let mut cdf: Vec<f64> = (0..mesh.indices.len())
            .map(|f| {
                running += mesh.triangle_area(f);
                running
            })
            .collect();
        for c in &mut cdf {
            *c /= running;
        }
        SurfaceSampler { cdf, area: running }
    }

    /// Total area A.
    pub fn area(&self) -> f64 {
        self.area
    }

    /// Maps three uniform numbers in [0, 1) to a surface sample.
    pub fn sample(&self, mesh: &TriangleMesh, u: [f64; 3]) -> SurfaceSample {
        let face = self.cdf.partition_point(|&c| c <= u[0]).min(self.cdf.len() - 1);
        // Square-root parameterisation of the triangle (pbrt's SampleUniformTriangle).
        let s = u[1].sqrt();
        let (b1, b2) = ((s * (1.0 - u[2])) as f32, (s * u[2]) as f32);
        let b0 = 1.0 - b1 - b2;
        let [i0, i1, i2] = mesh.indices[face].map(|i| i as usize);
        let position = b0 * mesh.positions[i0] + b1 * mesh.positions[i1] + b2 * mesh.positions[i2];
        let shading = b0 * mesh.normals[i0] + b1 * mesh.normals[i1] + b2 * mesh.normals[i2];
        let normal = shading.try_normalize().unwrap_or_else(|| mesh.face_normal(face));
        SurfaceSample {
            position,
            normal,
            face: face as u32,
            barycentric: [b1, b2],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two triangles of areas 1 and 3: sample counts follow the areas (binomial,
    /// 5 standard deviations), and points stay inside their faces.
    #[test]
    fn faces_are_chosen_by_area() {
        let p = vec![
            Vec3::ZERO,
            Vec3::new(2.0, 0.0, 0.0),
            Vec3::new(0.0, 1.0, 0.0),
            Vec3::new(10.0, 0.0, 0.0),
            Vec3::new(16.0, 0.0, 0.0),
            Vec3::new(10.0, 1.0, 0.0),
        ];
        let mesh = TriangleMesh::new("two", p, vec![[0, 1, 2], [3, 4, 5]], None).unwrap();
        let sampler = SurfaceSampler::new(&mesh);
        assert!((sampler.area() - 4.0).abs() < 1e-9);
        let n = 40_000;
        let mut first = 0;
        let mut state = 0x9e3779b97f4a7c15u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..n {
            let s = sampler.sample(&mesh, [next(), next(), next()]);
            let [b1, b2] = s.barycentric;
            assert!(b1 >= 0.0 && b2 >= 0.0 && b1 + b2 <= 1.0 + 1e-6);
            assert_eq!(s.normal, Vec3::Z);
            if s.face == 0 {
                first += 1;
                assert!(s.position.x <= 2.0 + 1e-5);
            }
        }
        let expected = n as f64 * 0.25;
        let sd = (n as f64 * 0.25 * 0.75).sqrt();
        assert!((first as f64 - expected).abs() < 5.0 * sd, "{first} vs {expected}");
    }
}
