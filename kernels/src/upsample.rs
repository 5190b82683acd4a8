//! Half-resolution disparity back to full resolution (model.md §8).
//!
//! Contract, from `d` (`h × w`, already in full-resolution pixel units):
//! - nearest `N[Y][X] = d[Y/2][X/2]` on `2h × 2w`;
//! - bilinear, TF-1 legacy (no half-pixel offset): `s = X/2`, `x0 = ⌊s⌋`,
//!   `x1 = min(x0+1, w−1)`, `fx = s − x0`; `top = tl + (tr − tl)·fx`, likewise
//!   `bottom`, `B = top + (bottom − top)·fy`;
//! - `F = |N − B| < 1 ? B : N`;
//! - crop to `height × width` by dropping the first `2h − height` rows and
//!   `2w − width` columns (undoing the top/left duplication of odd sizes).

use crate::LANES;
use crate::vector::{V, load};

fn check_half(half: &[f32], h: usize, w: usize, out: &[f32]) {
    assert!(h > 0 && w > 0, "non-empty map");
    assert_eq!(half.len(), h * w, "half-res size");
    assert_eq!(out.len(), 4 * h * w, "2× size");
}

/// Nearest 2× upsampling (scalar oracle; there is no faster variant to check).
pub fn upsample_nearest_reference(half: &[f32], h: usize, w: usize, out: &mut [f32]) {
    check_half(half, h, w, out);
    for y in 0..2 * h {
        for x in 0..2 * w {
            out[y * 2 * w + x] = half[(y / 2) * w + x / 2];
        }
    }
}

/// Source index pair and weight of output coordinate `o` (legacy mapping, scale ½).
#[inline(always)]
fn bilinear_source(o: usize, n: usize) -> (usize, usize, f32) {
    let s = o as f32 * 0.5;
    let i0 = s.floor() as usize;
    (i0, (i0 + 1).min(n - 1), s - i0 as f32)
}

/// Bilinear 2× upsampling, TF-1 legacy arithmetic (scalar oracle).
pub fn upsample_bilinear_reference(half: &[f32], h: usize, w: usize, out: &mut [f32]) {
    check_half(half, h, w, out);
    for y in 0..2 * h {
        let (y0, y1, fy) = bilinear_source(y, h);
        for x in 0..2 * w {
            let (x0, x1, fx) = bilinear_source(x, w);
            let (tl, tr) = (half[y0 * w + x0], half[y0 * w + x1]);
            let (bl, br) = (half[y1 * w + x0], half[y1 * w + x1]);
            let top = tl + (tr - tl) * fx;
            let bottom = bl + (br - bl) * fx;
            out[y * 2 * w + x] = top + (bottom - top) * fy;
        }
    }
}

/// `|N − B| < 1 ? B : N`, the authors' edge-preserving choice.
#[inline(always)]
pub fn select(nearest: f32, bilinear: f32) -> f32 {
    if (nearest - bilinear).abs() < 1.0 { bilinear } else { nearest }
}

/// Checks the shapes and returns the number of output rows in `out_rows`.
fn check_full(half: &[f32], h: usize, w: usize, height: usize, width: usize, out_rows: &[f32], row0: usize) -> usize {
    assert!(h > 0 && w > 0, "non-empty map");
    assert_eq!(half.len(), h * w, "half-res size");
    assert!(height.div_ceil(2) == h && width.div_ceil(2) == w, "full size halves to the map");
    assert!(out_rows.len().is_multiple_of(width), "output is whole rows");
    let rows = out_rows.len() / width;
    assert!(row0 + rows <= height, "rows inside the map");
    rows
}

/// Scalar oracle: nearest, bilinear, select and crop exactly as the contract
/// reads, for output rows `row0 .. row0 + out_rows.len() / width` (so that a
/// driver can hand row bands to threads).
pub fn upsample_select_crop_reference(
    half: &[f32],
    h: usize,
    w: usize,
    height: usize,
    width: usize,
    out_rows: &mut [f32],
    row0: usize,
) {
    check_full(half, h, w, height, width, out_rows, row0);
    let (dy, dx) = (2 * h - height, 2 * w - width);
    for (r, out_row) in out_rows.chunks_exact_mut(width).enumerate() {
        let yy = row0 + r + dy;
        for (x, o) in out_row.iter_mut().enumerate() {
            let xx = x + dx;
            let nearest = half[(yy / 2) * w + xx / 2];
            let (y0, y1, fy) = bilinear_source(yy, h);
            let (x0, x1, fx) = bilinear_source(xx, w);
            let top = half[y0 * w + x0] + (half[y0 * w + x1] - half[y0 * w + x0]) * fx;
            let bottom = half[y1 * w + x0] + (half[y1 * w + x1] - half[y1 * w + x0]) * fx;
            *o = select(nearest, top + (bottom - top) * fy);
        }
    }
}

/// Fused kernel: with scale ½ every weight is 0 or ½, so an even output
/// coordinate copies its source and an odd one averages it with the next
/// (clamped). Rows are built from two source rows without any intermediate map;
/// the arithmetic is the reference's, term for term (`a + (b − a)·0.5`).
/// Sixteen source columns at a time give 32 outputs (their even and odd
/// columns interleaved); the last column (clamped) and a cropped first one
/// take the scalar rule.
pub fn upsample_select_crop(
    half: &[f32],
    h: usize,
    w: usize,
    height: usize,
    width: usize,
    out_rows: &mut [f32],
    row0: usize,
) {
    check_full(half, h, w, height, width, out_rows, row0);
    let (dy, dx) = (2 * h - height, 2 * w - width);
    for (r, out_row) in out_rows.chunks_exact_mut(width).enumerate() {
        let yy = row0 + r + dy;
        let y0 = yy / 2;
        let (y1, fy) = if yy % 2 == 1 { ((y0 + 1).min(h - 1), 0.5) } else { (y0, 0.0) };
        let rows = SourceRows { top: &half[y0 * w..(y0 + 1) * w], bottom: &half[y1 * w..(y1 + 1) * w], fy };
        // Output column `2i + odd − dx` comes from source column i.
        let mut i = 0;
        if dx == 1 {
            out_row[0] = rows.at(0, true);
            i = 1;
        }
        while i + LANES < w {
            let (even, odd) = rows.lanes(i);
            let (even, odd) = (even.to_array(), odd.to_array());
            let pairs: &mut [f32; 2 * LANES] =
                (&mut out_row[2 * i - dx..2 * (i + LANES) - dx]).try_into().expect("32 outputs");
            for (l, pair) in pairs.chunks_exact_mut(2).enumerate() {
                pair[0] = even[l];
                pair[1] = odd[l];
            }
            i += LANES;
        }
        while i < w {
            out_row[2 * i - dx] = rows.at(i, false);
            if 2 * i + 1 - dx < width {
                out_row[2 * i + 1 - dx] = rows.at(i, true);
            }
            i += 1;
        }
    }
}

/// The two half-res rows one output row interpolates, and its vertical weight.
struct SourceRows<'a> {
    top: &'a [f32],
    bottom: &'a [f32],
    fy: f32,
}

impl SourceRows<'_> {
    /// Output from source column `i`: its even (`odd = false`) or odd neighbour.
    #[inline(always)]
    fn at(&self, i: usize, odd: bool) -> f32 {
        let (x1, fx) = if odd { ((i + 1).min(self.top.len() - 1), 0.5) } else { (i, 0.0) };
        let (r0, r1) = (self.top, self.bottom);
        let top = r0[i] + (r0[x1] - r0[i]) * fx;
        let bottom = r1[i] + (r1[x1] - r1[i]) * fx;
        select(r0[i], top + (bottom - top) * self.fy)
    }

    /// [`SourceRows::at`] for source columns `i .. i + 16` (`i + 16 < w`, so
    /// no odd neighbour is clamped): the even outputs and the odd ones.
    #[inline(always)]
    fn lanes(&self, i: usize) -> (V, V) {
        let (a0, a1) = (load(self.top, i), load(self.top, i + 1));
        let (b0, b1) = (load(self.bottom, i), load(self.bottom, i + 1));
        let (zero, half, fy) = (V::ZERO, V::splat(0.5), V::splat(self.fy));
        let blend = |top: V, bottom: V| {
            let bilinear = top + (bottom - top) * fy;
            // select(): |N − B| < 1 ? B : N, with N the top source.
            (a0 - bilinear).abs().simd_lt(V::splat(1.0)).select(bilinear, a0)
        };
        // `a + (b − a)·f`, as the scalar rule spells it (even outputs: b = a, f = 0).
        let lerp = |a: V, b: V, f: V| a + (b - a) * f;
        let even = blend(lerp(a0, a0, zero), lerp(b0, b0, zero));
        let odd = blend(lerp(a0, a1, half), lerp(b0, b1, half));
        (even, odd)
    }
}
