//! Primary rays of the pinhole camera.

use glam::{Vec2, Vec3};

use super::scene::Camera;

/// A camera bound to an image resolution.
#[derive(Clone, Copy, Debug)]
pub struct RasterCamera {
    camera: Camera,
    width: u32,
    height: u32,
    /// tan(yfov / 2): the image plane's half height at distance 1.
    tan_half_fov: f32,
}

impl RasterCamera {
    pub fn new(camera: Camera, width: u32, height: u32) -> Self {
        RasterCamera {
            camera,
            width,
            height,
            tan_half_fov: (0.5 * camera.yfov).tan(),
        }
    }

    pub fn width(&self) -> u32 {
        self.width
    }

    /// Origin and unit direction of the ray through `pixel` at offset `jitter` in [0, 1)^2
    /// (pixel (0, 0) is the top-left corner).
    pub fn ray(&self, pixel: [u32; 2], jitter: Vec2) -> (Vec3, Vec3) {
        let aspect = self.width as f32 / self.height as f32;
        let x = (2.0 * (pixel[0] as f32 + jitter.x) / self.width as f32 - 1.0) * aspect * self.tan_half_fov;
        let y = (1.0 - 2.0 * (pixel[1] as f32 + jitter.y) / self.height as f32) * self.tan_half_fov;
        let w = &self.camera.world_from_camera;
        let direction = w.transform_vector3(Vec3::new(x, y, -1.0)).normalize();
        (w.translation.into(), direction)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Affine3A;

    #[test]
    fn centre_ray_looks_down_minus_z_and_corners_span_the_fov() {
        let camera = Camera {
            world_from_camera: Affine3A::from_translation(Vec3::new(1.0, 2.0, 3.0)),
            yfov: 90f32.to_radians(),
            aspect_ratio: None,
        };
        let raster = RasterCamera::new(camera, 200, 100);
        let (o, d) = raster.ray([100, 50], Vec2::ZERO);
        assert_eq!(o, Vec3::new(1.0, 2.0, 3.0));
        assert!((d - -Vec3::Z).length() < 1e-6);
        // Top edge at 45 degrees up; left edge at atan(2) to the left (aspect 2).
        let (_, top) = raster.ray([100, 0], Vec2::ZERO);
        assert!((top.y / -top.z - 1.0).abs() < 1e-5);
        let (_, left) = raster.ray([0, 50], Vec2::ZERO);
        assert!((left.x / -left.z + 2.0).abs() < 1e-5);
    }
}
