//! What one frame takes and gives: the input pair, its checks, the probes of
//! intermediate tensors, and the per-stage profile.

use crate::error::{Error, Result};
use std::time::Duration;

/// Smallest side the network accepts (model.md §0).
pub const MIN_SIDE: usize = 32;
/// Default pixel limit: a 4-megapixel frame keeps the workspace under about 1 GB.
pub const DEFAULT_MAX_PIXELS: usize = 4_000_000;
/// A borrowed 8-bit RGB image, rows top to bottom, `rgb.len() == width * height * 3`.
#[derive(Clone, Copy, Debug)]
pub struct Image<'a> {
    pub width: usize,
    pub height: usize,
    pub rgb: &'a [u8],
}

/// An intermediate tensor handed to a probe (for tests and debugging).
#[derive(Clone, Copy, Debug)]
pub enum Probe<'a> {
    F32(&'a [f32]),
    U32(&'a [u32]),
}

/// A probe: called with each intermediate tensor's golden-file name.
pub type ProbeFn<'a> = dyn FnMut(&str, Probe) + Send + 'a;

/// What a caller asks one frame to fill. The pipeline fills each output
/// asked for; a new output is one more field and one more stage.
pub struct Outputs<'o, 'p> {
    /// Disparity at full resolution, `width × height`, in left-image pixels.
    pub disparity: &'o mut [f32],
    /// Intermediate tensors for a probe (tests and debugging).
    pub probe: Probing<'o, 'p>,
    /// The left–right check: pixels whose left and right views disagree are
    /// set to `+inf` in `disparity` (invalid). `None`: the plain map.
    pub lr_check: Option<LrCheck>,
    /// The largest disparity the scene can have, pixels. Beyond the network's
    /// 256 the pair is downscaled by the smallest integer factor that fits it,
    /// and the map upscaled and scaled back (`scale.rs`). `None`: as is.
    pub max_disparity: Option<f32>,
    /// The one-pass confidence map, `width × height`, in (0, 1], higher =
    /// surer (docs/model.md §11). It rates the first pass's map: the
    /// left–right check's invalid pixels keep their rating. `None`: not computed.
    pub confidence: Option<&'o mut [f32]>,
}

impl<'o> Outputs<'o, '_> {
    /// The disparity alone.
    pub fn disparity(disparity: &'o mut [f32]) -> Self {
        Outputs { disparity, probe: Probing::Off, lr_check: None, max_disparity: None, confidence: None }
    }
}

/// The left–right consistency check. A second pass runs the network on the
/// mirrored, swapped pair, which gives the right view's disparity `dR`; a
/// left pixel `x` with disparity `dL` stays valid when its match
/// `xr = round(x − dL)` lies in the image and `|dL − dR(xr)| ≤ threshold`.
/// The others (occlusions, mismatches) become `+inf`: 0 in a KITTI PNG, +inf
/// in a PFM, absent from depth maps and point clouds. A valid pixel keeps the
/// plain map's value bit for bit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LrCheck {
    /// Largest disagreement kept, pixels (the CLI's default: 1).
    pub threshold: f32,
}

impl LrCheck {
    pub(crate) fn validate(&self) -> Result<()> {
        if self.threshold.is_finite() && self.threshold > 0.0 {
            Ok(())
        } else {
            Err(Error::InvalidArgument(format!(
                "the left-right check's threshold must be a positive number of pixels, not {}",
                self.threshold
            )))
        }
    }

    /// Marks the pixels of `left` (`width` wide) that `right_mirrored` — the
    /// disparity of the mirrored right view — does not confirm.
    pub(crate) fn apply(&self, left: &mut [f32], right_mirrored: &[f32], width: usize) {
        for (row, mirrored) in left.chunks_exact_mut(width).zip(right_mirrored.chunks_exact(width)) {
            for (x, d) in row.iter_mut().enumerate() {
                // The right view's disparity at the match, linear between its two nearest columns.
                let xr = x as f32 - *d;
                let confirmed = xr >= 0.0 && {
                    let (x0, t) = (xr.floor() as usize, xr - xr.floor());
                    let x1 = (x0 + 1).min(width - 1);
                    let at = |c: usize| mirrored[width - 1 - c];
                    let right = at(x0) + t * (at(x1) - at(x0));
                    (*d - right).abs() <= self.threshold
                };
                if !confirmed {
                    *d = f32::INFINITY;
                }
            }
        }
    }
}

/// `image` mirrored left to right into `out` (resized to fit, so a buffer
/// kept for one size never reallocates).
pub(crate) fn mirror_into(image: &Image, out: &mut Vec<u8>) {
    out.resize(image.rgb.len(), 0);
    let row = image.width * 3;
    for (src, dst) in image.rgb.chunks_exact(row).zip(out.chunks_exact_mut(row)) {
        for (s, d) in src.chunks_exact(3).zip(dst.chunks_exact_mut(3).rev()) {
            d.copy_from_slice(s);
        }
    }
}

/// Whether and how a frame hands its intermediate tensors to a probe.
pub enum Probing<'o, 'p> {
    Off,
    /// Every tensor, whole: the streamed chains run as one band with whole-map
    /// windows (the same arithmetic; see `Engine::infer_probed`).
    WholeMaps(&'o mut ProbeFn<'p>),
    /// The production path itself, and the tensors it holds whole (see
    /// `Engine::infer_probed_streamed`). Exact precision, CPU backend only.
    Streamed(&'o mut ProbeFn<'p>),
}

/// Time spent in one stage of the last frame, with its multiply-accumulates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StageTime {
    pub name: &'static str,
    pub time: Duration,
    pub macs: u64,
}

/// Checks a pair against model.md §0 and the engine's limits.
pub fn validate_pair(left: &Image, right: &Image, max_pixels: usize) -> Result<()> {
    for img in [left, right] {
        let expected = img.width.checked_mul(img.height).and_then(|p| p.checked_mul(3)).unwrap_or(usize::MAX);
        if img.rgb.len() != expected {
            return Err(Error::BadPixelBuffer { expected, found: img.rgb.len() });
        }
    }
    if (left.width, left.height) != (right.width, right.height) {
        return Err(Error::SizeMismatch { left: (left.width, left.height), right: (right.width, right.height) });
    }
    if left.width < MIN_SIDE || left.height < MIN_SIDE {
        return Err(Error::ImageTooSmall { width: left.width, height: left.height, min: MIN_SIDE });
    }
    if left.width.saturating_mul(left.height) > max_pixels {
        return Err(Error::ImageTooLarge { width: left.width, height: left.height, limit: max_pixels });
    }
    Ok(())
}
