//! enc0 of the int8 tier without AMX: the same integers as the tiles
//! (`amx::int8`), summed as 16-bit pairs.
//!
//! `Enc0Int8` splits each output's 15-bit weight `q = 128·hi + lo` in two int8
//! limbs because a tile multiplies bytes. Vector units without AMX multiply
//! 16-bit pairs as fast as byte quads carry two limbs (`vpmaddwd` on AVX2,
//! `vpdpwssd` on AVX-VNNI and AVX512-VNNI: 16 products a ymm instruction, the
//! same as `vpdpbusd` on two limbs' 32 bytes), so these kernels take `q` whole
//! and the raw costs widened to u16:
//! `acc[p][o] = Σ_i x[p][i] · q[i][o]` over the 384 inputs, exact in i32
//! (`384 · 255 · 16319 < 2³¹`), which is `128·Σ x·hi + Σ x·lo` — the tiles'
//! integer — so `out = relu(b' + σ · f32(acc))` (multiply, then add) is bit for
//! bit the AMX tier's enc0 and [`crate::amx::int8::enc0_int8_reference`]'s.
//!
//! One register tile is 6 pixels × 16 outputs (two ymm of 8 i32 sums each):
//! 12 accumulators, two weight vectors and a broadcast in AVX2's 16 registers.
//! AVX512-VNNI takes 12 pixels × 32 outputs on zmm (24 accumulators of its 32
//! registers; the ymm tile for the ragged ends): twice the products an
//! instruction, where the ymm form was no faster than fp32 on zmm.
//! Each ISA is a `#[target_feature]` function over the same loop, chosen at run
//! time ([`Enc0Isa`]), so one `x86-64-v3` binary carries all three.

pub use crate::amx::int8::{Enc0Int8, PAIR_BLOCK as BLOCK, PAIRS};
use crate::cost::FEATURES;

/// Pixels of one register tile.
const TILE_PIXELS: usize = 6;

/// The raw u8 costs of `raw` as u16 (the pairs kernels' input).
pub fn widen_costs(raw: &[u8], out: &mut [u16]) {
    assert_eq!(raw.len(), out.len(), "one u16 a cost");
    for (o, &r) in out.iter_mut().zip(raw) {
        *o = u16::from(r);
    }
}

fn check(costs: &[u16], pixels: usize, w: &Enc0Int8, out: &[f32]) {
    assert!(costs.len() >= pixels * FEATURES, "384 costs a pixel");
    assert_eq!(out.len(), pixels * w.cout, "output size");
    assert_eq!(w.pairs.len(), w.cout.div_ceil(BLOCK) * PAIRS * BLOCK * 2, "packed pairs");
}

/// Scalar oracle of [`enc0_pairs_with`]: `q` rebuilt from the limbs, one i32 sum an output.
pub fn enc0_pairs_reference(costs: &[u16], pixels: usize, w: &Enc0Int8, out: &mut [f32]) {
    check(costs, pixels, w, out);
    let cout = w.cout;
    for p in 0..pixels {
        for o in 0..cout {
            let mut acc = 0i32;
            for i in 0..FEATURES {
                let q = 128 * i32::from(w.high[i * cout + o]) + i32::from(w.low[i * cout + o]);
                acc += i32::from(costs[p * FEATURES + i]) * q;
            }
            let value = w.bias[o] + w.scales[o] * acc as f32;
            out[p * cout + o] = value.max(0.0);
        }
    }
}

/// The instruction that sums the pairs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Enc0Isa {
    /// `vpmaddwd` + `vpaddd`.
    Avx2,
    /// VEX `vpdpwssd` ymm.
    AvxVnni,
    /// EVEX `vpdpwssd` zmm (ymm for the ragged pixels; AVX512-VNNI with VL).
    Avx512Vnni,
}

impl Enc0Isa {
    /// Whether this CPU runs the kernel.
    pub fn available(self) -> bool {
        #[cfg(target_arch = "x86_64")]
        {
            match self {
                Enc0Isa::Avx2 => is_x86_feature_detected!("avx2"),
                Enc0Isa::AvxVnni => is_x86_feature_detected!("avx2") && is_x86_feature_detected!("avxvnni"),
                Enc0Isa::Avx512Vnni => is_x86_feature_detected!("avx512vnni") && is_x86_feature_detected!("avx512vl"),
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            let _ = self;
            false
        }
    }
}

/// enc0 on u16 costs (`pixels × 384`, kind-major as `amx::int8::raw_costs`
/// writes them, widened) into fp32 (`pixels × cout`), ReLU fused, with `isa`'s
/// instruction. Panics if the CPU lacks it (the table only installs what
/// [`Enc0Isa::available`] says).
pub fn enc0_pairs_with(isa: Enc0Isa, costs: &[u16], pixels: usize, w: &Enc0Int8, out: &mut [f32]) {
    check(costs, pixels, w, out);
    assert!(isa.available(), "{isa:?} kernel on a CPU without it");
    #[cfg(target_arch = "x86_64")]
    // SAFETY: the CPU has the instructions of each function (asserted just
    // above); the sizes each reads and writes were checked by `check`.
    unsafe {
        match isa {
            Enc0Isa::Avx2 => x86::enc0_avx2(costs, pixels, w, out),
            Enc0Isa::AvxVnni => x86::enc0_avx_vnni(costs, pixels, w, out),
            Enc0Isa::Avx512Vnni => x86::enc0_avx512_vnni(costs, pixels, w, out),
        }
    }
}

/// [`enc0_pairs_with`] on AVX2.
pub fn enc0_pairs_avx2(costs: &[u16], pixels: usize, w: &Enc0Int8, out: &mut [f32]) {
    enc0_pairs_with(Enc0Isa::Avx2, costs, pixels, w, out)
}

/// [`enc0_pairs_with`] on AVX-VNNI.
pub fn enc0_pairs_avx_vnni(costs: &[u16], pixels: usize, w: &Enc0Int8, out: &mut [f32]) {
    enc0_pairs_with(Enc0Isa::AvxVnni, costs, pixels, w, out)
}

/// [`enc0_pairs_with`] on AVX512-VNNI.
pub fn enc0_pairs_avx512_vnni(costs: &[u16], pixels: usize, w: &Enc0Int8, out: &mut [f32]) {
    enc0_pairs_with(Enc0Isa::Avx512Vnni, costs, pixels, w, out)
}

#[cfg(target_arch = "x86_64")]
pub(crate) mod x86 {
    use super::{BLOCK, Enc0Int8, PAIRS, TILE_PIXELS};
    use crate::cost::FEATURES;
    use std::arch::x86_64::*;

    /// `acc + Σ pairs a·b` in each i32 lane, however the ISA does it.
    trait PairDot {
        unsafe fn dot(acc: __m256i, a: __m256i, b: __m256i) -> __m256i;
    }

    struct Avx2;
    struct AvxVnni;
    struct Avx512Vnni;

    impl PairDot for Avx2 {
        #[inline(always)]
        unsafe fn dot(acc: __m256i, a: __m256i, b: __m256i) -> __m256i {
            // SAFETY: only inlined into `enc0_avx2` (avx2 enabled). Costs ≤ 255
            // never reach vpmaddwd's one saturating case (both words −32768).
            unsafe { _mm256_add_epi32(acc, _mm256_madd_epi16(a, b)) }
        }
    }

    impl PairDot for AvxVnni {
        #[inline(always)]
        unsafe fn dot(acc: __m256i, a: __m256i, b: __m256i) -> __m256i {
            // SAFETY: only inlined into `enc0_avx_vnni` (avxvnni enabled).
            unsafe { _mm256_dpwssd_avx_epi32(acc, a, b) }
        }
    }

    impl PairDot for Avx512Vnni {
        #[inline(always)]
        unsafe fn dot(acc: __m256i, a: __m256i, b: __m256i) -> __m256i {
            // SAFETY: only inlined into `enc0_avx512_vnni` (avx512vnni + vl enabled).
            unsafe { _mm256_dpwssd_epi32(acc, a, b) }
        }
    }

    /// `relu(b' + σ · f32(acc))` (multiply, then add: the references'
    /// roundings) for the 8 outputs whose scales and biases start at `scale`
    /// and `bias`, into the first `lanes` floats at `dst`. Shared by the int8
    /// kernels' epilogues (`int8_conv` too).
    ///
    /// # Safety
    /// AVX2; 8 floats readable at `scale` and at `bias`; `lanes ≤ 8` floats writable at `dst`.
    #[inline(always)]
    pub(crate) unsafe fn store_relu(acc: __m256i, scale: *const f32, bias: *const f32, dst: *mut f32, lanes: usize) {
        // SAFETY: the caller's contract.
        unsafe {
            let sum = _mm256_mul_ps(_mm256_loadu_ps(scale), _mm256_cvtepi32_ps(acc));
            let v = _mm256_max_ps(_mm256_add_ps(_mm256_loadu_ps(bias), sum), _mm256_setzero_ps());
            if lanes == BLOCK {
                _mm256_storeu_ps(dst, v);
            } else {
                let mut tmp = [0.0f32; BLOCK];
                _mm256_storeu_ps(tmp.as_mut_ptr(), v);
                std::ptr::copy_nonoverlapping(tmp.as_ptr(), dst, lanes);
            }
        }
    }

    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn enc0_avx2(costs: &[u16], pixels: usize, w: &Enc0Int8, out: &mut [f32]) {
        // SAFETY: the caller's contract (sizes checked, CPU has AVX2).
        unsafe { enc0::<Avx2>(costs, pixels, w, out) }
    }

    #[target_feature(enable = "avx2,avxvnni")]
    pub(super) unsafe fn enc0_avx_vnni(costs: &[u16], pixels: usize, w: &Enc0Int8, out: &mut [f32]) {
        // SAFETY: as above, with AVX-VNNI.
        unsafe { enc0::<AvxVnni>(costs, pixels, w, out) }
    }

    #[target_feature(enable = "avx2,avx512f,avx512vl,avx512vnni")]
    pub(super) unsafe fn enc0_avx512_vnni(costs: &[u16], pixels: usize, w: &Enc0Int8, out: &mut [f32]) {
        // Whole 12-pixel × 32-output tiles on zmm; the ragged pixels and an odd
        // last block on the ymm loop (the same integers, so the same bits).
        let (whole, blocks) = (pixels / ZMM_PIXELS * ZMM_PIXELS, w.cout.div_ceil(BLOCK));
        // SAFETY: as above, with AVX512-VNNI and VL; each tile's pixels and
        // blocks are inside the checked sizes.
        unsafe {
            for p in (0..whole).step_by(ZMM_PIXELS) {
                let mut b = 0;
                while b + 4 <= blocks {
                    tile_zmm::<2>(costs, p, w, b, out);
                    b += 4;
                }
                if b + 2 <= blocks {
                    tile_zmm::<1>(costs, p, w, b, out);
                    b += 2;
                }
                if b < blocks {
                    tile::<Avx512Vnni, 6, 1>(costs, p, w, b, out);
                    tile::<Avx512Vnni, 6, 1>(costs, p + 6, w, b, out);
                }
            }
            if whole < pixels {
                enc0::<Avx512Vnni>(&costs[whole * FEATURES..], pixels - whole, w, &mut out[whole * w.cout..]);
            }
        }
    }

    /// Pixels of the zmm tile: 24 accumulators, two weight vectors and a
    /// broadcast of AVX-512's 32 registers.
    const ZMM_PIXELS: usize = 12;

    /// Pixels `p0 .. p0 + 12` × blocks `b0 .. b0 + 2·NZ`, two blocks a zmm
    /// (their pair panels side by side): the ymm tile's sums, so its bits.
    #[inline(always)]
    unsafe fn tile_zmm<const NZ: usize>(costs: &[u16], p0: usize, w: &Enc0Int8, b0: usize, out: &mut [f32]) {
        // SAFETY (whole body): the caller's bounds — cost reads are pixels
        // p0 .. p0 + 12 < pixels, pairs < 192; weight reads blocks
        // b0 .. b0 + 2·NZ ≤ blocks; stores clipped to `cout`.
        unsafe {
            let x = costs.as_ptr().add(p0 * FEATURES);
            let wp = w.pairs.as_ptr().add(b0 * PAIRS * BLOCK * 2);
            let mut acc = [[_mm512_setzero_si512(); NZ]; ZMM_PIXELS];
            for j in 0..PAIRS {
                let mut wv = [_mm512_setzero_si512(); NZ];
                for (k, v) in wv.iter_mut().enumerate() {
                    let lo = _mm256_loadu_si256(wp.add((2 * k * PAIRS + j) * BLOCK * 2).cast());
                    let hi = _mm256_loadu_si256(wp.add(((2 * k + 1) * PAIRS + j) * BLOCK * 2).cast());
                    *v = _mm512_inserti64x4::<1>(_mm512_castsi256_si512(lo), hi);
                }
                for (p, row) in acc.iter_mut().enumerate() {
                    let pair = _mm512_set1_epi32(x.add(p * FEATURES + 2 * j).cast::<i32>().read_unaligned());
                    for (a, v) in row.iter_mut().zip(wv) {
                        *a = _mm512_dpwssd_epi32(*a, pair, v);
                    }
                }
            }
            let cout = w.cout;
            for (p, row) in acc.iter().enumerate() {
                for (k, a) in row.iter().enumerate() {
                    for (half, sums) in
                        [_mm512_castsi512_si256(*a), _mm512_extracti64x4_epi64::<1>(*a)].into_iter().enumerate()
                    {
                        let o = (b0 + 2 * k + half) * BLOCK;
                        let dst = out.as_mut_ptr().add((p0 + p) * cout + o);
                        store_relu(sums, w.scales.as_ptr().add(o), w.bias.as_ptr().add(o), dst, (cout - o).min(BLOCK));
                    }
                }
            }
        }
    }

    /// Tiles of up to 6 pixels × 16 outputs over every pixel and output.
    #[inline(always)]
    unsafe fn enc0<D: PairDot>(costs: &[u16], pixels: usize, w: &Enc0Int8, out: &mut [f32]) {
        let blocks = w.cout.div_ceil(BLOCK);
        let mut p = 0;
        while p < pixels {
            let n = (pixels - p).min(TILE_PIXELS);
            let mut b = 0;
            while b < blocks {
                // SAFETY: pixels p .. p + n and blocks b, b + 1 (when < blocks)
                // are inside `costs`, the panels and `out` (sizes checked).
                unsafe {
                    match (n, blocks - b >= 2) {
                        (6, true) => tile::<D, 6, 2>(costs, p, w, b, out),
                        (6, false) => tile::<D, 6, 1>(costs, p, w, b, out),
                        (5, true) => tile::<D, 5, 2>(costs, p, w, b, out),
                        (5, false) => tile::<D, 5, 1>(costs, p, w, b, out),
                        (4, true) => tile::<D, 4, 2>(costs, p, w, b, out),
                        (4, false) => tile::<D, 4, 1>(costs, p, w, b, out),
                        (3, true) => tile::<D, 3, 2>(costs, p, w, b, out),
                        (3, false) => tile::<D, 3, 1>(costs, p, w, b, out),
                        (2, true) => tile::<D, 2, 2>(costs, p, w, b, out),
                        (2, false) => tile::<D, 2, 1>(costs, p, w, b, out),
                        (_, true) => tile::<D, 1, 2>(costs, p, w, b, out),
                        (_, false) => tile::<D, 1, 1>(costs, p, w, b, out),
                    }
                }
                b += 2;
            }
            p += n;
        }
    }

    /// Pixels `p0 .. p0 + P` × output blocks `b0 .. b0 + NB`: the pairs summed
    /// in increasing order (integers: any order gives the same sums), then the
    /// reference's epilogue in fp32.
    #[inline(always)]
    unsafe fn tile<D: PairDot, const P: usize, const NB: usize>(
        costs: &[u16],
        p0: usize,
        w: &Enc0Int8,
        b0: usize,
        out: &mut [f32],
    ) {
        // SAFETY (whole body): the caller's bounds — every cost read is pixel
        // p0 + p < pixels, pair j < 192 (4 bytes at 2j of a 384-cost pixel);
        // every weight read is block b0 + k < blocks, pair j < 192; stores are
        // clipped to the `cout` outputs of pixels < pixels.
        unsafe {
            let x = costs.as_ptr().add(p0 * FEATURES);
            let wp = w.pairs.as_ptr().add(b0 * PAIRS * BLOCK * 2);
            let mut acc = [[_mm256_setzero_si256(); NB]; P];
            for j in 0..PAIRS {
                let mut wv = [_mm256_setzero_si256(); NB];
                for (k, v) in wv.iter_mut().enumerate() {
                    *v = _mm256_loadu_si256(wp.add((k * PAIRS + j) * BLOCK * 2).cast());
                }
                for (p, row) in acc.iter_mut().enumerate() {
                    let pair = _mm256_set1_epi32(x.add(p * FEATURES + 2 * j).cast::<i32>().read_unaligned());
                    for (a, v) in row.iter_mut().zip(wv) {
                        *a = D::dot(*a, pair, v);
                    }
                }
            }
            let cout = w.cout;
            for (p, row) in acc.iter().enumerate() {
                for (k, a) in row.iter().enumerate() {
                    let o = (b0 + k) * BLOCK;
                    let dst = out.as_mut_ptr().add((p0 + p) * cout + o);
                    store_relu(*a, w.scales.as_ptr().add(o), w.bias.as_ptr().add(o), dst, (cout - o).min(BLOCK));
                }
            }
        }
    }
}
