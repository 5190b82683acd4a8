//! Half-resolution disparity back to full resolution (SPEC §8).
//!
//! Contract, from `d` (`h × w`, already in full-resolution pixel units):
//! - nearest `N[Y][X] = d[Y/2][X/2]` on `2h × 2w`;
//! - bilinear, TF-1 legacy (no half-pixel offset): `s = X/2`, `x0 = ⌊s⌋`,
//!   `x1 = min(x0+1, w−1)`, `fx = s − x0`; `top = tl + (tr − tl)·fx`, likewise
//!   `bottom`, `B = top + (bottom − top)·fy`;
//! - `F = |N − B| < 1 ? B : N`;
//! - crop to `height × width` by dropping the first `2h − height` rows and
//!   `2w − width` columns (undoing the top/left duplication of odd sizes).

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

fn check_full(half: &[f32], h: usize, w: usize, height: usize, width: usize, out: &[f32]) {
    assert!(h > 0 && w > 0, "non-empty map");
    assert_eq!(half.len(), h * w, "half-res size");
    assert!(height.div_ceil(2) == h && width.div_ceil(2) == w, "full size halves to the map");
    assert_eq!(out.len(), height * width, "output size");
}

/// Scalar oracle: nearest, bilinear, select and crop exactly as the contract reads.
pub fn upsample_select_crop_reference(half: &[f32], h: usize, w: usize, height: usize, width: usize, out: &mut [f32]) {
    check_full(half, h, w, height, width, out);
    let (dy, dx) = (2 * h - height, 2 * w - width);
    for y in 0..height {
        for x in 0..width {
            let (yy, xx) = (y + dy, x + dx);
            let nearest = half[(yy / 2) * w + xx / 2];
            let (y0, y1, fy) = bilinear_source(yy, h);
            let (x0, x1, fx) = bilinear_source(xx, w);
            let top = half[y0 * w + x0] + (half[y0 * w + x1] - half[y0 * w + x0]) * fx;
            let bottom = half[y1 * w + x0] + (half[y1 * w + x1] - half[y1 * w + x0]) * fx;
            out[y * width + x] = select(nearest, top + (bottom - top) * fy);
        }
    }
}

/// Fused kernel: with scale ½ every weight is 0 or ½, so an even output
/// coordinate copies its source and an odd one averages it with the next
/// (clamped). Rows are built from two source rows without any intermediate map;
/// the arithmetic is the reference's, term for term (`a + (b − a)·0.5`).
pub fn upsample_select_crop(half: &[f32], h: usize, w: usize, height: usize, width: usize, out: &mut [f32]) {
    check_full(half, h, w, height, width, out);
    let (dy, dx) = (2 * h - height, 2 * w - width);
    for (y, out_row) in out.chunks_exact_mut(width).enumerate() {
        let yy = y + dy;
        let y0 = yy / 2;
        let y1 = if yy % 2 == 1 { (y0 + 1).min(h - 1) } else { y0 };
        let fy = if yy % 2 == 1 { 0.5 } else { 0.0 };
        let (r0, r1) = (&half[y0 * w..(y0 + 1) * w], &half[y1 * w..(y1 + 1) * w]);
        for (x, o) in out_row.iter_mut().enumerate() {
            let xx = x + dx;
            let x0 = xx / 2;
            let (x1, fx) = if xx % 2 == 1 { ((x0 + 1).min(w - 1), 0.5) } else { (x0, 0.0) };
            let top = r0[x0] + (r0[x1] - r0[x0]) * fx;
            let bottom = r1[x0] + (r1[x1] - r1[x0]) * fx;
            *o = select(r0[x0], top + (bottom - top) * fy);
        }
    }
}
