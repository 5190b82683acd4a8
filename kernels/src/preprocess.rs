//! Half resolution, `lrl` and colour space (model.md §0–§2), bit-exact to the
//! authors' TensorFlow CPU arithmetic.
//!
//! Contract, for an `height × width` 8-bit RGB image (HWC, 3 channels):
//! - `v = u8 · f32(1/255)` (a multiply: TF's `to_float / 255` compiles to one);
//! - odd height: a copy of row 0 is added on top; odd width: a copy of column 0 on the left;
//! - each 2×2 block: `(((tl + tr) + bl) + br) / 4` → `half`, `h × w × 3`, `h = ⌈H/2⌉`, `w = ⌈W/2⌉`;
//! - `lrl = 2·half − 1` (no fused multiply-add);
//! - YUV per pixel: channel j = `fma(B, K[2][j], fma(G, K[1][j], R·K[0][j]))`.

#[cfg(all(target_arch = "x86_64", target_feature = "avx512vbmi"))]
use crate::vector::{V, interleave3};

/// TF's `_rgb_to_yuv_kernel`, rows R, G, B; columns Y, U, V.
#[allow(clippy::excessive_precision)] // spelled as in TF and docs/model.md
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
/// contiguous slices. With AVX512-VBMI, 16 output pixels a step: four byte
/// permutes pick each (corner, channel) of 16 pixels out of the 96 source
/// bytes of each row, widened and multiplied by `f32(1/255)` (the same bits as
/// the reference's product), summed and converted in vectors, and the
/// channels interleaved back in registers. Elsewhere (and for the first
/// column of an odd width and a row's last < 16 pixels) the scalar rule, with
/// `u8 · f32(1/255)` from a 256-entry table.
pub fn half_res_yuv(rgb: &[u8], height: usize, width: usize, lrl: &mut [f32], yuv: &mut [f32]) {
    let (h, w) = check(rgb, height, width, lrl, yuv);
    let table: [f32; 256] = std::array::from_fn(|v| v as f32 * INV_255);
    let odd_w = width % 2 == 1;
    for i in 0..h {
        let (y0, y1) = (source(i, 0, height % 2 == 1), source(i, 1, height % 2 == 1));
        let top = &rgb[y0 * width * 3..(y0 + 1) * width * 3];
        let bottom = &rgb[y1 * width * 3..(y1 + 1) * width * 3];
        let yuv_row = &mut yuv[i * w * 3..(i + 1) * w * 3];
        let mut lrl_row = if lrl.is_empty() { None } else { Some(&mut lrl[i * w * 3..(i + 1) * w * 3]) };
        let mut j = 0;
        while j < w {
            // An odd width's column 0 repeats its source column: the scalar rule.
            #[cfg(all(target_arch = "x86_64", target_feature = "avx512vbmi"))]
            if j >= usize::from(odd_w) && j + 16 <= w {
                // Source pixels 2j, 2j + 1 (minus one for an odd width) of 16 outputs: 96 bytes.
                let at = 3 * (2 * j - usize::from(odd_w));
                let rows = [&top[at..at + 96], &bottom[at..at + 96]].map(|r| <&[u8; 96]>::try_from(r).expect("96"));
                let (yuv_px, lrl_px) = vector16(rows);
                for (k, v) in yuv_px.iter().enumerate() {
                    yuv_row[j * 3 + 16 * k..j * 3 + 16 * (k + 1)].copy_from_slice(&v.to_array());
                }
                if let Some(l) = lrl_row.as_deref_mut() {
                    for (k, v) in lrl_px.iter().enumerate() {
                        l[j * 3 + 16 * k..j * 3 + 16 * (k + 1)].copy_from_slice(&v.to_array());
                    }
                }
                j += 16;
                continue;
            }
            let (x0, x1) = (source(j, 0, odd_w), source(j, 1, odd_w));
            let half: [f32; 3] = std::array::from_fn(|c| {
                let (a, b) = (table[top[x0 * 3 + c] as usize], table[top[x1 * 3 + c] as usize]);
                let (d, e) = (table[bottom[x0 * 3 + c] as usize], table[bottom[x1 * 3 + c] as usize]);
                (((a + b) + d) + e) * 0.25
            });
            yuv_row[j * 3..j * 3 + 3].copy_from_slice(&rgb_to_yuv(half[0], half[1], half[2]));
            if let Some(l) = lrl_row.as_deref_mut() {
                for c in 0..3 {
                    l[j * 3 + c] = 2.0 * half[c] - 1.0;
                }
            }
            j += 1;
        }
    }
}

/// 16 half-res pixels from the 96 bytes (32 RGB pixels) of their top and
/// bottom source rows: YUV and lrl, each as three vectors of interleaved channels.
#[cfg(all(target_arch = "x86_64", target_feature = "avx512vbmi"))]
#[inline(always)]
fn vector16(rows: [&[u8; 96]; 2]) -> ([V; 3], [V; 3]) {
    use std::arch::x86_64::{
        __m128i, __m512i, _mm512_castsi512_si128, _mm512_cvtepu8_epi32, _mm512_extracti32x4_epi32, _mm512_loadu_si512,
        _mm512_permutex2var_epi8,
    };
    // Byte 6p + 3k + c of a row is channel c of corner k (left, right) of output p;
    // segment s = 3k + c holds those 16 bytes. Permute 0 yields segments 0..4, 1 yields 4..6.
    const fn indices(permute: usize) -> [u8; 64] {
        let mut idx = [0u8; 64];
        let mut i = 0;
        while i < 64 {
            let (segment, p) = (4 * permute + i / 16, i % 16);
            if segment < 6 {
                let (k, c) = (segment / 3, segment % 3);
                idx[i] = (6 * p + 3 * k + c) as u8;
            }
            i += 1;
        }
        idx
    }
    const IDX: [[u8; 64]; 2] = [indices(0), indices(1)];
    let inv = V::splat(INV_255);
    // value[row][k][c]: the 16 pixels' corner-k channel-c values, `u8 · f32(1/255)`.
    let value: [[[V; 3]; 2]; 2] = rows.map(|row| {
        let mut bytes = [0u8; 128];
        bytes[..96].copy_from_slice(row);
        // SAFETY: avx512f/avx512bw/avx512vbmi are enabled at compile time (cfg:
        // VBMI implies them on every CPU that has it); the loads read the two
        // 64-byte halves of `bytes` and the 64-byte index constants; the
        // transmutes are between 64-byte plain vectors.
        unsafe {
            let (lo, hi) =
                (_mm512_loadu_si512(bytes.as_ptr().cast()), _mm512_loadu_si512(bytes.as_ptr().add(64).cast()));
            let picked: [__m512i; 2] =
                IDX.map(|idx| _mm512_permutex2var_epi8(lo, _mm512_loadu_si512(idx.as_ptr().cast()), hi));
            let segment = |s: usize| -> V {
                let quarter: __m128i = match s % 4 {
                    0 => _mm512_castsi512_si128(picked[s / 4]),
                    1 => _mm512_extracti32x4_epi32::<1>(picked[s / 4]),
                    2 => _mm512_extracti32x4_epi32::<2>(picked[s / 4]),
                    _ => _mm512_extracti32x4_epi32::<3>(picked[s / 4]),
                };
                let words: wide::i32x16 = std::mem::transmute::<__m512i, wide::i32x16>(_mm512_cvtepu8_epi32(quarter));
                V::from_i32x16(words) * inv
            };
            [[segment(0), segment(1), segment(2)], [segment(3), segment(4), segment(5)]]
        }
    });
    // (((top left + top right) + bottom left) + bottom right) / 4, channel by channel.
    let half: [V; 3] = std::array::from_fn(|c| {
        (((value[0][0][c] + value[0][1][c]) + value[1][0][c]) + value[1][1][c]) * V::splat(0.25)
    });
    let [r, g, b] = half;
    let yuv = std::array::from_fn(|j| {
        let k = |row: usize| V::splat(RGB_TO_YUV[row][j]);
        b.mul_add(k(2), g.mul_add(k(1), r * k(0)))
    });
    let lrl = half.map(|v| v * V::splat(2.0) - V::splat(1.0));
    (interleave3(yuv), interleave3(lrl))
}
