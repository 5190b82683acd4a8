//! Weights packed once, at load, into bf16 B tiles, and their rounding.

use crate::amx::layout::{bf16_to_f32, f32_to_bf16};
use crate::amx::{B_TILE_ELEMENTS, BF16_CHANNELS_PER_STEP, padded_channels};
use crate::{AlignedBuf, ConvWeights, LANES};

impl ConvWeights {
    /// Rounds the weights to bf16 so that, tap by tap, their rounding errors
    /// cancel on inputs with channel means `input_means`: for each output and
    /// tap, `Σ_ci (bf16(w) − w) · mean[ci]` stays within one rounding step of
    /// zero, each weight going to whichever of its two bf16 neighbours keeps
    /// the running sum nearer zero (so it moves by under one bf16 step, not
    /// half a step as round-to-nearest).
    ///
    /// Why: round-to-nearest changes each weight by up to 2⁻⁹ of itself, the
    /// same change at every pixel, so on ReLU features (all ≥ 0, means far from
    /// 0) a layer's outputs shift coherently, and the shifts of thirty layers
    /// add up (the fast path's drift from fp32, docs/fast-path.md); the
    /// rounding of the activations is noise that later layers average away.
    /// Balancing each tap on its own (not only the whole kernel, as a bias
    /// correction would) keeps border pixels, where zero padding drops taps,
    /// balanced too. The HWIO copy then holds bf16 values, so the tiles
    /// (packed from it by [`ConvWeights::pack_tiles`], call it after this) and
    /// the references round nothing further.
    pub fn round_to_bf16_balanced(&mut self, input_means: &[f64]) {
        assert!(!self.hwio.is_empty(), "round before dropping the HWIO layout");
        assert_eq!(input_means.len(), self.cin, "one mean per input channel");
        let (taps, cin, cout) = (self.kh * self.kw, self.cin, self.cout);
        for co in 0..cout {
            for t in 0..taps {
                let mut residual = 0.0f64;
                for (ci, &mean) in input_means.iter().enumerate() {
                    let at = (t * cin + ci) * cout + co;
                    let w = self.hwio[at];
                    let nearest = bf16_to_f32(f32_to_bf16(w));
                    let other = other_bf16_neighbour(w, nearest);
                    let error = |v: f32| (f64::from(v) - f64::from(w)) * mean;
                    let pick = if (residual + error(other)).abs() < (residual + error(nearest)).abs() {
                        other
                    } else {
                        nearest
                    };
                    residual += error(pick);
                    self.hwio[at] = pick;
                }
            }
        }
        self.pack_panels();
    }

    /// Packs the bf16 B tiles the AMX kernels read (needs the HWIO layout, so
    /// call it before [`ConvWeights::drop_reference_layout`]). Layout:
    /// `[output block][K step][channel pair (16)][output (16)][2]`, the "VNNI"
    /// pairing `tdpbf16ps` multiplies against one A row; K steps run tap by tap,
    /// 32 input channels each, except for inputs with a head (see `head_channels`).
    pub fn pack_tiles(&mut self) {
        assert!(!self.hwio.is_empty(), "pack tiles before dropping the HWIO layout");
        let (taps, cin, cout) = (self.kh * self.kw, self.cin, self.cout);
        // Every K step's (tap, input channel) of row i of the step, in kernel order.
        let rows: Vec<Vec<Option<(usize, usize)>>> = match head_channels(self) {
            Some(head) => {
                let head_step = (0..BF16_CHANNELS_PER_STEP).map(|i| (i < 9 * head).then(|| (i / head, i % head)));
                let body = (0..9).map(|t| (0..BF16_CHANNELS_PER_STEP).map(|i| Some((t, head + i))).collect());
                std::iter::once(head_step.collect()).chain(body).collect()
            }
            None => {
                let per_tap = padded_channels(cin) / BF16_CHANNELS_PER_STEP;
                (0..taps * per_tap)
                    .map(|s| {
                        let (t, k) = (s / per_tap, s % per_tap);
                        (0..BF16_CHANNELS_PER_STEP)
                            .map(|i| Some((t, k * BF16_CHANNELS_PER_STEP + i)).filter(|&(_, ci)| ci < cin))
                            .collect()
                    })
                    .collect()
            }
        };
        let steps = rows.len();
        let mut tiles = AlignedBuf::<u16>::zeroed(self.blocks() * steps * B_TILE_ELEMENTS);
        for block in 0..self.blocks() {
            for (step, k_rows) in rows.iter().enumerate() {
                let tile = (block * steps + step) * B_TILE_ELEMENTS;
                for (i, &tap_channel) in k_rows.iter().enumerate() {
                    let Some((t, ci)) = tap_channel else { continue };
                    for o in 0..LANES.min(cout.saturating_sub(block * LANES)) {
                        let co = block * LANES + o;
                        tiles[tile + ((i / 2) * LANES + o) * 2 + i % 2] =
                            f32_to_bf16(self.hwio[(t * cin + ci) * cout + co]);
                    }
                }
            }
        }
        self.tiles = tiles;
    }
}

/// The bf16 value on the other side of `w` from its nearest bf16 `nearest`
/// (`nearest` itself when `w` is a bf16 value, zero, or not finite).
pub(crate) fn other_bf16_neighbour(w: f32, nearest: f32) -> f32 {
    if nearest == w || nearest == 0.0 || !w.is_finite() {
        return nearest;
    }
    let bits = f32_to_bf16(nearest);
    // One bf16 step away from `nearest`, towards `w`: the magnitude grows when
    // `w` is farther from zero than `nearest`, else shrinks.
    let step = if w.abs() > nearest.abs() { bits + 1 } else { bits - 1 };
    let other = bf16_to_f32(step);
    if other.is_finite() { other } else { nearest }
}

/// `values` rounded to bf16 (for the references; allocates).
pub(super) fn rounded_all(values: &[f32]) -> Vec<f32> {
    values.iter().map(|&x| bf16_to_f32(f32_to_bf16(x))).collect()
}

/// A copy of `w` with its weights rounded to bf16 (the bias stays fp32, as the
/// kernels add it to the fp32 sums); for the references.
pub(super) fn rounded_weights(w: &ConvWeights) -> ConvWeights {
    assert!(!w.hwio.is_empty(), "the references need the HWIO layout");
    let bias: Vec<f32> = w.bias2.iter().map(|&b| b / 2.0).collect();
    ConvWeights::new(w.kh, w.kw, w.cin, w.cout, &rounded_all(&w.hwio), &bias)
}

/// Channels of a 3×3 layer's input "head" that share one K step across all
/// nine taps: FDSCS's 35-channel inputs ([lrl, 32 features]) would otherwise
/// pad every tap to 64 channels; with the 3 lrl channels of the nine taps
/// packed into one step (27 ≤ 32) a tap takes 1 step, not 2 — 10 steps in all
/// instead of 18. Applies when `cin` is 32 plus 1 to 3.
pub(crate) fn head_channels(w: &ConvWeights) -> Option<usize> {
    let head = w.cin.checked_sub(BF16_CHANNELS_PER_STEP)?;
    ((w.kh, w.kw) == (3, 3) && (1..=3).contains(&head)).then_some(head)
}
