//! 3×3 convolution, stride 1, zero padding 1 ("same"), computed directly
//! (no im2col) from a possibly concatenated input.
//!
//! Contract, for output rows `row0 .. row0 + rows` of an `height × width` map:
//! `out[y][x][co] = epilogue( Σ_{dy,dx,ci} in[y+dy-1][x+dx-1][ci] · W[dy][dx][ci][co] + 2·b[co] )`
//! where taps outside the image are skipped (identical to adding zero-padded
//! values). The sum runs dy, then dx, then ci (the first map's channels before
//! the second's). `out_rows` holds exactly the requested rows (`rows × width × cout`),
//! so a driver can hand disjoint row bands to different threads.

use crate::conv1x1::finish;
use crate::vector::{V, load, store};
use crate::{Concat, ConvWeights, Epilogue, LANES};

fn check(
    src: &Concat,
    height: usize,
    width: usize,
    w: &ConvWeights,
    out_rows: &[f32],
    row0: usize,
) -> usize {
    assert_eq!((w.kh, w.kw), (3, 3), "conv3x3 needs a 3×3 kernel");
    assert_eq!(src.channels(), w.cin, "input channels");
    src.assert_pixels(height * width);
    let row_len = width * w.cout;
    assert!(
        row_len > 0 && out_rows.len() % row_len == 0,
        "output is whole rows"
    );
    let rows = out_rows.len() / row_len;
    assert!(row0 + rows <= height, "rows inside the map");
    rows
}

/// Scalar oracle.
pub fn conv3x3_reference(
    src: Concat,
    height: usize,
    width: usize,
    w: &ConvWeights,
    epilogue: Epilogue,
    out_rows: &mut [f32],
    row0: usize,
) {
    let rows = check(&src, height, width, w, out_rows, row0);
    let (cin, cout) = (w.cin, w.cout);
    for r in 0..rows {
        let y = row0 + r;
        for x in 0..width {
            for co in 0..cout {
                let mut acc = 0.0f32;
                for dy in 0..3 {
                    for dx in 0..3 {
                        let (sy, sx) = (y as isize + dy as isize - 1, x as isize + dx as isize - 1);
                        if sy < 0 || sx < 0 || sy >= height as isize || sx >= width as isize {
                            continue;
                        }
                        let pixel = sy as usize * width + sx as usize;
                        for ci in 0..cin {
                            acc +=
                                src.at(pixel, ci) * w.hwio[((dy * 3 + dx) * cin + ci) * cout + co];
                        }
                    }
                }
                out_rows[(r * width + x) * cout + co] = epilogue.apply(acc + w.bias2[co]);
            }
        }
    }
}

/// SIMD kernel: register tiles of 8 pixels × 32 output channels in the interior,
/// single-pixel tiles on the left/right border (where one column of taps is
/// skipped), rows above/below the image skipped per row. Nothing is copied.
pub fn conv3x3(
    src: Concat,
    height: usize,
    width: usize,
    w: &ConvWeights,
    epilogue: Epilogue,
    out_rows: &mut [f32],
    row0: usize,
) {
    let rows = check(&src, height, width, w, out_rows, row0);
    let cout = w.cout;
    let blocks = w.blocks();
    for r in 0..rows {
        let y = row0 + r;
        let dy = (usize::from(y == 0))..(if y + 1 == height { 2 } else { 3 });
        let out_row = &mut out_rows[r * width * cout..(r + 1) * width * cout];
        let mut b = 0;
        while b < blocks {
            let nb = if blocks - b >= 2 { 2 } else { 1 };
            let mut emit = |x: usize, block: usize, v: V| {
                let co = block * LANES;
                store(out_row, x * cout + co, v, (cout - co).min(LANES));
            };
            // x = 0 and x = width-1 lose a column of taps; everything between is interior.
            let mut x = 0;
            while x < width {
                let dx = (usize::from(x == 0))..(if x + 1 == width { 2 } else { 3 });
                let interior = x > 0 && x + 8 < width;
                let span = if interior { 8 } else { 1 };
                match (span, nb) {
                    (8, 2) => emit_all(
                        &tile::<8, 2>(&src, width, w, y, x, b, dy.clone(), dx, epilogue),
                        x,
                        b,
                        &mut emit,
                    ),
                    (8, _) => emit_all(
                        &tile::<8, 1>(&src, width, w, y, x, b, dy.clone(), dx, epilogue),
                        x,
                        b,
                        &mut emit,
                    ),
                    (_, 2) => emit_all(
                        &tile::<1, 2>(&src, width, w, y, x, b, dy.clone(), dx, epilogue),
                        x,
                        b,
                        &mut emit,
                    ),
                    _ => emit_all(
                        &tile::<1, 1>(&src, width, w, y, x, b, dy.clone(), dx, epilogue),
                        x,
                        b,
                        &mut emit,
                    ),
                }
                x += span;
            }
            b += nb;
        }
    }
}

#[inline(always)]
fn emit_all<const P: usize, const NB: usize>(
    acc: &[[V; NB]; P],
    x0: usize,
    b0: usize,
    emit: &mut impl FnMut(usize, usize, V),
) {
    for (p, row) in acc.iter().enumerate() {
        for (j, &v) in row.iter().enumerate() {
            emit(x0 + p, b0 + j, v);
        }
    }
}

/// `P` pixels of row `y` from column `x0`, `NB` output blocks from `b0`, taps
/// restricted to `dy × dx` (the same for every pixel of the tile).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn tile<const P: usize, const NB: usize>(
    src: &Concat,
    width: usize,
    w: &ConvWeights,
    y: usize,
    x0: usize,
    b0: usize,
    dy: std::ops::Range<usize>,
    dx: std::ops::Range<usize>,
    epilogue: Epilogue,
) -> [[V; NB]; P] {
    let mut acc = [[V::ZERO; NB]; P];
    for ty in dy {
        for tx in dx.clone() {
            let tap = ty * 3 + tx;
            // First input pixel of the tile for this tap (in bounds by construction of dy, dx).
            let base = (y + ty - 1) * width + x0 + tx - 1;
            accumulate::<P, NB>(&mut acc, src.first, src.first_channels, base, w, b0, tap, 0);
            accumulate::<P, NB>(
                &mut acc,
                src.second,
                src.second_channels,
                base,
                w,
                b0,
                tap,
                src.first_channels,
            );
        }
    }
    finish(acc, w, b0, epilogue)
}

/// Adds one tap of one source map: `channels` input channels of pixels
/// `base .. base + P`, whose weights start at input channel `ci0`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn accumulate<const P: usize, const NB: usize>(
    acc: &mut [[V; NB]; P],
    map: &[f32],
    channels: usize,
    base: usize,
    w: &ConvWeights,
    b0: usize,
    tap: usize,
    ci0: usize,
) {
    if channels == 0 {
        return;
    }
    let pixels: [&[f32]; P] =
        std::array::from_fn(|p| &map[(base + p) * channels..(base + p + 1) * channels]);
    let streams: [&[f32]; NB] = std::array::from_fn(|j| {
        let start = w.packed_at(b0 + j, tap, ci0);
        &w.packed[start..start + channels * LANES]
    });
    for ci in 0..channels {
        let wv: [V; NB] = std::array::from_fn(|j| load(streams[j], ci * LANES));
        for p in 0..P {
            let x = V::splat(pixels[p][ci]);
            for j in 0..NB {
                acc[p][j] = x.mul_add(wv[j], acc[p][j]);
            }
        }
    }
}
