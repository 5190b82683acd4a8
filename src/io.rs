//! Files in and out: PNG/JPEG images in, KITTI 16-bit PNG, PFM and colour
//! visualisations out.

use crate::error::{Error, Result};
use std::path::Path;

/// An owned 8-bit RGB image as decoded from a file, with what was converted.
#[derive(Clone, Debug)]
pub struct RgbImage {
    pub width: usize,
    pub height: usize,
    pub rgb: Vec<u8>,
    /// Conversions applied (grayscale → RGB, alpha dropped, 16 → 8 bit), one line each.
    pub notices: Vec<String>,
}

impl RgbImage {
    pub fn view(&self) -> crate::Image<'_> {
        crate::Image { width: self.width, height: self.height, rgb: &self.rgb }
    }
}

/// Largest side decoded; bigger files are refused before their pixels are allocated.
pub const MAX_DECODE_SIDE: u32 = 1 << 15;

/// Decodes an image file (format from its content, not its name) into 8-bit RGB.
///
/// Conversions, each reported in `notices`: grayscale → R = G = B; alpha dropped;
/// palette expanded; 16-bit channels scaled to 8 bits as `round(v / 257)`, i.e.
/// `v / 65535` of full range; float images clamped to [0, 1] then scaled.
pub fn load_rgb(path: &Path) -> Result<RgbImage> {
    load_rgb_limited(path, crate::frame::DEFAULT_MAX_PIXELS)
}

/// As [`load_rgb`], refusing images of more than `max_pixels` pixels from their
/// header, before any pixel memory is allocated.
pub fn load_rgb_limited(path: &Path, max_pixels: usize) -> Result<RgbImage> {
    if path.is_dir() {
        return Err(Error::ImageDecode {
            path: path.to_path_buf(),
            reason: "is a directory, not an image file".into(),
        });
    }
    // The whole file, read through a bound (a device or FIFO has no size to trust).
    let bytes = crate::files::read_bounded(path, crate::files::max_image_file_bytes(max_pixels))?;
    rgb_from_bytes(&bytes, max_pixels, path)
}

/// [`load_rgb_limited`] on a file's bytes (the fuzzed entry point); `path`
/// names the image in errors and notices.
pub fn rgb_from_bytes(bytes: &[u8], max_pixels: usize, path: &Path) -> Result<RgbImage> {
    let decode_err = |reason: String| Error::ImageDecode { path: path.to_path_buf(), reason };
    let header = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| Error::Io { path: path.to_path_buf(), source: e })?;
    if header.format().is_none() {
        return Err(decode_err("not a PNG or JPEG file".into()));
    }
    let (width, height) = header.into_dimensions().map_err(|e| decode_err(e.to_string()))?;
    let (width, height) = (width as usize, height as usize);
    if width.saturating_mul(height) > max_pixels {
        return Err(Error::ImageTooLarge { width, height, limit: max_pixels }.in_file(path));
    }
    let img = decode_bytes(bytes, max_pixels).map_err(decode_err)?;
    let name = path.display();
    let mut notices = Vec::new();
    if is_palette_png(bytes) {
        notices.push(format!("{name}: palette image expanded to RGB"));
    }
    use image::DynamicImage as D;
    match &img {
        D::ImageRgb8(_) => {}
        D::ImageLuma8(_) => notices.push(format!("{name}: grayscale image converted to RGB (R = G = B)")),
        D::ImageLumaA8(_) => notices.push(format!("{name}: grayscale+alpha image converted to RGB, alpha dropped")),
        D::ImageRgba8(_) => notices.push(format!("{name}: alpha channel dropped")),
        D::ImageLuma16(_) | D::ImageLumaA16(_) | D::ImageRgb16(_) | D::ImageRgba16(_) => {
            notices.push(format!("{name}: 16-bit image scaled to 8 bits (v/65535 of full range, rounded)"))
        }
        _ => notices.push(format!("{name}: {:?} image converted to 8-bit RGB", img.color())),
    }
    let rgb = img.into_rgb8(); // no copy when already RGB8
    Ok(RgbImage { width: rgb.width() as usize, height: rgb.height() as usize, rgb: rgb.into_raw(), notices })
}

/// True for a PNG whose IHDR colour type is 3 (indexed); the decoder expands those silently.
fn is_palette_png(bytes: &[u8]) -> bool {
    bytes.len() >= 26 && bytes[..8] == *b"\x89PNG\r\n\x1a\n" && bytes[25] == 3
}

fn encode_err(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::ImageEncode { path: path.to_path_buf(), reason: e.to_string() }
}

/// KITTI's 16-bit disparity value: `u16(max(1, min(255, d) · 256))`, and 0 ("invalid") for a non-finite `d`.
pub fn kitti_value(d: f32) -> u16 {
    // KITTI's 0 is "no estimate": an invalid (non-finite) pixel, e.g. one the left–right check rejected.
    if d.is_finite() { (d.min(255.0) * 256.0).max(1.0) as u16 } else { 0 }
}

/// Writes a disparity map as a KITTI 16-bit grayscale PNG (model.md §9).
pub fn write_kitti_png(path: &Path, disp: &[f32], width: usize, height: usize) -> Result<()> {
    let data: Vec<u16> = disp.iter().map(|&d| kitti_value(d)).collect();
    let img = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(width as u32, height as u32, data)
        .ok_or_else(|| encode_err(path, "size mismatch"))?;
    write_png(path, &img)
}

/// A confidence in (0, 1] as its 16-bit PNG stores it: `round(65535 · c)`
/// (so 65535 is full confidence; a NaN is 0).
pub fn confidence_value(c: f32) -> u16 {
    if c.is_nan() { 0 } else { (c.clamp(0.0, 1.0) * 65535.0).round() as u16 }
}

/// Writes a confidence map ([`crate::Outputs::confidence`]) as a 16-bit grayscale PNG ([`confidence_value`]).
pub fn write_confidence_png(path: &Path, confidence: &[f32], width: usize, height: usize) -> Result<()> {
    let data: Vec<u16> = confidence.iter().map(|&c| confidence_value(c)).collect();
    let img = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(width as u32, height as u32, data)
        .ok_or_else(|| encode_err(path, "size mismatch"))?;
    write_png(path, &img)
}

/// Encodes a PNG in memory and writes it atomically ([`crate::files::write_atomic`]).
pub(crate) fn write_png<P: image::PixelWithColorType, C: std::ops::Deref<Target = [P::Subpixel]>>(
    path: &Path,
    img: &image::ImageBuffer<P, C>,
) -> Result<()>
where
    [P::Subpixel]: image::EncodableLayout,
{
    let mut bytes = std::io::Cursor::new(Vec::new());
    img.write_to(&mut bytes, image::ImageFormat::Png).map_err(|e| encode_err(path, e))?;
    crate::files::write_atomic(path, bytes.get_ref())
}

/// Largest ground-truth or mask image `eval` decodes, pixels (a full-size
/// Middlebury 2014 map is 6 MP).
pub const MAX_TRUTH_PIXELS: usize = 64 << 20;

/// Decodes any image file read through a byte bound, with the decoder's
/// allocation limited to `max_pixels` 16-bit RGBA pixels.
pub(crate) fn decode_image(path: &Path, max_pixels: usize) -> Result<image::DynamicImage> {
    let bytes = crate::files::read_bounded(path, crate::files::max_image_file_bytes(max_pixels))?;
    decode_bytes(&bytes, max_pixels).map_err(|reason| Error::ImageDecode { path: path.to_path_buf(), reason })
}

/// Decodes an image in memory, the decoder's allocation limited to
/// `max_pixels` 16-bit RGBA pixels and each side to [`MAX_DECODE_SIDE`].
fn decode_bytes(bytes: &[u8], max_pixels: usize) -> std::result::Result<image::DynamicImage, String> {
    let mut reader =
        image::ImageReader::new(std::io::Cursor::new(bytes)).with_guessed_format().map_err(|e| e.to_string())?;
    if reader.format().is_none() {
        return Err("not an image file".into());
    }
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_DECODE_SIDE);
    limits.max_image_height = Some(MAX_DECODE_SIDE);
    limits.max_alloc = Some((max_pixels as u64).saturating_mul(8).saturating_add(1 << 20));
    reader.limits(limits);
    reader.decode().map_err(|e| e.to_string())
}

/// Reads a KITTI 16-bit disparity PNG: `v / 256`, 0 → NaN (no ground truth).
pub fn read_kitti_png(path: &Path) -> Result<(Vec<f32>, usize, usize)> {
    Ok(kitti_values(decode_image(path, MAX_TRUTH_PIXELS)?))
}

/// Writes a Middlebury PFM: `Pf`, size, scale −1 (little endian), rows bottom to top.
pub fn write_pfm(path: &Path, disp: &[f32], width: usize, height: usize) -> Result<()> {
    let mut bytes = format!("Pf\n{width} {height}\n-1\n").into_bytes();
    bytes.reserve(disp.len() * 4);
    for row in disp.chunks_exact(width).rev() {
        for v in row {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
    }
    crate::files::write_atomic(path, &bytes)
}

/// Reads a single-channel PFM (either endianness) into top-to-bottom rows.
pub fn read_pfm(path: &Path) -> Result<(Vec<f32>, usize, usize)> {
    let limit = (MAX_TRUTH_PIXELS as u64) * 4 + 4096;
    let bytes = crate::files::read_bounded(path, limit)?;
    parse_pfm(&bytes).map_err(|reason| Error::ImageDecode { path: path.to_path_buf(), reason })
}

/// [`read_pfm`] on the file's bytes (the fuzzed entry point).
pub fn parse_pfm(bytes: &[u8]) -> std::result::Result<(Vec<f32>, usize, usize), String> {
    let bad = |reason: &str| reason.to_string();
    let mut fields = Vec::new();
    let mut at = 0;
    while fields.len() < 4 {
        while at < bytes.len() && bytes[at].is_ascii_whitespace() {
            at += 1;
        }
        let start = at;
        while at < bytes.len() && !bytes[at].is_ascii_whitespace() {
            at += 1;
        }
        if start == at {
            return Err(bad("truncated PFM header"));
        }
        fields.push(String::from_utf8_lossy(&bytes[start..at]).into_owned());
    }
    at += 1;
    if fields[0] != "Pf" {
        return Err(bad("not a single-channel PFM"));
    }
    let (w, h): (usize, usize) =
        (fields[1].parse().map_err(|_| bad("bad width"))?, fields[2].parse().map_err(|_| bad("bad height"))?);
    let scale: f32 = fields[3].parse().map_err(|_| bad("bad scale"))?;
    if !(scale.is_finite() && scale != 0.0) {
        return Err(bad("bad scale"));
    }
    let data = bytes.get(at..).ok_or_else(|| bad("no data"))?;
    if w.checked_mul(h).and_then(|n| n.checked_mul(4)) != Some(data.len()) {
        return Err(bad("data size does not match the header"));
    }
    let mut rows = Vec::with_capacity(w * h);
    // Bottom-to-top on disk.
    for row in data.chunks_exact(4 * w.max(1)).rev() {
        rows.extend(row.chunks_exact(4).map(|c| {
            let b: [u8; 4] = c.try_into().expect("4 bytes");
            if scale < 0.0 { f32::from_le_bytes(b) } else { f32::from_be_bytes(b) }
        }));
    }
    Ok((rows, w, h))
}

/// Decodes a KITTI 16-bit disparity PNG from memory (the fuzzed entry point of
/// [`read_kitti_png`]).
pub fn parse_kitti_png(bytes: &[u8]) -> std::result::Result<(Vec<f32>, usize, usize), String> {
    let img = decode_bytes(bytes, MAX_TRUTH_PIXELS)?;
    Ok(kitti_values(img))
}

fn kitti_values(img: image::DynamicImage) -> (Vec<f32>, usize, usize) {
    let gray = img.to_luma16();
    let (w, h) = (gray.width() as usize, gray.height() as usize);
    (gray.into_raw().into_iter().map(|v| if v == 0 { f32::NAN } else { v as f32 / 256.0 }).collect(), w, h)
}

/// The KITTI devkit's disparity colour map (`disp_to_color`): eight control colours
/// with relative bin widths, dark blue (near 0) through red to white (at `max`).
pub fn kitti_color(value: f32, max: f32) -> [u8; 3] {
    const MAP: [[f32; 4]; 8] = [
        [0.0, 0.0, 0.0, 114.0],
        [0.0, 0.0, 1.0, 185.0],
        [1.0, 0.0, 0.0, 114.0],
        [1.0, 0.0, 1.0, 174.0],
        [0.0, 1.0, 0.0, 114.0],
        [0.0, 1.0, 1.0, 185.0],
        [1.0, 1.0, 0.0, 114.0],
        [1.0, 1.0, 1.0, 0.0],
    ];
    let sum: f32 = MAP.iter().map(|m| m[3]).sum();
    let v = if max > 0.0 && value.is_finite() { (value / max).clamp(0.0, 1.0) } else { 0.0 };
    let mut cumulative = 0.0;
    let mut bin = 6;
    for (i, m) in MAP.iter().enumerate().take(7) {
        let next = cumulative + m[3] / sum;
        if v < next {
            bin = i;
            break;
        }
        cumulative = next;
    }
    if bin == 6 {
        cumulative = MAP[..6].iter().map(|m| m[3] / sum).sum();
    }
    let t = 1.0 - (v - cumulative) * (sum / MAP[bin][3]);
    std::array::from_fn(|c| ((t * MAP[bin][c] + (1.0 - t) * MAP[bin + 1][c]) * 255.0).clamp(0.0, 255.0) as u8)
}

/// Colour image of a disparity map with the KITTI map, scaled to `max` (the map's
/// own maximum when `None`, as the devkit does). Invalid (NaN) pixels are black.
pub fn color_image(disp: &[f32], max: Option<f32>) -> Vec<u8> {
    let max = max.unwrap_or_else(|| disp.iter().copied().filter(|v| v.is_finite()).fold(0.0, f32::max));
    disp.iter().flat_map(|&d| if d.is_finite() { kitti_color(d, max) } else { [0, 0, 0] }).collect()
}

/// Writes an 8-bit RGB PNG.
pub fn write_rgb_png(path: &Path, rgb: &[u8], width: usize, height: usize) -> Result<()> {
    let img = image::ImageBuffer::<image::Rgb<u8>, &[u8]>::from_raw(width as u32, height as u32, rgb)
        .ok_or_else(|| encode_err(path, "size mismatch"))?;
    write_png(path, &img)
}
