//! Half resolution, `lrl` and colour space (SPEC §0–§2), bit-exact to the
//! authors' TensorFlow CPU arithmetic.
//!
//! Contract, for an `height × width` 8-bit RGB image (HWC, 3 channels):
//! - `v = u8 · f32(1/255)` (a multiply: TF's `to_float / 255` compiles to one);
//! - odd height: a copy of row 0 is added on top; odd width: a copy of column 0 on the left;
//! - each 2×2 block: `(((tl + tr) + bl) + br) / 4` → `half`, `h × w × 3`, `h = ⌈H/2⌉`, `w = ⌈W/2⌉`;
//! - `lrl = 2·half − 1` (no fused multiply-add);
//! - YUV per pixel: channel j = `fma(B, K[2][j], fma(G, K[1][j], R·K[0][j]))`.

/// TF's `_rgb_to_yuv_kernel`, rows R, G, B; columns Y, U, V.
#[allow(clippy::excessive_precision)] // spelled as in TF and SPEC.md
pub const RGB_TO_YUV: [[f32; 3]; 3] =
    [[0.299, -0.14714119, 0.61497538], [0.587, -0.28886916, -0.51496512], [0.114, 0.43601035, -0.10001026]];

const INV_255: f32 = 1.0 / 255.0;

fn check(rgb: &[u8], height: usize, width: usize, lrl: &[f32], yuv: &[f32]) -> (usize, usize) {
    assert_eq!(rgb.len(), height * width * 3, "rgb size");
    let (h, w) = (height.div_ceil(2), width.div_ceil(2));
    assert!(lrl.is_empty() || lrl.len() == h * w * 3, "lrl size");
    assert_eq!(yuv.len(), h * w * 3, "yuv size");
    (h, w)
}

/// Source row/column of half-res output `(i, k)` of the 2×2 block, with the odd-size duplication.
#[inline(always)]
fn source(index: usize, k: usize, odd: bool) -> usize {
    let padded = 2 * index + k;
    if odd { padded.saturating_sub(1) } else { padded }
}

/// `fma(B, K[2][j], fma(G, K[1][j], R·K[0][j]))` for j = Y, U, V.
#[inline(always)]
pub fn rgb_to_yuv(r: f32, g: f32, b: f32) -> [f32; 3] {
    std::array::from_fn(|j| b.mul_add(RGB_TO_YUV[2][j], g.mul_add(RGB_TO_YUV[1][j], r * RGB_TO_YUV[0][j])))
}

/// Scalar oracle. Writes `yuv` and, unless `lrl` is empty, `lrl`.
pub fn half_res_yuv_reference(rgb: &[u8], height: usize, width: usize, lrl: &mut [f32], yuv: &mut [f32]) {
    let (h, w) = check(rgb, height, width, lrl, yuv);
    let value = |y: usize, x: usize, c: usize| rgb[(y * width + x) * 3 + c] as f32 * INV_255;
    for i in 0..h {
        let (y0, y1) = (source(i, 0, height % 2 == 1), source(i, 1, height % 2 == 1));
        for j in 0..w {
            let (x0, x1) = (source(j, 0, width % 2 == 1), source(j, 1, width % 2 == 1));
            let half: [f32; 3] = std::array::from_fn(|c| {
                (((value(y0, x0, c) + value(y0, x1, c)) + value(y1, x0, c)) + value(y1, x1, c)) / 4.0
            });
            let o = (i * w + j) * 3;
            if !lrl.is_empty() {
                for c in 0..3 {
                    lrl[o + c] = 2.0 * half[c] - 1.0;
                }
            }
            yuv[o..o + 3].copy_from_slice(&rgb_to_yuv(half[0], half[1], half[2]));
        }
    }
}

/// Row-streaming kernel: each half-res row reads two source rows once, as
/// contiguous slices, and converts 8-bit values through a 256-entry table
/// (`u8 · f32(1/255)` precomputed, so the same bits as the reference).
pub fn half_res_yuv(rgb: &[u8], height: usize, width: usize, lrl: &mut [f32], yuv: &mut [f32]) {
    let (h, w) = check(rgb, height, width, lrl, yuv);
    let table: [f32; 256] = std::array::from_fn(|v| v as f32 * INV_255);
    let odd_w = width % 2 == 1;
    for i in 0..h {
        let (y0, y1) = (source(i, 0, height % 2 == 1), source(i, 1, height % 2 == 1));
        let top = &rgb[y0 * width * 3..(y0 + 1) * width * 3];
        let bottom = &rgb[y1 * width * 3..(y1 + 1) * width * 3];
        let yuv_row = &mut yuv[i * w * 3..(i + 1) * w * 3];
        for j in 0..w {
            let (x0, x1) = (source(j, 0, odd_w), source(j, 1, odd_w));
            let half: [f32; 3] = std::array::from_fn(|c| {
                let (a, b) = (table[top[x0 * 3 + c] as usize], table[top[x1 * 3 + c] as usize]);
                let (d, e) = (table[bottom[x0 * 3 + c] as usize], table[bottom[x1 * 3 + c] as usize]);
                (((a + b) + d) + e) * 0.25
            });
            yuv_row[j * 3..j * 3 + 3].copy_from_slice(&rgb_to_yuv(half[0], half[1], half[2]));
            if !lrl.is_empty() {
                let o = (i * w + j) * 3;
                for c in 0..3 {
                    lrl[o + c] = 2.0 * half[c] - 1.0;
                }
            }
        }
    }
}
