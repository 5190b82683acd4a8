//! enc0 split by cost kind, the `avx512-bf16` tier's first signature layer
//! ([`Enc0Split`]): the 128 Hamming counts (widened to u16) against 15-bit
//! weights on `vpdpwssd`, two a lane; the 256 colour bytes |ΔU|, |ΔV| against
//! int8 weights on `vpdpbusd`, four a lane — 128 instructions a pixel and
//! 16 outputs where the pair kernel on all 384 costs takes 192.
//!
//! Three exact i32 sums an output (`128·255·16383 < 2³¹`), then one fp32
//! sequence: `f = σ₀·a₀`, `f = fma(σ₁, a₁, f)`, `f = fma(σ₂, a₂, f)`,
//! `out = relu(b' + f)`. The scalar reference repeats it bit for bit.

use crate::LANES;
use crate::amx::int8::Enc0Split;
use crate::cost::{DISPARITIES, FEATURES};

fn check(raw: &[u8], wide: &[u16], pixels: usize, w: &Enc0Split, out: &[f32]) {
    assert!(raw.len() >= pixels * FEATURES && wide.len() >= pixels * FEATURES, "384 costs a pixel");
    assert!(out.len() >= pixels * w.cout, "cout outputs a pixel");
}

/// Scalar oracle of [`enc0_split`]: `raw` the u8 costs kind-major
/// (`[p][k·128 + d]`), `wide` the same widened to u16 (only its Hamming
/// counts are read), ReLU outputs `[p][o]`.
pub fn enc0_split_reference(raw: &[u8], wide: &[u16], pixels: usize, w: &Enc0Split, out: &mut [f32]) {
    check(raw, wide, pixels, w, out);
    let cout = w.cout;
    for p in 0..pixels {
        for o in 0..cout {
            let mut a = [0i32; 3];
            for d in 0..DISPARITIES {
                a[0] += i32::from(wide[p * FEATURES + d]) * i32::from(w.q0[d * cout + o]);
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

/// The SIMD kernel, bit for bit [`enc0_split_reference`]: tiles of 6 pixels
/// × 32 outputs (12 zmm integer sums and 12 fp32 partial results), one kind
/// after the other. Panics if the CPU lacks it ([`available`]).
pub fn enc0_split(raw: &[u8], wide: &[u16], pixels: usize, w: &Enc0Split, out: &mut [f32]) {
    check(raw, wide, pixels, w, out);
    assert!(available(), "enc0_split needs AVX512-VNNI");
    #[cfg(target_arch = "x86_64")]
    // SAFETY: the features the kernel is compiled for were detected above.
    unsafe {
        x86::run(raw, wide, pixels, w, out)
    };
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::{DISPARITIES, Enc0Split, FEATURES, LANES};
    use std::arch::x86_64::*;

    /// Pixels of a register tile.
    const P: usize = 6;

    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512vnni")]
    pub(super) fn run(raw: &[u8], wide: &[u16], pixels: usize, w: &Enc0Split, out: &mut [f32]) {
        // Whole tiles of P pixels, then single pixels; pairs of blocks, then one.
        let blocks = w.cout.div_ceil(LANES);
        let mut p0 = 0;
        while p0 < pixels {
            let whole = pixels - p0 >= P;
            let mut b0 = 0;
            while b0 < blocks {
                let two = blocks - b0 >= 2;
                match (whole, two) {
                    (true, true) => tile::<P, 2>(raw, wide, p0, w, b0, out),
                    (true, false) => tile::<P, 1>(raw, wide, p0, w, b0, out),
                    (false, true) => tile::<1, 2>(raw, wide, p0, w, b0, out),
                    (false, false) => tile::<1, 1>(raw, wide, p0, w, b0, out),
                }
                b0 += if two { 2 } else { 1 };
            }
            p0 += if whole { P } else { 1 };
        }
    }

    /// Pixels `p0 .. p0 + PX` × blocks `b0 .. b0 + NB`.
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512vnni")]
    fn tile<const PX: usize, const NB: usize>(
        raw: &[u8],
        wide: &[u16],
        p0: usize,
        w: &Enc0Split,
        b0: usize,
        out: &mut [f32],
    ) {
        // Bounds of every access below, once: the tile's last pixel's costs,
        // and the last block's weights.
        assert!((p0 + PX) * FEATURES <= raw.len() && (p0 + PX) * FEATURES <= wide.len());
        assert!((b0 + NB) * DISPARITIES * LANES <= w.hamming.len());
        assert!((b0 + NB) * 2 * DISPARITIES * LANES <= w.colour.len());
        let (hamming, colour) = (w.hamming.as_ptr(), w.colour.as_ptr());
        let (xw, xr) = (wide.as_ptr(), raw.as_ptr());
        let mut f = [[_mm512_setzero_ps(); NB]; PX];
        // SAFETY (every block below): reads stay within the bounds asserted
        // above — pixel p < PX, pair j < 64, quad j < 32, block b < NB.
        unsafe {
            let mut acc = [[_mm512_setzero_si512(); NB]; PX];
            for j in 0..DISPARITIES / 2 {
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
                let mut acc = [[_mm512_setzero_si512(); NB]; PX];
                for j in 0..DISPARITIES / 4 {
                    let wv: [__m512i; NB] = std::array::from_fn(|b| {
                        let at = (((b0 + b) * 2 + k) * DISPARITIES / 4 + j) * 4 * LANES;
                        _mm512_loadu_si512(colour.add(at) as *const __m512i)
                    });
                    for (p, row) in acc.iter_mut().enumerate() {
                        let at = (p0 + p) * FEATURES + (k + 1) * DISPARITIES + 4 * j;
                        let x = _mm512_set1_epi32((xr.add(at) as *const i32).read_unaligned());
                        for (a, &wb) in row.iter_mut().zip(wv.iter()) {
                            *a = _mm512_dpbusd_epi32(*a, x, wb);
                        }
                    }
                }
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
