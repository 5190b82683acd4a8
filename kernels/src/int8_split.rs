//! enc0 split by cost kind ([`Enc0Split`]): one i32 sum an output and kind
//! over that kind's 128 costs, each kind with its own weight step. In the
//! int8 tiers' all-byte form (`Enc0Int8::new_bytes`) every cost is a byte
//! against an int8 weight, four a lane on `vpdpbusd`: 96 instructions a
//! pixel and 16 outputs where 16-bit pairs on all 384 costs take 192. The
//! `avx512-bf16` tier's form (`new_split`) keeps 15-bit Hamming weights on
//! `vpdpwssd` pairs (128 instructions). Kernels without a byte dot product
//! for every byte (AVX2) multiply the colour kinds as 16-bit pairs of the
//! widened costs: the same integers. On AArch64, [`enc0_split_neon_dotprod`]
//! runs the all-byte form on `sdot` (`crate::int8_neon`).
//!
//! Three exact i32 sums an output (`128·255·16383 < 2³¹`), then one fp32
//! sequence: `f = σ₀·a₀`, `f = fma(σ₁, a₁, f)`, `f = fma(σ₂, a₂, f)`,
//! `out = relu(b' + f)`. The scalar reference repeats it bit for bit.
//!
//! Pixels `x < 127` match their disparities `d > x` against the same pair of
//! columns whatever `x` is (the clamp `raw_costs` applies), so each kind's
//! integer sum over those disparities is one of the row's suffix sums
//! ([`clamped_suffix_sums`], once a row): given them ([`Clamped`]), the
//! kernels sum a tile's costs only up to the first quad of disparities that
//! every pixel of the tile has clamped and add the suffix sum from there —
//! the same integers, so the same bits, and for the pixels `x < 124` up to
//! 97 % fewer products (about 10 % of the layer on a KITTI row, more on
//! narrower images).

use crate::LANES;
#[cfg(target_arch = "x86_64")]
use crate::amx::int8::Enc0Form;
use crate::amx::int8::Enc0Split;
use crate::cost::{DISPARITIES, FEATURES};
use crate::int8::Enc0Isa;

/// Quads of disparities (four costs a `vpdpbusd` lane).
const QUADS: usize = DISPARITIES / 4;

/// A call's pixels against their row's clamped disparities: the first pixel
/// is column `x0`, and for every pixel `x < 127` its costs at `d > x` are the
/// row's clamped ones (as `amx::int8::raw_costs` writes them), whose sums are
/// `sums` ([`clamped_suffix_sums`] of the row).
#[derive(Clone, Copy)]
pub struct Clamped<'a> {
    pub x0: usize,
    pub sums: &'a [i32],
}

/// Outputs of a 16-lane block, padded.
fn padded(w: &Enc0Split) -> usize {
    w.cout.div_ceil(LANES) * LANES
}

/// Length of [`clamped_suffix_sums`]' output for `w`: `[quad (33)][kind][padded output]`.
pub fn suffix_len(w: &Enc0Split) -> usize {
    (QUADS + 1) * 3 * padded(w)
}

/// The row's suffix sums of each kind over its clamped disparities:
/// `sums[(j·3 + k)·padded + o] = Σ_{d ≥ max(4j, 1)} q_k[d][o] · c_k(d)`, where
/// `c` is `first`, the raw costs of the row's pixel `x = 0` (its costs at
/// every `d ≥ 1` are the row's clamped ones); `j = 32` holds zeros. Exact
/// i32 (`128 · 255 · 16383 < 2³¹`); a plain loop, vectorised over outputs by
/// the compiler (once a row: about one pixel's enc0).
pub fn clamped_suffix_sums(first: &[u8], w: &Enc0Split, sums: &mut [i32]) {
    assert!(first.len() >= FEATURES, "the 384 raw costs of pixel 0");
    let (cout, padded) = (w.cout, padded(w));
    let stride = 3 * padded;
    assert!(sums.len() >= suffix_len(w), "suffix_len sums");
    sums[QUADS * stride..(QUADS + 1) * stride].fill(0);
    for j in (0..QUADS).rev() {
        let (lower, upper) = sums.split_at_mut((j + 1) * stride);
        let dst = &mut lower[j * stride..];
        dst.copy_from_slice(&upper[..stride]);
        for d in (4 * j).max(1)..4 * j + 4 {
            for k in 0..3 {
                let c = i32::from(first[k * DISPARITIES + d]);
                let row = &mut dst[k * padded..k * padded + cout];
                if k == 0 {
                    for (s, &q) in row.iter_mut().zip(&w.q0[d * cout..(d + 1) * cout]) {
                        *s += c * i32::from(q);
                    }
                } else {
                    let q12 = &w.q12[((k - 1) * DISPARITIES + d) * cout..][..cout];
                    for (s, &q) in row.iter_mut().zip(q12) {
                        *s += c * i32::from(q);
                    }
                }
            }
        }
    }
}

/// What the SIMD loops read of a call: the raw costs, their widened copy
/// and the row's clamped-disparity sums.
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy)]
struct Costs<'a> {
    raw: &'a [u8],
    wide: &'a [u16],
    clamped: Option<Clamped<'a>>,
}

#[cfg(target_arch = "x86_64")]
impl Costs<'_> {
    /// The quads of disparities a tile of pixels `p0 .. p0 + px` sums from
    /// its costs: up to the one holding its last pixel's `d = x` (all of them
    /// without `clamped`); the rest come from the suffix sums.
    #[inline(always)]
    fn quads_read(&self, p0: usize, px: usize) -> usize {
        self.clamped.map_or(QUADS, |c| (c.x0 + p0 + px).div_ceil(4).min(QUADS))
    }

    /// Kind `k`'s suffix sums of the 16 outputs from `o` (a block) from quad
    /// `count`, the part of its sums a tile that read `count` quads lacks;
    /// `None` when it read them all.
    #[inline(always)]
    fn suffix(&self, w: &Enc0Split, count: usize, k: usize, o: usize) -> Option<&[i32]> {
        let c = self.clamped.filter(|_| count < QUADS)?;
        Some(&c.sums[(count * 3 + k) * padded(w) + o..][..LANES])
    }
}

pub(crate) fn check(raw: &[u8], wide: &[u16], pixels: usize, w: &Enc0Split, clamped: Option<Clamped>, out: &[f32]) {
    assert!(raw.len() >= pixels * FEATURES && wide.len() >= pixels * FEATURES, "384 costs a pixel");
    assert!(out.len() >= pixels * w.cout, "cout outputs a pixel");
    if let Some(c) = clamped {
        assert!(c.sums.len() >= suffix_len(w), "the row's suffix sums");
    }
}

/// Scalar oracle of [`enc0_split`]: `raw` the u8 costs kind-major
/// (`[p][k·128 + d]`), ReLU outputs `[p][o]`. `wide` holds the costs of
/// `w.form.widened()` widened to u16 for the kernels that read them as
/// 16-bit pairs (the rest of it is not read); the oracle reads `raw` only,
/// every cost of it: `clamped` (with which the kernels skip costs that
/// equal the row's clamped ones) does not change the sums.
pub fn enc0_split_reference(
    raw: &[u8],
    wide: &[u16],
    pixels: usize,
    w: &Enc0Split,
    clamped: Option<Clamped>,
    out: &mut [f32],
) {
    check(raw, wide, pixels, w, clamped, out);
    let cout = w.cout;
    for p in 0..pixels {
        for o in 0..cout {
            let mut a = [0i32; 3];
            for d in 0..DISPARITIES {
                a[0] += i32::from(raw[p * FEATURES + d]) * i32::from(w.q0[d * cout + o]);
                for k in 1..3 {
                    let x = i32::from(raw[p * FEATURES + k * DISPARITIES + d]);
                    a[k] += x * i32::from(w.q12[((k - 1) * DISPARITIES + d) * cout + o]);
                }
            }
            let mut f = w.scales[0][o] * a[0] as f32;
            f = w.scales[1][o].mul_add(a[1] as f32, f);
            f = w.scales[2][o].mul_add(a[2] as f32, f);
            out[p * cout + o] = (w.bias[o] + f).max(0.0);
        }
    }
}

/// Whether this CPU runs [`enc0_split`] (AVX512-VNNI with BW and VL).
pub fn available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        is_x86_feature_detected!("avx512f")
            && is_x86_feature_detected!("avx512bw")
            && is_x86_feature_detected!("avx512vl")
            && is_x86_feature_detected!("avx512vnni")
    }
    #[cfg(not(target_arch = "x86_64"))]
    false
}

/// The zmm kernel, bit for bit [`enc0_split_reference`]: tiles of 6 pixels
/// × 32 outputs (12 zmm integer sums and 12 fp32 partial results), one kind
/// after the other, byte kinds on `vpdpbusd`, 15-bit Hamming weights on
/// `vpdpwssd`. Panics if the CPU lacks it ([`available`]).
pub fn enc0_split(raw: &[u8], wide: &[u16], pixels: usize, w: &Enc0Split, clamped: Option<Clamped>, out: &mut [f32]) {
    check(raw, wide, pixels, w, clamped, out);
    assert!(available(), "enc0_split needs AVX512-VNNI");
    #[cfg(target_arch = "x86_64")]
    // SAFETY: the features the kernel is compiled for were detected above.
    unsafe {
        x86::run(Costs { raw, wide, clamped }, pixels, w, out)
    };
}

/// [`enc0_split`] on AVX2, on the `BytesWidened` form: the Hamming counts
/// four a lane on `vpmaddubsw` + `vpmaddwd` (exact: a count is at most 24),
/// the colour bytes as 16-bit pairs of the widened costs (`wide`) on
/// `vpmaddwd`, exact where `vpmaddubsw` would saturate — the same i32 sums,
/// so the same bits. Panics without AVX2.
pub fn enc0_split_avx2(
    raw: &[u8],
    wide: &[u16],
    pixels: usize,
    w: &Enc0Split,
    clamped: Option<Clamped>,
    out: &mut [f32],
) {
    check(raw, wide, pixels, w, clamped, out);
    assert!(Enc0Isa::Avx2.available(), "enc0_split_avx2 needs AVX2");
    #[cfg(target_arch = "x86_64")]
    // SAFETY: AVX2 was detected above.
    unsafe {
        ymm::run_avx2(Costs { raw, wide, clamped }, pixels, w, out)
    };
}

/// The ymm kernel with AVX-VNNI (VEX): every byte kind four a lane on
/// `vpdpbusd` (the colour bytes always, the Hamming counts in the all-byte
/// form), 15-bit Hamming weights on `vpdpwssd` pairs. Panics without AVX-VNNI.
pub fn enc0_split_avx_vnni(
    raw: &[u8],
    wide: &[u16],
    pixels: usize,
    w: &Enc0Split,
    clamped: Option<Clamped>,
    out: &mut [f32],
) {
    check(raw, wide, pixels, w, clamped, out);
    assert!(Enc0Isa::AvxVnni.available(), "enc0_split_avx_vnni needs AVX-VNNI");
    #[cfg(target_arch = "x86_64")]
    // SAFETY: AVX2 and AVX-VNNI were detected above.
    unsafe {
        ymm::run_avx_vnni(Costs { raw, wide, clamped }, pixels, w, out)
    };
}

/// [`enc0_split_avx_vnni`]'s loop with the EVEX encodings of the same two
/// instructions (AVX512-VNNI with VL): what the AVX-VNNI kernel computes,
/// runnable, and so tested, on AVX-512 CPUs without AVX-VNNI. Panics without them.
pub fn enc0_split_ymm_evex(
    raw: &[u8],
    wide: &[u16],
    pixels: usize,
    w: &Enc0Split,
    clamped: Option<Clamped>,
    out: &mut [f32],
) {
    check(raw, wide, pixels, w, clamped, out);
    assert!(Enc0Isa::Avx512Vnni.available(), "enc0_split_ymm_evex needs AVX512-VNNI and VL");
    #[cfg(target_arch = "x86_64")]
    // SAFETY: AVX512-VNNI and VL (hence AVX2 on every such CPU) were detected above.
    unsafe {
        ymm::run_evex(Costs { raw, wide, clamped }, pixels, w, out)
    };
}

/// [`enc0_split`]'s contract on AArch64 with the dot-product extension
/// (`crate::int8_neon`: `sdot` on the cost bytes read as `x − 128`, the
/// colour weights' offsets added back), on the `Bytes` form (every weight
/// int8; `wide` is not read). Panics if the CPU lacks it.
pub fn enc0_split_neon_dotprod(
    raw: &[u8],
    wide: &[u16],
    pixels: usize,
    w: &Enc0Split,
    clamped: Option<Clamped>,
    out: &mut [f32],
) {
    check(raw, wide, pixels, w, clamped, out);
    assert!(Enc0Isa::NeonDot.available(), "enc0_split_neon_dotprod needs AArch64 dotprod");
    assert_eq!(w.form, crate::amx::int8::Enc0Form::Bytes, "the all-byte form");
    let blocks = w.cout.div_ceil(LANES);
    assert!(w.hamming_quads.len() >= blocks * DISPARITIES * LANES, "packed Hamming quads");
    assert!(w.colour.len() >= blocks * 2 * DISPARITIES * LANES, "packed colour quads");
    assert!(w.colour_offsets.len() >= 2 * (QUADS + 1) * blocks * LANES, "colour offsets");
    #[cfg(target_arch = "aarch64")]
    // SAFETY: the CPU has FEAT_DotProd (asserted); the costs, weights,
    // offsets, suffix sums and outputs hold what the kernel reads and
    // writes (asserted here and in `check`).
    unsafe {
        crate::int8_neon::enc0(raw, pixels, w, clamped.map(|c| (c.x0, c.sums)), out)
    }
    #[cfg(not(target_arch = "aarch64"))]
    let _ = (raw, pixels, w, clamped, out);
}

#[cfg(target_arch = "x86_64")]
mod ymm {
    //! The ymm kernels: tiles of 6 pixels × 16 outputs (12 i32 sums, two
    //! weight vectors and a broadcast in 16 registers; the fp32 partial
    //! results wait in memory between kinds), one kind after the other. Byte
    //! kinds run four a lane on the ISA's byte dot product (`Q`) where it is
    //! exact for them, else on 16-bit pairs, bytes and weights widened (`D`):
    //! the same i32 sums either way.
    use super::{Costs, DISPARITIES, Enc0Form, Enc0Split, FEATURES, LANES};
    use crate::int8::x86::{Avx2, Avx512Vnni, AvxVnni, EvexQuads, PairDot, QuadDot, VexQuads};
    use std::arch::x86_64::*;

    const P: usize = 6;
    /// Outputs a ymm holds.
    const HALF: usize = LANES / 2;

    /// AVX2: `vpmaddubsw` (two products into a saturating i16), `vpmaddwd` by
    /// ones and `vpaddd`: three instructions for 32 products where 16-bit
    /// pairs take two for 16, exact for the counts only.
    struct MaddubsQuads;
    impl QuadDot for MaddubsQuads {
        const ANY_BYTE: bool = false;
        #[inline(always)]
        unsafe fn dot(acc: __m256i, a: __m256i, b: __m256i) -> __m256i {
            // SAFETY: only inlined into `run_avx2` (avx2 enabled); the caller
            // passes counts ≤ 24, so no pair sum saturates.
            unsafe { _mm256_add_epi32(acc, _mm256_madd_epi16(_mm256_maddubs_epi16(a, b), _mm256_set1_epi16(1))) }
        }
    }

    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn run_avx2(c: Costs, pixels: usize, w: &Enc0Split, out: &mut [f32]) {
        // SAFETY: the caller's contract (AVX2 and FMA present).
        unsafe { run::<Avx2, MaddubsQuads>(c, pixels, w, out) }
    }

    #[target_feature(enable = "avx2,fma,avxvnni")]
    pub(super) unsafe fn run_avx_vnni(c: Costs, pixels: usize, w: &Enc0Split, out: &mut [f32]) {
        // SAFETY: the caller's contract (AVX2, FMA and AVX-VNNI present).
        unsafe { run::<AvxVnni, VexQuads>(c, pixels, w, out) }
    }

    #[target_feature(enable = "avx2,fma,avx512f,avx512vl,avx512vnni")]
    pub(super) unsafe fn run_evex(c: Costs, pixels: usize, w: &Enc0Split, out: &mut [f32]) {
        // SAFETY: the caller's contract (AVX512-VNNI and VL present).
        unsafe { run::<Avx512Vnni, EvexQuads>(c, pixels, w, out) }
    }

    #[inline(always)]
    unsafe fn run<D: PairDot, Q: QuadDot>(c: Costs, pixels: usize, w: &Enc0Split, out: &mut [f32]) {
        let blocks = w.cout.div_ceil(LANES);
        let mut p0 = 0;
        while p0 < pixels {
            for b in 0..blocks {
                // SAFETY: pixels and block inside the layer (asserted in `tile`).
                unsafe {
                    if pixels - p0 >= P {
                        tile::<D, Q, P>(c, p0, w, b, out);
                    } else {
                        tile::<D, Q, 1>(c, p0, w, b, out);
                    }
                }
            }
            p0 += if pixels - p0 >= P { P } else { 1 };
        }
    }

    /// Pixels `p0 .. p0 + PX` × the 16 outputs of block `b`.
    #[inline(always)]
    unsafe fn tile<D: PairDot, Q: QuadDot, const PX: usize>(
        c: Costs,
        p0: usize,
        w: &Enc0Split,
        b: usize,
        out: &mut [f32],
    ) {
        let (raw, wide) = (c.raw, c.wide);
        // int8 Hamming weights run as byte quads; 15-bit ones as 16-bit pairs.
        let hamming_quads = w.form != Enc0Form::Split;
        assert!((p0 + PX) * FEATURES <= raw.len() && (p0 + PX) * FEATURES <= wide.len());
        // The layouts this ISA reads for the form: colour bytes as quads where
        // its byte dot product takes any byte, as 16-bit pairs of the widened
        // costs where not (AVX2, which reads the `BytesWidened` form).
        assert!(Q::ANY_BYTE != (w.form == Enc0Form::BytesWidened), "{:?} on this ISA's kernel", w.form);
        let hamming_len = if hamming_quads { w.hamming_quads.len() } else { w.hamming.len() };
        let colour_len = if Q::ANY_BYTE { w.colour.len() } else { w.colour_pairs.len() };
        assert!((b + 1) * DISPARITIES * LANES <= hamming_len);
        assert!((b + 1) * 2 * DISPARITIES * LANES <= colour_len);
        let count = c.quads_read(p0, PX);
        // SAFETY: AVX, which the callers' features include.
        let mut f = unsafe { [[_mm256_setzero_ps(); 2]; PX] };
        for k in 0..3 {
            // SAFETY: reads stay within the bounds asserted above — pixel
            // p < PX, pair j < 2·count ≤ 64 or quad j < count ≤ 32, half h < 2
            // of block b.
            let mut sums = unsafe {
                let at = |p: usize, j: usize, width: usize| (p0 + p) * FEATURES + k * DISPARITIES + width * j;
                let quads = if k == 0 { hamming_quads } else { Q::ANY_BYTE };
                if quads {
                    // Four bytes a lane: `[quad][16 outputs][4]` runs of the kind.
                    let weights = match k {
                        0 => w.hamming_quads.as_ptr().add(b * DISPARITIES * LANES),
                        _ => w.colour.as_ptr().add((b * 2 + k - 1) * DISPARITIES * LANES),
                    };
                    quad_dots::<Q, PX>(weights, count, |p, j| {
                        (raw.as_ptr().add(at(p, j, 4)) as *const i32).read_unaligned()
                    })
                } else {
                    // The widened costs, pair by pair.
                    let weights = match k {
                        0 => w.hamming.as_ptr().add(b * DISPARITIES * LANES),
                        _ => w.colour_pairs.as_ptr().add((b * 2 + k - 1) * DISPARITIES * LANES),
                    };
                    dots::<D, PX>(weights, 2 * count, |p, j| {
                        (wide.as_ptr().add(at(p, j, 2)) as *const i32).read_unaligned()
                    })
                }
            };
            if let Some(suffix) = c.suffix(w, count, k, b * LANES) {
                // The clamped disparities from quad `count` on: the row's suffix sums.
                for row in sums.iter_mut() {
                    for (h, s) in row.iter_mut().enumerate() {
                        // SAFETY: 8 i32 inside `suffix`; AVX2 as above.
                        unsafe { *s = _mm256_add_epi32(*s, _mm256_loadu_si256(suffix[h * HALF..].as_ptr().cast())) };
                    }
                }
            }
            for (fp, sp) in f.iter_mut().zip(&sums) {
                for h in 0..2 {
                    // SAFETY: the scales hold whole blocks; AVX2 and FMA as above.
                    unsafe {
                        let scale = _mm256_loadu_ps(w.scales[k][b * LANES + h * HALF..].as_ptr());
                        let x = _mm256_cvtepi32_ps(sp[h]);
                        fp[h] = if k == 0 { _mm256_mul_ps(scale, x) } else { _mm256_fmadd_ps(scale, x, fp[h]) };
                    }
                }
            }
        }
        let cout = w.cout;
        for (p, fp) in f.iter().enumerate() {
            for (h, &fh) in fp.iter().enumerate() {
                let co = b * LANES + h * HALF;
                if co >= cout {
                    break;
                }
                let lanes = (cout - co).min(HALF);
                let at = (p0 + p) * cout + co;
                assert!(at + lanes <= out.len());
                // SAFETY: `bias` holds whole blocks; `lanes` floats from `at` are inside `out`.
                unsafe {
                    let bias = _mm256_loadu_ps(w.bias[co..co + HALF].as_ptr());
                    let v = _mm256_max_ps(_mm256_add_ps(bias, fh), _mm256_setzero_ps());
                    if lanes == HALF {
                        // A whole half: one store, not a variable-length copy call.
                        _mm256_storeu_ps(out.as_mut_ptr().add(at), v);
                    } else {
                        let mut lane = [0.0f32; HALF];
                        _mm256_storeu_ps(lane.as_mut_ptr(), v);
                        std::ptr::copy_nonoverlapping(lane.as_ptr(), out.as_mut_ptr().add(at), lanes);
                    }
                }
            }
        }
    }

    /// The first `count ≤ 64` pair steps of one kind: `Σ_j pair(p, j) ·
    /// weights[j]` for each pixel `p` and half of the block (`weights`:
    /// `[pair][16 outputs][2]`).
    ///
    /// # Safety
    /// AVX2 (and `D`'s ISA); `count · 32` i16 readable at `weights`.
    #[inline(always)]
    unsafe fn dots<D: PairDot, const PX: usize>(
        weights: *const i16,
        count: usize,
        pair: impl Fn(usize, usize) -> i32,
    ) -> [[__m256i; 2]; PX] {
        // SAFETY: the caller's contract (AVX2), as for the loop.
        let mut acc = unsafe { [[_mm256_setzero_si256(); 2]; PX] };
        // SAFETY: the caller's contract.
        unsafe {
            for j in 0..count {
                let wv: [__m256i; 2] = std::array::from_fn(|h| {
                    _mm256_loadu_si256(weights.add(j * 2 * LANES + h * LANES) as *const __m256i)
                });
                for (p, row) in acc.iter_mut().enumerate() {
                    let x = _mm256_set1_epi32(pair(p, j));
                    for (a, &wh) in row.iter_mut().zip(wv.iter()) {
                        *a = D::dot(*a, x, wh);
                    }
                }
            }
        }
        acc
    }

    /// The first `count ≤ 32` quad steps of one byte kind: `Σ_j quad(p, j)
    /// · weights[j]` for each pixel `p` and half of the block (`weights`:
    /// `[quad][16 outputs][4]` int8, a half's 8 outputs 32 contiguous bytes).
    ///
    /// # Safety
    /// AVX2 and `Q`'s ISA; `count · 64` bytes readable at `weights`.
    #[inline(always)]
    unsafe fn quad_dots<Q: QuadDot, const PX: usize>(
        weights: *const i8,
        count: usize,
        quad: impl Fn(usize, usize) -> i32,
    ) -> [[__m256i; 2]; PX] {
        // SAFETY: the caller's contract (AVX2), as for the loop.
        let mut acc = unsafe { [[_mm256_setzero_si256(); 2]; PX] };
        // SAFETY: the caller's contract.
        unsafe {
            for j in 0..count {
                let wv: [__m256i; 2] = std::array::from_fn(|h| {
                    _mm256_loadu_si256(weights.add(j * 4 * LANES + h * 4 * HALF) as *const __m256i)
                });
                for (p, row) in acc.iter_mut().enumerate() {
                    let x = _mm256_set1_epi32(quad(p, j));
                    for (a, &wh) in row.iter_mut().zip(wv.iter()) {
                        *a = Q::dot(*a, x, wh);
                    }
                }
            }
        }
        acc
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::{Costs, DISPARITIES, Enc0Form, Enc0Split, FEATURES, LANES};
    use std::arch::x86_64::*;

    /// Pixels of a register tile.
    const P: usize = 6;

    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512vnni")]
    pub(super) fn run(c: Costs, pixels: usize, w: &Enc0Split, out: &mut [f32]) {
        // Whole tiles of P pixels, then single pixels; pairs of blocks, then one.
        let blocks = w.cout.div_ceil(LANES);
        let mut p0 = 0;
        while p0 < pixels {
            let whole = pixels - p0 >= P;
            let mut b0 = 0;
            while b0 < blocks {
                let two = blocks - b0 >= 2;
                match (whole, two) {
                    (true, true) => tile::<P, 2>(c, p0, w, b0, out),
                    (true, false) => tile::<P, 1>(c, p0, w, b0, out),
                    (false, true) => tile::<1, 2>(c, p0, w, b0, out),
                    (false, false) => tile::<1, 1>(c, p0, w, b0, out),
                }
                b0 += if two { 2 } else { 1 };
            }
            p0 += if whole { P } else { 1 };
        }
    }

    /// One kind's first `count ≤ 32` quad steps: `Σ_j bytes(p, j) ·
    /// weights(b, j)` for each pixel `p` and block `b` (`bytes`: 4 u8 costs;
    /// `weights`: a zmm of `[16 outputs][4]` int8).
    ///
    /// # Safety
    /// AVX512-VNNI; 4 bytes readable at every `bytes(p, j)` and 64 at every
    /// `weights(b, j)`, for p < PX, b < NB, j < count.
    #[inline(always)]
    unsafe fn quads<const PX: usize, const NB: usize>(
        count: usize,
        weights: impl Fn(usize, usize) -> *const i8,
        bytes: impl Fn(usize, usize) -> *const u8,
    ) -> [[__m512i; NB]; PX] {
        // SAFETY: the caller's contract.
        unsafe {
            let mut acc = [[_mm512_setzero_si512(); NB]; PX];
            for j in 0..count {
                let wv: [__m512i; NB] = std::array::from_fn(|b| _mm512_loadu_si512(weights(b, j) as *const __m512i));
                for (p, row) in acc.iter_mut().enumerate() {
                    let x = _mm512_set1_epi32((bytes(p, j) as *const i32).read_unaligned());
                    for (a, &wb) in row.iter_mut().zip(wv.iter()) {
                        *a = _mm512_dpbusd_epi32(*a, x, wb);
                    }
                }
            }
            acc
        }
    }

    /// Kind `k`'s sums of blocks `b0 .. b0 + NB` plus the row's suffix sums
    /// from quad `count` (nothing when the tile summed every quad).
    ///
    /// # Safety
    /// AVX512F.
    #[inline(always)]
    unsafe fn add_suffix<const PX: usize, const NB: usize>(
        acc: &mut [[__m512i; NB]; PX],
        c: Costs,
        w: &Enc0Split,
        count: usize,
        k: usize,
        b0: usize,
    ) {
        for b in 0..NB {
            let Some(suffix) = c.suffix(w, count, k, (b0 + b) * LANES) else { return };
            // SAFETY: 16 i32 inside `suffix`; AVX512F (the caller's).
            let s = unsafe { _mm512_loadu_si512(suffix.as_ptr().cast()) };
            for row in acc.iter_mut() {
                // SAFETY: as above.
                row[b] = unsafe { _mm512_add_epi32(row[b], s) };
            }
        }
    }

    /// Pixels `p0 .. p0 + PX` × blocks `b0 .. b0 + NB`.
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512vnni")]
    fn tile<const PX: usize, const NB: usize>(c: Costs, p0: usize, w: &Enc0Split, b0: usize, out: &mut [f32]) {
        let (raw, wide) = (c.raw, c.wide);
        // Bounds of every access below, once: the tile's last pixel's costs,
        // and the last block's weights.
        assert!((p0 + PX) * FEATURES <= raw.len() && (p0 + PX) * FEATURES <= wide.len());
        let bytes = w.form == Enc0Form::Bytes;
        assert!(matches!(w.form, Enc0Form::Bytes | Enc0Form::Split), "the zmm kernel reads byte quads");
        let hamming_len = if bytes { w.hamming_quads.len() } else { w.hamming.len() };
        assert!((b0 + NB) * DISPARITIES * LANES <= hamming_len);
        assert!((b0 + NB) * 2 * DISPARITIES * LANES <= w.colour.len());
        let (hamming, colour) = (w.hamming.as_ptr(), w.colour.as_ptr());
        let (xw, xr) = (wide.as_ptr(), raw.as_ptr());
        let count = c.quads_read(p0, PX);
        let mut f = [[_mm512_setzero_ps(); NB]; PX];
        // SAFETY (every block below): reads stay within the bounds asserted
        // above — pixel p < PX, pair j < 2·count ≤ 64, quad j < count ≤ 32,
        // block b < NB.
        unsafe {
            let mut acc = if bytes {
                // The Hamming counts as bytes, as the colour kinds.
                quads::<PX, NB>(
                    count,
                    |b, j| w.hamming_quads.as_ptr().add(((b0 + b) * DISPARITIES / 4 + j) * 4 * LANES),
                    |p, j| xr.add((p0 + p) * FEATURES + 4 * j),
                )
            } else {
                let mut acc = [[_mm512_setzero_si512(); NB]; PX];
                for j in 0..2 * count {
                    let wv: [__m512i; NB] = std::array::from_fn(|b| {
                        _mm512_loadu_si512(hamming.add(((b0 + b) * DISPARITIES / 2 + j) * 2 * LANES) as *const __m512i)
                    });
                    for (p, row) in acc.iter_mut().enumerate() {
                        let pair = (xw.add((p0 + p) * FEATURES + 2 * j) as *const i32).read_unaligned();
                        let x = _mm512_set1_epi32(pair);
                        for (a, &wb) in row.iter_mut().zip(wv.iter()) {
                            *a = _mm512_dpwssd_epi32(*a, x, wb);
                        }
                    }
                }
                acc
            };
            add_suffix(&mut acc, c, w, count, 0, b0);
            for (p, row) in f.iter_mut().enumerate() {
                for (b, fb) in row.iter_mut().enumerate() {
                    let scale = _mm512_loadu_ps(w.scales[0][(b0 + b) * LANES..].as_ptr());
                    *fb = _mm512_mul_ps(scale, _mm512_cvtepi32_ps(acc[p][b]));
                }
            }
        }
        for k in 0..2 {
            // SAFETY: as above.
            unsafe {
                let mut acc = quads::<PX, NB>(
                    count,
                    |b, j| colour.add((((b0 + b) * 2 + k) * DISPARITIES / 4 + j) * 4 * LANES),
                    |p, j| xr.add((p0 + p) * FEATURES + (k + 1) * DISPARITIES + 4 * j),
                );
                add_suffix(&mut acc, c, w, count, k + 1, b0);
                for (p, row) in f.iter_mut().enumerate() {
                    for (b, fb) in row.iter_mut().enumerate() {
                        let scale = _mm512_loadu_ps(w.scales[k + 1][(b0 + b) * LANES..].as_ptr());
                        *fb = _mm512_fmadd_ps(scale, _mm512_cvtepi32_ps(acc[p][b]), *fb);
                    }
                }
            }
        }
        let cout = w.cout;
        for (p, row) in f.iter().enumerate() {
            for (b, &fb) in row.iter().enumerate() {
                let co = (b0 + b) * LANES;
                let lanes = (cout - co).min(LANES);
                let mask = ((1u32 << lanes) - 1) as u16;
                let at = (p0 + p) * cout + co;
                assert!(at + lanes <= out.len());
                // SAFETY: `bias` holds whole blocks; the mask writes `lanes` floats from `at`, inside `out`.
                unsafe {
                    let bias = _mm512_loadu_ps(w.bias[co..co + LANES].as_ptr());
                    let v = _mm512_max_ps(_mm512_add_ps(bias, fb), _mm512_setzero_ps());
                    _mm512_mask_storeu_ps(out.as_mut_ptr().add(at), mask, v);
                }
            }
        }
    }
}
