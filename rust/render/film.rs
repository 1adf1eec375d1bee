//! The image being rendered: per-pixel sums of radiance samples, written as
//! linear EXR and as an sRGB PNG for viewing.

use std::path::Path;

use glam::{DVec3, Vec3};

use crate::error::{Error, Result};
use crate::io::write_atomically;

/// Sums of radiance samples per pixel, row-major from the top-left.
#[derive(Clone, Debug)]
pub struct Film {
    pub width: u32,
    pub height: u32,
    sum: Vec<Vec3>,
    /// Sums of squared per-pass values (f64: the variance is their difference
    /// from the squared mean), kept by [`Film::add_pass`].
    sum_sq: Vec<DVec3>,
    /// Samples per pixel added so far (every pixel gets the same count).
    pub spp: u32,
}

impl Film {
    pub fn new(width: u32, height: u32) -> Self {
        Film {
            width,
            height,
            sum: vec![Vec3::ZERO; (width * height) as usize],
            sum_sq: vec![DVec3::ZERO; (width * height) as usize],
            spp: 0,
        }
    }

    /// Adds `pass`, one sample per pixel, as the next sample of every pixel,
    /// and clears it for the next pass.
    pub fn add_pass(&mut self, pass: &mut Film) {
        for ((sum, sum_sq), value) in self.sum.iter_mut().zip(&mut self.sum_sq).zip(&mut pass.sum) {
            *sum += *value;
            *sum_sq += value.as_dvec3() * value.as_dvec3();
            *value = Vec3::ZERO;
        }
        self.spp += 1;
    }

    /// The standard error of each pixel's mean, from the spread of the samples
    /// added by [`Film::add_pass`] (zero below two samples).
    pub fn standard_errors(&self) -> Vec<Vec3> {
        let n = f64::from(self.spp);
        if self.spp < 2 {
            return vec![Vec3::ZERO; self.sum.len()];
        }
        self.sum
            .iter()
            .zip(&self.sum_sq)
            .map(|(&sum, &sum_sq)| {
                let mean = sum.as_dvec3() / n;
                let variance = (sum_sq / n - mean * mean).max(DVec3::ZERO) * (n / (n - 1.0));
                (variance / n).map(f64::sqrt).as_vec3()
            })
            .collect()
    }

    pub fn add(&mut self, pixel: u32, radiance: Vec3) {
        self.sum[pixel as usize] += radiance;
    }

    /// The estimate per pixel: the sample mean.
    pub fn pixels(&self) -> Vec<Vec3> {
        let scale = 1.0 / self.spp.max(1) as f32;
        self.sum.iter().map(|&s| s * scale).collect()
    }

    /// Writes linear RGB as a 32-bit float EXR, atomically.
    pub fn write_exr(&self, path: &Path) -> Result<()> {
        let pixels = self.pixels();
        write_atomically(path, |tmp| {
            exr::prelude::write_rgb_file(tmp, self.width as usize, self.height as usize, |x, y| {
                let p = pixels[y * self.width as usize + x];
                (p.x, p.y, p.z)
            })
            .map_err(|e| Error::file(path, e.to_string()))
        })
    }

    /// Writes an 8-bit sRGB PNG (clamped, no tone mapping), atomically.
    pub fn write_png(&self, path: &Path) -> Result<()> {
        let bytes: Vec<u8> = self
            .pixels()
            .iter()
            .flat_map(|p| p.to_array().map(|c| (srgb_encode(c) * 255.0 + 0.5) as u8))
            .collect();
        write_atomically(path, |tmp| {
            image::save_buffer_with_format(
                tmp,
                &bytes,
                self.width,
                self.height,
                image::ColorType::Rgb8,
                image::ImageFormat::Png,
            )
            .map_err(|e| Error::file(path, e.to_string()))
        })
    }
}

/// Reads a linear RGB EXR (its first RGBA layer) as row-major pixels.
pub fn read_exr(path: &Path) -> Result<(u32, u32, Vec<Vec3>)> {
    use exr::prelude::*;
    let image = read_first_rgba_layer_from_file(
        path,
        |resolution, _| {
            (
                resolution.width(),
                vec![Vec3::ZERO; resolution.width() * resolution.height()],
            )
        },
        |(width, pixels): &mut (usize, Vec<Vec3>), position, (r, g, b, _): (f32, f32, f32, f32)| {
            pixels[position.y() * *width + position.x()] = Vec3::new(r, g, b);
        },
    )
    .map_err(|e| crate::Error::file(path, e.to_string()))?;
    let size = image.layer_data.size;
    let (_, pixels) = image.layer_data.channel_data.pixels;
    Ok((size.width() as u32, size.height() as u32, pixels))
}

/// The sRGB transfer function on [0, 1] (values outside are clamped).
pub fn srgb_encode(linear: f32) -> f32 {
    let c = if linear.is_finite() {
        linear.clamp(0.0, 1.0)
    } else {
        0.0
    };
    if c <= 0.003_130_8 {
        12.92 * c
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exr_round_trip_and_png() {
        let dir = std::env::temp_dir().join(format!("sss-film-{}", std::process::id()));
        let mut film = Film::new(3, 2);
        film.add(0, Vec3::new(0.5, 1.0, 2.0));
        film.add(5, Vec3::new(4.0, 0.0, 0.25));
        film.add(5, Vec3::new(0.0, 0.0, 0.25));
        film.spp = 2;
        film.write_exr(&dir.join("a.exr")).unwrap();
        film.write_png(&dir.join("a.png")).unwrap();
        let (w, h, pixels) = read_exr(&dir.join("a.exr")).unwrap();
        assert_eq!((w, h), (3, 2));
        assert_eq!(pixels, film.pixels());
        assert_eq!(pixels[5], Vec3::new(2.0, 0.0, 0.25));
        let png = image::open(dir.join("a.png")).unwrap().to_rgb8();
        assert_eq!(png.get_pixel(0, 0).0, [137, 188, 255]);
        assert_eq!(png.get_pixel(1, 0).0, [0, 0, 0]);
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn passes_give_the_mean_and_its_standard_error() {
        let mut film = Film::new(2, 1);
        let mut pass = Film::new(2, 1);
        for value in [1.0, 2.0, 3.0, 6.0] {
            pass.add(0, Vec3::splat(value));
            pass.add(1, Vec3::ONE);
            film.add_pass(&mut pass);
        }
        assert_eq!(film.spp, 4);
        assert_eq!(film.pixels(), vec![Vec3::splat(3.0), Vec3::ONE]);
        // Sample variance 14/3 over 4 samples.
        let se = film.standard_errors();
        assert!((se[0].x - (14.0f32 / 12.0).sqrt()).abs() < 1e-6, "{}", se[0]);
        assert_eq!(se[1], Vec3::ZERO);
    }
}
