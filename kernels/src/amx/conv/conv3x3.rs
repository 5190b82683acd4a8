//! 3×3 layers on AMX tiles (rows staged once, every tap a strided tile load), with their references.

use super::jobs::{Finished, Jobs, store_staged, store16};
use super::pack::{head_channels, rounded_all, rounded_weights};
use crate::amx::layout::{
    LayerOut, StagedLayout, bf16_to_f32, round_rows, staged_columns, staged_row_len, with_staged,
};
use crate::amx::stage::{copy_rows, stage_head_taps, stage_rows};
use crate::amx::tiles::TileScope;
use crate::amx::{BF16_CHANNELS_PER_STEP, PIXELS_PER_TILE, padded_channels};
use crate::{Concat, ConvWeights, Epilogue, LANES};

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

pub(super) fn check_staged_out(width: usize, w: &ConvWeights, out: &[u16]) -> usize {
    assert_eq!((w.kh, w.kw), (3, 3), "a 3×3 kernel");
    let row_len = staged_row_len(width, w.cout);
    assert!(width > 0 && out.len().is_multiple_of(row_len), "output is whole staged rows");
    out.len() / row_len
}

pub(super) fn check_staged_in(staged: &[u16], width: usize, w: &ConvWeights, out: &LayerOut) -> usize {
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
pub(super) fn row_pair_emitter<'o>(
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

/// Where a head layer's 32 body channels come from: `src` past its head
/// channels (staged, i.e. rounded), or a bf16 map copied as it is (rows
/// `stride` elements apart, `width × 32` values each).
#[derive(Clone, Copy)]
pub(super) enum Body<'a> {
    FromSrc,
    Bf16 { rows: &'a [u16], stride: usize },
}

/// The staging 3×3 kernel over `rows` output rows, into either output.
#[allow(clippy::too_many_arguments)]
pub(super) fn conv3x3_staging(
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
