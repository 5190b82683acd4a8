//! Matching cost of every pixel at the 128 half-resolution disparities (model.md §4).
//!
//! Contract, for pixels `x0 .. x0 + n` of row `y` (`n = out.len() / 384`):
//! ```text
//! x >= d: lx = x,            rx = x − d
//! x <  d: lx = min(d, w−1),  rx = max(lx − d, 0)      // the project's clamp for narrow images
//! out[p][3d+0] = (popcount(censusL[lx] ^ censusR[rx]) − 11.08282948) · 0.1949711
//! out[p][3d+1] = (|U_L[lx] − U_R[rx]| − 0.02175535) · 35.91432953
//! out[p][3d+2] = (|V_L[lx] − V_R[rx]| − 0.02679042) · 26.79782867
//! ```
//! subtract then multiply, in f32 (bit-exact to the authors' pipeline).

use crate::vector::{V, interleave3, store};
use wide::{i32x16, u32x16};

/// Disparities at half resolution.
pub const DISPARITIES: usize = 128;
/// Features per pixel: 3 cost kinds × 128 disparities, index `3d + k`.
pub const FEATURES: usize = 3 * DISPARITIES;
/// Per-kind normalisation `(c − MEAN[k]) · SCALE[k]`.
#[allow(clippy::excessive_precision)] // spelled as in docs/model.md, rounded to f32 by the compiler
pub const MEAN: [f32; 3] = [11.08282948, 0.02175535, 0.02679042];
#[allow(clippy::excessive_precision)]
pub const SCALE: [f32; 3] = [0.1949711, 35.91432953, 26.79782867];

/// One image's inputs to the cost: census codes (`h × w`) and YUV (`h × w × 3`).
#[derive(Clone, Copy, Debug)]
pub struct CostSide<'a> {
    pub census: &'a [u32],
    pub yuv: &'a [f32],
}

/// Checks a tile of `out_len` features (whole pixels) of row `y` from `x0`; returns its pixels.
pub(crate) fn check(left: &CostSide, right: &CostSide, width: usize, y: usize, x0: usize, out_len: usize) -> usize {
    assert!(width > 0 && out_len.is_multiple_of(FEATURES), "whole pixels");
    let n = out_len / FEATURES;
    assert!(x0 + n <= width, "tile inside the row");
    for side in [left, right] {
        assert!(side.census.len() >= (y + 1) * width && side.yuv.len() == side.census.len() * 3, "inputs cover row y");
    }
    n
}

/// `(lx, rx)` for pixel `x` at disparity `d` in a row of `width`.
#[inline(always)]
pub fn match_columns(x: usize, d: usize, width: usize) -> (usize, usize) {
    if x >= d {
        (x, x - d)
    } else {
        let lx = d.min(width - 1);
        (lx, lx.saturating_sub(d))
    }
}

/// model.md's three normalised costs of left column `lx` against right column `rx` of a row.
#[inline(always)]
pub(crate) fn cost_scalar(left: &CostSide, right: &CostSide, row: usize, lx: usize, rx: usize) -> [f32; 3] {
    let (l, r) = (row + lx, row + rx);
    let hamming = (left.census[l] ^ right.census[r]).count_ones() as f32;
    let du = (left.yuv[l * 3 + 1] - right.yuv[r * 3 + 1]).abs();
    let dv = (left.yuv[l * 3 + 2] - right.yuv[r * 3 + 2]).abs();
    [(hamming - MEAN[0]) * SCALE[0], (du - MEAN[1]) * SCALE[1], (dv - MEAN[2]) * SCALE[2]]
}

/// Scalar oracle. `scratch` is unused (the SIMD kernel's signature).
pub fn cost_volume_reference(
    left: CostSide,
    right: CostSide,
    width: usize,
    y: usize,
    x0: usize,
    out: &mut [f32],
    _scratch: &mut [u32],
) {
    let n = check(&left, &right, width, y, x0, out.len());
    for p in 0..n {
        for d in 0..DISPARITIES {
            let (lx, rx) = match_columns(x0 + p, d, width);
            let c = cost_scalar(&left, &right, y * width, lx, rx);
            out[p * FEATURES + 3 * d..p * FEATURES + 3 * d + 3].copy_from_slice(&c);
        }
    }
}

/// Scratch words [`cost_volume`] needs for a row of `width`.
pub fn cost_scratch_len(width: usize) -> usize {
    3 * width
}

/// SIMD kernel: 16 disparities at once. The right row's census, U and V are
/// first laid out reversed in `scratch` (`rev[w−1−rx]`), so the 16 right
/// pixels `x−d` of consecutive disparities load as one contiguous vector;
/// the three kinds are interleaved into `3d + k` order in registers
/// (`vector::interleave3`). A pixel `x < d` matches the same two columns at
/// disparity `d` whatever `x` is (the clamp), so those costs are computed once
/// a call by the scalar rule and copied after the in-row blocks.
pub fn cost_volume(
    left: CostSide,
    right: CostSide,
    width: usize,
    y: usize,
    x0: usize,
    out: &mut [f32],
    scratch: &mut [u32],
) {
    let n = check(&left, &right, width, y, x0, out.len());
    let row = y * width;
    let [rev_census, rev_u, rev_v] = reversed_right_row(&right, width, y, x0, n, scratch);
    let mean: [V; 3] = std::array::from_fn(|k| V::splat(MEAN[k]));
    let scale: [V; 3] = std::array::from_fn(|k| V::splat(SCALE[k]));
    let clamped = (x0 < DISPARITIES - 1).then(|| {
        let mut costs = [0.0f32; FEATURES];
        // The tile's pixels x ≥ x0 copy disparities d > x0; pixel 0 < d stands for every x < d.
        for d in x0 + 1..DISPARITIES {
            let (lx, rx) = match_columns(0, d, width);
            costs[3 * d..3 * d + 3].copy_from_slice(&cost_scalar(&left, &right, row, lx, rx));
        }
        costs
    });
    for p in 0..n {
        let x = x0 + p;
        let dst = &mut out[p * FEATURES..(p + 1) * FEATURES];
        let lc = u32x16::splat(left.census[row + x]);
        let lu = V::splat(left.yuv[(row + x) * 3 + 1]);
        let lv = V::splat(left.yuv[(row + x) * 3 + 2]);
        // Disparities 0 ..= x match inside the row (all 128 once x ≥ 127).
        let inside = (x + 1).min(DISPARITIES);
        for d0 in (0..inside).step_by(16) {
            let at = width - 1 - x + d0;
            // Lanes past `inside` read nothing and are overwritten below.
            let load = |r: &[u32]| load_first(r, at, inside - d0);
            let hamming = popcount(lc ^ load(rev_census));
            let hamming = V::from_i32x16(bytemuck::cast::<u32x16, i32x16>(hamming));
            let du = (lu - bytemuck::cast::<u32x16, V>(load(rev_u))).abs();
            let dv = (lv - bytemuck::cast::<u32x16, V>(load(rev_v))).abs();
            let kinds = [(hamming - mean[0]) * scale[0], (du - mean[1]) * scale[1], (dv - mean[2]) * scale[2]];
            // Three whole-vector stores (a loop over the array went through the stack).
            let [a, b, c] = interleave3(kinds);
            store(dst, 3 * d0, a, 16);
            store(dst, 3 * d0 + 16, b, 16);
            store(dst, 3 * d0 + 32, c, 16);
        }
        if inside < DISPARITIES {
            let clamped = clamped.as_ref().expect("a tile with pixels x < 127 has the clamped costs");
            dst[3 * inside..].copy_from_slice(&clamped[3 * inside..]);
        }
    }
}

/// Lays the right row's census, U and V bits out reversed in `scratch`
/// (`rev[w−1−rx]`, only the columns pixels `x0 .. x0 + n` can match), so that
/// the 16 right pixels `x−d` of consecutive disparities load as one vector.
pub(crate) fn reversed_right_row<'s>(
    right: &CostSide,
    width: usize,
    y: usize,
    x0: usize,
    n: usize,
    scratch: &'s mut [u32],
) -> [&'s [u32]; 3] {
    assert!(scratch.len() >= cost_scratch_len(width), "scratch size");
    let row = y * width;
    let (rev_census, rest) = scratch.split_at_mut(width);
    let (rev_u, rev_v) = rest.split_at_mut(width);
    for rx in x0.saturating_sub(DISPARITIES - 1)..x0 + n {
        let i = width - 1 - rx;
        rev_census[i] = right.census[row + rx];
        rev_u[i] = right.yuv[(row + rx) * 3 + 1].to_bits();
        rev_v[i] = right.yuv[(row + rx) * 3 + 2].to_bits();
    }
    [rev_census, &rev_u[..width], &rev_v[..width]]
}

#[inline(always)]
pub(crate) fn load_u32(s: &[u32], at: usize) -> u32x16 {
    let a: [u32; 16] = s[at..at + 16].try_into().expect("16 lanes");
    u32x16::from(a)
}

/// `s[at..]`'s first `min(k, 16)` values as lanes, the rest zero: the blocks
/// of a pixel `x < 127`, whose last in-row block ends at the reversed row's end.
#[inline(always)]
pub(crate) fn load_first(s: &[u32], at: usize, k: usize) -> u32x16 {
    if k >= 16 {
        return load_u32(s, at);
    }
    let mut lanes = [0u32; 16];
    lanes[..k].copy_from_slice(&s[at..at + k]);
    u32x16::from(lanes)
}

/// Bit count of each lane: `vpopcntd` where the build has AVX512-VPOPCNTDQ,
/// else SWAR (pairs, nibbles, bytes, then a multiply-sum).
#[inline(always)]
pub(crate) fn popcount(v: u32x16) -> u32x16 {
    #[cfg(all(target_arch = "x86_64", target_feature = "avx512vpopcntdq"))]
    {
        use std::arch::x86_64::{__m512i, _mm512_popcnt_epi32};
        // SAFETY: the target feature is enabled at compile time (cfg); u32x16 and
        // __m512i are both 64 plain bytes.
        return unsafe {
            std::mem::transmute::<__m512i, u32x16>(_mm512_popcnt_epi32(std::mem::transmute::<u32x16, __m512i>(v)))
        };
    }
    #[allow(unreachable_code)]
    let v = v - ((v >> 1) & u32x16::splat(0x5555_5555));
    let v = (v & u32x16::splat(0x3333_3333)) + ((v >> 2) & u32x16::splat(0x3333_3333));
    let v = (v + (v >> 4)) & u32x16::splat(0x0F0F_0F0F);
    (v * u32x16::splat(0x0101_0101)) >> 24
}
