//! bf16 convolutions on AMX tiles (1×1, 3×3, learned upsampling), each with the
//! signature of its fp32 kernel and a scalar reference that emulates it.
//!
//! A tile job computes 32 pixels × 32 output channels (two A blocks × two B
//! blocks, four accumulators) over `steps` K steps of 32 channels; a 3×3 layer's
//! steps run tap by tap (dy, then dx), each over the staged channels. The
//! references sum in that order too, but the tile unit's internal order and
//! rounding are not documented bit for bit (measured: sequential fp32 sums
//! differ in the last bits for ~20 % of outputs), so random data compare within
//! a dot-product bound and multiples of 0.25 compare exactly.

use super::stage::{
    bf16_to_f32, copy_rows, f32_to_bf16, round_pair, round_run, stage_flat, stage_head_taps, stage_rows,
};
use super::tiles::TileScope;
use super::{B_TILE_ELEMENTS, BF16_CHANNELS_PER_STEP, PIXELS_PER_TILE, padded_channels};
use crate::aligned::OnCacheLine;
use crate::{AlignedBuf, Concat, ConvWeights, Epilogue, LANES};
use std::cell::RefCell;
use std::sync::atomic::{AtomicUsize, Ordering};
use wide::f32x16;

/// Pixels of one tile job (two A tiles).
const JOB_PIXELS: usize = 2 * PIXELS_PER_TILE;
/// Jobs that share one pass over the output blocks: their A rows (≤ 8 × 32
/// pixels) stay in L1/L2 while every block pair's B tiles are applied, however
/// large the call (a whole-map 1×1 layer otherwise streams its input once a pair).
const JOBS_PER_CHUNK: usize = 8;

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
                    let nearest = super::bf16_to_f32(f32_to_bf16(w));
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
fn other_bf16_neighbour(w: f32, nearest: f32) -> f32 {
    if nearest == w || nearest == 0.0 || !w.is_finite() {
        return nearest;
    }
    let bits = f32_to_bf16(nearest);
    // One bf16 step away from `nearest`, towards `w`: the magnitude grows when
    // `w` is farther from zero than `nearest`, else shrinks.
    let step = if w.abs() > nearest.abs() { bits + 1 } else { bits - 1 };
    let other = super::bf16_to_f32(step);
    if other.is_finite() { other } else { nearest }
}

thread_local! {
    /// Each thread's staged bf16 rows: grown to the largest call once, then reused,
    /// so a steady-state frame allocates nothing.
    static STAGED: RefCell<AlignedBuf<u16>> = const { RefCell::new(AlignedBuf::new()) };
}

/// The largest staging any thread has needed so far (elements).
static STAGED_HIGH_WATER: AtomicUsize = AtomicUsize::new(0);

fn with_staged<R>(len: usize, f: impl FnOnce(&mut [u16]) -> R) -> R {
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

/// `values` rounded to bf16 (for the references; allocates).
fn rounded_all(values: &[f32]) -> Vec<f32> {
    values.iter().map(|&x| super::bf16_to_f32(f32_to_bf16(x))).collect()
}

/// A copy of `w` with its weights rounded to bf16 (the bias stays fp32, as the
/// kernels add it to the fp32 sums); for the references.
fn rounded_weights(w: &ConvWeights) -> ConvWeights {
    assert!(!w.hwio.is_empty(), "the references need the HWIO layout");
    let bias: Vec<f32> = w.bias2.iter().map(|&b| b / 2.0).collect();
    ConvWeights::new(w.kh, w.kw, w.cin, w.cout, &rounded_all(&w.hwio), &bias)
}

/// Stores the first `min(16, room)` of `values` at `at`: a fixed-size copy when
/// all 16 fit (a variable-length one is a libc call per 64 bytes).
#[inline(always)]
fn store16(out: &mut [f32], at: usize, values: &[f32; 16], room: usize) {
    if room >= LANES {
        let dst: &mut [f32; 16] = (&mut out[at..at + LANES]).try_into().expect("16 lanes");
        *dst = *values;
    } else {
        out[at..at + room].copy_from_slice(&values[..room]);
    }
}

// ---- 1×1 -------------------------------------------------------------------

/// Reference of [`conv1x1_bf16`]: the fp32 reference on inputs and weights
/// rounded to bf16 (each product is then exact, so the sum rounds as the
/// tiles' fp32 accumulation does, in increasing channel order).
pub fn conv1x1_bf16_reference(input: &[f32], pixels: usize, w: &ConvWeights, epilogue: Epilogue, out: &mut [f32]) {
    crate::conv1x1::conv1x1_reference(&rounded_all(input), pixels, &rounded_weights(w), epilogue, out);
}

/// 1×1 convolution on AMX-BF16 (bias and epilogue fused into the tile store).
pub fn conv1x1_bf16(input: &[f32], pixels: usize, w: &ConvWeights, epilogue: Epilogue, out: &mut [f32]) {
    crate::conv1x1::check(input, pixels, w, out);
    let cout = w.cout;
    gemm_1x1(input, pixels, w, epilogue, |p, co, values| {
        store16(out, p * cout + co, values, cout - co);
    });
}

/// Elements of a 1×1 layer's staged input: `pixels` rounded up to whole
/// 32-pixel jobs, each pixel `channels` padded to whole K steps.
pub fn staged_flat_len(pixels: usize, channels: usize) -> usize {
    pixels.div_ceil(JOB_PIXELS) * JOB_PIXELS * padded_channels(channels)
}

/// A 1×1 layer of a chain (the signature layers) on input already staged as
/// [`conv1x1_bf16`] stages it (see [`staged_flat_len`]; pixels past `pixels`
/// may hold anything finite or not, their outputs are dropped), into fp32
/// pixels or, with [`LayerOut::Staged`], straight into the staged input of the
/// next 1×1 layer (padding channels and pixels zero).
pub fn conv1x1_bf16_staged(staged: &[u16], pixels: usize, w: &ConvWeights, epilogue: Epilogue, out: LayerOut) {
    assert_eq!((w.kh, w.kw), (1, 1), "a 1×1 kernel");
    assert!(staged.len() >= staged_flat_len(pixels, w.cin), "staged input covers whole jobs");
    let cout = w.cout;
    match out {
        LayerOut::Map(o) => {
            assert_eq!(o.len(), pixels * cout, "output size");
            gemm_1x1_staged(staged, pixels, w, epilogue, |p, co, values| store16(o, p * cout + co, values, cout - co));
        }
        LayerOut::Staged(o) => {
            let padded = padded_channels(cout);
            assert_eq!(o.len(), staged_flat_len(pixels, cout), "staged output size");
            zero_flat_padding(o, pixels, cout);
            gemm_1x1_tiles(staged, pixels, w, epilogue, |p0, co, n, tiles| {
                store_staged(tiles, n, cout - co, o, |i| (p0 + i) * padded + co);
            });
        }
        LayerOut::Bf16Rows { rows: o, stride } => {
            assert!(
                stride == o.len() && o.len() == pixels * cout,
                "a 1×1 layer's bf16 output is one row of its pixels"
            );
            gemm_1x1_tiles(staged, pixels, w, epilogue, |p0, co, n, tiles| {
                store_staged(tiles, n, cout - co, o, |i| (p0 + i) * cout + co);
            });
        }
    }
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

/// Reference of [`conv1x1_bf16_staged`]: the staged input back in fp32
/// (exact), the bf16 reference, and for a staged output its rounding.
pub fn conv1x1_bf16_staged_reference(
    staged: &[u16],
    pixels: usize,
    w: &ConvWeights,
    epilogue: Epilogue,
    out: LayerOut,
) {
    let input = StagedLayout::Flat.unstage(staged, pixels, w.cin);
    match out {
        LayerOut::Map(o) => conv1x1_bf16_reference(&input, pixels, w, epilogue, o),
        LayerOut::Staged(o) => {
            let mut fp32 = vec![0.0; pixels * w.cout];
            conv1x1_bf16_reference(&input, pixels, w, epilogue, &mut fp32);
            StagedLayout::Flat.stage(&fp32, w.cout, o);
        }
        LayerOut::Bf16Rows { rows: o, stride } => {
            assert!(
                stride == o.len() && o.len() == pixels * w.cout,
                "a 1×1 layer's bf16 output is one row of its pixels"
            );
            let mut fp32 = vec![0.0; pixels * w.cout];
            conv1x1_bf16_reference(&input, pixels, w, epilogue, &mut fp32);
            round_rows(&fp32, pixels * w.cout, o, stride);
        }
    }
}

/// `values` (rows of `row_len`) rounded to bf16 into rows `stride` apart.
fn round_rows(values: &[f32], row_len: usize, out: &mut [u16], stride: usize) {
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
    fn unstage(self, staged: &[u16], pixels: usize, channels: usize) -> Vec<f32> {
        let padded = padded_channels(channels);
        (0..pixels * channels)
            .map(|i| super::bf16_to_f32(staged[self.at(i / channels, padded) + i % channels]))
            .collect()
    }
}

/// Stages `pixels × cin` and hands every finished 16-channel group to `emit(pixel, first channel, values)`.
fn gemm_1x1(
    input: &[f32],
    pixels: usize,
    w: &ConvWeights,
    epilogue: Epilogue,
    emit: impl FnMut(usize, usize, &[f32; 16]),
) {
    let padded = padded_channels(w.cin);
    let pixels_padded = pixels.div_ceil(JOB_PIXELS) * JOB_PIXELS;
    with_staged(pixels_padded * padded, |staged| {
        stage_flat(&Concat::single(input, w.cin), pixels, padded, pixels_padded, staged);
        gemm_1x1_staged(staged, pixels, w, epilogue, emit);
    });
}

/// The tile jobs of a 1×1 layer on a staged input, every finished 16-channel
/// group handed to `emit(pixel, first channel, values)`.
fn gemm_1x1_staged(
    staged: &[u16],
    pixels: usize,
    w: &ConvWeights,
    epilogue: Epilogue,
    mut emit: impl FnMut(usize, usize, &[f32; 16]),
) {
    gemm_1x1_tiles(staged, pixels, w, epilogue, |p0, co, n, tiles| {
        for (j, tile) in tiles.iter().enumerate() {
            tile.for_rows(n, |i, values| emit(p0 + i, co + j * LANES, values));
        }
    });
}

/// The tile jobs of a 1×1 layer on a staged input, the finished tiles of each
/// block pair handed over together: `emit(first pixel, first channel, pixels
/// to keep (≤ 16), the one or two blocks' tiles)`.
fn gemm_1x1_tiles(
    staged: &[u16],
    pixels: usize,
    w: &ConvWeights,
    epilogue: Epilogue,
    mut emit: impl FnMut(usize, usize, usize, &[Finished]),
) {
    let padded = padded_channels(w.cin);
    let pixels_padded = pixels.div_ceil(JOB_PIXELS) * JOB_PIXELS;
    let steps = padded / BF16_CHANNELS_PER_STEP;
    let jobs = Jobs { w, steps, a_stride: padded, epilogue };
    let scope = TileScope::begin();
    jobs.run(
        &scope,
        staged,
        pixels_padded / JOB_PIXELS,
        |job, s| job * JOB_PIXELS * padded + s * BF16_CHANNELS_PER_STEP,
        |job, p0, co, tiles| {
            let p0 = job * JOB_PIXELS + p0;
            emit(p0, co, pixels.saturating_sub(p0).min(PIXELS_PER_TILE), tiles);
        },
    );
}

// ---- learned upsampling ----------------------------------------------------

/// Reference of [`conv1x1_depth_to_space_bf16`]: the fp32 reference on
/// inputs and weights rounded to bf16.
pub fn conv1x1_depth_to_space_bf16_reference(
    input_rows: &[f32],
    width: usize,
    w: &ConvWeights,
    epilogue: Epilogue,
    out_rows: &mut [f32],
) {
    crate::shuffle::conv1x1_depth_to_space_reference(
        &rounded_all(input_rows),
        width,
        &rounded_weights(w),
        epilogue,
        out_rows,
    );
}

/// Learned upsampling on AMX-BF16: the 1×1 tiles stored straight into the shuffled layout.
pub fn conv1x1_depth_to_space_bf16(
    input_rows: &[f32],
    width: usize,
    w: &ConvWeights,
    epilogue: Epilogue,
    out_rows: &mut [f32],
) {
    let (rows, _) = crate::shuffle::check(input_rows, width, w, out_rows);
    let (cout, n) = (w.cout, w.cout / 4);
    gemm_1x1(input_rows, rows * width, w, epilogue, |p, co, values| {
        let lanes = (cout - co).min(LANES);
        if n % LANES == 0 {
            let at = crate::shuffle::target(p, co, width, n);
            store16(out_rows, at, values, LANES);
        } else {
            for (l, &v) in values.iter().enumerate().take(lanes) {
                out_rows[crate::shuffle::target(p, co + l, width, n)] = v;
            }
        }
    });
}

// ---- 3×3 -------------------------------------------------------------------

/// Reference of [`conv3x3_bf16`]: the fp32 contract of `conv3x3` (its
/// reference) on inputs and weights rounded to bf16, summed in fp32 tap by tap,
/// channel by channel.
pub fn conv3x3_bf16_reference(
    src: Concat,
    height: usize,
    width: usize,
    w: &ConvWeights,
    epilogue: Epilogue,
    out_rows: &mut [f32],
    row0: usize,
) {
    let (first, second) = (rounded_all(src.first), rounded_all(src.second));
    let src = Concat::pair(&first, src.first_channels, &second, src.second_channels);
    crate::conv3x3::conv3x3_reference(src, height, width, &rounded_weights(w), epilogue, out_rows, row0);
}

/// Reference of [`conv3x3_bf16_to_staged`]: the bf16 reference's rows, rounded
/// to bf16 and laid out as staged rows.
pub fn conv3x3_bf16_to_staged_reference(
    src: Concat,
    height: usize,
    width: usize,
    w: &ConvWeights,
    epilogue: Epilogue,
    out: &mut [u16],
    row0: usize,
) {
    let rows = check_staged_out(width, w, out);
    let mut map = vec![0.0; rows * width * w.cout];
    conv3x3_bf16_reference(src, height, width, w, epilogue, &mut map, row0);
    StagedLayout::Rows { width }.stage(&map, w.cout, out);
}

/// Reference of [`conv3x3_bf16_staged`]: the staged rows back in fp32 (exact)
/// as a map of `rows + 2` rows, the bf16 reference on its inner rows.
pub fn conv3x3_bf16_staged_reference(staged: &[u16], width: usize, w: &ConvWeights, epilogue: Epilogue, out: LayerOut) {
    let rows = check_staged_in(staged, width, w, &out);
    let layout = StagedLayout::Rows { width };
    let map = layout.unstage(staged, (rows + 2) * width, w.cin);
    let src = Concat::single(&map, w.cin);
    match out {
        LayerOut::Map(o) => conv3x3_bf16_reference(src, rows + 2, width, w, epilogue, o, 1),
        LayerOut::Staged(o) => {
            let mut fp32 = vec![0.0; rows * width * w.cout];
            conv3x3_bf16_reference(src, rows + 2, width, w, epilogue, &mut fp32, 1);
            layout.stage(&fp32, w.cout, o);
        }
        LayerOut::Bf16Rows { rows: o, stride } => {
            let mut fp32 = vec![0.0; rows * width * w.cout];
            conv3x3_bf16_reference(src, rows + 2, width, w, epilogue, &mut fp32, 1);
            round_rows(&fp32, width * w.cout, o, stride);
        }
    }
}

/// 3×3 convolution on AMX-BF16: the rows it reads are staged once per call
/// (so a driver should hand it bands of several rows), then each tap is a
/// strided tile load; zero padding comes from the staged zero border.
pub fn conv3x3_bf16(
    src: Concat,
    height: usize,
    width: usize,
    w: &ConvWeights,
    epilogue: Epilogue,
    out_rows: &mut [f32],
    row0: usize,
) {
    let rows = crate::conv3x3::check(&src, height, width, w, out_rows, row0);
    conv3x3_staging(src, Body::FromSrc, height, width, w, epilogue, LayerOut::Map(out_rows), rows, row0);
}

/// As [`conv3x3_bf16`] into [`LayerOut::Bf16Rows`]: the output rows rounded
/// to bf16, plain `[pixel][cout]` rows `stride` apart (a chain's last layer
/// storing a bf16 map when its input is an fp32 window, not staged rows).
#[allow(clippy::too_many_arguments)]
pub fn conv3x3_bf16_to_bf16_rows(
    src: Concat,
    height: usize,
    width: usize,
    w: &ConvWeights,
    epilogue: Epilogue,
    out: &mut [u16],
    stride: usize,
    row0: usize,
) {
    crate::conv3x3::check(&src, height, width, w, &[], 0);
    let rows = LayerOut::bf16_rows(out, stride, width, w.cout);
    assert!(row0 + rows <= height, "rows inside the map");
    conv3x3_staging(
        src,
        Body::FromSrc,
        height,
        width,
        w,
        epilogue,
        LayerOut::Bf16Rows { rows: out, stride },
        rows,
        row0,
    );
}

/// Reference of [`conv3x3_bf16_to_bf16_rows`]: the bf16 reference, rounded.
#[allow(clippy::too_many_arguments)]
pub fn conv3x3_bf16_to_bf16_rows_reference(
    src: Concat,
    height: usize,
    width: usize,
    w: &ConvWeights,
    epilogue: Epilogue,
    out: &mut [u16],
    stride: usize,
    row0: usize,
) {
    let rows = LayerOut::bf16_rows(out, stride, width, w.cout);
    let mut map = vec![0.0; rows * width * w.cout];
    conv3x3_bf16_reference(src, height, width, w, epilogue, &mut map, row0);
    round_rows(&map, width * w.cout, out, stride);
}

/// As [`conv3x3_bf16`], but the output rows stay bf16 for the next 3×3 layer of
/// a chain: they go to `out` in the staged layout that layer's tiles read
/// ([`staged_row_len`]`(width, cout)` elements a row; border columns and the
/// channels past `cout` zero), so it needs no staging and its input takes half
/// the bytes.
pub fn conv3x3_bf16_to_staged(
    src: Concat,
    height: usize,
    width: usize,
    w: &ConvWeights,
    epilogue: Epilogue,
    out: &mut [u16],
    row0: usize,
) {
    let rows = check_staged_out(width, w, out);
    assert!(row0 + rows <= height, "rows inside the map");
    // The input's shapes (no fp32 output rows to check).
    crate::conv3x3::check(&src, height, width, w, &[], 0);
    conv3x3_staging(src, Body::FromSrc, height, width, w, epilogue, LayerOut::Staged(out), rows, row0);
}

/// As [`conv3x3_bf16_to_staged`] for a head layer (`cin` = 32 + 1…3) whose 32
/// body channels are already bf16: `head` holds the head channels (fp32,
/// `width × (cin − 32)` a row, rounded as staging rounds), `body` the body
/// (map row `y` at `y · body_stride`, `width × 32` values, copied as they
/// are) — e.g. cenc's `[lrl, signature]` with the signature stored as bf16.
#[allow(clippy::too_many_arguments)]
pub fn conv3x3_bf16_to_staged_bf16_body(
    head: &[f32],
    body: &[u16],
    body_stride: usize,
    height: usize,
    width: usize,
    w: &ConvWeights,
    epilogue: Epilogue,
    out: &mut [u16],
    row0: usize,
) {
    let head_channels = head_channels(w).expect("a head layer: 32 body channels and 1 to 3 head channels");
    let rows = check_staged_out(width, w, out);
    assert!(row0 + rows <= height, "rows inside the map");
    assert_eq!(head.len(), height * width * head_channels, "head map size");
    assert!(body_stride >= width * BF16_CHANNELS_PER_STEP, "body rows hold 32 channels a pixel");
    assert!(height == 0 || body.len() >= (height - 1) * body_stride + width * BF16_CHANNELS_PER_STEP, "body map size");
    let src = Concat::single(head, head_channels);
    let body = Body::Bf16 { rows: body, stride: body_stride };
    conv3x3_staging(src, body, height, width, w, epilogue, LayerOut::Staged(out), rows, row0);
}

/// Reference of [`conv3x3_bf16_to_staged_bf16_body`]: the body widened to
/// fp32 (exactly), then [`conv3x3_bf16_to_staged_reference`] on `[head, body]`.
#[allow(clippy::too_many_arguments)]
pub fn conv3x3_bf16_to_staged_bf16_body_reference(
    head: &[f32],
    body: &[u16],
    body_stride: usize,
    height: usize,
    width: usize,
    w: &ConvWeights,
    epilogue: Epilogue,
    out: &mut [u16],
    row0: usize,
) {
    let head_channels = head_channels(w).expect("a head layer: 32 body channels and 1 to 3 head channels");
    let row = width * BF16_CHANNELS_PER_STEP;
    let widened: Vec<f32> = (0..height)
        .flat_map(|y| body[y * body_stride..y * body_stride + row].iter().map(|&h| bf16_to_f32(h)))
        .collect();
    let src = Concat::pair(head, head_channels, &widened, BF16_CHANNELS_PER_STEP);
    conv3x3_bf16_to_staged_reference(src, height, width, w, epilogue, out, row0);
}

/// A 3×3 layer whose input is already staged (the output of
/// [`conv3x3_bf16_to_staged`]): `staged` holds the `rows + 2` map rows around
/// the output rows, zero rows standing for rows outside the map, plus one more
/// readable row (any values) when `rows` is odd; output as fp32 rows or staged.
pub fn conv3x3_bf16_staged(staged: &[u16], width: usize, w: &ConvWeights, epilogue: Epilogue, mut out: LayerOut) {
    let rows = check_staged_in(staged, width, w, &out);
    let padded = padded_channels(w.cin);
    let (columns, groups16) = (staged_columns(width), width.div_ceil(PIXELS_PER_TILE));
    let jobs = Jobs { w, steps: 9 * (padded / BF16_CHANNELS_PER_STEP), a_stride: padded, epilogue };
    let scope = TileScope::begin();
    let base = |job: usize| (2 * (job / groups16) * columns + (job % groups16) * PIXELS_PER_TILE) * padded;
    let emit = row_pair_emitter(&mut out, rows, width, w.cout, groups16);
    jobs.run_row_pairs(&scope, staged, rows.div_ceil(2) * groups16, base, columns * padded, None, emit);
}

/// Where a layer of a chain writes: fp32 values of the map, or bf16 in the
/// staged layout the next layer reads — staged rows ([`staged_row_len`]) after
/// a 3×3 layer, pixel rows of padded channels ([`staged_flat_len`]) after a 1×1.
pub enum LayerOut<'a> {
    Map(&'a mut [f32]),
    Staged(&'a mut [u16]),
    /// The map's values rounded to bf16 (as [`super::f32_to_bf16`]), pixel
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
    fn bf16_rows(rows: &[u16], stride: usize, width: usize, cout: usize) -> usize {
        assert!(stride >= width * cout && stride > 0, "a bf16 row holds width × cout values");
        assert!(rows.len().is_multiple_of(stride), "bf16 output is whole rows");
        rows.len() / stride
    }
}

/// Staged pixels a row: the pixels in whole 32-pixel groups, plus a zero column each side.
fn staged_columns(width: usize) -> usize {
    width.div_ceil(JOB_PIXELS) * JOB_PIXELS + 2
}

/// Elements of one staged row of a `width`-pixel, `channels`-channel map
/// (column `x + 1` holds pixel `x`, channels padded to whole K steps).
pub fn staged_row_len(width: usize, channels: usize) -> usize {
    staged_columns(width) * padded_channels(channels)
}

fn check_staged_out(width: usize, w: &ConvWeights, out: &[u16]) -> usize {
    assert_eq!((w.kh, w.kw), (3, 3), "a 3×3 kernel");
    let row_len = staged_row_len(width, w.cout);
    assert!(width > 0 && out.len().is_multiple_of(row_len), "output is whole staged rows");
    out.len() / row_len
}

fn check_staged_in(staged: &[u16], width: usize, w: &ConvWeights, out: &LayerOut) -> usize {
    assert!(head_channels(w).is_none() && (w.kh, w.kw) == (3, 3), "a 3×3 layer without a head");
    let rows = match out {
        LayerOut::Map(o) => {
            assert!(width > 0 && o.len().is_multiple_of(width * w.cout), "output is whole rows");
            o.len() / (width * w.cout)
        }
        LayerOut::Staged(o) => check_staged_out(width, w, o),
        LayerOut::Bf16Rows { rows, stride } => LayerOut::bf16_rows(rows, *stride, width, w.cout),
    };
    let needed = (rows + 2 + rows % 2) * staged_row_len(width, w.cin);
    assert!(staged.len() >= needed, "staged input holds the rows around the output (and a spare for odd rows)");
    rows
}

/// The emitter of a row-pair job's finished tiles into `out`: fp32 stores, or
/// bf16 into the staged layout (whose border columns and padding channels it
/// zeroes first).
fn row_pair_emitter<'o>(
    out: &'o mut LayerOut,
    rows: usize,
    width: usize,
    cout: usize,
    groups16: usize,
) -> impl FnMut(usize, usize, usize, &[Finished]) + 'o {
    if let LayerOut::Staged(staged) = out {
        let (columns, padded) = (staged_columns(width), padded_channels(cout));
        for row in staged.chunks_exact_mut(columns * padded) {
            row[..padded].fill(0);
            row[(width + 1) * padded..].fill(0);
            if cout < padded {
                for pixel in row[padded..(width + 1) * padded].chunks_exact_mut(padded) {
                    pixel[cout..].fill(0);
                }
            }
        }
    }
    move |job: usize, half: usize, co: usize, tiles: &[Finished]| {
        let (r, x0) = (2 * (job / groups16) + half, (job % groups16) * PIXELS_PER_TILE);
        if r >= rows {
            return;
        }
        match out {
            LayerOut::Map(o) => {
                for (j, tile) in tiles.iter().enumerate() {
                    let c = co + j * LANES;
                    let base = (r * width + x0) * cout + c;
                    tile.for_rows(width - x0, |i, values| store16(o, base + i * cout, values, cout - c));
                }
            }
            LayerOut::Staged(o) => {
                let padded = padded_channels(cout);
                let base = (r * staged_columns(width) + x0 + 1) * padded + co;
                store_staged(tiles, width - x0, cout - co, o, |i| base + i * padded);
            }
            LayerOut::Bf16Rows { rows: o, stride } => {
                let base = r * *stride + x0 * cout + co;
                store_staged(tiles, width - x0, cout - co, o, |i| base + i * cout);
            }
        }
    }
}

/// Stores the finished tiles of a block pair (`tiles`: one or two blocks from
/// the same first channel, `channels` of the layer's outputs from there on)
/// rounded to bf16, pixel `i < n` at `o[at(i)..]`: with two whole blocks each
/// pixel's 32 channels in one `vcvtne2ps2bf16` and one 64-byte store, else
/// block by block — only the layer's channels, so padding channels stay zero.
#[inline(always)]
fn store_staged(tiles: &[Finished], n: usize, channels: usize, o: &mut [u16], at: impl Fn(usize) -> usize) {
    match tiles {
        [a, b] if channels >= 2 * LANES => Finished::for_row_pairs([a, b], n, |i, low, high| {
            let at = at(i);
            round_pair(low, high, &mut o[at..at + 2 * LANES]);
        }),
        _ => {
            for (j, tile) in tiles.iter().enumerate() {
                let lanes = (channels - j * LANES).min(LANES);
                tile.for_rows(n, |i, values| {
                    let at = at(i) + j * LANES;
                    round_run(&values[..lanes], &mut o[at..at + lanes]);
                });
            }
        }
    }
}

/// Where a head layer's 32 body channels come from: `src` past its head
/// channels (staged, i.e. rounded), or a bf16 map copied as it is (rows
/// `stride` elements apart, `width × 32` values each).
#[derive(Clone, Copy)]
enum Body<'a> {
    FromSrc,
    Bf16 { rows: &'a [u16], stride: usize },
}

/// The staging 3×3 kernel over `rows` output rows, into either output.
#[allow(clippy::too_many_arguments)]
fn conv3x3_staging(
    src: Concat,
    body_src: Body,
    height: usize,
    width: usize,
    w: &ConvWeights,
    epilogue: Epilogue,
    mut out: LayerOut,
    rows: usize,
    row0: usize,
) {
    let columns = staged_columns(width);
    // Jobs of 16 pixels × 2 output rows; an odd last row reads one extra zero row.
    let (pairs, groups16) = (rows.div_ceil(2), width.div_ceil(PIXELS_PER_TILE));
    let emit_pair = row_pair_emitter(&mut out, rows, width, w.cout, groups16);
    let pair_base =
        |job: usize, padded: usize| (2 * (job / groups16) * columns + (job % groups16) * PIXELS_PER_TILE) * padded;
    if let Some(head) = head_channels(w) {
        // Step 0: the head channels of all nine taps, im2col'd; steps 1..=9: the 32 body channels, tap by tap.
        let row_len = columns * BF16_CHANNELS_PER_STEP;
        let body_len = (2 * pairs + 2) * row_len;
        let taps_columns = columns - 2;
        let taps_len = 2 * pairs * taps_columns * BF16_CHANNELS_PER_STEP;
        let head_rows_len = (rows + 2) * (width + 2) * head;
        with_staged(body_len + taps_len + head_rows_len, |staged| {
            let (body, rest) = staged.split_at_mut(body_len);
            let (taps, head_rows) = rest.split_at_mut(taps_len);
            match body_src {
                Body::FromSrc => {
                    stage_rows(&src, head, height, width, row0, rows, BF16_CHANNELS_PER_STEP, columns, body)
                }
                Body::Bf16 { rows: map, stride } => copy_rows(map, stride, height, width, row0, rows, columns, body),
            }
            body[(rows + 2) * row_len..].fill(0);
            stage_head_taps(&src, head, height, width, row0, rows, taps_columns, taps, head_rows);
            taps[rows * taps_columns * BF16_CHANNELS_PER_STEP..].fill(0);
            let jobs = Jobs { w, steps: 10, a_stride: BF16_CHANNELS_PER_STEP, epilogue };
            let scope = TileScope::begin();
            let head_at = |job: usize| {
                body_len
                    + (2 * (job / groups16) * taps_columns + (job % groups16) * PIXELS_PER_TILE)
                        * BF16_CHANNELS_PER_STEP
            };
            jobs.run_row_pairs(
                &scope,
                staged,
                pairs * groups16,
                |job| pair_base(job, BF16_CHANNELS_PER_STEP),
                row_len,
                Some((&head_at, taps_columns * BF16_CHANNELS_PER_STEP)),
                emit_pair,
            );
        });
        return;
    }
    assert!(matches!(body_src, Body::FromSrc), "a bf16 body belongs to a head layer");
    let padded = padded_channels(w.cin);
    let row_len = columns * padded;
    with_staged((2 * pairs + 2) * row_len, |staged| {
        stage_rows(&src, 0, height, width, row0, rows, padded, columns, staged);
        staged[(rows + 2) * row_len..].fill(0);
        let jobs = Jobs { w, steps: 9 * (padded / BF16_CHANNELS_PER_STEP), a_stride: padded, epilogue };
        let scope = TileScope::begin();
        jobs.run_row_pairs(&scope, staged, pairs * groups16, |job| pair_base(job, padded), row_len, None, emit_pair);
    });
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

// ---- the tile job ----------------------------------------------------------

/// One K step's products for all four accumulators: A tiles already in
/// registers `$first` (accumulators 0, 2) and `$second` (1, 3) times the B tile
/// of the first block at `$b` (tmm6) and, when `$two`, of the second block at
/// `$b + $next` (tmm7). Needs a live `TileScope` and in-bounds B tiles.
#[cfg(target_arch = "x86_64")]
macro_rules! times_b {
    ($first:literal, $second:literal, $b:expr, $next:expr, $two:expr) => {{
        let b = $b;
        tile!(load 6, b, 64usize);
        tile!(bf16 0 += $first * 6);
        tile!(bf16 1 += $second * 6);
        if $two {
            tile!(load 7, b.add($next), 64usize);
            tile!(bf16 2 += $first * 7);
            tile!(bf16 3 += $second * 7);
        }
    }};
}

/// Stores accumulators tmm0, tmm1 (and tmm2, tmm3 when `two_blocks`) into `acc`.
///
/// # Safety
/// After a job has accumulated into those tiles.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn store_accumulators(_tiles: &TileScope, acc: &mut [[f32; 256]; 4], two_blocks: bool) {
    use super::tiles::tile;
    for (t, out) in acc.iter_mut().enumerate() {
        let p = out.as_mut_ptr();
        // SAFETY: each `out` is 1 KB = 16 rows × 64 bytes; the caller holds the scope.
        unsafe {
            match t {
                0 => tile!(store 0, p, 64usize),
                1 => tile!(store 1, p, 64usize),
                2 if two_blocks => tile!(store 2, p, 64usize),
                3 if two_blocks => tile!(store 3, p, 64usize),
                _ => {}
            }
        }
    }
}

#[cfg(not(target_arch = "x86_64"))]
unsafe fn store_accumulators(_tiles: &TileScope, _acc: &mut [[f32; 256]; 4], _two_blocks: bool) {
    unreachable!("TileScope::begin refuses to start without AMX")
}

/// One stored accumulator tile (16 pixels × 16 outputs) whose bias and
/// epilogue are applied row by row as its consumer stores it: each finished
/// row goes from registers to its destination, not back through the tile
/// buffer (`microbench`, one core: a 1×1 192 → 192 layer 286 → 321 GMAC/s).
#[derive(Clone, Copy)]
struct Finished<'t> {
    tile: &'t [[f32; 16]; 16],
    bias: f32x16,
    epilogue: Epilogue,
}

impl Finished<'_> {
    /// Hands the finished outputs of pixels `0 .. min(n, 16)` to `store(pixel, values)`.
    #[inline(always)]
    fn for_rows(&self, n: usize, mut store: impl FnMut(usize, &[f32; 16])) {
        Finished::rows_of([self], n, |i, [v]| store(i, &v.to_array()));
    }

    /// As [`Finished::for_rows`] for the tiles of two adjacent output blocks
    /// (same pixels, same epilogue): `store(pixel, first block's 16 values,
    /// second block's)`, so that a consumer can round the 32 channels to bf16
    /// with one `vcvtne2ps2bf16` and one 64-byte store.
    #[inline(always)]
    fn for_row_pairs(pair: [&Finished; 2], n: usize, mut store: impl FnMut(usize, f32x16, f32x16)) {
        Finished::rows_of(pair, n, |i, [low, high]| store(i, low, high));
    }

    /// Pixel by pixel (`0 .. min(n, 16)`), the finished rows of `N` tiles of the
    /// same pixels and epilogue; the epilogue is chosen once, outside the loop.
    #[inline(always)]
    fn rows_of<const N: usize>(tiles: [&Finished; N], n: usize, mut store: impl FnMut(usize, [f32x16; N])) {
        #[inline(always)]
        fn each<const N: usize>(
            tiles: [&Finished; N],
            n: usize,
            f: impl Fn(f32x16) -> f32x16,
            store: &mut impl FnMut(usize, [f32x16; N]),
        ) {
            for i in 0..n.min(PIXELS_PER_TILE) {
                store(i, tiles.map(|t| f(f32x16::from(t.tile[i]) + t.bias)));
            }
        }
        match tiles[0].epilogue {
            Epilogue::Relu => each(tiles, n, |v| v.max(f32x16::ZERO), &mut store),
            Epilogue::Linear => each(tiles, n, |v| v, &mut store),
            Epilogue::ReluAfterOffset(o) => each(tiles, n, |v| (v + f32x16::splat(o)).max(f32x16::ZERO), &mut store),
        }
    }
}

/// What every tile job of one call shares.
struct Jobs<'a> {
    w: &'a ConvWeights,
    /// K steps of 32 channels (taps × steps per tap).
    steps: usize,
    /// Staged elements between consecutive pixels (A rows).
    a_stride: usize,
    epilogue: Epilogue,
}

impl Jobs<'_> {
    /// `jobs` tile jobs of 32 pixels × all output channels. K step `s` of job
    /// `j` reads its first pixel's 32 channels at `a[at(j, s)]` and the next
    /// pixels every `a_stride` elements (`at` increases with `j` for every `s`);
    /// `emit(job, first pixel in job (0 or 16), first channel, 16 pixels × 16
    /// finished values)` receives every result. Output blocks are the outer
    /// loop, so a block pair's B tiles stay in L1 across all jobs.
    #[inline(always)]
    fn run(
        &self,
        tiles: &TileScope,
        a: &[u16],
        jobs: usize,
        at: impl Fn(usize, usize) -> usize,
        mut emit: impl FnMut(usize, usize, usize, &[Finished]),
    ) {
        if jobs == 0 {
            return;
        }
        // Every A row the last job reads, at every step: its second block's last pixel, 32 channels.
        let last_start = (0..self.steps).map(|s| at(jobs - 1, s)).max().unwrap_or(0);
        let a_end = last_start + (JOB_PIXELS - 1) * self.a_stride + BF16_CHANNELS_PER_STEP;
        assert!(a_end <= a.len(), "staged input covers the jobs");
        let half_pixels = |half: usize| half * PIXELS_PER_TILE;
        self.run_with(
            tiles,
            jobs,
            |job, b, next_block, two| {
                // SAFETY: A loads read rows `at(job, s) + (16·i + r)·a_stride .. + 32`
                // elements, all below `a_end <= a.len()` (asserted for the last job,
                // every step; `at` increases with the job); `run_with` vouches for B.
                unsafe { self.accumulate(a.as_ptr(), &|s| at(job, s), b, next_block, two) }
            },
            |job, half, co, tiles| emit(job, half_pixels(half), co, tiles),
        );
    }

    /// The frame of every call: chunks of jobs, block pairs, then each job's
    /// `accumulate(job, B tiles of the pair's first block, elements to the
    /// second block's, two blocks?)` into the accumulator tiles and the
    /// epilogue; `emit(job, half (accumulator tile 0 or 1 of a block), first
    /// channel, the tiles of the pair's one or two blocks)`. Each job's
    /// epilogue runs while the tile unit accumulates the next job: its
    /// products are issued, then the previous job's stored sums are emitted,
    /// then its own tiles are stored (one buffer: the emit reads it first).
    #[inline(always)]
    fn run_with(
        &self,
        tiles: &TileScope,
        jobs: usize,
        accumulate: impl Fn(usize, *const u16, usize, bool),
        mut emit: impl FnMut(usize, usize, usize, &[Finished]),
    ) {
        let w = self.w;
        assert!(!w.tiles.is_empty(), "AMX kernel without packed tiles (call ConvWeights::pack_tiles)");
        let blocks = w.blocks();
        let tiles_per_block = self.steps * B_TILE_ELEMENTS;
        assert_eq!(w.tiles.len(), blocks * tiles_per_block, "packed tiles match the layer");
        let mut acc = OnCacheLine([[0.0f32; 256]; 4]);
        // The job whose sums `acc` holds: (job, first block, two blocks?, biases).
        let mut stored: Option<(usize, usize, bool, [f32x16; 2])> = None;
        let mut finish = |acc: &[[f32; 256]; 4], (job, b0, two, bias): (usize, usize, bool, [f32x16; 2])| {
            for half in 0..2 {
                let tiles: [Finished; 2] = std::array::from_fn(|j| Finished {
                    tile: bytemuck::cast_ref(&acc[2 * j + half]),
                    bias: bias[j],
                    epilogue: self.epilogue,
                });
                emit(job, half, b0 * LANES, &tiles[..1 + usize::from(two)]);
            }
        };
        for chunk in (0..jobs).step_by(JOBS_PER_CHUNK) {
            for b0 in (0..blocks).step_by(2) {
                let two = b0 + 1 < blocks;
                let bias: [f32x16; 2] = std::array::from_fn(|j| {
                    let co = (b0 + j).min(blocks - 1) * LANES;
                    f32x16::from(<[f32; 16]>::try_from(&w.packed_bias2[co..co + LANES]).expect("16 lanes"))
                });
                // B tiles of blocks b0 (and b0 + 1 when `two`): inside `w.tiles` (length asserted).
                let b = w.tiles[b0 * tiles_per_block..].as_ptr();
                for job in chunk..(chunk + JOBS_PER_CHUNK).min(jobs) {
                    // The live TileScope `tiles` configures the tiles `accumulate` uses.
                    accumulate(job, b, tiles_per_block, two);
                    if let Some(previous) = stored {
                        finish(&acc.0, previous);
                    }
                    // SAFETY: the scope is live and the accumulator tiles hold this job's sums.
                    unsafe { store_accumulators(tiles, &mut acc.0, two) };
                    stored = Some((job, b0, two, bias));
                }
            }
        }
        if let Some(previous) = stored {
            finish(&acc.0, previous);
        }
    }

    /// As [`Jobs::run`] for a 3×3 layer, each job 16 pixels of *two* output
    /// rows: staged rows `r .. r + 4` feed both rows, so the A tile of tap row
    /// `dy + 1` of the first output row is reloaded as tap row `dy` of the
    /// second only once — 4 A loads for 12 multiply-accumulates a (dx, step),
    /// against 6 with jobs along a row (the tile unit is load-bound here).
    /// Job `j`'s top-left staged pixel is `a[base(j)]`; staged rows are `row`
    /// elements apart; `emit(job, output row in pair (0 or 1), first channel,
    /// the tiles of the pair's one or two blocks)`.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn run_row_pairs(
        &self,
        tiles: &TileScope,
        a: &[u16],
        jobs: usize,
        base: impl Fn(usize) -> usize,
        row: usize,
        head: Option<(&dyn Fn(usize) -> usize, usize)>,
        emit: impl FnMut(usize, usize, usize, &[Finished]),
    ) {
        if jobs == 0 {
            return;
        }
        let head_steps = usize::from(head.is_some());
        let per_tap = (self.steps - head_steps) / 9;
        if let Some((head_at, head_row)) = head {
            let end = head_at(jobs - 1) + head_row + (PIXELS_PER_TILE - 1) * self.a_stride + BF16_CHANNELS_PER_STEP;
            assert!(end <= a.len(), "staged head taps cover the row pairs");
        }
        // The last job's furthest A row: staged row r + 3, tap dx = 2, last step, 16th pixel.
        let a_end = base(jobs - 1)
            + 3 * row
            + 2 * self.a_stride
            + (per_tap - 1) * BF16_CHANNELS_PER_STEP
            + (PIXELS_PER_TILE - 1) * self.a_stride
            + BF16_CHANNELS_PER_STEP;
        assert!(a_end <= a.len(), "staged input covers the row pairs");
        self.run_with(
            tiles,
            jobs,
            |job, b, next_block, two| {
                // SAFETY: every A row read is below `a_end <= a.len()` (asserted
                // for the last job; `base` increases with the job); `run_with`
                // vouches for B.
                unsafe {
                    let head = head.map(|(at, head_row)| (a.as_ptr().add(at(job)), head_row));
                    self.accumulate_row_pair(a.as_ptr().add(base(job)), row, head, per_tap, b, next_block, two)
                }
            },
            emit,
        );
    }

    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    unsafe fn accumulate(
        &self,
        a: *const u16,
        offset: &impl Fn(usize) -> usize,
        b: *const u16,
        next_block: usize,
        two_blocks: bool,
    ) {
        use super::tiles::tile;
        let a_bytes = self.a_stride * 2;
        let second = PIXELS_PER_TILE * self.a_stride;
        // SAFETY: the caller's contract (see `run`).
        unsafe {
            tile!(zero 0);
            tile!(zero 1);
            tile!(zero 2);
            tile!(zero 3);
            for s in 0..self.steps {
                let pa = a.add(offset(s));
                let pb = b.add(s * B_TILE_ELEMENTS);
                tile!(load 4, pa, a_bytes);
                tile!(load 5, pa.add(second), a_bytes);
                times_b!(4, 5, pb, next_block, two_blocks);
            }
        }
    }

    /// Two output rows × 16 pixels: accumulators tmm0/tmm2 (row 0, blocks
    /// 0/1) and tmm1/tmm3 (row 1); A tiles tmm4/tmm5 alternate between staged
    /// rows, B tiles tmm6/tmm7. Sums run dx, then the step's channels, then dy.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn accumulate_row_pair(
        &self,
        a: *const u16,
        row: usize,
        head: Option<(*const u16, usize)>,
        per_tap: usize,
        b: *const u16,
        next_block: usize,
        two_blocks: bool,
    ) {
        use super::tiles::tile;
        let a_bytes = self.a_stride * 2;
        // SAFETY: the caller's contract (see `run_row_pairs`); B tiles
        // `((dy·3 + dx)·per_tap + k)·512` are inside the pair's blocks.
        unsafe {
            tile!(zero 0);
            tile!(zero 1);
            tile!(zero 2);
            tile!(zero 3);
            // K step 0 of an input with a head: each output row's own im2col'd tile.
            if let Some((pa, head_row)) = head {
                tile!(load 4, pa, a_bytes);
                tile!(load 5, pa.add(head_row), a_bytes);
                times_b!(4, 5, b, next_block, two_blocks);
            }
            let b = b.add(usize::from(head.is_some()) * B_TILE_ELEMENTS);
            for dx in 0..3 {
                for k in 0..per_tap {
                    let pa = a.add(dx * self.a_stride + k * BF16_CHANNELS_PER_STEP);
                    let pb = |dy: usize| b.add(((dy * 3 + dx) * per_tap + k) * B_TILE_ELEMENTS);
                    tile!(load 4, pa, a_bytes);
                    tile!(load 5, pa.add(row), a_bytes);
                    // dy = 0: row 0 reads staged row 0 (tmm4), row 1 staged row 1 (tmm5).
                    times_b!(4, 5, pb(0), next_block, two_blocks);
                    // dy = 1: staged rows 1 (tmm5) and 2 (now tmm4).
                    tile!(load 4, pa.add(2 * row), a_bytes);
                    times_b!(5, 4, pb(1), next_block, two_blocks);
                    // dy = 2: staged rows 2 (tmm4) and 3 (now tmm5).
                    tile!(load 5, pa.add(3 * row), a_bytes);
                    times_b!(4, 5, pb(2), next_block, two_blocks);
                }
            }
        }
    }

    #[cfg(not(target_arch = "x86_64"))]
    #[allow(clippy::too_many_arguments)]
    unsafe fn accumulate_row_pair(
        &self,
        _a: *const u16,
        _row: usize,
        _head: Option<(*const u16, usize)>,
        _per_tap: usize,
        _b: *const u16,
        _next_block: usize,
        _two_blocks: bool,
    ) {
        unreachable!("TileScope::begin refuses to start without AMX")
    }

    #[cfg(not(target_arch = "x86_64"))]
    unsafe fn accumulate(
        &self,
        _a: *const u16,
        _offset: &impl Fn(usize) -> usize,
        _b: *const u16,
        _next_block: usize,
        _two_blocks: bool,
    ) {
        unreachable!("TileScope::begin refuses to start without AMX")
    }
}
