//! 1×1 convolution (a GEMM over pixels): the signature layers enc0–enc3 and `out`.
//!
//! Contract: `out[p][co] = epilogue( Σ_ci in[p][ci] · W[0][0][ci][co] + 2·b[co] )`
//! for `p < pixels`, with `in` `pixels × cin` and `out` `pixels × cout`, both HWC.
//! The sum runs over `ci` in increasing order (the SIMD kernel fuses each
//! multiply-add; the reference rounds twice, so random inputs agree to a few ulps
//! of the dot product and multiples of 0.25 agree exactly) — but for one output
//! channel, where the SIMD kernel sums 16 lanes apart and then adds them up.

use crate::microkernel::{TileInput, accumulate, tile_pixels};
use crate::vector::{V, load, store};
use crate::weights::PANEL_BLOCKS;
use crate::{ConvWeights, Epilogue, LANES};

pub(crate) fn check(input: &[f32], pixels: usize, w: &ConvWeights, out: &[f32]) {
    assert_eq!((w.kh, w.kw), (1, 1), "conv1x1 needs a 1×1 kernel");
    assert_eq!(input.len(), pixels * w.cin, "input size");
    assert_eq!(out.len(), pixels * w.cout, "output size");
}

/// Scalar oracle.
pub fn conv1x1_reference(input: &[f32], pixels: usize, w: &ConvWeights, epilogue: Epilogue, out: &mut [f32]) {
    check(input, pixels, w, out);
    let (cin, cout) = (w.cin, w.cout);
    for p in 0..pixels {
        for co in 0..cout {
            let mut acc = 0.0f32;
            for ci in 0..cin {
                acc += input[p * cin + ci] * w.hwio[ci * cout + co];
            }
            out[p * cout + co] = epilogue.apply(acc + w.bias2[co]);
        }
    }
}

/// SIMD kernel: register tiles (up to 6 pixels × 64 output channels, see `microkernel`),
/// weights streamed from the packed layout, bias and epilogue fused into the store;
/// a layer with one output channel runs a dot product a pixel instead (`single_output`).
pub fn conv1x1(input: &[f32], pixels: usize, w: &ConvWeights, epilogue: Epilogue, out: &mut [f32]) {
    check(input, pixels, w, out);
    if w.cout == 1 {
        return single_output(input, w, epilogue, out);
    }
    if w.cin > SPLIT_ABOVE && w.cout.is_multiple_of(LANES) {
        return conv1x1_split(input, pixels, w, epilogue, out);
    }
    let cout = w.cout;
    for_each_tile(input, pixels, w, epilogue, |p, block, v| {
        let co = block * LANES;
        store(out, p * cout + co, v, (cout - co).min(LANES));
    });
}

/// Input channels whose weights [`single_output`] gathers at once (on the stack).
const SINGLE_OUTPUT_CHUNK: usize = 64;

/// The 16 lanes summed in one fixed order — halves added, 8 + 8, 4 + 4, 2 + 2,
/// 1 + 1 — written out so that every build gives the same bits (`wide`'s
/// `reduce_add` sums two ymm halves apart on AVX2 and a zmm tree on AVX-512).
#[inline(always)]
fn sum_lanes(v: V) -> f32 {
    let a = v.to_array();
    let h: [f32; 8] = std::array::from_fn(|i| a[i] + a[i + 8]);
    let q = [h[0] + h[4], h[1] + h[5], h[2] + h[6], h[3] + h[7]];
    (q[0] + q[2]) + (q[1] + q[3])
}

/// One output channel (FDSCS's `out`, 32 → 1): a 16-lane output block would
/// keep one lane of every multiply-add, so instead each pixel's dot product runs
/// along its input channels — 16 lane-wise partial sums (channels `c ≡ lane`
/// mod 16, increasing, fused multiply-adds), one horizontal add in a fixed order, then the
/// channels past the last whole vector, per chunk of [`SINGLE_OUTPUT_CHUNK`]
/// channels. A different order of the same terms than the reference's (random
/// inputs agree to a few ulps; multiples of 0.25 exactly).
fn single_output(input: &[f32], w: &ConvWeights, epilogue: Epilogue, out: &mut [f32]) {
    let cin = w.cin;
    let mut weights = [0.0f32; SINGLE_OUTPUT_CHUNK];
    if cin == 0 {
        out.fill(0.0);
    }
    for c0 in (0..cin).step_by(SINGLE_OUTPUT_CHUNK) {
        let chunk = SINGLE_OUTPUT_CHUNK.min(cin - c0);
        // Lane 0 of each packed vector holds the weight of the one output channel.
        for (c, weight) in weights[..chunk].iter_mut().enumerate() {
            *weight = w.packed[w.packed_at(0, 0, c0 + c)];
        }
        let whole = chunk / LANES * LANES;
        // One output a pixel: `check` made `out` exactly `pixels` long.
        for (p, o) in out.iter_mut().enumerate() {
            let x = &input[p * cin + c0..p * cin + c0 + chunk];
            let mut lanes = V::ZERO;
            for c in (0..whole).step_by(LANES) {
                lanes = load(x, c).mul_add(load(&weights, c), lanes);
            }
            let mut sum = sum_lanes(lanes);
            for c in whole..chunk {
                sum = x[c].mul_add(weights[c], sum);
            }
            *o = if c0 == 0 { sum } else { *o + sum };
        }
    }
    let bias = w.packed_bias2[0];
    for o in out.iter_mut() {
        *o = epilogue.apply(*o + bias);
    }
}

/// Input channels above which [`conv1x1`] splits the sum (enc0, enc1; the split
/// path needs whole 16-channel blocks, which every such FDSCS layer has).
const SPLIT_ABOVE: usize = 128;
/// Input channels per chunk of the split sum: a panel's weights for one chunk
/// (64 × 64 floats, 16 KB) stay in L1 while every pixel tile uses them.
const K_CHUNK: usize = 64;

/// Long dot products (enc0's 384 inputs): for each panel, the sum over input
/// channels runs in chunks of [`K_CHUNK`], each chunk over all pixel tiles, with
/// the partial sums parked in `out` between chunks. Every output still sums its
/// terms in increasing channel order with the same fused multiply-adds, so the
/// result is bitwise that of the unsplit loop; only the weights' trips from L2
/// to L1 drop, from once per 6-pixel tile to once per call.
fn conv1x1_split(input: &[f32], pixels: usize, w: &ConvWeights, epilogue: Epilogue, out: &mut [f32]) {
    split_panels(input, pixels, w, w.cin, epilogue, false, out);
}

/// Scalar oracle of [`conv1x1_prefix_onto`].
pub fn conv1x1_prefix_onto_reference(
    input: &[f32],
    pixels: usize,
    w: &ConvWeights,
    channels: usize,
    epilogue: Epilogue,
    out: &mut [f32],
) {
    check(input, pixels, w, out);
    assert!(channels <= w.cin, "a prefix of the input channels");
    let (cin, cout) = (w.cin, w.cout);
    for p in 0..pixels {
        for co in 0..cout {
            let mut acc = out[p * cout + co];
            for ci in 0..channels {
                acc = input[p * cin + ci].mul_add(w.hwio[ci * cout + co], acc);
            }
            out[p * cout + co] = epilogue.apply(acc + w.bias2[co]);
        }
    }
}

/// The first `channels` input channels of a 1×1 layer added onto partial
/// sums: `out[p][co] = epilogue(out[p][co] + Σ_{ci < channels} in[p][ci] ·
/// W[ci][co] + 2·b[co])`, in increasing `ci` from the value already in `out`
/// (the exact path's enc0 for pixels `x < 127`, whose costs past their
/// in-row disparities come in as a precomputed sum: `clamped`). `in` holds
/// all `cin` channels a pixel. Needs `cout` in whole 16-channel blocks and
/// `channels ≥ 1`.
pub fn conv1x1_prefix_onto(
    input: &[f32],
    pixels: usize,
    w: &ConvWeights,
    channels: usize,
    epilogue: Epilogue,
    out: &mut [f32],
) {
    check(input, pixels, w, out);
    assert!((1..=w.cin).contains(&channels) && w.cout.is_multiple_of(LANES), "a prefix, whole output blocks");
    split_panels(input, pixels, w, channels, epilogue, true, out);
}

/// The panels of [`conv1x1_split`] over input channels `0 .. channels`;
/// with `resume`, every sum starts from the value in `out` instead of zero.
fn split_panels(
    input: &[f32],
    pixels: usize,
    w: &ConvWeights,
    channels: usize,
    epilogue: Epilogue,
    resume: bool,
    out: &mut [f32],
) {
    let blocks = w.blocks();
    let mut b = 0;
    while b < blocks {
        let nb = (blocks - b).min(PANEL_BLOCKS);
        let k = (channels, resume);
        match nb {
            4 => split_panel::<{ tile_pixels(4) }, 4>(input, pixels, w, b, k, epilogue, out),
            3 => split_panel::<{ tile_pixels(3) }, 3>(input, pixels, w, b, k, epilogue, out),
            2 => split_panel::<{ tile_pixels(2) }, 2>(input, pixels, w, b, k, epilogue, out),
            _ => split_panel::<{ tile_pixels(1) }, 1>(input, pixels, w, b, k, epilogue, out),
        }
        b += nb;
    }
}

/// One panel; `(channels, resume)` as in [`split_panels`].
#[inline(always)]
fn split_panel<const P: usize, const NB: usize>(
    input: &[f32],
    pixels: usize,
    w: &ConvWeights,
    b0: usize,
    (channels, resume): (usize, bool),
    epilogue: Epilogue,
    out: &mut [f32],
) {
    for c0 in (0..channels).step_by(K_CHUNK) {
        let chunk = K_CHUNK.min(channels - c0);
        let last = c0 + chunk == channels;
        let parked = c0 > 0 || resume;
        let mut p = 0;
        while p + P <= pixels {
            split_tile::<P, NB>(input, p, w, b0, c0, chunk, parked, last, epilogue, out);
            p += P;
        }
        while p + 4 <= pixels {
            split_tile::<4, NB>(input, p, w, b0, c0, chunk, parked, last, epilogue, out);
            p += 4;
        }
        while p < pixels {
            split_tile::<1, NB>(input, p, w, b0, c0, chunk, parked, last, epilogue, out);
            p += 1;
        }
    }
}

/// One register tile, one chunk of input channels: resume from the partial
/// sums parked in `out` (if `parked`), accumulate, then park them again or finish.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn split_tile<const P: usize, const NB: usize>(
    input: &[f32],
    p0: usize,
    w: &ConvWeights,
    b0: usize,
    c0: usize,
    chunk: usize,
    parked: bool,
    last: bool,
    epilogue: Epilogue,
    out: &mut [f32],
) {
    let cout = w.cout;
    let at = |p: usize, j: usize| (p0 + p) * cout + (b0 + j) * LANES;
    let mut acc = [[V::ZERO; NB]; P];
    if parked {
        for (p, row) in acc.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = load(out, at(p, j));
            }
        }
    }
    let source = TileInput { data: input, base: p0 * w.cin + c0, stride: w.cin, channels: chunk };
    accumulate::<P, NB>(&mut acc, source, w, b0, 0, c0);
    let acc = if last { finish(acc, w, b0, epilogue) } else { acc };
    for (p, row) in acc.iter().enumerate() {
        for (j, &v) in row.iter().enumerate() {
            store(out, at(p, j), v, LANES);
        }
    }
}

/// Runs the register-blocked micro-kernel over all pixels and output blocks and
/// hands each finished vector (pixel `p`, output block `b`, 16 channels) to `emit`.
/// Shared by [`conv1x1`] and the learned upsampling, which only stores elsewhere.
#[inline(always)]
pub(crate) fn for_each_tile(
    input: &[f32],
    pixels: usize,
    w: &ConvWeights,
    epilogue: Epilogue,
    mut emit: impl FnMut(usize, usize, V),
) {
    let blocks = w.blocks();
    let mut b = 0;
    while b < blocks {
        let nb = (blocks - b).min(PANEL_BLOCKS);
        match nb {
            4 => blocks_over_pixels::<{ tile_pixels(4) }, 4>(input, pixels, w, b, epilogue, &mut emit),
            3 => blocks_over_pixels::<{ tile_pixels(3) }, 3>(input, pixels, w, b, epilogue, &mut emit),
            2 => blocks_over_pixels::<{ tile_pixels(2) }, 2>(input, pixels, w, b, epilogue, &mut emit),
            _ => blocks_over_pixels::<{ tile_pixels(1) }, 1>(input, pixels, w, b, epilogue, &mut emit),
        }
        b += nb;
    }
}

/// Output blocks `b0 .. b0 + NB` for every pixel: full tiles of `P`, then 4, 3, 2, 1.
#[inline(always)]
fn blocks_over_pixels<const P: usize, const NB: usize>(
    input: &[f32],
    pixels: usize,
    w: &ConvWeights,
    b0: usize,
    epilogue: Epilogue,
    emit: &mut impl FnMut(usize, usize, V),
) {
    let mut p = 0;
    while p + P <= pixels {
        emit_tile(&tile::<P, NB>(input, p, w, b0, epilogue), p, b0, emit);
        p += P;
    }
    while p + 4 <= pixels {
        emit_tile(&tile::<4, NB>(input, p, w, b0, epilogue), p, b0, emit);
        p += 4;
    }
    // Narrower tails: a single-pixel tile runs at a quarter of the full rate.
    if p + 3 <= pixels {
        emit_tile(&tile::<3, NB>(input, p, w, b0, epilogue), p, b0, emit);
        p += 3;
    }
    if p + 2 <= pixels {
        emit_tile(&tile::<2, NB>(input, p, w, b0, epilogue), p, b0, emit);
        p += 2;
    }
    while p < pixels {
        emit_tile(&tile::<1, NB>(input, p, w, b0, epilogue), p, b0, emit);
        p += 1;
    }
}

#[inline(always)]
pub(crate) fn emit_tile<const P: usize, const NB: usize>(
    acc: &[[V; NB]; P],
    p0: usize,
    b0: usize,
    emit: &mut impl FnMut(usize, usize, V),
) {
    for (p, row) in acc.iter().enumerate() {
        for (j, &v) in row.iter().enumerate() {
            emit(p0 + p, b0 + j, v);
        }
    }
}

/// `P` pixels from `p0` × `NB` blocks from `b0`: accumulate, add bias, apply epilogue.
#[inline(always)]
fn tile<const P: usize, const NB: usize>(
    input: &[f32],
    p0: usize,
    w: &ConvWeights,
    b0: usize,
    epilogue: Epilogue,
) -> [[V; NB]; P] {
    let mut acc = [[V::ZERO; NB]; P];
    let source = TileInput { data: input, base: p0 * w.cin, stride: w.cin, channels: w.cin };
    accumulate::<P, NB>(&mut acc, source, w, b0, 0, 0);
    finish(acc, w, b0, epilogue)
}

/// Bias + epilogue on a register tile (shared with the 3×3 kernel).
#[inline(always)]
pub(crate) fn finish<const P: usize, const NB: usize>(
    mut acc: [[V; NB]; P],
    w: &ConvWeights,
    b0: usize,
    epilogue: Epilogue,
) -> [[V; NB]; P] {
    let bias: [V; NB] = std::array::from_fn(|j| load(&w.packed_bias2, (b0 + j) * LANES));
    for row in acc.iter_mut() {
        for (v, &b) in row.iter_mut().zip(bias.iter()) {
            *v = with_bias(epilogue, *v, b);
        }
    }
    acc
}

/// `epilogue.apply(sum + bias)` on 16 lanes: the store of every fp32 SIMD convolution.
#[inline(always)]
pub(crate) fn with_bias(epilogue: Epilogue, sum: V, bias: V) -> V {
    match epilogue {
        Epilogue::Relu => (sum + bias).max(V::ZERO),
        Epilogue::Linear => sum + bias,
        Epilogue::ReluAfterOffset(o) => ((sum + bias) + V::splat(o)).max(V::ZERO),
    }
}
