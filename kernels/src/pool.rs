//! 2×2 max-pool, stride 2, no padding (TF "VALID": a trailing odd row/column is dropped).
//!
//! Contract: `out[y][x][c] = max(in[2y][2x][c], in[2y][2x+1][c], in[2y+1][2x][c], in[2y+1][2x+1][c])`
//! for an `height × width × channels` input and a `⌊h/2⌋ × ⌊w/2⌋ × channels` output.

use crate::vector::{V, load, store};

fn check(input: &[f32], height: usize, width: usize, channels: usize, out: &[f32]) {
    assert_eq!(input.len(), height * width * channels, "input size");
    assert_eq!(out.len(), (height / 2) * (width / 2) * channels, "output size");
}

/// Scalar oracle.
pub fn maxpool2x2_reference(input: &[f32], height: usize, width: usize, channels: usize, out: &mut [f32]) {
    check(input, height, width, channels, out);
    let at = |y: usize, x: usize, c: usize| input[(y * width + x) * channels + c];
    for y in 0..height / 2 {
        for x in 0..width / 2 {
            for c in 0..channels {
                let m = at(2 * y, 2 * x, c).max(at(2 * y, 2 * x + 1, c)).max(at(2 * y + 1, 2 * x, c)).max(at(
                    2 * y + 1,
                    2 * x + 1,
                    c,
                ));
                out[(y * (width / 2) + x) * channels + c] = m;
            }
        }
    }
}

/// SIMD kernel: 16 channels per vector, scalar for a channel tail under 16.
pub fn maxpool2x2(input: &[f32], height: usize, width: usize, channels: usize, out: &mut [f32]) {
    check(input, height, width, channels, out);
    pool_pixels(height, width, channels, width * channels, |at| load(input, at), |at| input[at], out);
}

/// The 2×2 max of every output pixel, 16 channels a vector: `lanes(at)` and
/// `value(at)` read the input's 16 channels and one channel from element `at`,
/// input row `y` starting at `y · stride`.
#[inline(always)]
fn pool_pixels(
    height: usize,
    width: usize,
    channels: usize,
    stride: usize,
    lanes: impl Fn(usize) -> V,
    value: impl Fn(usize) -> f32,
    out: &mut [f32],
) {
    let (oh, ow) = (height / 2, width / 2);
    let vector_channels = channels - channels % 16;
    for y in 0..oh {
        for x in 0..ow {
            let src = [(2 * y, 2 * x), (2 * y, 2 * x + 1), (2 * y + 1, 2 * x), (2 * y + 1, 2 * x + 1)]
                .map(|(sy, sx)| sy * stride + sx * channels);
            let dst = (y * ow + x) * channels;
            for c in (0..vector_channels).step_by(16) {
                let m = lanes(src[0] + c).max(lanes(src[1] + c)).max(lanes(src[2] + c)).max(lanes(src[3] + c));
                store(out, dst + c, m, 16);
            }
            for c in vector_channels..channels {
                out[dst + c] = value(src[0] + c).max(value(src[1] + c)).max(value(src[2] + c)).max(value(src[3] + c));
            }
        }
    }
}

fn check_bf16(input: &[u16], stride: usize, height: usize, width: usize, channels: usize, out: &[f32]) {
    assert!(stride >= width * channels, "a row holds width × channels values");
    assert!(height == 0 || input.len() >= (height - 1) * stride + width * channels, "input rows");
    assert_eq!(out.len(), (height / 2) * (width / 2) * channels, "output size");
}

/// Reference of [`maxpool2x2_bf16`]: each bf16 value widened to fp32
/// (exactly), then [`maxpool2x2_reference`]'s rule.
pub fn maxpool2x2_bf16_reference(
    input: &[u16],
    stride: usize,
    height: usize,
    width: usize,
    channels: usize,
    out: &mut [f32],
) {
    check_bf16(input, stride, height, width, channels, out);
    let at = |y: usize, x: usize, c: usize| f32::from_bits(u32::from(input[y * stride + x * channels + c]) << 16);
    for y in 0..height / 2 {
        for x in 0..width / 2 {
            for c in 0..channels {
                let top = at(2 * y, 2 * x, c).max(at(2 * y, 2 * x + 1, c));
                let m = top.max(at(2 * y + 1, 2 * x, c)).max(at(2 * y + 1, 2 * x + 1, c));
                out[(y * (width / 2) + x) * channels + c] = m;
            }
        }
    }
}

/// 2×2 max-pool of a bf16 map (row `y` at `y · stride`, `width × channels`
/// values) into fp32 — the fast path pools skip₅ from its bf16 rows. The max
/// of the rounded values is the rounding of the max (rounding is monotonic),
/// so a consumer that rounds its input sees what pooling the fp32 map gave.
/// SIMD: 16 channels widened per vector, scalar for a channel tail under 16.
pub fn maxpool2x2_bf16(input: &[u16], stride: usize, height: usize, width: usize, channels: usize, out: &mut [f32]) {
    check_bf16(input, stride, height, width, channels, out);
    let widen = |at: usize| {
        let bits: &[u16; 16] = input[at..at + 16].try_into().expect("16 lanes");
        V::from(bits.map(|h| f32::from_bits(u32::from(h) << 16)))
    };
    let value = |at: usize| f32::from_bits(u32::from(input[at]) << 16);
    pool_pixels(height, width, channels, stride, widen, value, out);
}
