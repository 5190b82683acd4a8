//! Scenes deeper than the network's range (`Outputs::max_disparity`): the
//! network matches at most 256 px of disparity at full resolution, so a pair
//! whose disparities reach `D > 256` is downscaled by the smallest integer
//! factor `k = ⌈D / 256⌉`, run, and its map upscaled and multiplied by `k`.
//! Integer factors keep the downscaling an exact box filter (each network
//! pixel the mean of a k × k block) on the same pixel grid at every size.

use crate::error::{Error, Result};
use crate::frame::{Image, MIN_SIDE};

/// The network's disparity range at full resolution, pixels.
pub const NETWORK_MAX_DISPARITY: f32 = 256.0;

/// The downscaling factor for disparities up to `max_disparity` pixels.
pub fn factor_for(max_disparity: f32) -> Result<usize> {
    if !(max_disparity.is_finite() && max_disparity > 0.0 && max_disparity <= 1e5) {
        return Err(Error::InvalidArgument(format!(
            "the largest disparity must be a number of pixels in (0, 100000], not {max_disparity}"
        )));
    }
    Ok((max_disparity / NETWORK_MAX_DISPARITY).ceil().max(1.0) as usize)
}

/// The size of `width × height` downscaled by `k` (partial blocks at the right and bottom count).
pub fn scaled_size(width: usize, height: usize, k: usize) -> Result<(usize, usize)> {
    let (w, h) = (width.div_ceil(k), height.div_ceil(k));
    if w < MIN_SIDE || h < MIN_SIDE {
        return Err(Error::InvalidArgument(format!(
            "{width}x{height} downscaled by {k} for that disparity range is {w}x{h}, under {MIN_SIDE} px a side"
        )));
    }
    Ok((w, h))
}

/// `image` downscaled by `k`: each pixel the rounded mean of its k × k block
/// (clipped at the right and bottom edges), into `out` (resized to fit).
pub fn downscale_into(image: &Image, k: usize, out: &mut Vec<u8>) {
    let (w, h) = (image.width.div_ceil(k), image.height.div_ceil(k));
    out.resize(w * h * 3, 0);
    for y in 0..h {
        let rows = y * k..((y + 1) * k).min(image.height);
        for x in 0..w {
            let cols = x * k..((x + 1) * k).min(image.width);
            let mut sum = [0u32; 3];
            for sy in rows.clone() {
                for sx in cols.clone() {
                    let p = (sy * image.width + sx) * 3;
                    for (s, &v) in sum.iter_mut().zip(&image.rgb[p..p + 3]) {
                        *s += u32::from(v);
                    }
                }
            }
            let n = (rows.len() * cols.len()) as u32;
            for (o, s) in out[(y * w + x) * 3..][..3].iter_mut().zip(sum) {
                *o = ((s + n / 2) / n) as u8;
            }
        }
    }
}

/// The `w × h` map `small` (disparities of the pair downscaled by `k`) back at
/// `width × height`: bilinear between block centres, clamped at the edges,
/// times `gain` (`k` for a disparity, 1 for a confidence map). A non-finite sample (the left–right check's +inf) is not
/// blended: the pixel takes its nearest sample.
#[allow(clippy::too_many_arguments)]
pub fn upscale_into(
    small: &[f32],
    w: usize,
    h: usize,
    k: usize,
    gain: f32,
    out: &mut [f32],
    width: usize,
    height: usize,
) {
    let source = |x: usize, n: usize| {
        let s = ((x as f32 + 0.5) / k as f32 - 0.5).clamp(0.0, (n - 1) as f32);
        let s0 = s.floor() as usize;
        (s0, (s0 + 1).min(n - 1), s - s0 as f32)
    };
    for y in 0..height {
        let (y0, y1, ty) = source(y, h);
        for x in 0..width {
            let (x0, x1, tx) = source(x, w);
            let at = |yy: usize, xx: usize| small[yy * w + xx];
            let corners = [at(y0, x0), at(y0, x1), at(y1, x0), at(y1, x1)];
            let value = if corners.iter().all(|v| v.is_finite()) {
                let top = corners[0] + tx * (corners[1] - corners[0]);
                let bottom = corners[2] + tx * (corners[3] - corners[2]);
                top + ty * (bottom - top)
            } else {
                let (yy, xx) = (if ty < 0.5 { y0 } else { y1 }, if tx < 0.5 { x0 } else { x1 });
                at(yy, xx)
            };
            out[y * width + x] = value * gain;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_factor_is_the_smallest_integer_that_fits() {
        assert_eq!(factor_for(100.0).unwrap(), 1);
        assert_eq!(factor_for(256.0).unwrap(), 1);
        assert_eq!(factor_for(257.0).unwrap(), 2);
        assert_eq!(factor_for(512.0).unwrap(), 2);
        assert_eq!(factor_for(700.0).unwrap(), 3);
        for bad in [0.0, -5.0, f32::NAN, f32::INFINITY, 2e5] {
            assert!(factor_for(bad).is_err(), "{bad}");
        }
        assert!(scaled_size(100, 100, 4).is_err());
        assert_eq!(scaled_size(101, 64, 2).unwrap(), (51, 32));
    }

    #[test]
    fn a_constant_map_upscales_to_the_constant_times_k_and_blocks_average() {
        let rgb: Vec<u8> = (0..5 * 4 * 3).map(|i| (i * 7 % 256) as u8).collect();
        let image = Image { width: 5, height: 4, rgb: &rgb };
        let mut small = Vec::new();
        downscale_into(&image, 2, &mut small);
        assert_eq!(small.len(), 3 * 2 * 3);
        // Block (0, 0): pixels (0,0), (1,0), (0,1), (1,1), channel 0.
        let mean = [0, 1, 5, 6].iter().map(|&p| u32::from(rgb[p * 3])).sum::<u32>();
        assert_eq!(u32::from(small[0]), (mean + 2) / 4);
        // The last column's blocks are one pixel wide.
        assert_eq!(u32::from(small[2 * 3]), (u32::from(rgb[4 * 3]) + u32::from(rgb[9 * 3])).div_ceil(2));
        let mut out = vec![0.0; 5 * 4];
        upscale_into(&[3.0; 6], 3, 2, 2, 2.0, &mut out, 5, 4);
        assert!(out.iter().all(|&v| v == 6.0));
        let mut with_inf = [1.0f32; 6];
        with_inf[0] = f32::INFINITY;
        upscale_into(&with_inf, 3, 2, 2, 2.0, &mut out, 5, 4);
        assert!(out[0].is_infinite() && out.iter().filter(|v| v.is_infinite()).count() <= 4);
        assert!(out.iter().all(|v| v.is_infinite() || *v == 2.0));
    }
}
