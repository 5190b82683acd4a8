//! 2×2 max-pool, stride 2, no padding (TF "VALID": a trailing odd row/column is dropped).
//!
//! Contract: `out[y][x][c] = max(in[2y][2x][c], in[2y][2x+1][c], in[2y+1][2x][c], in[2y+1][2x+1][c])`
//! for an `height × width × channels` input and a `⌊h/2⌋ × ⌊w/2⌋ × channels` output.

use crate::vector::{load, store};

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
    let (oh, ow) = (height / 2, width / 2);
    let vector_channels = channels - channels % 16;
    for y in 0..oh {
        for x in 0..ow {
            let src = [(2 * y, 2 * x), (2 * y, 2 * x + 1), (2 * y + 1, 2 * x), (2 * y + 1, 2 * x + 1)]
                .map(|(sy, sx)| (sy * width + sx) * channels);
            let dst = (y * ow + x) * channels;
            for c in (0..vector_channels).step_by(16) {
                let m = load(input, src[0] + c)
                    .max(load(input, src[1] + c))
                    .max(load(input, src[2] + c))
                    .max(load(input, src[3] + c));
                store(out, dst + c, m, 16);
            }
            for c in vector_channels..channels {
                out[dst + c] = input[src[0] + c].max(input[src[1] + c]).max(input[src[2] + c]).max(input[src[3] + c]);
            }
        }
    }
}
