//! Compact in-memory images and cues, and their decoding from disk.
//!
//! Colour is 8-bit RGB, depth 16-bit with a per-map scale, normals 8-bit per component,
//! masks one byte per pixel: an 80-view 320×240 scene with every cue fits in ~40 MB.

use crate::error::{DataError, Result};
use crate::npy;
use crate::scene::{Background, DepthEncoding, DepthKind, DepthSource};
use std::path::Path;

/// An 8-bit RGB image, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Image8 {
    pub width: u32,
    pub height: u32,
    pub data: Vec<u8>,
}

impl Image8 {
    pub fn new(width: u32, height: u32) -> Self {
        Image8 { width, height, data: vec![0; width as usize * height as usize * 3] }
    }

    /// An image of RGB values in [0, 1] (row-major, `width·height·3`; clamped, rounded).
    pub fn from_unit(width: u32, height: u32, rgb: &[f32]) -> Self {
        Image8 { width, height, data: rgb.iter().map(|x| (x.clamp(0.0, 1.0) * 255.0).round() as u8).collect() }
    }

    /// A grey image of `values / scale` (one value a pixel, row-major).
    pub fn grey(width: u32, height: u32, values: &[f32], scale: f32) -> Self {
        let rgb: Vec<f32> = values.iter().flat_map(|v| [v / scale; 3]).collect();
        Self::from_unit(width, height, &rgb)
    }

    /// A grey image of a depth map scaled by its largest value (near dark, far light).
    pub fn depth(width: u32, height: u32, depth: &[f32]) -> Self {
        Self::grey(width, height, depth, depth.iter().cloned().fold(0.0f32, f32::max).max(1e-6))
    }

    /// RGB of pixel (col, row) in [0, 1].
    pub fn get(&self, col: u32, row: u32) -> [f32; 3] {
        let i = (row as usize * self.width as usize + col as usize) * 3;
        [self.data[i] as f32 / 255.0, self.data[i + 1] as f32 / 255.0, self.data[i + 2] as f32 / 255.0]
    }

    /// Grey level of every pixel (mean of R, G, B, in [0, 1]), row-major.
    pub fn grey_levels(&self) -> Vec<f32> {
        self.data.chunks_exact(3).map(|p| (p[0] as f32 + p[1] as f32 + p[2] as f32) / 765.0).collect()
    }

    /// Standard deviation of the grey level (mean of R, G, B, in [0, 1]) over the 5 × 5
    /// pixels around (col, row), clamped at the borders: how textured the neighbourhood is.
    pub fn texture_std(&self, col: u32, row: u32) -> f32 {
        let (w, h) = (self.width as i64, self.height as i64);
        let mut v = [0.0f32; 25];
        for (k, (dy, dx)) in (-2i64..=2).flat_map(|dy| (-2i64..=2).map(move |dx| (dy, dx))).enumerate() {
            let c = (col as i64 + dx).clamp(0, w - 1) as u32;
            let r = (row as i64 + dy).clamp(0, h - 1) as u32;
            let [a, b, cc] = self.get(c, r);
            v[k] = (a + b + cc) / 3.0;
        }
        let mean = v.iter().sum::<f32>() / 25.0;
        (v.iter().map(|x| (x - mean) * (x - mean)).sum::<f32>() / 25.0).sqrt()
    }

    pub fn set(&mut self, col: u32, row: u32, rgb: [u8; 3]) {
        let i = (row as usize * self.width as usize + col as usize) * 3;
        self.data[i..i + 3].copy_from_slice(&rgb);
    }

    /// Encodes the image as PNG.
    pub fn to_png(&self) -> Vec<u8> {
        encode_png(&self.data, self.width, self.height, image::ExtendedColorType::Rgb8)
    }
}

/// A depth map: `data[i] · world_per_unit` is the z-depth in world units; 0 is invalid.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthMap {
    pub width: u32,
    pub height: u32,
    pub data: Vec<u16>,
    pub world_per_unit: f64,
    pub kind: DepthKind,
}

impl DepthMap {
    /// Depth of pixel (col, row) in world units, `None` where invalid.
    pub fn get(&self, col: u32, row: u32) -> Option<f64> {
        let v = self.data[row as usize * self.width as usize + col as usize];
        (v != 0).then_some(v as f64 * self.world_per_unit)
    }

    /// Quantises float depths (world units; non-positive or non-finite = invalid) to 16 bits
    /// with a scale chosen so the largest value maps to 65535.
    pub fn from_f32(width: u32, height: u32, depth: &[f32], kind: DepthKind) -> Self {
        let max = depth.iter().filter(|d| d.is_finite() && **d > 0.0).fold(0.0f32, |m, &d| m.max(d));
        let world_per_unit = if max > 0.0 { max as f64 / 65535.0 } else { 1.0 };
        let data = depth
            .iter()
            .map(|&d| {
                if d.is_finite() && d > 0.0 {
                    ((d as f64 / world_per_unit).round() as u32).clamp(1, 65535) as u16
                } else {
                    0
                }
            })
            .collect();
        DepthMap { width, height, data, world_per_unit, kind }
    }
}

/// Camera-space unit normals (OpenCV axes), 8 bits per component: n = v / 127.5 − 1.
#[derive(Debug, Clone, PartialEq)]
pub struct NormalMap {
    pub width: u32,
    pub height: u32,
    pub data: Vec<[u8; 3]>,
}

impl NormalMap {
    pub fn get(&self, col: u32, row: u32) -> [f32; 3] {
        let v = self.data[row as usize * self.width as usize + col as usize];
        [v[0] as f32 / 127.5 - 1.0, v[1] as f32 / 127.5 - 1.0, v[2] as f32 / 127.5 - 1.0]
    }

    pub fn encode(n: [f32; 3]) -> [u8; 3] {
        n.map(|c| ((c.clamp(-1.0, 1.0) + 1.0) * 127.5).round() as u8)
    }
}

/// A normal map as MonoSDF stores it: float32 (3, H, W) with components mapped to [0, 1].
pub fn normals_to_npy(nm: &NormalMap) -> crate::npy::NpyArray {
    let n = nm.width as usize * nm.height as usize;
    let mut v = vec![0f32; 3 * n];
    for (j, px) in nm.data.iter().enumerate() {
        for c in 0..3 {
            v[c * n + j] = px[c] as f32 / 255.0;
        }
    }
    crate::npy::NpyArray::f32(vec![3, nm.height as usize, nm.width as usize], v)
}

/// A foreground mask, one byte per pixel (0 = background, 1 = foreground).
#[derive(Debug, Clone, PartialEq)]
pub struct Mask {
    pub width: u32,
    pub height: u32,
    pub data: Vec<u8>,
}

impl Mask {
    pub fn get(&self, col: u32, row: u32) -> bool {
        self.data[row as usize * self.width as usize + col as usize] != 0
    }
}

pub(crate) fn encode_png(data: &[u8], width: u32, height: u32, color: image::ExtendedColorType) -> Vec<u8> {
    use image::ImageEncoder;
    let mut out = Vec::new();
    image::codecs::png::PngEncoder::new(&mut out)
        .write_image(data, width, height, color)
        .expect("encoding a PNG into memory cannot fail for a buffer of the right size");
    out
}

/// Encodes 16-bit depth as a grayscale PNG.
pub fn depth_to_png(width: u32, height: u32, data: &[u16]) -> Vec<u8> {
    // The encoder takes 16-bit samples in native byte order and writes them big-endian.
    let bytes: Vec<u8> = data.iter().flat_map(|v| v.to_ne_bytes()).collect();
    encode_png(&bytes, width, height, image::ExtendedColorType::L16)
}

fn open_image(path: &Path) -> Result<image::DynamicImage> {
    let bytes = crate::error::read_file(path)?;
    if bytes.is_empty() {
        return Err(DataError::invalid(path, "image file is empty"));
    }
    let img =
        image::load_from_memory(&bytes).map_err(|e| DataError::invalid(path, format!("cannot decode image: {e}")))?;
    if img.width() == 0 || img.height() == 0 {
        return Err(DataError::invalid(path, "image has zero size"));
    }
    Ok(img)
}

/// Size of an image from its header, without decoding the pixels.
pub fn image_size(path: &Path) -> Result<(u32, u32)> {
    let (w, h) = image::image_dimensions(path).map_err(|e| match e {
        image::ImageError::IoError(io) if io.kind() == std::io::ErrorKind::UnexpectedEof => {
            DataError::invalid(path, "cannot read image header: the file is empty or truncated")
        }
        image::ImageError::IoError(io) => DataError::io(path, io),
        e => DataError::invalid(path, format!("cannot read image header: {e}")),
    })?;
    if w == 0 || h == 0 {
        return Err(DataError::invalid(path, "image has zero size"));
    }
    Ok((w, h))
}

/// Target size for an integer downscale (rounded down, at least 1 pixel).
pub fn downscaled_size(width: u32, height: u32, factor: u32) -> (u32, u32) {
    let f = factor.max(1);
    ((width / f).max(1), (height / f).max(1))
}

/// Box-filter downscale of an interleaved 8-bit image with `c` channels; the output is the
/// mean of each `f×f` block (edge pixels beyond a whole block are dropped).
fn box_downscale_u8(src: &[u8], w: u32, h: u32, c: usize, f: u32) -> (Vec<u8>, u32, u32) {
    let (nw, nh) = downscaled_size(w, h, f);
    let f = f.max(1) as usize;
    let mut out = vec![0u8; nw as usize * nh as usize * c];
    for y in 0..nh as usize {
        for x in 0..nw as usize {
            for ch in 0..c {
                let mut s = 0u32;
                for dy in 0..f {
                    for dx in 0..f {
                        s += src[((y * f + dy) * w as usize + (x * f + dx)) * c + ch] as u32;
                    }
                }
                out[(y * nw as usize + x) * c + ch] = ((s as f32 / (f * f) as f32).round()) as u8;
            }
        }
    }
    (out, nw, nh)
}

/// Reads a colour image as 8-bit RGB, compositing any alpha channel over `background`,
/// downscaled by `factor`. Returns the image and, for RGBA input, the alpha mask
/// (alpha ≥ 0.5 is foreground).
pub fn load_rgb(path: &Path, factor: u32, background: Background) -> Result<(Image8, Option<Mask>)> {
    let img = open_image(path)?;
    let (w, h) = (img.width(), img.height());
    let has_alpha = img.color().has_alpha();
    let rgba = img.into_rgba8();
    let bg = match background {
        Background::White => 255.0,
        Background::Black => 0.0,
    };
    let mut rgb = Vec::with_capacity(w as usize * h as usize * 3);
    let mut alpha = Vec::with_capacity(if has_alpha { w as usize * h as usize } else { 0 });
    for p in rgba.pixels() {
        let a = p[3] as f32 / 255.0;
        for ch in 0..3 {
            rgb.push((p[ch] as f32 * a + bg * (1.0 - a)).round() as u8);
        }
        if has_alpha {
            alpha.push(p[3]);
        }
    }
    let (rgb, nw, nh) = box_downscale_u8(&rgb, w, h, 3, factor);
    let mask = has_alpha.then(|| {
        let (a, _, _) = box_downscale_u8(&alpha, w, h, 1, factor);
        Mask { width: nw, height: nh, data: a.into_iter().map(|v| (v >= 128) as u8).collect() }
    });
    Ok((Image8 { width: nw, height: nh, data: rgb }, mask))
}

/// Nearest-neighbour subsampling for cues (depth, normals, masks), which must not be
/// blended across edges: each block keeps the pixel at offset `f/2` in both directions,
/// the one whose centre is nearest the block's centre.
fn subsample<T: Copy>(src: &[T], w: u32, h: u32, f: u32) -> (Vec<T>, u32, u32) {
    let (nw, nh) = downscaled_size(w, h, f);
    if f <= 1 {
        return (src.to_vec(), w, h);
    }
    let o = (f / 2) as usize;
    let mut out = Vec::with_capacity(nw as usize * nh as usize);
    for y in 0..nh as usize {
        for x in 0..nw as usize {
            out.push(src[(y * f as usize + o) * w as usize + x * f as usize + o]);
        }
    }
    (out, nw, nh)
}

/// Why an 8-bit depth PNG is refused.
const EIGHT_BIT_DEPTH: &str = "depth image is 8-bit, but depth PNGs hold 16-bit integers (millimetres in 7-Scenes and \
     Neural RGB-D, 0 = missing): 8 bits hold at most 255 of them, so this is a preview or a converted copy, not the \
     depth; use the sensor's 16-bit files";

/// The refusal of a depth PNG that is not single-channel 16-bit.
fn depth_color_error(path: &Path, color: image::ColorType) -> DataError {
    match color {
        image::ColorType::L8 => DataError::invalid(path, EIGHT_BIT_DEPTH),
        other => DataError::invalid(path, format!("depth image must be single-channel 16-bit, found {other:?}")),
    }
}

/// Size of a depth file from its header alone (a PNG's size, an `.npy`'s (H, W) shape),
/// refusing a PNG that is not single-channel 16-bit.
pub fn depth_size(src: &DepthSource) -> Result<(u32, u32)> {
    use image::ImageDecoder;
    let path = &src.path;
    match src.encoding {
        DepthEncoding::Png16 { .. } => {
            let header_err = |e: image::ImageError| DataError::invalid(path, format!("cannot read image header: {e}"));
            let reader = image::ImageReader::open(path)
                .map_err(|e| DataError::io(path, e))?
                .with_guessed_format()
                .map_err(|e| DataError::io(path, e))?;
            let decoder = reader.into_decoder().map_err(header_err)?;
            match decoder.color_type() {
                image::ColorType::L16 => Ok(decoder.dimensions()),
                other => Err(depth_color_error(path, other)),
            }
        }
        DepthEncoding::Npy { .. } => {
            let (h, w) = npy::image_shape(&npy::read_npy_shape(path)?, path, 1)?;
            Ok((w, h))
        }
    }
}

/// Reads a depth file and converts it to a [`DepthMap`], downscaled by `factor`.
pub fn load_depth(src: &DepthSource, factor: u32) -> Result<DepthMap> {
    let path = &src.path;
    match src.encoding {
        DepthEncoding::Png16 { world_per_unit } => {
            let img = open_image(path)?;
            let (w, h) = (img.width(), img.height());
            let luma = match img {
                image::DynamicImage::ImageLuma16(b) => b.into_raw(),
                other => return Err(depth_color_error(path, other.color())),
            };
            let (mut data, nw, nh) = subsample(&luma, w, h, factor);
            // 65535 is the "no reading" value of Kinect-style sensors (7-Scenes), not a depth.
            data.iter_mut().filter(|v| **v == u16::MAX).for_each(|v| *v = 0);
            Ok(DepthMap { width: nw, height: nh, data, world_per_unit, kind: src.kind })
        }
        DepthEncoding::Npy { world_per_unit } => {
            let arr = npy::read_npy_file(path)?;
            let (h, w) = arr.image_shape(path, 1)?;
            let vals: Vec<f32> = arr.to_f32().into_iter().map(|v| v * world_per_unit as f32).collect();
            let (vals, nw, nh) = subsample(&vals, w, h, factor);
            Ok(DepthMap::from_f32(nw, nh, &vals, src.kind))
        }
    }
}

/// Reads a MonoSDF normal file: `.npy` (3, H, W) or (H, W, 3) with components in [0, 1].
pub fn load_normals(path: &Path, factor: u32) -> Result<NormalMap> {
    let arr = npy::read_npy_file(path)?;
    let v = arr.to_f32();
    let (h, w, planar) = match arr.shape.as_slice() {
        [3, h, w] => (*h as u32, *w as u32, true),
        [h, w, 3] => (*h as u32, *w as u32, false),
        s => {
            return Err(DataError::invalid(
                path,
                format!("normal map must have shape (3, H, W) or (H, W, 3), found {s:?}"),
            ))
        }
    };
    let n = w as usize * h as usize;
    if n == 0 {
        return Err(DataError::invalid(path, "normal map has zero size"));
    }
    let px: Vec<[u8; 3]> = (0..n)
        .map(|i| {
            let c = |k: usize| if planar { v[k * n + i] } else { v[i * 3 + k] };
            NormalMap::encode([c(0) * 2.0 - 1.0, c(1) * 2.0 - 1.0, c(2) * 2.0 - 1.0])
        })
        .collect();
    let (data, nw, nh) = subsample(&px, w, h, factor);
    Ok(NormalMap { width: nw, height: nh, data })
}

/// Reads a mask: `.npy` (H, W) (non-zero = foreground) or an image (non-zero = foreground).
pub fn load_mask(path: &Path, factor: u32) -> Result<Mask> {
    let is_npy = path.extension().map(|e| e.eq_ignore_ascii_case("npy")).unwrap_or(false);
    let (vals, w, h) = if is_npy {
        let arr = npy::read_npy_file(path)?;
        let (h, w) = arr.image_shape(path, 1)?;
        (arr.to_f32().into_iter().map(|v| (v > 0.5) as u8).collect::<Vec<u8>>(), w, h)
    } else {
        let img = open_image(path)?.into_luma8();
        let (w, h) = (img.width(), img.height());
        (img.into_raw().into_iter().map(|v| (v > 127) as u8).collect(), w, h)
    };
    let (data, nw, nh) = subsample(&vals, w, h, factor);
    Ok(Mask { width: nw, height: nh, data })
}
