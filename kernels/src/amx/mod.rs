//! The fast path: convolutions on AMX tiles with bf16 inputs and fp32 sums
//! (`Precision::Fast` in the engine). Fenced here: nothing outside this module
//! issues a tile instruction, and every kernel has a scalar reference that
//! emulates its rounding.
//!
//! Layout. Activations stay the engine's fp32 HWC maps, so the fast and exact
//! paths share one buffer plan and one pipeline. A kernel call first *stages*
//! the rows it reads as bf16 (round to nearest even, the rounding `vcvtneps2bf16`
//! does), with channels zero-padded to a multiple of 32 (one 64-byte tile row)
//! and, for 3×3, a zero column each side and zero rows outside the map: every
//! tap of a 3×3 convolution is then one strided tile load from the staged rows,
//! with no im2col and no border cases. Rounding an input when it is staged gives
//! the value rounding it at the producer's store would give (ReLU and max-pool
//! commute with monotone rounding), so this is the "bf16 activations" model of
//! `docs/fast-path.md` exactly.
//!
//! Weights are packed once, at load, into B tiles (`ConvWeights::pack_tiles`, in `conv/pack.rs`).

pub mod conv;
pub mod int8;
mod layout;
mod stage;
mod tiles;

pub use layout::{bf16_to_f32, f32_to_bf16};
pub use stage::{
    round_to_bf16, round_to_bf16_reference, stage_row, stage_row_bf16_f32, stage_row_bf16_f32_reference,
    stage_row_reference,
};
pub use tiles::{DISABLE_ENV, available};

/// Channels per K step of a bf16 tile (32 × 2 bytes = one 64-byte tile row).
pub const BF16_CHANNELS_PER_STEP: usize = 32;
/// Pixels of one A tile.
pub const PIXELS_PER_TILE: usize = tiles::TILE_ROWS;
/// Elements (u16) of one packed B tile.
const B_TILE_ELEMENTS: usize = tiles::TILE_ROWS * tiles::TILE_ROW_BYTES / 2;

/// `c` rounded up to whole K steps.
pub fn padded_channels(c: usize) -> usize {
    c.div_ceil(BF16_CHANNELS_PER_STEP) * BF16_CHANNELS_PER_STEP
}
