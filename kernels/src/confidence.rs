//! The one-pass confidence map (docs/model.md §11): how far to trust each
//! disparity, from what a frame has already computed — the half-resolution
//! disparity and the census codes of both views.
//!
//! At a half-resolution pixel with disparity `d` (full-resolution pixels) the
//! uncertainty is
//!
//! ```text
//! u = range + 0.25 · cost
//! range = max − min of d over the 5×5 window (clipped to the map), pixels
//! cost  = mean over the same window of the census Hamming distance (bits,
//!         0…24) between each window pixel and its match at the centre's
//!         half-resolution disparity k = clamp(round(d / 2), 0, 127), paired
//!         as the cost volume pairs them (§4)
//! ```
//!
//! and the confidence is `1 / (1 + u)`, in (0, 1], higher = surer. The range
//! finds depth edges and unstable estimates; the cost finds smooth estimates
//! that the images do not support (a surface the network filled in). The full
//! resolution map takes each pixel's value from its half-resolution pixel,
//! cropped as §8 crops the disparity. The weights were chosen by measurement
//! (docs/PERFORMANCE.md, "Which pixels to trust").

use crate::cost::match_columns;
use wide::f32x8;

/// Weight of the mean census cost (bits) against the disparity range (pixels).
pub const COST_WEIGHT: f32 = 0.25;
/// Half-width of the square window: 5×5.
pub const RADIUS: usize = 2;
/// Largest half-resolution disparity the cost volume has.
const MAX_K: f32 = 127.0;

/// The cost volume's disparity index for a disparity of `d` full-resolution pixels.
#[inline]
fn disparity_index(d: f32) -> usize {
    (d * 0.5).round().clamp(0.0, MAX_K) as usize
}

#[inline]
fn from_parts(range: f32, cost_sum: u32, count: u32) -> f32 {
    let u = range + COST_WEIGHT * (cost_sum as f32 / count as f32);
    1.0 / (1.0 + u)
}

fn check(half: &[f32], census_l: &[u32], census_r: &[u32], h: usize, w: usize, out: &[f32], row0: usize) {
    assert!(h > 0 && w > 0, "a non-empty map");
    assert_eq!(half.len(), h * w, "half-resolution disparity size");
    assert_eq!(census_l.len(), h * w, "left census size");
    assert_eq!(census_r.len(), h * w, "right census size");
    assert!(out.len().is_multiple_of(w) && row0 + out.len() / w <= h, "output rows inside the map");
}

/// Confidence of half-resolution rows `row0 ..` (`out.len() / w` rows): plain
/// loops over each pixel's window, the oracle for [`confidence_half`].
pub fn confidence_half_reference(
    half: &[f32],
    census_l: &[u32],
    census_r: &[u32],
    h: usize,
    w: usize,
    out: &mut [f32],
    row0: usize,
) {
    check(half, census_l, census_r, h, w, out, row0);
    for (i, row) in out.chunks_exact_mut(w).enumerate() {
        let y = row0 + i;
        for (x, c) in row.iter_mut().enumerate() {
            let k = disparity_index(half[y * w + x]);
            let (mut lo, mut hi, mut cost, mut count) = (f32::INFINITY, f32::NEG_INFINITY, 0u32, 0u32);
            for yy in y.saturating_sub(RADIUS)..(y + RADIUS + 1).min(h) {
                for xx in x.saturating_sub(RADIUS)..(x + RADIUS + 1).min(w) {
                    let d = half[yy * w + xx];
                    lo = lo.min(d);
                    hi = hi.max(d);
                    let (lx, rx) = match_columns(xx, k, w);
                    cost += (census_l[yy * w + lx] ^ census_r[yy * w + rx]).count_ones();
                    count += 1;
                }
            }
            *c = from_parts(hi - lo, cost, count);
        }
    }
}

/// As [`confidence_half_reference`], bit for bit: the window's range eight
/// pixels at a time (f32x8 max/min over the 25 shifted rows; max and min are
/// exact, so the order does not matter), the Hamming distances as sums of
/// window columns slid along the row while the disparity index stays (integer
/// sums: any grouping gives the same total).
pub fn confidence_half(
    half: &[f32],
    census_l: &[u32],
    census_r: &[u32],
    h: usize,
    w: usize,
    out: &mut [f32],
    row0: usize,
) {
    check(half, census_l, census_r, h, w, out, row0);
    for (i, row) in out.chunks_exact_mut(w).enumerate() {
        let y = row0 + i;
        let rows = y.saturating_sub(RADIUS)..(y + RADIUS + 1).min(h);
        let mut columns = ColumnSums::new(census_l, census_r, w, rows.clone());
        // Columns whose whole window lies inside the row, eight at a time.
        let mut x = 0;
        while x < w {
            let vector = x >= RADIUS && x + 8 + RADIUS <= w;
            let n = if vector { 8 } else { 1 };
            let (lo, hi) = if vector {
                let (mut lo, mut hi) = (f32x8::splat(f32::INFINITY), f32x8::splat(f32::NEG_INFINITY));
                for yy in rows.clone() {
                    let base = yy * w + x - RADIUS;
                    for dx in 0..WINDOW {
                        let v = f32x8::from(<[f32; 8]>::try_from(&half[base + dx..base + dx + 8]).unwrap());
                        lo = lo.min(v);
                        hi = hi.max(v);
                    }
                }
                (lo.to_array(), hi.to_array())
            } else {
                let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
                for yy in rows.clone() {
                    for d in &half[yy * w + x.saturating_sub(RADIUS)..yy * w + (x + RADIUS + 1).min(w)] {
                        lo = lo.min(*d);
                        hi = hi.max(*d);
                    }
                }
                ([lo; 8], [hi; 8])
            };
            for j in 0..n {
                let xc = x + j;
                let (cost, count) = columns.window(xc, disparity_index(half[y * w + xc]));
                row[xc] = from_parts(hi[j] - lo[j], cost, count);
            }
            x += n;
        }
    }
}

/// The Hamming distances of one output row's window columns at one disparity
/// index: each column's sum over the window's rows, the last `WINDOW` columns
/// kept, so that the next pixel with the same index adds one column.
struct ColumnSums<'a> {
    /// The window's rows of both census images (the first `rows` entries).
    left: [&'a [u32]; WINDOW],
    right: [&'a [u32]; WINDOW],
    rows: usize,
    w: usize,
    k: usize,
    /// Columns up to `held_end` have their sums at `sums[x % WINDOW]`, for index `k`.
    held_end: usize,
    sums: [u32; WINDOW],
}

/// Pixels across the window.
const WINDOW: usize = 2 * RADIUS + 1;

impl<'a> ColumnSums<'a> {
    fn new(census_l: &'a [u32], census_r: &'a [u32], w: usize, rows: std::ops::Range<usize>) -> Self {
        let (mut left, mut right) = ([&census_l[..0]; WINDOW], [&census_r[..0]; WINDOW]);
        for (r, y) in rows.clone().enumerate() {
            left[r] = &census_l[y * w..(y + 1) * w];
            right[r] = &census_r[y * w..(y + 1) * w];
        }
        ColumnSums { left, right, rows: rows.len(), w, k: usize::MAX, held_end: 0, sums: [0; WINDOW] }
    }

    #[inline]
    fn column(&self, x: usize) -> u32 {
        let (lx, rx) = match_columns(x, self.k, self.w);
        let mut sum = 0;
        for r in 0..self.rows {
            sum += (self.left[r][lx] ^ self.right[r][rx]).count_ones();
        }
        sum
    }

    /// The summed distances and the pixel count of the window around column
    /// `x` at index `k` (`x` grows by one from call to call along a row).
    #[inline]
    fn window(&mut self, x: usize, k: usize) -> (u32, u32) {
        let (start, end) = (x.saturating_sub(RADIUS), (x + RADIUS + 1).min(self.w));
        let first_new = if k == self.k { self.held_end.max(start) } else { start };
        self.k = k;
        for c in first_new..end {
            self.sums[c % WINDOW] = self.column(c);
        }
        self.held_end = end;
        let mut cost = 0;
        for c in start..end {
            cost += self.sums[c % WINDOW];
        }
        (cost, ((end - start) * self.rows) as u32)
    }
}

/// Output rows `row0 ..` of the `height × width` confidence map from the
/// half-resolution one (`h × w`): each pixel its half-resolution pixel's value,
/// cropped as the disparity is (§8).
pub fn confidence_full(
    half_conf: &[f32],
    h: usize,
    w: usize,
    height: usize,
    width: usize,
    out: &mut [f32],
    row0: usize,
) {
    assert_eq!(half_conf.len(), h * w, "half-resolution confidence size");
    assert!(2 * h >= height && 2 * w >= width && 2 * h - height <= 1 && 2 * w - width <= 1, "the §1 sizes");
    assert!(out.len().is_multiple_of(width) && row0 + out.len() / width <= height, "output rows inside the map");
    let (dy, dx) = (2 * h - height, 2 * w - width);
    for (i, row) in out.chunks_exact_mut(width).enumerate() {
        let src = &half_conf[(row0 + i + dy) / 2 * w..][..w];
        for (x, c) in row.iter_mut().enumerate() {
            *c = src[(x + dx) / 2];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_flat_well_matched_map_is_certain_and_a_step_is_not() {
        let (h, w) = (6, 40);
        // Disparity 8 px (k = 4): the right view is the left shifted by 4 columns.
        let cl: Vec<u32> = (0..h * w).map(|i| (i as u32).wrapping_mul(2_654_435_761) & 0x01FF_FFFE).collect();
        let mut cr = vec![0; h * w];
        for y in 0..h {
            for x in 0..w - 4 {
                cr[y * w + x] = cl[y * w + x + 4];
            }
        }
        let mut half = vec![8.0; h * w];
        let mut out = vec![0.0; h * w];
        confidence_half_reference(&half, &cl, &cr, h, w, &mut out, 0);
        // Away from the left edge (where the cost volume clamps) every match is exact.
        assert!(out.iter().enumerate().filter(|(i, _)| i % w >= 4 + RADIUS).all(|(_, c)| *c == 1.0));
        // A 10 px step between columns 19 and 20: range 10 within two columns of it.
        half.iter_mut().enumerate().filter(|(i, _)| i % w >= 20).for_each(|(_, d)| *d = 18.0);
        confidence_half_reference(&half, &cl, &cr, h, w, &mut out, 0);
        let c = |x: usize| out[2 * w + x];
        // Left of the step the matches stay exact: the range alone. Right of it
        // the left view is matched 9 columns away (k = 9) where it moved by 4: a cost too.
        assert_eq!(c(18), 1.0 / 11.0);
        assert!(c(21) < 1.0 / 11.0, "{}", c(21));
        assert_eq!(c(17), 1.0);
    }

    #[test]
    fn the_full_map_copies_each_half_pixel_and_crops_like_the_disparity() {
        // 5 × 3 from 3 × 2: the first row and column of the doubled map are dropped.
        let half = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let mut out = [0.0; 15];
        confidence_full(&half, 3, 2, 5, 3, &mut out, 0);
        assert_eq!(out, [1.0, 2.0, 2.0, 3.0, 4.0, 4.0, 3.0, 4.0, 4.0, 5.0, 6.0, 6.0, 5.0, 6.0, 6.0]);
    }
}
