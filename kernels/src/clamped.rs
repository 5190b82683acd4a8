//! enc0's share of the clamped disparities, once a row.
//!
//! A pixel `x < d` matches the same pair of columns at disparity `d` whatever
//! `x` is (model.md's clamp: left `min(d, w − 1)`, right `max(lx − d, 0)`), so
//! its costs there, `c(d)`, are the row's, and enc0's sum over them is a
//! suffix sum of the row: `S[x] = Σ_{d > x} Σ_k W[3d + k] · c(d)_k`. The
//! exact path computes `S` once a row ([`clamped_suffix_sums`]); a tile then
//! zeroes its clamped costs and runs enc0 on only the disparities its pixels
//! match inside the row, from `S` ([`enc0_clamped_tile`]): for the tiles of `x < 120`, 25–80 % of
//! enc0's multiply-adds go (8 % of the layer on a KITTI row). The same terms
//! in another order: results agree with the direct sum to rounding.

use crate::conv1x1::{conv1x1_prefix_onto, conv1x1_prefix_onto_reference};
use crate::cost::{CostSide, DISPARITIES, FEATURES, cost_scalar, match_columns};
use crate::vector::{V, load, store};
use crate::{ConvWeights, Epilogue, LANES};

/// Pixels with clamped disparities: `x < 127`.
pub const CLAMPED_PIXELS: usize = DISPARITIES - 1;

/// The normalised clamped costs of every disparity `d ≥ 1` (`x < d`) in row
/// `y`, `[d][k]` (entry 0 unused), as `cost::cost_volume` computes them.
fn clamped_costs(left: &CostSide, right: &CostSide, width: usize, y: usize) -> [[f32; 3]; DISPARITIES] {
    let mut costs = [[0.0; 3]; DISPARITIES];
    for (d, c) in costs.iter_mut().enumerate().skip(1) {
        let (lx, rx) = match_columns(0, d, width);
        *c = cost_scalar(left, right, y * width, lx, rx);
    }
    costs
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
    let costs = clamped_costs(&left, &right, width, y);
    for o in 0..cout {
        let mut acc = 0.0f32;
        for d in (1..DISPARITIES).rev() {
            for (k, ck) in costs[d].into_iter().enumerate() {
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
    let costs = clamped_costs(&left, &right, width, y);
    for b in 0..w.blocks() {
        let lanes = (cout - b * LANES).min(LANES);
        let mut acc = V::ZERO;
        for d in (1..DISPARITIES).rev() {
            for (k, ck) in costs[d].into_iter().enumerate() {
                acc = V::splat(ck).mul_add(load(&w.packed, w.packed_at(b, 0, 3 * d + k)), acc);
            }
            store(out, (d - 1) * cout + b * LANES, acc, lanes);
        }
    }
}

type PrefixOnto = fn(&[f32], usize, &ConvWeights, usize, Epilogue, &mut [f32]);

/// Scalar oracle of [`enc0_clamped_tile`] (on `conv1x1_prefix_onto_reference`).
pub fn enc0_clamped_tile_reference(costs: &mut [f32], x0: usize, sums: &[f32], w: &ConvWeights, out: &mut [f32]) {
    clamped_tile(costs, x0, sums, w, out, conv1x1_prefix_onto_reference);
}

/// enc0 (ReLU) of a tile `x0 .. x0 + n` of a row (`n = costs.len() / 384`,
/// `x0 < 127`) from its cost volume and the row's [`clamped_suffix_sums`]
/// `sums`: each pixel's clamped costs up to disparity `min(x0 + n, 128)` are
/// zeroed, its sum starts at `S[x]` (0 for `x ≥ 127`), and enc0 runs over the
/// first `3·min(x0 + n, 128)` channels only (`conv1x1::conv1x1_prefix_onto`).
pub fn enc0_clamped_tile(costs: &mut [f32], x0: usize, sums: &[f32], w: &ConvWeights, out: &mut [f32]) {
    clamped_tile(costs, x0, sums, w, out, conv1x1_prefix_onto);
}

fn clamped_tile(costs: &mut [f32], x0: usize, sums: &[f32], w: &ConvWeights, out: &mut [f32], onto: PrefixOnto) {
    let cout = w.cout;
    assert!(x0 < CLAMPED_PIXELS && costs.len().is_multiple_of(FEATURES), "a tile with clamped pixels");
    assert!(sums.len() == CLAMPED_PIXELS * cout && out.len() == costs.len() / FEATURES * cout, "sizes");
    let n = costs.len() / FEATURES;
    let disparities = (x0 + n).min(DISPARITIES);
    for (p, (pixel, start)) in costs.chunks_exact_mut(FEATURES).zip(out.chunks_exact_mut(cout)).enumerate() {
        let x = x0 + p;
        // Pixel x matches disparities 0 ..= x inside the row; the rest are in `sums`.
        if x + 1 < disparities {
            pixel[3 * (x + 1)..3 * disparities].fill(0.0);
        }
        if x < CLAMPED_PIXELS {
            start.copy_from_slice(&sums[x * cout..(x + 1) * cout]);
        } else {
            start.fill(0.0);
        }
    }
    onto(costs, n, w, 3 * disparities, Epilogue::Relu, out);
}
