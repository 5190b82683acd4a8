//! Compute kernels of the fdscs engine.
//!
//! Every stage of the FDSCS test-time pipeline (docs/model.md §1–§8) is here, each
//! as a pair with one signature: `*_reference`, plain loops that are obviously
//! right (the oracle), and the SIMD kernel the engine runs. `tests/` checks each
//! pair with proptest on ragged shapes.
//!
//! Conventions shared by all kernels:
//! - activations are HWC (NHWC without N): channel fastest, `index = (y*w + x)*c + ch`;
//! - kernels write into caller-provided buffers and never allocate;
//! - shapes are checked once at entry with `assert!` (a wrong shape is a bug in
//!   the caller, never a property of user input: the engine validates input first);
//! - kernels never spawn threads: the driver splits rows across threads, and each
//!   output value is computed by the same instruction sequence whatever the split,
//!   so results do not depend on the thread count.

pub mod aligned;
pub mod amx;
pub mod census;
pub mod clamped;
pub mod confidence;
pub mod conv1x1;
pub mod conv3x3;
pub mod cost;
pub mod int8;
pub mod int8_conv;
#[cfg(target_arch = "aarch64")]
mod int8_neon;
pub mod int8_split;
mod microkernel;
pub mod pad;
pub mod pool;
pub mod preprocess;
pub mod shuffle;
pub mod signature;
pub mod table;
pub mod upsample;
mod vector;
mod weights;
pub mod winograd;
pub mod winograd2d;
pub mod winograd_bf16;

pub use aligned::AlignedBuf;
pub use weights::{ConvWeights, Epilogue, LANES, LayerRole};

/// A channel-concatenated input read from up to two HWC maps without copying:
/// channel `c` is `first[c]` for `c < first_channels`, else `second[c - first_channels]`.
/// Both maps have the same height and width.
#[derive(Clone, Copy, Debug)]
pub struct Concat<'a> {
    pub first: &'a [f32],
    pub first_channels: usize,
    pub second: &'a [f32],
    pub second_channels: usize,
}

impl<'a> Concat<'a> {
    /// One map, no concatenation.
    pub fn single(data: &'a [f32], channels: usize) -> Self {
        Concat { first: data, first_channels: channels, second: &[], second_channels: 0 }
    }

    /// Two maps, `first` channels first.
    pub fn pair(first: &'a [f32], first_channels: usize, second: &'a [f32], second_channels: usize) -> Self {
        Concat { first, first_channels, second, second_channels }
    }

    /// Pixels `range` of both maps.
    pub fn pixels(&self, range: std::ops::Range<usize>) -> Concat<'a> {
        let (a, b) = (self.first_channels, self.second_channels);
        Concat {
            first: &self.first[range.start * a..range.end * a],
            first_channels: a,
            second: &self.second[range.start * b..range.end * b],
            second_channels: b,
        }
    }

    pub fn channels(&self) -> usize {
        self.first_channels + self.second_channels
    }

    /// Checks that both maps hold `pixels` pixels.
    pub fn assert_pixels(&self, pixels: usize) {
        assert_eq!(self.first.len(), pixels * self.first_channels, "first map size");
        assert_eq!(self.second.len(), pixels * self.second_channels, "second map size");
    }

    /// Channel `c` of pixel `p` (scalar path).
    #[inline]
    pub fn at(&self, pixel: usize, c: usize) -> f32 {
        if c < self.first_channels {
            self.first[pixel * self.first_channels + c]
        } else {
            self.second[pixel * self.second_channels + c - self.first_channels]
        }
    }
}
