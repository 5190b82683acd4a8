//! bf16 values and the staged layout the tile kernels read and write: the
//! geometry of staged rows and pixels, where a layer of a chain writes
//! ([`LayerOut`]), and each thread's staging scratch.

use super::PIXELS_PER_TILE;
use super::padded_channels;
use crate::AlignedBuf;
use std::cell::RefCell;
use std::sync::atomic::{AtomicUsize, Ordering};

/// fp32 → bf16, round to nearest even; subnormals become zero (AMX treats bf16
/// subnormal inputs as zero, so the references see what the tiles see).
#[inline(always)]
pub fn f32_to_bf16(x: f32) -> u16 {
    let bits = x.to_bits();
    let rounded = (bits.wrapping_add(0x7fff + ((bits >> 16) & 1)) >> 16) as u16;
    let signed_zero = ((bits >> 16) & 0x8000) as u16;
    // A select, not an early return, so that staging loops vectorise.
    if bits & 0x7f80_0000 == 0 { signed_zero } else { rounded }
}

/// bf16 → fp32 (exact).
#[inline(always)]
pub fn bf16_to_f32(h: u16) -> f32 {
    f32::from_bits(u32::from(h) << 16)
}

/// Pixels of one tile job (two A tiles).
pub(crate) const JOB_PIXELS: usize = 2 * PIXELS_PER_TILE;

thread_local! {
    /// Each thread's staged bf16 rows: grown to the largest call once, then reused,
    /// so a steady-state frame allocates nothing.
    static STAGED: RefCell<AlignedBuf<u16>> = const { RefCell::new(AlignedBuf::new()) };
}

/// The largest staging any thread has needed so far (elements).
static STAGED_HIGH_WATER: AtomicUsize = AtomicUsize::new(0);

pub(crate) fn with_staged<R>(len: usize, f: impl FnOnce(&mut [u16]) -> R) -> R {
    STAGED_HIGH_WATER.fetch_max(len, Ordering::Relaxed);
    STAGED.with(|cell| {
        let mut staged = cell.borrow_mut();
        staged.reset_to_at_least(len);
        f(&mut staged[..len])
    })
}

/// Grows the calling thread's staging to the largest any thread has needed.
/// A driver calls it on every worker after a first frame, so that a later frame
/// never allocates, whichever thread runs which band.
pub fn reserve_staging() {
    let len = STAGED_HIGH_WATER.load(Ordering::Relaxed);
    STAGED.with(|cell| {
        let mut staged = cell.borrow_mut();
        staged.reset_to_at_least(len);
    });
}

/// Elements of a 1×1 layer's staged input: `pixels` rounded up to whole
/// 32-pixel jobs, each pixel `channels` padded to whole K steps.
pub fn staged_flat_len(pixels: usize, channels: usize) -> usize {
    pixels.div_ceil(JOB_PIXELS) * JOB_PIXELS * padded_channels(channels)
}

/// Zeroes what a staged 1×1 input holds beyond `pixels × channels`: the
/// padding channels of every pixel and the pixels past `pixels`.
pub(crate) fn zero_flat_padding(staged: &mut [u16], pixels: usize, channels: usize) {
    let padded = padded_channels(channels);
    if channels < padded {
        for pixel in staged[..pixels * padded].chunks_exact_mut(padded) {
            pixel[channels..].fill(0);
        }
    }
    staged[pixels * padded..].fill(0);
}

/// `values` (rows of `row_len`) rounded to bf16 into rows `stride` apart.
pub(crate) fn round_rows(values: &[f32], row_len: usize, out: &mut [u16], stride: usize) {
    for (row, dst) in values.chunks_exact(row_len).zip(out.chunks_exact_mut(stride)) {
        for (d, &v) in dst.iter_mut().zip(row) {
            *d = f32_to_bf16(v);
        }
    }
}

/// The references' view of a staged bf16 buffer.
#[derive(Clone, Copy)]
pub(crate) enum StagedLayout {
    /// A 3×3 layer's staged rows of `width` pixels (a zero column each side).
    Rows { width: usize },
    /// A 1×1 layer's staged pixels, one after the other.
    Flat,
}

impl StagedLayout {
    /// Where pixel `p` starts, pixels `padded` elements apart.
    fn at(self, p: usize, padded: usize) -> usize {
        match self {
            StagedLayout::Rows { width } => ((p / width) * staged_columns(width) + p % width + 1) * padded,
            StagedLayout::Flat => p * padded,
        }
    }

    /// `values` (`channels` a pixel) rounded to bf16 into `out`, zero elsewhere.
    pub(crate) fn stage(self, values: &[f32], channels: usize, out: &mut [u16]) {
        let padded = padded_channels(channels);
        out.fill(0);
        for (p, pixel) in values.chunks_exact(channels).enumerate() {
            let at = self.at(p, padded);
            for (d, &v) in out[at..at + channels].iter_mut().zip(pixel) {
                *d = f32_to_bf16(v);
            }
        }
    }

    /// The first `pixels` pixels of `staged` back in fp32 (exact).
    pub(crate) fn unstage(self, staged: &[u16], pixels: usize, channels: usize) -> Vec<f32> {
        let padded = padded_channels(channels);
        (0..pixels * channels).map(|i| bf16_to_f32(staged[self.at(i / channels, padded) + i % channels])).collect()
    }
}

/// Where a layer of a chain writes: fp32 values of the map, or bf16 in the
/// staged layout the next layer reads — staged rows ([`staged_row_len`]) after
/// a 3×3 layer, pixel rows of padded channels ([`staged_flat_len`]) after a 1×1.
pub enum LayerOut<'a> {
    Map(&'a mut [f32]),
    Staged(&'a mut [u16]),
    /// The map's values rounded to bf16 (as [`f32_to_bf16`]), pixel
    /// after pixel with `cout` channels, output row `r` at `r · stride` (the
    /// rest of each row untouched): `rows.len()` is whole rows of `stride`.
    /// A 1×1 layer's pixels are one row (`stride = rows.len()`).
    Bf16Rows {
        rows: &'a mut [u16],
        stride: usize,
    },
}

impl LayerOut<'_> {
    /// Output rows of `width × cout` in a [`LayerOut::Bf16Rows`].
    pub(crate) fn bf16_rows(rows: &[u16], stride: usize, width: usize, cout: usize) -> usize {
        assert!(stride >= width * cout && stride > 0, "a bf16 row holds width × cout values");
        assert!(rows.len().is_multiple_of(stride), "bf16 output is whole rows");
        rows.len() / stride
    }
}

/// Staged pixels a row: the pixels in whole 32-pixel groups, plus a zero column each side.
pub(crate) fn staged_columns(width: usize) -> usize {
    width.div_ceil(JOB_PIXELS) * JOB_PIXELS + 2
}

/// Elements of one staged row of a `width`-pixel, `channels`-channel map
/// (column `x + 1` holds pixel `x`, channels padded to whole K steps).
pub fn staged_row_len(width: usize, channels: usize) -> usize {
    staged_columns(width) * padded_channels(channels)
}
