//! 3×3 convolution, stride 1, zero padding 1 ("same"), computed directly
//! (no im2col) from a possibly concatenated input.
//!
//! Contract, for output rows `row0 .. row0 + rows` of an `height × width` map:
//! `out[y][x][co] = epilogue( Σ_{dy,dx,ci} in[y+dy-1][x+dx-1][ci] · W[dy][dx][ci][co] + 2·b[co] )`
//! where taps outside the image are skipped (identical to adding zero-padded
//! values). The sum runs dy, then dx, then ci (the first map's channels before
//! the second's). `out_rows` holds exactly the requested rows (`rows × width × cout`),
//! so a driver can hand disjoint row bands to different threads.

use crate::conv1x1::{emit_tile, finish};
use crate::microkernel::{TileInput, accumulate, tile_pixels};
use crate::vector::{V, store};
use crate::weights::PANEL_BLOCKS;
use crate::{Concat, ConvWeights, Epilogue, LANES};

pub(crate) fn check(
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
    assert!(row_len > 0 && out_rows.len().is_multiple_of(row_len), "output is whole rows");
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
                            acc += src.at(pixel, ci) * w.hwio[((dy * 3 + dx) * cin + ci) * cout + co];
                        }
                    }
                }
                out_rows[(r * width + x) * cout + co] = epilogue.apply(acc + w.bias2[co]);
            }
        }
    }
}

/// SIMD kernel: register tiles (up to 6 pixels × 64 output channels, see
/// `microkernel`) in the interior, single-pixel tiles on the left/right border
/// (where one column of taps is skipped), rows above/below the image skipped
/// per row. Nothing is copied.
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
        let out_row = &mut out_rows[r * width * cout..(r + 1) * width * cout];
        let mut emit = |x: usize, block: usize, v: V| {
            let co = block * LANES;
            store(out_row, x * cout + co, v, (cout - co).min(LANES));
        };
        let mut b = 0;
        while b < blocks {
            let nb = (blocks - b).min(PANEL_BLOCKS);
            let row = RowJob { src: &src, height, width, w, y, b0: b, epilogue };
            match nb {
                4 => row.run::<{ tile_pixels(4) }, 4>(&mut emit),
                3 => row.run::<{ tile_pixels(3) }, 3>(&mut emit),
                2 => row.run::<{ tile_pixels(2) }, 2>(&mut emit),
                _ => row.run::<{ tile_pixels(1) }, 1>(&mut emit),
            }
            b += nb;
        }
    }
}

/// Output row `y`, output blocks `b0 ..`: the tiles of one row.
struct RowJob<'a> {
    src: &'a Concat<'a>,
    height: usize,
    width: usize,
    w: &'a ConvWeights,
    y: usize,
    b0: usize,
    epilogue: Epilogue,
}

impl RowJob<'_> {
    #[inline(always)]
    fn run<const P: usize, const NB: usize>(&self, emit: &mut impl FnMut(usize, usize, V)) {
        let width = self.width;
        // x = 0 and x = width−1 lose a column of taps; everything between is interior.
        emit_tile(&self.tile::<1, NB>(0), 0, self.b0, emit);
        let mut x = 1;
        while x + P < width {
            emit_tile(&self.tile::<P, NB>(x), x, self.b0, emit);
            x += P;
        }
        while x + 4 < width {
            emit_tile(&self.tile::<4, NB>(x), x, self.b0, emit);
            x += 4;
        }
        if x + 3 < width {
            emit_tile(&self.tile::<3, NB>(x), x, self.b0, emit);
            x += 3;
        }
        if x + 2 < width {
            emit_tile(&self.tile::<2, NB>(x), x, self.b0, emit);
            x += 2;
        }
        while x < width {
            emit_tile(&self.tile::<1, NB>(x), x, self.b0, emit);
            x += 1;
        }
    }

    /// `P` pixels of row `y` from column `x0`. Taps outside the image are skipped;
    /// a multi-pixel tile never touches the left or right border.
    #[inline(always)]
    fn tile<const P: usize, const NB: usize>(&self, x0: usize) -> [[V; NB]; P] {
        let (y, width, src) = (self.y, self.width, self.src);
        let dy = usize::from(y == 0)..(if y + 1 == self.height { 2 } else { 3 });
        let dx = usize::from(x0 == 0)..(if x0 + P == width { 2 } else { 3 });
        let mut acc = [[V::ZERO; NB]; P];
        let (ca, cb) = (src.first_channels, src.second_channels);
        if cb == 0 && dx == (0..3) {
            // One map, all three columns of taps: for each row of taps the inputs
            // (pixel x−1, x, x+1 × all channels) and the weights (taps dx = 0, 1, 2)
            // are both contiguous, so the three taps are one run of 3·cin terms —
            // the same terms in the same order, in one loop instead of three.
            for ty in dy {
                let pixel = (y + ty - 1) * width + x0 - 1;
                let run = TileInput { data: src.first, base: pixel * ca, stride: ca, channels: 3 * ca };
                accumulate::<P, NB>(&mut acc, run, self.w, self.b0, ty * 3, 0);
            }
            return finish(acc, self.w, self.b0, self.epilogue);
        }
        for ty in dy {
            for tx in dx.clone() {
                let tap = ty * 3 + tx;
                let pixel = (y + ty - 1) * width + x0 + tx - 1;
                let first = TileInput { data: src.first, base: pixel * ca, stride: ca, channels: ca };
                accumulate::<P, NB>(&mut acc, first, self.w, self.b0, tap, 0);
                let second = TileInput { data: src.second, base: pixel * cb, stride: cb, channels: cb };
                accumulate::<P, NB>(&mut acc, second, self.w, self.b0, tap, ca);
            }
        }
        finish(acc, self.w, self.b0, self.epilogue)
    }
}
