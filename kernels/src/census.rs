//! 5×5 census transform of Y (SPEC §3).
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

/// SIMD kernel: 16 pixels of a row at once where the whole 5×5 window is
/// inside the image (one compare + mask per neighbour), the scalar rule on the
/// two-pixel frame. `scratch_luma` (≥ `height × width`) receives Y as a plane so
/// that neighbours load contiguously.
pub fn census(yuv: &[f32], height: usize, width: usize, codes: &mut [u32], scratch_luma: &mut [f32]) {
    check(yuv, height, width, codes);
    assert!(scratch_luma.len() >= height * width, "scratch size");
    let luma = &mut scratch_luma[..height * width];
    for (l, px) in luma.iter_mut().zip(yuv.chunks_exact(3)) {
        *l = px[0];
    }
    let one = u32x16::splat(1);
    for y in 0..height {
        let interior_row = y >= 2 && y + 2 < height;
        let mut x = 0;
        while x < width {
            if interior_row && x >= 2 && x + 16 + 2 <= width {
                let centre = load16(luma, y * width + x);
                let mut code = u32x16::ZERO;
                for dy in 0..5 {
                    for dx in 0..5 {
                        if dy == 2 && dx == 2 {
                            continue;
                        }
                        let nb = load16(luma, (y + dy - 2) * width + x + dx - 2);
                        let mask: u32x16 = bytemuck::cast(centre.simd_ge(nb));
                        code = (code | (mask & one)) << 1;
                    }
                }
                codes[y * width + x..y * width + x + 16].copy_from_slice(&code.to_array());
                x += 16;
            } else {
                codes[y * width + x] = census_at(yuv, height, width, y, x);
                x += 1;
            }
        }
    }
}

#[inline(always)]
fn load16(s: &[f32], at: usize) -> V {
    crate::vector::load(s, at)
}
