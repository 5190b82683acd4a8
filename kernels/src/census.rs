//! 5×5 census transform of Y (model.md §3).
//!
//! Contract: for each pixel, visit the 24 neighbours row by row (dy = −2..2
//! outer, dx = −2..2 inner, centre skipped); after each one
//! `code |= (inside && Y[centre] >= Y[neighbour]) as u32; code <<= 1`.
//! Bits 1..=24 are used, bit 0 is always 0, neighbour (−2, −2) lands in bit 24.
//! `yuv` is `height × width × 3` (Y is channel 0); `codes` is `height × width`.

use crate::vector::V;
use wide::u32x16;

fn check(yuv: &[f32], height: usize, width: usize, codes: &[u32]) {
    assert_eq!(yuv.len(), height * width * 3, "yuv size");
    assert_eq!(codes.len(), height * width, "codes size");
}

fn census_at(yuv: &[f32], height: usize, width: usize, y: usize, x: usize) -> u32 {
    let luma = |y: usize, x: usize| yuv[(y * width + x) * 3];
    let centre = luma(y, x);
    let mut code = 0u32;
    for dy in -2isize..=2 {
        for dx in -2isize..=2 {
            if dy == 0 && dx == 0 {
                continue;
            }
            let (ny, nx) = (y as isize + dy, x as isize + dx);
            let inside = ny >= 0 && nx >= 0 && (ny as usize) < height && (nx as usize) < width;
            if inside && centre >= luma(ny as usize, nx as usize) {
                code |= 1;
            }
            code <<= 1;
        }
    }
    code
}

/// Scalar oracle.
pub fn census_reference(yuv: &[f32], height: usize, width: usize, codes: &mut [u32]) {
    check(yuv, height, width, codes);
    for y in 0..height {
        for x in 0..width {
            codes[y * width + x] = census_at(yuv, height, width, y, x);
        }
    }
}

/// Floats of the scratch [`census`] needs: Y as a plane with a two-pixel frame.
pub fn census_scratch_len(height: usize, width: usize) -> usize {
    (height + 4) * (width + 4)
}

/// SIMD kernel: 16 pixels of a row at once, everywhere. `scratch_luma` (at
/// least [`census_scratch_len`]) receives Y as a plane framed by two pixels of
/// NaN: `centre >= NaN` is false, which is the rule's bit for a neighbour
/// outside the image, so border pixels need no scalar path. A row's last
/// vector starts at `width − 16` (recomputing a few codes, identically);
/// rows narrower than a vector take the scalar rule.
pub fn census(yuv: &[f32], height: usize, width: usize, codes: &mut [u32], scratch_luma: &mut [f32]) {
    check(yuv, height, width, codes);
    if width == 0 {
        return;
    }
    let pw = width + 4;
    let luma = &mut scratch_luma[..census_scratch_len(height, width)];
    luma[..2 * pw].fill(f32::NAN);
    luma[(height + 2) * pw..].fill(f32::NAN);
    for (row, src) in luma[2 * pw..(height + 2) * pw].chunks_exact_mut(pw).zip(yuv.chunks_exact(3 * width)) {
        row[..2].fill(f32::NAN);
        row[width + 2..].fill(f32::NAN);
        for (l, px) in row[2..width + 2].iter_mut().zip(src.chunks_exact(3)) {
            *l = px[0];
        }
    }
    let one = u32x16::splat(1);
    for (y, out_row) in codes.chunks_exact_mut(width).enumerate() {
        if width < 16 {
            for (x, code) in out_row.iter_mut().enumerate() {
                *code = census_at(yuv, height, width, y, x);
            }
            continue;
        }
        for x in (0..width).step_by(16).map(|x| x.min(width - 16)) {
            // Padded row y + 2 holds image row y; column x + 2 pixel x.
            let centre = load16(luma, (y + 2) * pw + x + 2);
            let mut code = u32x16::ZERO;
            for dy in 0..5 {
                for dx in 0..5 {
                    if dy == 2 && dx == 2 {
                        continue;
                    }
                    let nb = load16(luma, (y + dy) * pw + x + dx);
                    let mask: u32x16 = bytemuck::cast(centre.simd_ge(nb));
                    code = (code | (mask & one)) << 1;
                }
            }
            out_row[x..x + 16].copy_from_slice(&code.to_array());
        }
    }
}

#[inline(always)]
fn load16(s: &[f32], at: usize) -> V {
    crate::vector::load(s, at)
}
