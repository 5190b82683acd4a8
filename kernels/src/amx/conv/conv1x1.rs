//! 1×1 layers and the learned upsampling on AMX tiles, with their references.

use super::jobs::{Finished, Jobs, store_staged, store16};
use super::pack::{rounded_all, rounded_weights};
use crate::amx::layout::{
    JOB_PIXELS, LayerOut, StagedLayout, round_rows, staged_flat_len, with_staged, zero_flat_padding,
};
use crate::amx::stage::stage_flat;
use crate::amx::tiles::TileScope;
use crate::amx::{BF16_CHANNELS_PER_STEP, PIXELS_PER_TILE, padded_channels};
use crate::{Concat, ConvWeights, Epilogue, LANES};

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

/// Stages `pixels × cin` and hands every finished 16-channel group to `emit(pixel, first channel, values)`.
pub(super) fn gemm_1x1(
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
pub(super) fn gemm_1x1_staged(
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
pub(super) fn gemm_1x1_tiles(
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
