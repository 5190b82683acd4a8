//! enc0's share of the clamped disparities, once a row.
//!
//! A pixel `x < d` matches the same pair of columns at disparity `d` whatever
//! `x` is (SPEC's clamp: left `min(d, w − 1)`, right `max(lx − d, 0)`), so
//! its costs there, `c(d)`, are the row's, and enc0's sum over them is a
//! suffix sum of the row: `S[x] = Σ_{d > x} Σ_k W[3d + k] · c(d)_k`. The
//! exact path computes `S` once a row ([`clamped_suffix_sums`]), zeroes a
//! tile's clamped costs ([`zero_clamped_costs`]) and runs enc0 on only the
//! disparities its pixels match inside the row, from `S`
//! (`conv1x1::conv1x1_prefix_onto`): for the tiles of `x < 120`, 25–80 % of
//! enc0's multiply-adds go (8 % of the layer on a KITTI row). The same terms
//! in another order: results agree with the direct sum to rounding.

use crate::cost::{CostSide, DISPARITIES, FEATURES, MEAN, SCALE, match_columns};
use crate::vector::{V, load, store};
use crate::{ConvWeights, LANES};

/// Pixels with clamped disparities: `x < 127`.
pub const CLAMPED_PIXELS: usize = DISPARITIES - 1;

/// The normalised clamped costs of disparity `d` (`x < d`) in row `y`, as
/// `cost::cost_volume` computes them.
fn clamped_costs(left: &CostSide, right: &CostSide, width: usize, y: usize, d: usize) -> [f32; 3] {
    let (lx, rx) = match_columns(0, d, width);
    let (l, r) = (y * width + lx, y * width + rx);
    let hamming = (left.census[l] ^ right.census[r]).count_ones() as f32;
    let du = (left.yuv[l * 3 + 1] - right.yuv[r * 3 + 1]).abs();
    let dv = (left.yuv[l * 3 + 2] - right.yuv[r * 3 + 2]).abs();
    [(hamming - MEAN[0]) * SCALE[0], (du - MEAN[1]) * SCALE[1], (dv - MEAN[2]) * SCALE[2]]
}

fn check(left: &CostSide, right: &CostSide, width: usize, y: usize, w: &ConvWeights, out: &[f32]) {
    assert_eq!((w.kh, w.kw, w.cin), (1, 1, FEATURES), "enc0: a 1×1 layer over the 384 costs");
    assert_eq!(out.len(), CLAMPED_PIXELS * w.cout, "one sum a pixel x < 127");
    for side in [left, right] {
        assert!(side.census.len() >= (y + 1) * width && side.yuv.len() == side.census.len() * 3, "inputs cover row y");
    }
}

/// Scalar oracle of [`clamped_suffix_sums`] (from the HWIO weights).
pub fn clamped_suffix_sums_reference(
    left: CostSide,
    right: CostSide,
    width: usize,
    y: usize,
    w: &ConvWeights,
    out: &mut [f32],
) {
    check(&left, &right, width, y, w, out);
    let cout = w.cout;
    for o in 0..cout {
        let mut acc = 0.0f32;
        for d in (1..DISPARITIES).rev() {
            let c = clamped_costs(&left, &right, width, y, d);
            for (k, ck) in c.into_iter().enumerate() {
                acc = ck.mul_add(w.hwio[(3 * d + k) * cout + o], acc);
            }
            out[(d - 1) * cout + o] = acc;
        }
    }
}

/// `out[x][o] = S[x]` for `x < 127` (the module doc): from `d = 127` down, each
/// disparity's three terms fused onto the running sum, stored after each `d`
/// as the sum of pixel `d − 1`; 16 outputs a vector, from the packed weights.
pub fn clamped_suffix_sums(left: CostSide, right: CostSide, width: usize, y: usize, w: &ConvWeights, out: &mut [f32]) {
    check(&left, &right, width, y, w, out);
    let cout = w.cout;
    for b in 0..w.blocks() {
        let lanes = (cout - b * LANES).min(LANES);
        let mut acc = V::ZERO;
        for d in (1..DISPARITIES).rev() {
            let c = clamped_costs(&left, &right, width, y, d);
            for (k, ck) in c.into_iter().enumerate() {
                acc = V::splat(ck).mul_add(load(&w.packed, w.packed_at(b, 0, 3 * d + k)), acc);
            }
            store(out, (d - 1) * cout + b * LANES, acc, lanes);
        }
    }
}

/// Zeroes the clamped costs of a tile `x0 .. x0 + n` (`n = costs.len() / 384`)
/// up to disparity `disparities`: pixel `x`'s entries `3(x + 1) .. 3·disparities`
/// (none for `x ≥ disparities − 1`). enc0 over the first `3·disparities`
/// channels then sums only in-row matches; [`clamped_suffix_sums`] has the rest.
pub fn zero_clamped_costs(costs: &mut [f32], x0: usize, disparities: usize) {
    assert!(costs.len().is_multiple_of(FEATURES) && disparities <= DISPARITIES, "whole pixels");
    for (p, pixel) in costs.chunks_exact_mut(FEATURES).enumerate() {
        let first = 3 * (x0 + p + 1);
        if first < 3 * disparities {
            pixel[first..3 * disparities].fill(0.0);
        }
    }
}
