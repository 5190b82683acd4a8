//! The fused signature stage (docs/model.md §4–5), one tile at a time: the
//! cost volume of `n` pixels of a row, then enc0 → enc1 → enc2 → enc3, so that
//! the 384-channel costs and the wide intermediate layers never leave the
//! tile's scratch (179 MB for a whole KITTI frame; a tile is a few hundred KB
//! at most). Each kernel-table entry picks one tile function and the kernels it
//! calls ([`SignatureKernels`]); the engine's stage only walks the tiles.

use crate::amx::conv::{LayerOut, staged_flat_len};
use crate::amx::int8::{Enc0Int8, Enc0Split, JOB_PIXELS};
use crate::cost::{CostSide, FEATURES, cost_scratch_len};
use crate::int8::Bytes1x1;
use crate::int8_split::{Clamped, clamped_suffix_sums, suffix_len};
use crate::{AlignedBuf, ConvWeights, Epilogue, clamped};

/// Signature of the cost-volume kernels (left, right, width, row, first column, out, scratch).
pub type CostKernel = fn(CostSide, CostSide, usize, usize, usize, &mut [f32], &mut [u32]);
/// The same into u8 raw costs (the fast path).
pub type RawCostKernel = fn(CostSide, CostSide, usize, usize, usize, &mut [u8], &mut [u32]);
/// Signature of the 1×1 kernels (input, pixels, weights, epilogue, output).
pub type Conv1x1Kernel = fn(&[f32], usize, &ConvWeights, Epilogue, &mut [f32]);
/// A 1×1 layer on staged bf16 input (`amx::conv::conv1x1_bf16_staged`).
pub type Conv1x1StagedKernel = fn(&[u16], usize, &ConvWeights, Epilogue, LayerOut);
/// enc0 on int8, into enc1's staged bf16 input.
pub type Enc0Int8Kernel = fn(&[u8], usize, &Enc0Int8, &mut [u16]);
/// enc0 split by cost kind on the raw bytes and their u16 widening, given
/// the row's clamped-disparity sums for pixels `x < 127` (`int8_split`).
pub type Enc0SplitKernel = fn(&[u8], &[u16], usize, &Enc0Split, Option<Clamped>, &mut [f32]);
/// enc1…enc3 on quantised pixels and their steps into fp32 (`int8::bytes_1x1_*`).
pub type Bytes1x1Kernel = fn(&[u8], usize, &Bytes1x1, &[f32], &mut [f32]);
/// A row's clamped-disparity sums of enc0 (`clamped::clamped_suffix_sums`).
pub type SuffixSumsKernel = fn(CostSide, CostSide, usize, usize, &ConvWeights, &mut [f32]);
/// enc0 on a tile of pixels `x < 127` from those sums (`clamped::enc0_clamped_tile`).
pub type ClampedTileKernel = fn(&mut [f32], usize, &[f32], &ConvWeights, &mut [f32]);
/// One tile of the stage: see [`signature_tile_fp32`] and [`signature_tile_int8_bf16`].
pub type SignatureTileKernel = fn(&SignatureKernels, SignatureTile, &SignatureWeights, &mut SignatureScratch, LayerOut);

/// The kernels one table entry runs in the signature stage.
#[derive(Clone, Copy)]
pub struct SignatureKernels {
    /// The tile function, which calls the others.
    pub tile: SignatureTileKernel,
    pub cost: CostKernel,
    pub conv1x1: Conv1x1Kernel,
    /// enc0 for pixels `x < 127`: the row's clamped-disparity sums, then only
    /// the in-row disparities (`None`: every tile whole).
    pub clamped_enc0: Option<(SuffixSumsKernel, ClampedTileKernel)>,
    /// The int8 tile's kernels: raw u8 costs, int8 enc0, the bf16 1×1s on staged input.
    pub int8: Option<(RawCostKernel, Enc0Int8Kernel, Conv1x1StagedKernel)>,
    /// The int8 tiers' tile ([`signature_tile_int8_split`]): raw u8 costs,
    /// enc0 split by cost kind, and enc1…enc3 on quantised pixels.
    pub int8_split: Option<(RawCostKernel, Enc0SplitKernel, Bytes1x1Kernel)>,
}

/// Which pixels a tile covers: `n` pixels from column `x0` of row `y`.
#[derive(Clone, Copy)]
pub struct SignatureTile<'a> {
    pub left: CostSide<'a>,
    pub right: CostSide<'a>,
    pub width: usize,
    pub y: usize,
    pub x0: usize,
    pub n: usize,
}

/// The stage's weights: enc0…enc3, enc0 quantised for the int8 tiles, and
/// enc1…enc3 for the int8 tiers' tile.
#[derive(Clone, Copy)]
pub struct SignatureWeights<'a> {
    pub enc: [&'a ConvWeights; 4],
    pub enc0_int8: Option<&'a Enc0Int8>,
    pub enc1_3_int8: Option<&'a [Bytes1x1; 3]>,
}

/// A thread's scratch for tiles of up to `tile` pixels of rows `width` wide.
pub struct SignatureScratch {
    costs: AlignedBuf<f32>,
    raw_costs: AlignedBuf<u8>,
    /// The raw costs widened (for the kernels on 16-bit pairs).
    wide_costs: AlignedBuf<u16>,
    /// enc1…enc3's quantised input.
    quantised: AlignedBuf<u8>,
    /// The quantised pixels' steps.
    steps: AlignedBuf<f32>,
    /// The row's clamped-disparity sums of enc0 (pixels x < 127): fp32
    /// `[x][o]` for the exact tile, i32 `[quad][kind][o]` for the int8 one
    /// (`int8_split::clamped_suffix_sums`, fewer values).
    clamped: AlignedBuf<f32>,
    enc0: AlignedBuf<f32>,
    enc1: AlignedBuf<f32>,
    enc2: AlignedBuf<f32>,
    cost_words: Vec<u32>,
}

impl SignatureScratch {
    pub fn new(tile: usize, width: usize) -> SignatureScratch {
        SignatureScratch {
            costs: AlignedBuf::zeroed(tile * FEATURES),
            raw_costs: AlignedBuf::zeroed(tile.next_multiple_of(JOB_PIXELS) * FEATURES),
            wide_costs: AlignedBuf::zeroed(tile * FEATURES),
            quantised: AlignedBuf::zeroed(tile * 192),
            steps: AlignedBuf::zeroed(tile),
            clamped: AlignedBuf::zeroed(clamped::CLAMPED_PIXELS * 192),
            enc0: AlignedBuf::zeroed(tile * 192),
            enc1: AlignedBuf::zeroed(tile * 96),
            enc2: AlignedBuf::zeroed(tile * 48),
            cost_words: vec![0; cost_scratch_len(width)],
        }
    }
}

/// The exact tile: normalised fp32 costs through four fp32 1×1 layers into
/// fp32 pixels (`out` is [`LayerOut::Map`], `n × 32` values).
pub fn signature_tile_fp32(
    k: &SignatureKernels,
    t: SignatureTile,
    w: &SignatureWeights,
    s: &mut SignatureScratch,
    out: LayerOut,
) {
    let LayerOut::Map(out) = out else { panic!("the fp32 signature tile writes fp32 pixels") };
    let (n, enc) = (t.n, w.enc);
    let costs = &mut s.costs[..n * FEATURES];
    (k.cost)(t.left, t.right, t.width, t.y, t.x0, costs, &mut s.cost_words);
    match k.clamped_enc0 {
        Some((suffix_sums, clamped_tile)) if t.x0 < clamped::CLAMPED_PIXELS => {
            // Pixels x < 127: their clamped disparities' share is the row's
            // suffix sum; enc0 runs on the in-row ones only.
            if t.x0 == 0 {
                suffix_sums(t.left, t.right, t.width, t.y, enc[0], &mut s.clamped);
            }
            clamped_tile(costs, t.x0, &s.clamped, enc[0], &mut s.enc0[..n * 192]);
        }
        _ => (k.conv1x1)(costs, n, enc[0], Epilogue::Relu, &mut s.enc0[..n * 192]),
    }
    enc1_to_enc3_fp32(k, enc, s, n, out);
}

/// enc1 → enc2 → enc3 in fp32 on the `n` pixels of `s.enc0`, into `out`.
fn enc1_to_enc3_fp32(
    k: &SignatureKernels,
    enc: [&ConvWeights; 4],
    s: &mut SignatureScratch,
    n: usize,
    out: &mut [f32],
) {
    (k.conv1x1)(&s.enc0[..n * 192], n, enc[1], Epilogue::Relu, &mut s.enc1[..n * 96]);
    (k.conv1x1)(&s.enc1[..n * 96], n, enc[2], Epilogue::Relu, &mut s.enc2[..n * 48]);
    (k.conv1x1)(&s.enc2[..n * 48], n, enc[3], Epilogue::Relu, out);
}

/// The tile of the int8 tiers without AMX: raw u8 costs, [`crate::int8_split`]'s
/// enc0 on them (the costs its form's kernels sum as 16-bit pairs also widened
/// to u16, `Enc0Form::widened`), then enc1…enc3, each layer's pixels quantised
/// on their own steps (`int8::quantise_pixels`) into the byte kernel; `out`
/// is [`LayerOut::Map`].
pub fn signature_tile_int8_split(
    k: &SignatureKernels,
    t: SignatureTile,
    w: &SignatureWeights,
    s: &mut SignatureScratch,
    out: LayerOut,
) {
    let LayerOut::Map(out) = out else { panic!("the int8 split tile writes fp32 pixels") };
    let (raw_costs, enc0, bytes) = k.int8_split.expect("the int8 split tile's kernels");
    let split = w.enc0_int8.and_then(|q| q.split.as_ref()).expect("enc0 split by cost kind");
    let n = t.n;
    let raw = &mut s.raw_costs[..n * FEATURES];
    raw_costs(t.left, t.right, t.width, t.y, t.x0, raw, &mut s.cost_words);
    let widened = split.form.widened();
    if !widened.is_empty() {
        for (r, wide) in raw.chunks_exact(FEATURES).zip(s.wide_costs.chunks_exact_mut(FEATURES)) {
            crate::int8::widen_costs(&r[widened.clone()], &mut wide[widened.clone()]);
        }
    }
    // Pixels x < 127: enc0 sums their costs only up to the disparities the
    // tile's pixels match inside the row; the rest is the row's suffix sums,
    // made from pixel 0's costs when the row starts.
    let sums: &mut [i32] = bytemuck::cast_slice_mut(&mut s.clamped[..]);
    let clamped = (t.x0 < clamped::CLAMPED_PIXELS).then(|| {
        if t.x0 == 0 {
            clamped_suffix_sums(&s.raw_costs[..FEATURES], split, sums);
        }
        Clamped { x0: t.x0, sums: &sums[..suffix_len(split)] }
    });
    enc0(&s.raw_costs[..n * FEATURES], &s.wide_costs[..n * FEATURES], n, split, clamped, &mut s.enc0[..n * 192]);
    int8_tail(bytes, w, s, n, out);
}

/// enc1…enc3 of the int8 tiles on enc0's fp32 output in `s.enc0`: each layer's
/// pixels quantised to bytes on their own steps, then the byte kernel.
fn int8_tail(bytes: Bytes1x1Kernel, w: &SignatureWeights, s: &mut SignatureScratch, n: usize, out: &mut [f32]) {
    let [enc1, enc2, enc3] = w.enc1_3_int8.expect("enc1…enc3 quantised for the int8 tile");
    let (x, steps) = (&mut s.quantised, &mut s.steps[..n]);
    crate::int8::quantise_pixels(&s.enc0[..n * 192], n, 192, &mut x[..n * 192], steps);
    bytes(&x[..n * 192], n, enc1, steps, &mut s.enc1[..n * 96]);
    crate::int8::quantise_pixels(&s.enc1[..n * 96], n, 96, &mut x[..n * 96], steps);
    bytes(&x[..n * 96], n, enc2, steps, &mut s.enc2[..n * 48]);
    crate::int8::quantise_pixels(&s.enc2[..n * 48], n, 48, &mut x[..n * 48], steps);
    bytes(&x[..n * 48], n, enc3, steps, out);
}

/// The fast tile: raw u8 costs, the int8 enc0, then the bf16 1×1s, each layer
/// storing straight into the next one's staged input; `out` takes fp32
/// pixels or bf16 ([`LayerOut::Bf16Rows`], rounded as the next layer's
/// staging would round them).
pub fn signature_tile_int8_bf16(
    k: &SignatureKernels,
    t: SignatureTile,
    w: &SignatureWeights,
    s: &mut SignatureScratch,
    out: LayerOut,
) {
    let (raw_costs, enc0_int8, conv) = k.int8.expect("the int8 tile's kernels");
    let quantised = w.enc0_int8.expect("enc0 quantised for the int8 tile");
    let (n, enc) = (t.n, w.enc);
    raw_costs(t.left, t.right, t.width, t.y, t.x0, &mut s.raw_costs[..n * FEATURES], &mut s.cost_words);
    fn staged(buf: &mut [f32], pixels: usize, channels: usize) -> &mut [u16] {
        &mut bytemuck::cast_slice_mut(buf)[..staged_flat_len(pixels, channels)]
    }
    let (e0, e1, e2) = (staged(&mut s.enc0, n, 192), staged(&mut s.enc1, n, 96), staged(&mut s.enc2, n, 48));
    let jobs = n.div_ceil(JOB_PIXELS) * JOB_PIXELS;
    enc0_int8(&s.raw_costs[..jobs * FEATURES], n, quantised, e0);
    conv(e0, n, enc[1], Epilogue::Relu, LayerOut::Staged(e1));
    conv(e1, n, enc[2], Epilogue::Relu, LayerOut::Staged(e2));
    conv(e2, n, enc[3], Epilogue::Relu, out);
}
