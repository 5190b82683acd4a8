//! Learned upsampling: 1×1 convolution to `4n` channels followed by TF's
//! `depth_to_space(2)` (DCR order), written straight into the shuffled layout.
//!
//! Contract, for input rows `row0 ..` of an `height × width × cin` map and
//! `cout = 4n`: `q = epilogue(conv1x1(in) + 2b)`, then
//! `out[2y+i][2x+j][c] = q[y][x][(2i+j)·n + c]` on a `2h × 2w × n` map.
//! `input_rows` holds whole input rows; `out_rows` the matching `2×` as many output rows.

use crate::conv1x1::for_each_tile;
use crate::vector::store;
use crate::{ConvWeights, Epilogue, LANES};

pub(crate) fn check(input_rows: &[f32], width: usize, w: &ConvWeights, out_rows: &[f32]) -> (usize, usize) {
    assert_eq!((w.kh, w.kw), (1, 1), "learned upsampling uses a 1×1 kernel");
    assert!(w.cout.is_multiple_of(4), "cout = 4n");
    let row_len = width * w.cin;
    assert!(row_len > 0 && input_rows.len().is_multiple_of(row_len), "whole input rows");
    let rows = input_rows.len() / row_len;
    assert_eq!(out_rows.len(), rows * 4 * width * w.cout / 4, "output size");
    (rows, w.cout / 4)
}

/// Output offset of channel `co` of input pixel `p` (pixel index within the rows).
#[inline(always)]
pub(crate) fn target(p: usize, co: usize, width: usize, n: usize) -> usize {
    let (y, x) = (p / width, p % width);
    let (quadrant, c) = (co / n, co % n);
    let (i, j) = (quadrant / 2, quadrant % 2);
    ((2 * y + i) * 2 * width + 2 * x + j) * n + c
}

/// Scalar oracle.
pub fn conv1x1_depth_to_space_reference(
    input_rows: &[f32],
    width: usize,
    w: &ConvWeights,
    epilogue: Epilogue,
    out_rows: &mut [f32],
) {
    let (rows, n) = check(input_rows, width, w, out_rows);
    let (cin, cout) = (w.cin, w.cout);
    for p in 0..rows * width {
        for co in 0..cout {
            let mut acc = 0.0f32;
            for ci in 0..cin {
                acc += input_rows[p * cin + ci] * w.hwio[ci * cout + co];
            }
            out_rows[target(p, co, width, n)] = epilogue.apply(acc + w.bias2[co]);
        }
    }
}

/// SIMD kernel: the 1×1 micro-kernel of [`crate::conv1x1`], storing each
/// 16-channel vector at its shuffled place (one contiguous store when 16 divides n).
pub fn conv1x1_depth_to_space(
    input_rows: &[f32],
    width: usize,
    w: &ConvWeights,
    epilogue: Epilogue,
    out_rows: &mut [f32],
) {
    let (rows, n) = check(input_rows, width, w, out_rows);
    let cout = w.cout;
    for_each_tile(input_rows, rows * width, w, epilogue, |p, block, v| {
        let co = block * LANES;
        if n % LANES == 0 {
            store(out_rows, target(p, co, width, n), v, LANES);
        } else {
            let lanes = v.to_array();
            for (l, &value) in lanes.iter().enumerate().take((cout - co).min(LANES)) {
                out_rows[target(p, co + l, width, n)] = value;
            }
        }
    });
}
