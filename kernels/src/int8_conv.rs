//! An int8 3×3 convolution for the VNNI tiers, measured and kept out of the
//! kernel table (one byte a weight breaks the accuracy contract:
//! docs/fast-path.md, "Why not the 3×3 layers"): u8 activations × s8
//! weights summed four channels a lane, as `vpdpbusd` does.
//!
//! Quantisation of one layer ([`Conv3x3Int8::new`]): the input is one or two
//! maps (`Concat`), each with its own step `s` and zero point `z` (0 for a
//! non-negative map such as a ReLU output, 128 for a signed one such as
//! `lrl`): `u = clamp(round_even(x / s) + z, 0, 255)`. The step of each map is
//! folded into the weights, `E = W · s`, and each output gets one weight scale
//! `σ = max |E| / 127`, `q = round(E / σ)` in −127…127. Then
//! `out = relu(b' + σ · f32(Σ q·u − c))` (multiply, then add), where the zero
//! points' share `c = Σ z·q` over every tap is a constant of the output,
//! because the padding rows and columns hold `z` too — a staged zero is the
//! real 0. The integer sum is exact (`9 · cin · 255 · 127 < 2³¹` for
//! `cin < 7000`), so every ISA gives the same bits.
//!
//! Staged input ([`stage_u8_reference`]): `(h + 2) × (w + 2)` pixels, each
//! `cin` rounded up to a multiple of 4 bytes (padding channels 0, weights 0);
//! pixel `(y, x)` at staged `(y + 1, x + 1)`, the border the zero points.
//!
//! The kernel's inner step is one `dot4` (`acc + Σ_{j<4} u[4l+j] · q[4l+j]` a
//! lane): `vpdpbusd` on AVX-VNNI and AVX512-VNNI (VL), and on AVX2 an exact
//! emulation (bytes split even / odd into 16-bit lanes, two `vpmaddwd`), which
//! computes the same integers — so the loop, the layout and the epilogue are
//! tested on any AVX2 CPU, the VNNI instructions where the CPU has them.

use crate::{Concat, ConvWeights, Epilogue};

/// Outputs of one weight vector (8 i32 lanes of a ymm).
pub const BLOCK: usize = 8;
/// Pixels of one register tile.
#[cfg(target_arch = "x86_64")]
const TILE_PIXELS: usize = 4;

/// A 3×3 layer quantised for u8 × s8 sums.
#[derive(Clone, Debug)]
pub struct Conv3x3Int8 {
    pub cin: usize,
    pub cout: usize,
    /// `cin` rounded up to a multiple of 4.
    pub cin4: usize,
    /// Channels of the first input map (the second map has `cin − first`).
    pub first: usize,
    /// Step and zero point of each input map.
    pub step: [f32; 2],
    pub zero: [u8; 2],
    /// `q`, `[tap][ci (cin4)][o]` (the reference layout).
    pub q: Vec<i8>,
    /// `[block][tap][ci / 4][lane (8)][4]`, outputs past `cout` zero.
    pub packed: Vec<i8>,
    /// `σ`, `b'` and the zero points' share `c`, padded to whole blocks.
    pub scale: Vec<f32>,
    pub bias: Vec<f32>,
    pub zero_sum: Vec<i32>,
}

impl Conv3x3Int8 {
    /// Quantises `w` (3×3, HWIO present) for inputs whose first `first`
    /// channels come from a map with values in `range[0]` and the rest from
    /// one in `range[1]` (each `(min, max)`; a map with `min < 0` gets zero
    /// point 128). Values outside a range saturate.
    pub fn new(w: &ConvWeights, first: usize, range: [(f32, f32); 2]) -> Conv3x3Int8 {
        assert!((w.kh, w.kw) == (3, 3) && !w.hwio.is_empty() && first <= w.cin, "a 3×3 layer with its HWIO weights");
        let (cin, cout) = (w.cin, w.cout);
        let cin4 = cin.div_ceil(4) * 4;
        let mut step = [1.0f32; 2];
        let mut zero = [0u8; 2];
        for (k, (lo, hi)) in range.into_iter().enumerate() {
            let signed = lo < 0.0;
            let span = if signed { hi.abs().max(lo.abs()) / 127.0 } else { hi / 255.0 };
            step[k] = if span > 0.0 && span.is_finite() { span } else { 1.0 };
            zero[k] = if signed { 128 } else { 0 };
        }
        let part = |ci: usize| usize::from(ci >= first);
        let blocks = cout.div_ceil(BLOCK);
        let mut q = vec![0i8; 9 * cin4 * cout];
        let (mut scale, mut bias) = (vec![0.0f32; blocks * BLOCK], vec![0.0f32; blocks * BLOCK]);
        let mut zero_sum = vec![0i32; blocks * BLOCK];
        for o in 0..cout {
            let real = |t: usize, ci: usize| f64::from(w.hwio[(t * cin + ci) * cout + o]) * f64::from(step[part(ci)]);
            let max = (0..9)
                .flat_map(|t| (0..cin).map(move |ci| (t, ci)))
                .map(|(t, ci)| real(t, ci).abs())
                .fold(0.0, f64::max);
            let sigma = max / 127.0;
            scale[o] = sigma as f32;
            bias[o] = w.bias2[o];
            for t in 0..9 {
                for ci in 0..cin {
                    let v = if sigma > 0.0 { (real(t, ci) / sigma).round().clamp(-127.0, 127.0) } else { 0.0 };
                    q[(t * cin4 + ci) * cout + o] = v as i8;
                    zero_sum[o] += i32::from(zero[part(ci)]) * v as i32;
                }
            }
        }
        let mut packed = vec![0i8; blocks * 9 * cin4 * BLOCK];
        for b in 0..blocks {
            for t in 0..9 {
                for ci in 0..cin4 {
                    for l in 0..BLOCK.min(cout - b * BLOCK) {
                        let at = (((b * 9 + t) * (cin4 / 4) + ci / 4) * BLOCK + l) * 4 + ci % 4;
                        packed[at] = q[(t * cin4 + ci) * cout + b * BLOCK + l];
                    }
                }
            }
        }
        Conv3x3Int8 { cin, cout, cin4, first, step, zero, q, packed, scale, bias, zero_sum }
    }

    /// Bytes of the staged input of an `h × w` map.
    pub fn staged_len(&self, h: usize, w: usize) -> usize {
        (h + 2) * (w + 2) * self.cin4
    }

    fn quantise(&self, x: f32, ci: usize) -> u8 {
        let k = usize::from(ci >= self.first);
        ((x / self.step[k]).round_ties_even() + f32::from(self.zero[k])).clamp(0.0, 255.0) as u8
    }
}

/// Stages an `h × w` input (`Concat` of the layer's maps) as u8, with the
/// border and the padding channels described in the module doc.
pub fn stage_u8_reference(input: Concat, h: usize, w: usize, q: &Conv3x3Int8, staged: &mut [u8]) {
    assert_eq!(input.channels(), q.cin, "input channels");
    input.assert_pixels(h * w);
    assert_eq!(staged.len(), q.staged_len(h, w), "staged size");
    let (cin, cin4, sw) = (q.cin, q.cin4, w + 2);
    for sy in 0..h + 2 {
        for sx in 0..sw {
            let dst = &mut staged[(sy * sw + sx) * cin4..][..cin4];
            let inside = (1..=h).contains(&sy) && (1..=w).contains(&sx);
            for (ci, d) in dst.iter_mut().enumerate() {
                *d = if ci >= cin {
                    0
                } else if inside {
                    q.quantise(input.at((sy - 1) * w + sx - 1, ci), ci)
                } else {
                    q.zero[usize::from(ci >= q.first)]
                };
            }
        }
    }
}

fn check(staged: &[u8], h: usize, w: usize, q: &Conv3x3Int8, epilogue: Epilogue, out: &[f32]) {
    assert_eq!(staged.len(), q.staged_len(h, w), "staged size");
    assert_eq!(out.len(), h * w * q.cout, "output size");
    assert!(matches!(epilogue, Epilogue::Relu), "the int8 3×3 layers end in ReLU");
}

/// Scalar oracle of [`conv3x3_u8_with`]: one i32 sum an output, then the epilogue.
pub fn conv3x3_u8_reference(staged: &[u8], h: usize, w: usize, q: &Conv3x3Int8, epilogue: Epilogue, out: &mut [f32]) {
    check(staged, h, w, q, epilogue, out);
    let (cin4, cout, sw) = (q.cin4, q.cout, w + 2);
    for y in 0..h {
        for x in 0..w {
            for o in 0..cout {
                let mut acc = 0i32;
                for t in 0..9 {
                    let pixel = ((y + t / 3) * sw + x + t % 3) * cin4;
                    for ci in 0..cin4 {
                        acc += i32::from(staged[pixel + ci]) * i32::from(q.q[(t * cin4 + ci) * cout + o]);
                    }
                }
                let value = q.bias[o] + q.scale[o] * (acc - q.zero_sum[o]) as f32;
                out[(y * w + x) * cout + o] = value.max(0.0);
            }
        }
    }
}

/// The instruction that sums the byte quads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dot4Isa {
    /// The exact emulation on AVX2 (for testing the loop; slower than fp32).
    Avx2Emulated,
    /// VEX `vpdpbusd` ymm.
    AvxVnni,
    /// EVEX `vpdpbusd` zmm (ymm for ragged pixels; AVX512-VNNI with VL).
    Avx512Vnni,
}

impl Dot4Isa {
    /// Whether this CPU runs the kernel.
    pub fn available(self) -> bool {
        match self {
            Dot4Isa::Avx2Emulated => crate::int8::Enc0Isa::Avx2.available(),
            Dot4Isa::AvxVnni => crate::int8::Enc0Isa::AvxVnni.available(),
            Dot4Isa::Avx512Vnni => crate::int8::Enc0Isa::Avx512Vnni.available(),
        }
    }
}

/// The 3×3 layer on staged u8 input (`h × w` outputs, fp32, ReLU) with
/// `isa`'s dot product. Panics if the CPU lacks it.
pub fn conv3x3_u8_with(
    isa: Dot4Isa,
    staged: &[u8],
    h: usize,
    w: usize,
    q: &Conv3x3Int8,
    epilogue: Epilogue,
    out: &mut [f32],
) {
    check(staged, h, w, q, epilogue, out);
    assert_eq!(q.packed.len(), q.cout.div_ceil(BLOCK) * 9 * q.cin4 * BLOCK, "packed weights");
    assert!(isa.available(), "{isa:?} kernel on a CPU without it");
    #[cfg(target_arch = "x86_64")]
    // SAFETY: the CPU has each function's instructions (asserted above); the
    // sizes each reads and writes were checked above.
    unsafe {
        match isa {
            Dot4Isa::Avx2Emulated => x86::conv_avx2(staged, h, w, q, out),
            Dot4Isa::AvxVnni => x86::conv_avx_vnni(staged, h, w, q, out),
            Dot4Isa::Avx512Vnni => x86::conv_avx512_vnni(staged, h, w, q, out),
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::{BLOCK, Conv3x3Int8, TILE_PIXELS};
    use crate::int8::x86::store_relu;
    use std::arch::x86_64::*;

    /// `acc + Σ_{j<4} u8(a[4l+j]) · s8(b[4l+j])` in each i32 lane.
    trait Dot4 {
        unsafe fn dot4(acc: __m256i, a: __m256i, b: __m256i) -> __m256i;
    }

    struct Avx2;
    struct AvxVnni;
    struct Avx512Vnni;

    impl Dot4 for Avx2 {
        #[inline(always)]
        unsafe fn dot4(acc: __m256i, a: __m256i, b: __m256i) -> __m256i {
            // SAFETY: only inlined into `conv_avx2` (avx2 enabled). The even and
            // odd bytes widened to 16 bits (u8 zero-extended, s8 sign-extended):
            // products ≤ 255 · 128, pair sums far from vpmaddwd's saturation.
            unsafe {
                let a_even = _mm256_and_si256(a, _mm256_set1_epi16(0x00FF));
                let a_odd = _mm256_srli_epi16::<8>(a);
                let b_even = _mm256_srai_epi16::<8>(_mm256_slli_epi16::<8>(b));
                let b_odd = _mm256_srai_epi16::<8>(b);
                let sum = _mm256_add_epi32(_mm256_madd_epi16(a_even, b_even), _mm256_madd_epi16(a_odd, b_odd));
                _mm256_add_epi32(acc, sum)
            }
        }
    }

    impl Dot4 for AvxVnni {
        #[inline(always)]
        unsafe fn dot4(acc: __m256i, a: __m256i, b: __m256i) -> __m256i {
            // SAFETY: only inlined into `conv_avx_vnni` (avxvnni enabled).
            unsafe { _mm256_dpbusd_avx_epi32(acc, a, b) }
        }
    }

    impl Dot4 for Avx512Vnni {
        #[inline(always)]
        unsafe fn dot4(acc: __m256i, a: __m256i, b: __m256i) -> __m256i {
            // SAFETY: only inlined into `conv_avx512_vnni` (avx512vnni + vl enabled).
            unsafe { _mm256_dpbusd_epi32(acc, a, b) }
        }
    }

    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn conv_avx2(staged: &[u8], h: usize, w: usize, q: &Conv3x3Int8, out: &mut [f32]) {
        // SAFETY: the caller's contract (sizes checked, CPU has AVX2).
        unsafe { conv::<Avx2>(staged, h, w, q, out) }
    }

    #[target_feature(enable = "avx2,avxvnni")]
    pub(super) unsafe fn conv_avx_vnni(staged: &[u8], h: usize, w: usize, q: &Conv3x3Int8, out: &mut [f32]) {
        // SAFETY: as above, with AVX-VNNI.
        unsafe { conv::<AvxVnni>(staged, h, w, q, out) }
    }

    #[target_feature(enable = "avx2,avx512f,avx512vl,avx512vnni")]
    pub(super) unsafe fn conv_avx512_vnni(staged: &[u8], h: usize, w: usize, q: &Conv3x3Int8, out: &mut [f32]) {
        // Whole 12-pixel tiles × 32 or 16 outputs on zmm; the ragged pixels and
        // an odd last block on the ymm tiles (the same integers, so the same bits).
        let blocks = q.cout.div_ceil(BLOCK);
        // SAFETY: as above, with AVX512-VNNI and VL; each tile's pixels and
        // blocks are inside the checked sizes.
        unsafe {
            for y in 0..h {
                let mut x = 0;
                while x + ZMM_PIXELS <= w {
                    let mut b = 0;
                    while b + 4 <= blocks {
                        tile_zmm::<2>(staged, w, q, y, x, b, out);
                        b += 4;
                    }
                    if b + 2 <= blocks {
                        tile_zmm::<1>(staged, w, q, y, x, b, out);
                        b += 2;
                    }
                    if b < blocks {
                        for dx in (0..ZMM_PIXELS).step_by(TILE_PIXELS) {
                            tile::<Avx512Vnni, TILE_PIXELS, 1>(staged, w, q, y, x + dx, b, out);
                        }
                    }
                    x += ZMM_PIXELS;
                }
                while x < w {
                    let n = (w - x).min(TILE_PIXELS);
                    for b in 0..blocks {
                        match n {
                            4 => tile::<Avx512Vnni, 4, 1>(staged, w, q, y, x, b, out),
                            3 => tile::<Avx512Vnni, 3, 1>(staged, w, q, y, x, b, out),
                            2 => tile::<Avx512Vnni, 2, 1>(staged, w, q, y, x, b, out),
                            _ => tile::<Avx512Vnni, 1, 1>(staged, w, q, y, x, b, out),
                        }
                    }
                    x += n;
                }
            }
        }
    }

    /// Pixels of the zmm tile: 24 accumulators, two weight vectors and a
    /// broadcast of AVX-512's 32 registers.
    const ZMM_PIXELS: usize = 12;

    /// Output pixels `x0 .. x0 + 12` of row `y` × blocks `b0 .. b0 + 2·NZ`, two
    /// blocks a zmm (their packed weights side by side): the ymm tile's sums.
    #[inline(always)]
    unsafe fn tile_zmm<const NZ: usize>(
        staged: &[u8],
        w: usize,
        q: &Conv3x3Int8,
        y: usize,
        x0: usize,
        b0: usize,
        out: &mut [f32],
    ) {
        // SAFETY (whole body): as `tile`'s, for 12 pixels and blocks
        // b0 .. b0 + 2·NZ ≤ blocks.
        unsafe {
            let (cin4, sw, quads) = (q.cin4, w + 2, q.cin4 / 4);
            let wp = q.packed.as_ptr();
            let mut acc = [[_mm512_setzero_si512(); NZ]; ZMM_PIXELS];
            for t in 0..9 {
                let row = staged.as_ptr().add(((y + t / 3) * sw + x0 + t % 3) * cin4);
                for c in 0..quads {
                    let mut wv = [_mm512_setzero_si512(); NZ];
                    for (k, v) in wv.iter_mut().enumerate() {
                        let at = |b: usize| wp.add(((b * 9 + t) * quads + c) * BLOCK * 4).cast::<__m256i>();
                        let lo = _mm256_loadu_si256(at(b0 + 2 * k));
                        let hi = _mm256_loadu_si256(at(b0 + 2 * k + 1));
                        *v = _mm512_inserti64x4::<1>(_mm512_castsi256_si512(lo), hi);
                    }
                    for (p, accs) in acc.iter_mut().enumerate() {
                        let quad = _mm512_set1_epi32(row.add(p * cin4 + 4 * c).cast::<i32>().read_unaligned());
                        for (a, v) in accs.iter_mut().zip(wv) {
                            *a = _mm512_dpbusd_epi32(*a, quad, v);
                        }
                    }
                }
            }
            let cout = q.cout;
            for (p, accs) in acc.iter().enumerate() {
                for (k, a) in accs.iter().enumerate() {
                    for (half, sums) in
                        [_mm512_castsi512_si256(*a), _mm512_extracti64x4_epi64::<1>(*a)].into_iter().enumerate()
                    {
                        let o = (b0 + 2 * k + half) * BLOCK;
                        let zero_sum = _mm256_loadu_si256(q.zero_sum.as_ptr().add(o).cast());
                        let dst = out.as_mut_ptr().add((y * w + x0 + p) * cout + o);
                        let (scale, bias) = (q.scale.as_ptr().add(o), q.bias.as_ptr().add(o));
                        store_relu(_mm256_sub_epi32(sums, zero_sum), scale, bias, dst, (cout - o).min(BLOCK));
                    }
                }
            }
        }
    }

    /// Each output row in tiles of up to 4 pixels × 16 outputs.
    #[inline(always)]
    unsafe fn conv<D: Dot4>(staged: &[u8], h: usize, w: usize, q: &Conv3x3Int8, out: &mut [f32]) {
        let blocks = q.cout.div_ceil(BLOCK);
        for y in 0..h {
            let mut x = 0;
            while x < w {
                let n = (w - x).min(TILE_PIXELS);
                let mut b = 0;
                while b < blocks {
                    // SAFETY: pixels x .. x + n of row y and blocks b, b + 1 (when
                    // < blocks) are inside `staged`, the packed weights and `out`.
                    unsafe {
                        match (n, blocks - b >= 2) {
                            (4, true) => tile::<D, 4, 2>(staged, w, q, y, x, b, out),
                            (4, false) => tile::<D, 4, 1>(staged, w, q, y, x, b, out),
                            (3, true) => tile::<D, 3, 2>(staged, w, q, y, x, b, out),
                            (3, false) => tile::<D, 3, 1>(staged, w, q, y, x, b, out),
                            (2, true) => tile::<D, 2, 2>(staged, w, q, y, x, b, out),
                            (2, false) => tile::<D, 2, 1>(staged, w, q, y, x, b, out),
                            (_, true) => tile::<D, 1, 2>(staged, w, q, y, x, b, out),
                            (_, false) => tile::<D, 1, 1>(staged, w, q, y, x, b, out),
                        }
                    }
                    b += 2;
                }
                x += n;
            }
        }
    }

    /// Output pixels `x0 .. x0 + P` of row `y` × blocks `b0 .. b0 + NB`: taps
    /// and channel quads in increasing order (integers: any order gives the
    /// same sums), then the reference's epilogue.
    #[inline(always)]
    unsafe fn tile<D: Dot4, const P: usize, const NB: usize>(
        staged: &[u8],
        w: usize,
        q: &Conv3x3Int8,
        y: usize,
        x0: usize,
        b0: usize,
        out: &mut [f32],
    ) {
        // SAFETY (whole body): staged rows y .. y + 2 and columns x0 .. x0 + P + 1
        // exist ((h + 2) × (w + 2) pixels); each 4-byte read is a quad < cin4;
        // weight reads are blocks < blocks, taps < 9, quads < cin4 / 4; stores
        // are clipped to `cout`.
        unsafe {
            let (cin4, sw, quads) = (q.cin4, w + 2, q.cin4 / 4);
            let wp = q.packed.as_ptr();
            let mut acc = [[_mm256_setzero_si256(); NB]; P];
            for t in 0..9 {
                let row = staged.as_ptr().add(((y + t / 3) * sw + x0 + t % 3) * cin4);
                for c in 0..quads {
                    let mut wv = [_mm256_setzero_si256(); NB];
                    for (k, v) in wv.iter_mut().enumerate() {
                        *v = _mm256_loadu_si256(wp.add((((b0 + k) * 9 + t) * quads + c) * BLOCK * 4).cast());
                    }
                    for (p, accs) in acc.iter_mut().enumerate() {
                        let quad = _mm256_set1_epi32(row.add(p * cin4 + 4 * c).cast::<i32>().read_unaligned());
                        for (a, v) in accs.iter_mut().zip(wv) {
                            *a = D::dot4(*a, quad, v);
                        }
                    }
                }
            }
            let cout = q.cout;
            for (p, accs) in acc.iter().enumerate() {
                for (k, a) in accs.iter().enumerate() {
                    let o = (b0 + k) * BLOCK;
                    let zero_sum = _mm256_loadu_si256(q.zero_sum.as_ptr().add(o).cast());
                    let dst = out.as_mut_ptr().add((y * w + x0 + p) * cout + o);
                    let (scale, bias) = (q.scale.as_ptr().add(o), q.bias.as_ptr().add(o));
                    store_relu(_mm256_sub_epi32(*a, zero_sum), scale, bias, dst, (cout - o).min(BLOCK));
                }
            }
        }
    }
}
