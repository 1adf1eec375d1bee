//! glTF textures to [`TextureRef`]s: the sampler, KHR_texture_transform, and
//! the image, decoded once however many textures use it.
//!
//! Images are PNG, JPEG or WebP (EXT_texture_webp, with or without a
//! fallback source); they are read from the file's buffers, from a file
//! beside it or from a data URI. KTX2 (KHR_texture_basisu) is refused with
//! an error that names the texture. Only images that a read texture uses are
//! decoded.

use std::path::Path;

use glam::Vec2;
use serde_json::Value;

use super::texture::{texture_transform, Encoding, Filter, Image, Sampler, TextureRef, Wrap};
use crate::error::{Error, Result};

/// Decodes a document's images on first use.
pub struct Images<'a> {
    path: &'a Path,
    document: &'a gltf::Document,
    buffers: &'a [gltf::buffer::Data],
    /// Per glTF image, its index in `decoded` once decoded.
    slots: Vec<Option<usize>>,
    pub decoded: Vec<Image>,
}

impl<'a> Images<'a> {
    pub fn new(path: &'a Path, document: &'a gltf::Document, buffers: &'a [gltf::buffer::Data]) -> Self {
        Images {
            path,
            document,
            buffers,
            slots: vec![None; document.images().len()],
            decoded: Vec::new(),
        }
    }

    /// The texture `info` names, as `what` (e.g. "material 'skin':
    /// baseColorTexture") reads it.
    pub fn texture(&mut self, info: &gltf::texture::Info, encoding: Encoding, what: &str) -> Result<TextureRef> {
        let transform = info.extension_value("KHR_texture_transform").map(Transform::from_json);
        self.texture_at(&info.texture(), info.tex_coord(), transform, encoding, what)
    }

    /// A texture named by a raw textureInfo (`{"index": n, "texCoord": k}`)
    /// of an extension that the gltf crate does not parse.
    pub fn texture_info_json(&mut self, info: &Value, encoding: Encoding, what: &str) -> Result<TextureRef> {
        let fail = |problem: &str| Error::file(self.path, format!("{what}: {problem}"));
        let index = info
            .get("index")
            .and_then(Value::as_u64)
            .ok_or_else(|| fail("no texture index"))?;
        let tex_coord = match info.get("texCoord") {
            None => 0,
            Some(k) => k.as_u64().ok_or_else(|| fail("texCoord is not an index"))? as u32,
        };
        let texture = self
            .document
            .textures()
            .nth(index as usize)
            .ok_or_else(|| fail(&format!("texture {index} does not exist")))?;
        let transform = info
            .get("extensions")
            .and_then(|e| e.get("KHR_texture_transform"))
            .map(Transform::from_json);
        self.texture_at(&texture, tex_coord, transform, encoding, what)
    }

    /// [`Self::texture`] from a texture, its texCoord and its transform
    /// (glTF's normal and occlusion textures have their own info types).
    pub fn texture_at(
        &mut self,
        texture: &gltf::Texture,
        tex_coord: u32,
        transform: Option<Transform>,
        encoding: Encoding,
        what: &str,
    ) -> Result<TextureRef> {
        let fail = |problem: String| Error::file(self.path, format!("{what}: texture {}: {problem}", texture.index()));
        let source = match image_source(texture) {
            Ok(source) => source,
            Err(problem) => return Err(fail(problem)),
        };
        let image = match self.slots[source] {
            Some(slot) => slot,
            None => {
                let image = self
                    .document
                    .images()
                    .nth(source)
                    .ok_or_else(|| fail(format!("no image {source}")))?;
                let decoded = decode(self.path, self.buffers, &image).map_err(&fail)?;
                self.decoded.push(decoded);
                self.slots[source] = Some(self.decoded.len() - 1);
                self.decoded.len() - 1
            }
        };
        let sampler = texture.sampler();
        let wrap = |mode| match mode {
            gltf::texture::WrappingMode::ClampToEdge => Wrap::ClampToEdge,
            gltf::texture::WrappingMode::MirroredRepeat => Wrap::MirroredRepeat,
            gltf::texture::WrappingMode::Repeat => Wrap::Repeat,
        };
        let filter = match sampler.mag_filter() {
            Some(gltf::texture::MagFilter::Nearest) => Filter::Nearest,
            _ => Filter::Bilinear,
        };
        let (texcoord, transform) = match transform {
            Some(t) => (
                t.tex_coord.unwrap_or(tex_coord),
                texture_transform(t.offset, t.rotation, t.scale),
            ),
            None => (tex_coord, glam::Affine2::IDENTITY),
        };
        if !transform.is_finite() {
            return Err(fail("KHR_texture_transform is not finite".into()));
        }
        Ok(TextureRef {
            image,
            sampler: Sampler {
                wrap: [wrap(sampler.wrap_s()), wrap(sampler.wrap_t())],
                filter,
            },
            encoding,
            texcoord: texcoord as usize,
            transform,
        })
    }
}

/// KHR_texture_transform's fields.
pub struct Transform {
    pub offset: Vec2,
    pub rotation: f32,
    pub scale: Vec2,
    /// The texCoord set that replaces the textureInfo's.
    pub tex_coord: Option<u32>,
}

impl Transform {
    /// From a textureInfo's KHR_texture_transform object, with glTF's
    /// defaults. Read as JSON for every kind of textureInfo (the core ones,
    /// the normal texture's, an extension's), so one parser serves all.
    pub fn from_json(t: &Value) -> Transform {
        let pair = |key: &str, default: f32| {
            t.get(key)
                .and_then(Value::as_array)
                .filter(|a| a.len() == 2)
                .map_or(Vec2::splat(default), |a| {
                    Vec2::new(
                        a[0].as_f64().unwrap_or(f64::NAN) as f32,
                        a[1].as_f64().unwrap_or(f64::NAN) as f32,
                    )
                })
        };
        Transform {
            offset: pair("offset", 0.0),
            rotation: t.get("rotation").and_then(Value::as_f64).unwrap_or(0.0) as f32,
            scale: pair("scale", 1.0),
            tex_coord: t.get("texCoord").and_then(Value::as_u64).map(|k| k as u32),
        }
    }
}

/// The image a texture shows: its core source, else EXT_texture_webp's.
fn image_source(texture: &gltf::Texture) -> std::result::Result<usize, String> {
    let extension = |name: &str| {
        texture
            .extension_value(name)
            .and_then(|e| e.get("source"))
            .and_then(Value::as_u64)
    };
    if let Some(image) = texture.source() {
        return Ok(image.index());
    }
    if let Some(image) = extension("EXT_texture_webp") {
        return Ok(image as usize);
    }
    if extension("KHR_texture_basisu").is_some() {
        return Err("a KTX2 image (KHR_texture_basisu), which this renderer cannot read; \
                    give the texture a PNG, JPEG or WebP source"
            .into());
    }
    Err("no image source".into())
}

/// The image's encoded bytes, decoded to RGBA8.
fn decode(
    path: &Path,
    buffers: &[gltf::buffer::Data],
    image: &gltf::image::Image,
) -> std::result::Result<Image, String> {
    let (bytes, mime, label) = match image.source() {
        gltf::image::Source::View { view, mime_type } => {
            let buffer = &buffers[view.buffer().index()];
            let range = view.offset()..view.offset() + view.length();
            let bytes = buffer
                .get(range)
                .ok_or_else(|| format!("image {}: its buffer view lies outside its buffer", image.index()))?;
            (bytes.to_vec(), Some(mime_type), format!("image {}", image.index()))
        }
        gltf::image::Source::Uri { uri, mime_type } => {
            let label = if uri.starts_with("data:") {
                format!("image {} (data URI)", image.index())
            } else {
                format!("image '{uri}'")
            };
            // The gltf crate's buffer reader resolves files and data URIs alike.
            let base = path.parent().unwrap_or(Path::new("."));
            let data = gltf::buffer::Data::from_source(gltf::buffer::Source::Uri(uri), Some(base))
                .map_err(|e| format!("{label}: {e}"))?;
            (data.0, mime_type, label)
        }
    };
    if mime == Some("image/ktx2") || bytes.starts_with(b"\xABKTX 20\xBB") {
        return Err(format!(
            "{label} is KTX2, which this renderer cannot read; use PNG, JPEG or WebP"
        ));
    }
    let decoded = image::load_from_memory(&bytes).map_err(|e| format!("{label}: {e}"))?;
    let rgba = decoded.to_rgba8();
    let (width, height) = rgba.dimensions();
    if width == 0 || height == 0 {
        return Err(format!("{label} is empty"));
    }
    Ok(Image {
        name: label,
        width,
        height,
        texels: rgba.pixels().map(|p| p.0).collect(),
    })
}
