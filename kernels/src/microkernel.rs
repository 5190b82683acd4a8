//! The register-blocked multiply-accumulate shared by the 1×1 and 3×3 convolutions.
//!
//! A tile is `P` pixels × `NB` blocks of 16 output channels, held in `P·NB`
//! vector registers. For each input channel the kernel loads `NB` weight vectors
//! (contiguous in the packed layout) and broadcasts `P` input values, then issues
//! `P·NB` fused multiply-adds. The tile shapes below keep 24 accumulators plus
//! the operands within AVX-512's 32 registers, and make each broadcast feed 2–4
//! FMAs so the loop is bound by FMA throughput, not loads.

use crate::vector::V;
use crate::weights::PANEL_BLOCKS;
use crate::{ConvWeights, LANES};

/// One source of input channels for a tile: `pixels[p]` starts `p · stride`
/// floats after `base`, and holds `channels` consecutive channels.
#[derive(Clone, Copy)]
pub(crate) struct TileInput<'a> {
    pub data: &'a [f32],
    pub base: usize,
    pub stride: usize,
    pub channels: usize,
}

/// Adds `Σ_ci in[p][ci] · W[tap][ci0 + ci][block b0 + j]` to `acc[p][j]`, in
/// increasing `ci`, one fused multiply-add per term.
#[inline(always)]
pub(crate) fn accumulate<const P: usize, const NB: usize>(
    acc: &mut [[V; NB]; P],
    input: TileInput,
    w: &ConvWeights,
    b0: usize,
    tap: usize,
    ci0: usize,
) {
    let channels = input.channels;
    if channels == 0 {
        return;
    }
    // Bounds of everything the loop touches, checked once per call.
    let last_pixel = input.base + (P - 1) * input.stride;
    assert!(last_pixel + channels <= input.data.len(), "tile input in bounds");
    // The tile spans one whole panel, so its NB vectors for an input channel are
    // adjacent and consecutive channels follow each other.
    debug_assert!(b0.is_multiple_of(PANEL_BLOCKS) && w.panel_width(b0) == NB, "tile = one panel");
    let weight_at = w.packed_at(b0, tap, ci0);
    assert!(weight_at + channels * NB * LANES <= w.packed.len(), "tile weights in bounds");
    let x = input.data.as_ptr();
    let wp = w.packed.as_ptr();
    for ci in 0..channels {
        // SAFETY: `base + p·stride + ci < data.len()` for p < P and ci < channels
        // (asserted above: the last pixel's last channel is in bounds), and
        // `weight_at + (ci·NB + j)·16 + 15 < packed.len()` for j < NB likewise.
        // Checking once per call instead of per element took the 3×3 kernel from
        // ~50 to ~73 GMAC/s in cache (docs/perf-log.md).
        unsafe {
            let wv: [V; NB] =
                std::array::from_fn(|j| V::from(*(wp.add(weight_at + (ci * NB + j) * LANES) as *const [f32; LANES])));
            for (p, row) in acc.iter_mut().enumerate() {
                let xv = V::splat(*x.add(input.base + p * input.stride + ci));
                for (a, &wj) in row.iter_mut().zip(wv.iter()) {
                    *a = xv.mul_add(wj, *a);
                }
            }
        }
    }
}

/// Pixels of a register tile of `blocks` 16-channel blocks in this build.
/// With AVX-512 a tile's accumulators (≤ 24) fit the 32 zmm registers
/// ([`pixels_for`]); without, each 16-lane vector is two of the 16 ymm
/// registers, and wider tiles spill. The tile width never changes an output's
/// arithmetic (each output's sum runs over its inputs in the same order), so
/// the results are the same bits either way.
pub(crate) const fn tile_pixels(blocks: usize) -> usize {
    if cfg!(target_feature = "avx512f") { pixels_for(blocks) } else { AVX2_PIXELS[blocks] }
}

/// By panel width in blocks (index 1…4): 1, 2 or 3 blocks of 2 ymm each keep
/// the accumulators and a pixel's weights within 16 ymm registers (measured
/// per layer: docs/perf-log.md, sessions 10 and 11).
const AVX2_PIXELS: [usize; 5] = [0, 6, 2, 1, 1];

/// Tile widths in pixels for a given number of 16-channel blocks (≤ 24
/// accumulators) with AVX-512; also the widest tile any build uses, which
/// sizes the Winograd ring ([`crate::winograd::fits`]).
pub(crate) const fn pixels_for(blocks: usize) -> usize {
    match blocks {
        4 => 6,
        3 => 8,
        2 => 12,
        _ => 16,
    }
}
