//! Image textures as glTF samples them: 8-bit texels, sRGB or linear, looked
//! up at a texture coordinate through a glTF sampler (wrap per axis, nearest
//! or bilinear) after KHR_texture_transform.
//!
//! There are no mipmaps: a pixel's samples spread over its footprint, so a
//! minified texture converges to its footprint's mean as samples accumulate.

use glam::{Affine2, Vec2, Vec4};

/// A decoded image, row-major from the top row (glTF's uv origin is the
/// top-left corner), four 8-bit channels per texel.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    /// The image's name in the file, for messages.
    pub name: String,
    pub width: u32,
    pub height: u32,
    pub texels: Vec<[u8; 4]>,
}

/// How coordinates outside [0, 1] fold back, per axis.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Wrap {
    #[default]
    Repeat,
    ClampToEdge,
    MirroredRepeat,
}

impl Wrap {
    /// The texel index for texel coordinate `i` of a row of `n`.
    fn fold(self, i: i64, n: u32) -> u32 {
        let n = i64::from(n);
        let folded = match self {
            Wrap::Repeat => i.rem_euclid(n),
            Wrap::ClampToEdge => i.clamp(0, n - 1),
            Wrap::MirroredRepeat => {
                let period = i.rem_euclid(2 * n);
                if period < n {
                    period
                } else {
                    2 * n - 1 - period
                }
            }
        };
        folded as u32
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Filter {
    Nearest,
    Bilinear,
}

/// A glTF sampler; glTF leaves the filter to the renderer when the file does
/// not say, and this one then filters bilinearly.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Sampler {
    pub wrap: [Wrap; 2],
    pub filter: Filter,
}

impl Default for Sampler {
    fn default() -> Self {
        Sampler {
            wrap: [Wrap::Repeat; 2],
            filter: Filter::Bilinear,
        }
    }
}

/// Whether texel values are sRGB-encoded colours or linear data.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Encoding {
    Srgb,
    Linear,
}

/// One use of an image by a material.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TextureRef {
    /// Index into [`super::scene::Scene::images`].
    pub image: usize,
    pub sampler: Sampler,
    pub encoding: Encoding,
    /// Which TEXCOORD_n set the lookup reads.
    pub texcoord: usize,
    /// KHR_texture_transform's offset, rotation and scale (identity without it).
    pub transform: Affine2,
}

impl TextureRef {
    /// The linear value at texture coordinate `uv`.
    pub fn lookup(&self, images: &[Image], uv: Vec2) -> Vec4 {
        images[self.image].lookup(self.transform.transform_point2(uv), &self.sampler, self.encoding)
    }
}

/// KHR_texture_transform as glTF defines it: T(offset) R(rotation) S(scale),
/// with the rotation turning uv counter-clockwise in the image, i.e.
/// [[cos, sin], [-sin, cos]] acting on (u, v).
pub fn texture_transform(offset: Vec2, rotation: f32, scale: Vec2) -> Affine2 {
    let (sin, cos) = rotation.sin_cos();
    let rotate = glam::Mat2::from_cols(Vec2::new(cos, -sin), Vec2::new(sin, cos));
    Affine2::from_translation(offset) * Affine2::from_mat2(rotate) * Affine2::from_scale(scale)
}

/// sRGB's transfer function, decoded for all 256 codes once.
fn srgb_to_linear(code: u8) -> f32 {
    static TABLE: std::sync::OnceLock<[f32; 256]> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        std::array::from_fn(|i| {
            let c = i as f32 / 255.0;
            if c <= 0.04045 {
                c / 12.92
            } else {
                ((c + 0.055) / 1.055).powf(2.4)
            }
        })
    })[usize::from(code)]
}

impl Image {
    /// The decoded texel at (x, y); alpha is always linear.
    fn texel(&self, x: u32, y: u32, encoding: Encoding) -> Vec4 {
        let [r, g, b, a] = self.texels[(y * self.width + x) as usize];
        let decode = |c: u8| match encoding {
            Encoding::Srgb => srgb_to_linear(c),
            Encoding::Linear => f32::from(c) / 255.0,
        };
        Vec4::new(decode(r), decode(g), decode(b), f32::from(a) / 255.0)
    }

    /// The filtered value at `uv` (texel centres at (i + 0.5) / size),
    /// decoded before filtering.
    pub fn lookup(&self, uv: Vec2, sampler: &Sampler, encoding: Encoding) -> Vec4 {
        // Non-finite coordinates (a broken UV set) read texel 0.
        let uv = if uv.is_finite() { uv } else { Vec2::ZERO };
        let (w, h) = (self.width, self.height);
        let x = f64::from(uv.x) * f64::from(w);
        let y = f64::from(uv.y) * f64::from(h);
        let [wrap_s, wrap_t] = sampler.wrap;
        match sampler.filter {
            Filter::Nearest => self.texel(
                wrap_s.fold(x.floor() as i64, w),
                wrap_t.fold(y.floor() as i64, h),
                encoding,
            ),
            Filter::Bilinear => {
                let (x, y) = (x - 0.5, y - 0.5);
                let (x0, y0) = (x.floor(), y.floor());
                let (fx, fy) = ((x - x0) as f32, (y - y0) as f32);
                let (x0, y0) = (x0 as i64, y0 as i64);
                let (xs, ys) = (
                    [wrap_s.fold(x0, w), wrap_s.fold(x0 + 1, w)],
                    [wrap_t.fold(y0, h), wrap_t.fold(y0 + 1, h)],
                );
                let row = |y: u32| self.texel(xs[0], y, encoding).lerp(self.texel(xs[1], y, encoding), fx);
                row(ys[0]).lerp(row(ys[1]), fy)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn image() -> Image {
        // 2 x 2: black, white / red, mid-grey (sRGB 188 ~ linear 0.5).
        Image {
            name: "test".into(),
            width: 2,
            height: 2,
            texels: vec![
                [0, 0, 0, 255],
                [255, 255, 255, 255],
                [255, 0, 0, 0],
                [188, 188, 188, 255],
            ],
        }
    }

    #[test]
    fn nearest_lookups_wrap_per_axis() {
        let img = image();
        let nearest = |wrap| Sampler {
            wrap: [wrap; 2],
            filter: Filter::Nearest,
        };
        let at = |uv: Vec2, wrap| img.lookup(uv, &nearest(wrap), Encoding::Linear);
        assert_eq!(at(Vec2::new(0.75, 0.25), Wrap::Repeat), Vec4::ONE);
        assert_eq!(at(Vec2::new(1.75, -0.75), Wrap::Repeat), Vec4::ONE);
        // Clamped: far right of the top row is its last texel.
        assert_eq!(at(Vec2::new(7.0, 0.25), Wrap::ClampToEdge), Vec4::ONE);
        assert_eq!(
            at(Vec2::new(-7.0, 0.25), Wrap::ClampToEdge),
            Vec4::new(0.0, 0.0, 0.0, 1.0)
        );
        // Mirrored: u in [1, 2) reads the row backwards.
        assert_eq!(at(Vec2::new(1.25, 0.25), Wrap::MirroredRepeat), Vec4::ONE);
        assert_eq!(
            at(Vec2::new(1.75, 0.25), Wrap::MirroredRepeat),
            Vec4::new(0.0, 0.0, 0.0, 1.0)
        );
        // Bottom-left is red with alpha 0; sRGB decoding leaves 0 and 1 alone.
        let red = img.lookup(Vec2::new(0.25, 0.75), &nearest(Wrap::Repeat), Encoding::Srgb);
        assert_eq!(red, Vec4::new(1.0, 0.0, 0.0, 0.0));
        let grey = img.lookup(Vec2::new(0.75, 0.75), &nearest(Wrap::Repeat), Encoding::Srgb);
        assert!((grey.x - 0.5029).abs() < 1e-3, "{grey}");
    }

    /// Bilinear filtering reproduces texel centres exactly, interpolates
    /// linearly between them, and wraps at the edges.
    #[test]
    fn bilinear_interpolates_between_texel_centres() {
        let img = image();
        let sampler = Sampler::default();
        let at = |u: f32, v: f32| img.lookup(Vec2::new(u, v), &sampler, Encoding::Linear);
        assert_eq!(at(0.25, 0.25), Vec4::new(0.0, 0.0, 0.0, 1.0));
        assert_eq!(at(0.75, 0.25), Vec4::ONE);
        let half = at(0.5, 0.25);
        assert!(
            (half - Vec4::new(0.5, 0.5, 0.5, 1.0)).abs().max_element() < 1e-6,
            "{half}"
        );
        // At u = 0 the left and right texels of a repeating image meet halfway.
        assert!((at(0.0, 0.25) - half).abs().max_element() < 1e-6);
        let clamped = Sampler {
            wrap: [Wrap::ClampToEdge; 2],
            filter: Filter::Bilinear,
        };
        assert_eq!(
            img.lookup(Vec2::new(0.0, 0.25), &clamped, Encoding::Linear),
            Vec4::new(0.0, 0.0, 0.0, 1.0)
        );
        assert_eq!(at(f32::NAN, 0.25), at(0.0, 0.0));
    }

    /// glTF's KHR_texture_transform example: a quarter turn maps the image's
    /// u axis onto -v, applied after the scale and before the offset.
    #[test]
    fn texture_transform_follows_the_extension() {
        let t = texture_transform(Vec2::new(0.5, 0.0), std::f32::consts::FRAC_PI_2, Vec2::new(2.0, 1.0));
        let p = t.transform_point2(Vec2::new(1.0, 0.0));
        assert!((p - Vec2::new(0.5, -2.0)).length() < 1e-6, "{p}");
        let q = t.transform_point2(Vec2::new(0.0, 1.0));
        assert!((q - Vec2::new(1.5, 0.0)).length() < 1e-6, "{q}");
    }
}
