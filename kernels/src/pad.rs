//! Reflect padding to multiples of 16 (model.md §6), of a channel concatenation.
//!
//! Contract: `py = (16 − h mod 16) mod 16`, `top = py / 2`, `bottom = py − top`
//! (same for x: `left`, `right`). Output `(h+py) × (w+px) × C` with
//! `out[Y][X] = in[reflect(Y − top, h)][reflect(X − left, w)]` where
//! `reflect(i, n)` mirrors without repeating the edge (−1 → 1, n → n−2).
//! `C` is the channel count of the [`Concat`] input, its first map first.
//! Valid for `h, w ≥ 9` (a pad never exceeds 15, so `top, bottom ≤ 8 ≤ n − 1`).
//! A call writes padded rows `row0 ..` only, so a driver can pad band by band.

use crate::Concat;

/// Padding of one dimension: `(before, after)`.
pub fn reflect_pad_amounts(n: usize) -> (usize, usize) {
    let p = (16 - n % 16) % 16;
    (p / 2, p - p / 2)
}

/// Padded size of one dimension.
pub fn padded_len(n: usize) -> usize {
    n.div_ceil(16) * 16
}

#[inline(always)]
fn reflect(i: isize, n: usize) -> usize {
    let n = n as isize;
    let r = if i < 0 {
        -i
    } else if i >= n {
        2 * (n - 1) - i
    } else {
        i
    };
    r as usize
}

/// Checks shapes; returns the number of output rows in `out_rows`.
fn check(src: &Concat, height: usize, width: usize, out_rows: &[f32], row0: usize) -> usize {
    assert!(height >= 9 && width >= 9, "reflect padding needs at least 9×9");
    src.assert_pixels(height * width);
    let row_len = padded_len(width) * src.channels();
    assert!(row_len > 0 && out_rows.len().is_multiple_of(row_len), "output is whole padded rows");
    let rows = out_rows.len() / row_len;
    assert!(row0 + rows <= padded_len(height), "rows inside the padded map");
    rows
}

/// Scalar oracle. Writes padded rows `row0 .. row0 + rows` (`out_rows` holds exactly those).
pub fn reflect_pad16_reference(src: Concat, height: usize, width: usize, out_rows: &mut [f32], row0: usize) {
    let rows = check(&src, height, width, out_rows, row0);
    let (top, _) = reflect_pad_amounts(height);
    let (left, _) = reflect_pad_amounts(width);
    let (pw, c) = (padded_len(width), src.channels());
    for r in 0..rows {
        let sy = reflect((row0 + r) as isize - top as isize, height);
        for x in 0..pw {
            let sx = reflect(x as isize - left as isize, width);
            for ch in 0..c {
                out_rows[(r * pw + x) * c + ch] = src.at(sy * width + sx, ch);
            }
        }
    }
}

/// Copy kernel: each output pixel is two contiguous slice copies (the two maps'
/// channels). For the network's `[lrl, context]` (3 + 32 channels) the copies
/// have fixed lengths and compile to vector moves; other shapes call `memcpy`
/// per pixel (measured: 2 % of a fast frame before the fixed-length case).
pub fn reflect_pad16(src: Concat, height: usize, width: usize, out_rows: &mut [f32], row0: usize) {
    check(&src, height, width, out_rows, row0);
    match (src.first_channels, src.second_channels) {
        (3, 32) => pad_rows(&src, height, width, out_rows, row0, copy_fixed::<3>, copy_fixed::<32>),
        _ => pad_rows(&src, height, width, out_rows, row0, <[f32]>::copy_from_slice, <[f32]>::copy_from_slice),
    }
}

#[inline(always)]
fn copy_fixed<const N: usize>(dst: &mut [f32], src: &[f32]) {
    let dst: &mut [f32; N] = dst.try_into().expect("N channels");
    *dst = src.try_into().expect("N channels");
}

#[inline(always)]
fn pad_rows(
    src: &Concat,
    height: usize,
    width: usize,
    out_rows: &mut [f32],
    row0: usize,
    copy_first: impl Fn(&mut [f32], &[f32]),
    copy_second: impl Fn(&mut [f32], &[f32]),
) {
    let (top, _) = reflect_pad_amounts(height);
    let (left, _) = reflect_pad_amounts(width);
    let pw = padded_len(width);
    let (ca, cb) = (src.first_channels, src.second_channels);
    for (r, out_row) in out_rows.chunks_exact_mut(pw * (ca + cb)).enumerate() {
        let sy = reflect((row0 + r) as isize - top as isize, height);
        for (x, px) in out_row.chunks_exact_mut(ca + cb).enumerate() {
            let s = sy * width + reflect(x as isize - left as isize, width);
            let (first, second) = px.split_at_mut(ca);
            copy_first(first, &src.first[s * ca..(s + 1) * ca]);
            copy_second(second, &src.second[s * cb..(s + 1) * cb]);
        }
    }
}

/// Checks shapes of the one-map pad; returns the number of output rows.
fn check_map<T>(
    src: &[T],
    channels: usize,
    stride: usize,
    height: usize,
    width: usize,
    out_rows: &[T],
    row0: usize,
) -> usize {
    assert!(height >= 9 && width >= 9, "reflect padding needs at least 9×9");
    assert!(channels > 0 && stride >= width * channels, "rows hold `width × channels` values");
    assert!(src.len() >= (height - 1) * stride + width * channels, "source map size");
    let row_len = padded_len(width) * channels;
    assert!(out_rows.len().is_multiple_of(row_len), "output is whole padded rows");
    let rows = out_rows.len() / row_len;
    assert!(row0 + rows <= padded_len(height), "rows inside the padded map");
    rows
}

/// Scalar oracle of [`reflect_pad16_map`].
pub fn reflect_pad16_map_reference<T: Copy>(
    src: &[T],
    channels: usize,
    stride: usize,
    height: usize,
    width: usize,
    out_rows: &mut [T],
    row0: usize,
) {
    let rows = check_map(src, channels, stride, height, width, out_rows, row0);
    let (top, _) = reflect_pad_amounts(height);
    let (left, _) = reflect_pad_amounts(width);
    let pw = padded_len(width);
    for r in 0..rows {
        let sy = reflect((row0 + r) as isize - top as isize, height);
        for x in 0..pw {
            let sx = reflect(x as isize - left as isize, width);
            for ch in 0..channels {
                out_rows[(r * pw + x) * channels + ch] = src[sy * stride + sx * channels + ch];
            }
        }
    }
}

/// The same padding (contract at the top) of one map of any element type
/// whose row `y` starts at `y · stride` — the fast path pads `lrl` (fp32) and
/// the context map (bf16, each row in the first half of its fp32 slot) apart,
/// so that u1u1_5 reads the bf16 context as it is. Each padded row is one copy
/// of the source row plus the ≤ 8 mirrored pixels each side.
pub fn reflect_pad16_map<T: Copy>(
    src: &[T],
    channels: usize,
    stride: usize,
    height: usize,
    width: usize,
    out_rows: &mut [T],
    row0: usize,
) {
    check_map(src, channels, stride, height, width, out_rows, row0);
    let (top, _) = reflect_pad_amounts(height);
    let (left, _) = reflect_pad_amounts(width);
    let pw = padded_len(width);
    for (r, out_row) in out_rows.chunks_exact_mut(pw * channels).enumerate() {
        let sy = reflect((row0 + r) as isize - top as isize, height);
        let src_row = &src[sy * stride..sy * stride + width * channels];
        out_row[left * channels..(left + width) * channels].copy_from_slice(src_row);
        let mirrored = (0..left).chain(left + width..pw);
        for x in mirrored {
            let sx = reflect(x as isize - left as isize, width);
            out_row[x * channels..(x + 1) * channels].copy_from_slice(&src_row[sx * channels..(sx + 1) * channels]);
        }
    }
}
