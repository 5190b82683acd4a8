//! bf16 rounding and the staging of fp32 rows into zero-padded bf16 tile rows.

use super::layout::{StagedLayout, bf16_to_f32, f32_to_bf16, staged_row_len};
use crate::Concat;
use wide::f32x16;

/// Rounds `src` into `dst[..src.len()]` as [`f32_to_bf16`] does. With
/// AVX512-BF16, 32 values an instruction (`vcvtne2ps2bf16`, then one
/// `vcvtneps2bf16` for a remaining 16: the same round to nearest even and the
/// same flushing of subnormals), instead of the scalar rule's compare-and-add
/// per value.
#[inline(always)]
pub(crate) fn round_run(src: &[f32], dst: &mut [u16]) {
    let dst = &mut dst[..src.len()];
    #[allow(unused_mut)]
    let mut done = 0;
    #[cfg(all(target_arch = "x86_64", target_feature = "avx512bf16"))]
    {
        use std::arch::x86_64::{__m512bh, _mm512_cvtne2ps_pbh, _mm512_loadu_ps};
        while done + 32 <= src.len() {
            // SAFETY: the target feature is enabled at compile time (cfg); the
            // loads read src[done..done + 32] and the store writes
            // dst[done..done + 32], both in bounds (loop condition, equal lengths).
            unsafe {
                let lo = _mm512_loadu_ps(src.as_ptr().add(done));
                let hi = _mm512_loadu_ps(src.as_ptr().add(done + 16));
                let packed: __m512bh = _mm512_cvtne2ps_pbh(hi, lo);
                std::ptr::write_unaligned(dst.as_mut_ptr().add(done) as *mut __m512bh, packed);
            }
            done += 32;
        }
    }
    #[cfg(all(target_arch = "x86_64", target_feature = "avx512bf16"))]
    if done + 16 <= src.len() {
        let lanes: [f32; 16] = src[done..done + 16].try_into().expect("16 values");
        round16(f32x16::from(lanes), &mut dst[done..done + 16]);
        done += 16;
    }
    for (d, &s) in dst[done..].iter_mut().zip(&src[done..]) {
        *d = f32_to_bf16(s);
    }
}

/// 32 values rounded to bf16 (as [`f32_to_bf16`] does) into `dst`: `low` the
/// first 16, `high` the next; one `vcvtne2ps2bf16` with AVX512-BF16.
#[inline(always)]
pub(crate) fn round_pair(low: f32x16, high: f32x16, dst: &mut [u16]) {
    let dst: &mut [u16; 32] = dst.try_into().expect("32 channels");
    #[cfg(all(target_arch = "x86_64", target_feature = "avx512bf16"))]
    {
        use std::arch::x86_64::{__m512, __m512bh, _mm512_cvtne2ps_pbh};
        // SAFETY: the target feature is enabled at compile time (cfg); f32x16 and
        // __m512 are both 64 plain bytes, and __m512bh and [u16; 32] too.
        unsafe {
            let packed: __m512bh = _mm512_cvtne2ps_pbh(
                std::mem::transmute::<f32x16, __m512>(high),
                std::mem::transmute::<f32x16, __m512>(low),
            );
            *dst = std::mem::transmute::<__m512bh, [u16; 32]>(packed);
        }
    }
    #[cfg(not(all(target_arch = "x86_64", target_feature = "avx512bf16")))]
    for (d, v) in dst.iter_mut().zip(low.to_array().into_iter().chain(high.to_array())) {
        *d = f32_to_bf16(v);
    }
}

/// 16 values rounded to bf16 (as [`f32_to_bf16`] does) into `dst`; one
/// `vcvtneps2bf16` from the register with AVX512-BF16 (no trip through memory).
#[inline(always)]
pub(crate) fn round16(v: f32x16, dst: &mut [u16]) {
    let dst: &mut [u16; 16] = dst.try_into().expect("16 channels");
    #[cfg(all(target_arch = "x86_64", target_feature = "avx512bf16"))]
    {
        use std::arch::x86_64::{__m256bh, __m512, _mm512_cvtneps_pbh};
        // SAFETY: the target feature is enabled at compile time (cfg); f32x16 and
        // __m512 are both 64 plain bytes, and __m256bh and [u16; 16] 32.
        unsafe {
            let packed: __m256bh = _mm512_cvtneps_pbh(std::mem::transmute::<f32x16, __m512>(v));
            *dst = std::mem::transmute::<__m256bh, [u16; 16]>(packed);
        }
    }
    #[cfg(not(all(target_arch = "x86_64", target_feature = "avx512bf16")))]
    for (d, x) in dst.iter_mut().zip(v.to_array()) {
        *d = f32_to_bf16(x);
    }
}

/// `src` rounded to bf16 into `dst` (equal lengths), as [`f32_to_bf16`] rounds
/// each value: 32 values an instruction with AVX512-BF16.
pub fn round_to_bf16(src: &[f32], dst: &mut [u16]) {
    assert_eq!(src.len(), dst.len(), "one bf16 value a float");
    round_run(src, dst);
}

/// Reference of [`round_to_bf16`]: value by value.
pub fn round_to_bf16_reference(src: &[f32], dst: &mut [u16]) {
    assert_eq!(src.len(), dst.len(), "one bf16 value a float");
    for (d, &v) in dst.iter_mut().zip(src) {
        *d = f32_to_bf16(v);
    }
}

/// Channels `c0 .. c0 + n` of pixel `pixel` (possibly across both maps) into
/// `dst[..n]`, with `n = min(dst.len(), channels − c0)`; zeros after them.
#[inline(always)]
fn stage_channels(src: &Concat, pixel: usize, c0: usize, dst: &mut [u16]) {
    let ca = src.first_channels;
    let n = (src.channels() - c0).min(dst.len());
    let in_first = ca.saturating_sub(c0).min(n);
    if in_first > 0 {
        round_run(&src.first[pixel * ca + c0..pixel * ca + c0 + in_first], dst);
    }
    if in_first < n {
        let (cb, s0) = (src.second_channels, c0 + in_first - ca);
        round_run(&src.second[pixel * cb + s0..pixel * cb + s0 + n - in_first], &mut dst[in_first..]);
    }
    for z in &mut dst[n..] {
        *z = 0;
    }
}

/// Pixels `first .. first + count` of `src`, channels `c0 ..` (as
/// [`stage_channels`] stages one), into `dst` (`count` × `padded`). The split
/// between the two maps is the same for every pixel, so it is worked out once;
/// and the padding channels, when there are any, are zeroed with one fill of
/// the whole run instead of a short fill a pixel (a `memset` call each).
#[inline(always)]
fn stage_pixels(src: &Concat, c0: usize, first: usize, count: usize, padded: usize, dst: &mut [u16]) {
    let (ca, cb) = (src.first_channels, src.second_channels);
    let n = (src.channels() - c0).min(padded);
    let in_first = ca.saturating_sub(c0).min(n);
    let second_from = (c0 + in_first).saturating_sub(ca);
    if n < padded {
        dst.fill(0);
    }
    for (i, px) in dst.chunks_exact_mut(padded).take(count).enumerate() {
        let p = first + i;
        if in_first > 0 {
            round_run(&src.first[p * ca + c0..][..in_first], px);
        }
        if in_first < n {
            round_run(&src.second[p * cb + second_from..][..n - in_first], &mut px[in_first..]);
        }
    }
}

/// The map whose rows are channels `c0 .. c0 + padded` of `src`'s pixels,
/// back to back (nothing skipped or padded): the first map when it is all of
/// them, or the second when `c0` skips exactly the first (the body of a
/// `[lrl, features]` input).
#[inline(always)]
fn contiguous<'a>(src: &Concat<'a>, c0: usize, padded: usize) -> Option<&'a [f32]> {
    let (a, b) = (src.first_channels, src.second_channels);
    if c0 == 0 && b == 0 && a == padded {
        Some(src.first)
    } else if c0 == a && b == padded {
        Some(src.second)
    } else {
        None
    }
}

/// Stages `pixels` consecutive pixels of a flat map into `pixels_padded` rows of
/// `padded` channels; rows past `pixels` are zero.
pub(crate) fn stage_flat(src: &Concat, pixels: usize, padded: usize, pixels_padded: usize, staged: &mut [u16]) {
    if let Some(map) = contiguous(src, 0, padded) {
        round_run(&map[..pixels * padded], &mut staged[..pixels * padded]);
    } else {
        stage_pixels(src, 0, 0, pixels, padded, &mut staged[..pixels * padded]);
    }
    staged[pixels * padded..pixels_padded * padded].fill(0);
}

/// Stages channels `c0 .. c0 + padded` (zero past the input's) of input rows
/// `row0 − 1 .. row0 + rows + 1` of a `height × width` map as `rows + 2` staged
/// rows of `columns` pixels: staged column `x + 1` holds pixel `x`; column 0,
/// columns past `width` and rows outside the map are zero.
#[allow(clippy::too_many_arguments)]
pub(crate) fn stage_rows(
    src: &Concat,
    c0: usize,
    height: usize,
    width: usize,
    row0: usize,
    rows: usize,
    padded: usize,
    columns: usize,
    staged: &mut [u16],
) {
    for r in 0..rows + 2 {
        let row = &mut staged[r * columns * padded..(r + 1) * columns * padded];
        let y = (row0 + r).wrapping_sub(1);
        if y >= height {
            row.fill(0);
        } else {
            stage_one_row(src, c0, y, width, padded, row);
        }
    }
}

/// Channels `c0 .. c0 + padded` of map row `y` of `src` as one staged row
/// (`row`: whole columns of `padded` elements): column `x + 1` holds pixel
/// `x`; column 0 and the columns past `width` are zero.
#[inline(always)]
fn stage_one_row(src: &Concat, c0: usize, y: usize, width: usize, padded: usize, row: &mut [u16]) {
    row[..padded].fill(0);
    if let Some(map) = contiguous(src, c0, padded) {
        let pixels = &map[y * width * padded..(y + 1) * width * padded];
        round_run(pixels, &mut row[padded..(width + 1) * padded]);
    } else {
        stage_pixels(src, c0, y * width, width, padded, &mut row[padded..(width + 1) * padded]);
    }
    row[(width + 1) * padded..].fill(0);
}

/// Stages one row of `width` pixels — all of `src`, whose maps hold just that
/// row — into `out`, one staged row as a 3×3 layer's tiles read it
/// ([`staged_row_len`]`(width, src.channels())` elements; column
/// `x + 1` holds pixel `x`, rounded to bf16; the border columns and the
/// channels past `src.channels()` zero). For inputs a driver assembles row by
/// row, e.g. a merge layer's `[skip, upsampled]`.
pub fn stage_row(src: Concat, width: usize, out: &mut [u16]) {
    let padded = super::padded_channels(src.channels());
    src.assert_pixels(width);
    assert_eq!(out.len(), staged_row_len(width, src.channels()), "one staged row");
    stage_one_row(&src, 0, 0, width, padded, out);
}

/// Reference of [`stage_row`]: each value rounded alone, at its layout position.
pub fn stage_row_reference(src: Concat, width: usize, out: &mut [u16]) {
    let channels = src.channels();
    let values: Vec<f32> = (0..width * channels).map(|i| src.at(i / channels, i % channels)).collect();
    StagedLayout::Rows { width }.stage(&values, channels, out);
}

/// As [`stage_row`] for a row whose first map is already bf16 (`first`,
/// `first_channels` a pixel, copied as it is) and whose second is fp32
/// (rounded): e.g. a merge layer's `[skip, upsampled]` when the skip map was
/// stored as bf16.
pub fn stage_row_bf16_f32(
    first: &[u16],
    first_channels: usize,
    second: &[f32],
    second_channels: usize,
    width: usize,
    out: &mut [u16],
) {
    let (ca, cb) = (first_channels, second_channels);
    let padded = super::padded_channels(ca + cb);
    assert_eq!(first.len(), width * ca, "first map: one row");
    assert_eq!(second.len(), width * cb, "second map: one row");
    assert_eq!(out.len(), staged_row_len(width, ca + cb), "one staged row");
    out[..padded].fill(0);
    let pixels = &mut out[padded..(width + 1) * padded];
    if ca + cb < padded {
        pixels.fill(0);
    }
    for (x, px) in pixels.chunks_exact_mut(padded).enumerate() {
        px[..ca].copy_from_slice(&first[x * ca..(x + 1) * ca]);
        round_run(&second[x * cb..(x + 1) * cb], &mut px[ca..ca + cb]);
    }
    out[(width + 1) * padded..].fill(0);
}

/// Reference of [`stage_row_bf16_f32`]: the bf16 map widened (exactly), then
/// [`stage_row_reference`].
pub fn stage_row_bf16_f32_reference(
    first: &[u16],
    first_channels: usize,
    second: &[f32],
    second_channels: usize,
    width: usize,
    out: &mut [u16],
) {
    let widened: Vec<f32> = first.iter().map(|&h| bf16_to_f32(h)).collect();
    stage_row_reference(Concat::pair(&widened, first_channels, second, second_channels), width, out);
}

/// As [`stage_rows`] for a 32-channel map already in bf16 (`map`: row `y` at
/// `y · stride`, `width × 32` values), copied: input rows `row0 − 1 .. row0 +
/// rows + 1` as `rows + 2` staged rows of `columns` pixels, zero outside.
#[allow(clippy::too_many_arguments)]
pub(crate) fn copy_rows(
    map: &[u16],
    stride: usize,
    height: usize,
    width: usize,
    row0: usize,
    rows: usize,
    columns: usize,
    staged: &mut [u16],
) {
    const CHANNELS: usize = super::BF16_CHANNELS_PER_STEP;
    for r in 0..rows + 2 {
        let row = &mut staged[r * columns * CHANNELS..(r + 1) * columns * CHANNELS];
        let y = (row0 + r).wrapping_sub(1);
        if y >= height {
            row.fill(0);
            continue;
        }
        row[..CHANNELS].fill(0);
        row[CHANNELS..(width + 1) * CHANNELS].copy_from_slice(&map[y * stride..y * stride + width * CHANNELS]);
        row[(width + 1) * CHANNELS..].fill(0);
    }
}

/// The head channels of all nine taps of each output pixel, im2col'd: for
/// output rows `row0 .. row0 + rows` and `columns` pixels a row, 32 elements a
/// pixel, element `tap·head + c` = channel `c` at `(y + dy − 1, x + dx − 1)`
/// (zero outside the map and past `9·head`). The head channels are first staged
/// as rows with a zero border (`rows_scratch`: `(rows + 2)·(width + 2)·head`),
/// so that each tap row (dx = 0, 1, 2) is one contiguous run of `3·head`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn stage_head_taps(
    src: &Concat,
    head: usize,
    height: usize,
    width: usize,
    row0: usize,
    rows: usize,
    columns: usize,
    staged: &mut [u16],
    rows_scratch: &mut [u16],
) {
    let line = (width + 2) * head;
    for r in 0..rows + 2 {
        let dst = &mut rows_scratch[r * line..(r + 1) * line];
        let y = (row0 + r).wrapping_sub(1);
        if y >= height {
            dst.fill(0);
        } else if src.first_channels == head {
            // The head is the whole first map (FDSCS's lrl): one run a row.
            dst[..head].fill(0);
            round_run(&src.first[y * width * head..(y + 1) * width * head], &mut dst[head..(width + 1) * head]);
            dst[(width + 1) * head..].fill(0);
        } else if head < src.first_channels {
            // A prefix of each pixel of the first map (a padded [lrl, context] window).
            let ca = src.first_channels;
            dst[..head].fill(0);
            let pixels = &src.first[y * width * ca..(y + 1) * width * ca];
            for (px, from) in dst[head..(width + 1) * head].chunks_exact_mut(head).zip(pixels.chunks_exact(ca)) {
                for (d, &v) in px.iter_mut().zip(from) {
                    *d = f32_to_bf16(v);
                }
            }
            dst[(width + 1) * head..].fill(0);
        } else {
            dst.fill(0);
            for x in 0..width {
                stage_channels(src, y * width + x, 0, &mut dst[(x + 1) * head..(x + 2) * head]);
            }
        }
    }
    // Fixed-length runs (9 elements for FDSCS's 3-channel head) compile to
    // vector moves; a variable-length copy is a `memcpy` call per tap row.
    match head {
        1 => gather_taps::<3>(rows, width, columns, line, staged, rows_scratch),
        2 => gather_taps::<6>(rows, width, columns, line, staged, rows_scratch),
        3 => gather_taps::<9>(rows, width, columns, line, staged, rows_scratch),
        _ => unreachable!("a head is 1 to 3 channels"),
    }
}

/// The im2col step of [`stage_head_taps`] for runs of `RUN = 3·head` elements.
#[inline(always)]
fn gather_taps<const RUN: usize>(
    rows: usize,
    width: usize,
    columns: usize,
    line: usize,
    staged: &mut [u16],
    rows_scratch: &[u16],
) {
    const STEP: usize = 32;
    let head = RUN / 3;
    for r in 0..rows {
        for x in 0..width {
            let dst: &mut [u16; STEP] =
                (&mut staged[(r * columns + x) * STEP..(r * columns + x + 1) * STEP]).try_into().expect("one step");
            for dy in 0..3 {
                let from: &[u16; RUN] = rows_scratch[(r + dy) * line + x * head..][..RUN].try_into().expect("a run");
                let to: &mut [u16; RUN] = (&mut dst[dy * RUN..(dy + 1) * RUN]).try_into().expect("a run");
                *to = *from;
            }
            dst[3 * RUN..].fill(0);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rounding_is_to_nearest_even() {
        // 1 + 2^-8 is halfway between two bf16 values: ties go to the even one (1.0).
        assert_eq!(f32_to_bf16(1.0 + 2f32.powi(-8)), f32_to_bf16(1.0));
        // 1 + 3·2^-8 is halfway too: the even neighbour is 1 + 2^-6.
        assert_eq!(bf16_to_f32(f32_to_bf16(1.0 + 3.0 * 2f32.powi(-8))), 1.0 + 2f32.powi(-6));
        assert_eq!(bf16_to_f32(f32_to_bf16(-2.5)), -2.5);
        assert_eq!(f32_to_bf16(f32::MIN_POSITIVE / 2.0), 0);
        assert_eq!(bf16_to_f32(f32_to_bf16(1.0 + 2f32.powi(-9))), 1.0);
    }

    #[test]
    fn vector_rounding_equals_scalar_rounding() {
        // Finite values of every exponent, ties, subnormals; lengths around 32.
        let mut state = 0x9E37_79B9u32;
        let mut values: Vec<f32> = (0..4099)
            .map(|i| {
                state ^= state << 13;
                state ^= state >> 17;
                state ^= state << 5;
                let bits = match i % 4 {
                    0 => state & 0xFFFF_0000 | 0x8000, // a tie
                    1 => state & 0x807F_FFFF,          // a subnormal
                    _ => state,
                };
                f32::from_bits(bits)
            })
            .filter(|v| v.is_finite())
            .collect();
        values.truncate(4000);
        for len in [0, 1, 15, 16, 17, 31, 32, 33, 48, 49, 64, 95, 4000] {
            let mut dst = vec![0xFFFFu16; len];
            round_run(&values[..len], &mut dst);
            for (i, (&d, &v)) in dst.iter().zip(&values).enumerate() {
                assert_eq!(d, f32_to_bf16(v), "len {len}, element {i}: {v:e}");
            }
        }
    }
}
