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
