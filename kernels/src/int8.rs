//! enc1…enc3 of the int8 tiers without AMX: 1×1 layers on 16-bit pairs.
//!
//! Each input pixel is quantised to 0…511 with its own step
//! ([`quantise_pixels`]: a step from the data, so nothing is calibrated), the
//! weights to 15 bits with one step an output ([`Pairs1x1`]), and the pair
//! instruction sums `acc[p][o] = Σ_i x[p][i] · q[i][o]` exactly in i32
//! (`192 · 511 · 16383 < 2³¹`): `vpmaddwd` + `vpaddd` on AVX2, `vpdpwssd` on
//! AVX-VNNI and AVX512-VNNI, 16 products a ymm instruction, 32 a zmm. Then
//! `out = relu(b + σ_o · (s_p · f32(acc)))` in fp32, the same on every ISA.
//!
//! One register tile is 6 pixels × 16 outputs (two ymm of 8 i32 sums each):
//! 12 accumulators, two weight vectors and a broadcast in AVX2's 16 registers.
//! AVX512-VNNI takes 12 pixels × 32 outputs on zmm (24 accumulators of its 32
//! registers; the ymm tile for the ragged ends): twice the products an
//! instruction, where the ymm form was no faster than fp32 on zmm.
//! Each ISA is a `#[target_feature]` function over the same loop, chosen at run
//! time ([`Enc0Isa`]), so one `x86-64-v3` binary carries all three. (enc0 of
//! these tiers is `crate::int8_split`'s, on bytes.)

use crate::ConvWeights;
use crate::amx::int8::pack_pairs;
pub use crate::amx::int8::{PAIR_BLOCK as BLOCK, WEIGHT_LEVELS};
use crate::vector::load;
use crate::{LANES, vector::V};
use wide::u32x16;

/// Largest quantised activation: `192 · 511 · 16383 < 2³¹`, so a layer of up
/// to [`MAX_CIN`] inputs sums exactly in i32 in any order.
pub const ACT_LEVELS: f32 = 511.0;
/// Most inputs a [`Pairs1x1`] layer may have (enc1's 192).
pub const MAX_CIN: usize = 192;

/// Pixels of one register tile.
const TILE_PIXELS: usize = 6;

/// The raw u8 costs of `raw` as u16 (the pairs kernels' input).
pub fn widen_costs(raw: &[u8], out: &mut [u16]) {
    assert_eq!(raw.len(), out.len(), "one u16 a cost");
    for (o, &r) in out.iter_mut().zip(raw) {
        *o = u16::from(r);
    }
}

/// What the pair loop reads of a layer: `cin` inputs (even), `cout` outputs,
/// the `[block of 8 outputs][pair][output lane][2]` panels, `σ` and `b`
/// (zero-padded to whole blocks).
#[derive(Clone, Copy)]
pub(crate) struct PairPanels<'a> {
    pub cin: usize,
    pub cout: usize,
    pub pairs: &'a [i16],
    pub scales: &'a [f32],
    pub bias: &'a [f32],
}

/// A 1×1 layer (enc1…enc3) as whole 15-bit weights for the pair kernels:
/// `q[i][o] = round(w[i][o] / σ_o)`, `σ_o = max_i |w[i][o]| / 16383`.
#[derive(Clone, Debug)]
pub struct Pairs1x1 {
    pub cin: usize,
    pub cout: usize,
    /// `q` in the reference layout `[i][o]`.
    pub q: Vec<i16>,
    /// `σ_o` (zero-padded to whole blocks).
    pub scales: Vec<f32>,
    /// The layer's `bias2` (zero-padded).
    pub bias: Vec<f32>,
    /// `q` packed `[block of 8 outputs][pair][output lane][2]` (`amx::int8::pack_pairs`).
    pub pairs: Vec<i16>,
}

impl Pairs1x1 {
    /// Quantises a 1×1 layer of an even number of inputs, at most [`MAX_CIN`]
    /// (HWIO still present).
    pub fn new(layer: &ConvWeights) -> Pairs1x1 {
        let (cin, cout) = (layer.cin, layer.cout);
        assert_eq!((layer.kh, layer.kw), (1, 1), "a 1×1 layer");
        assert!(cin.is_multiple_of(2) && cin <= MAX_CIN, "an even number of inputs, at most {MAX_CIN}");
        assert!(!layer.hwio.is_empty(), "quantise before dropping the HWIO layout");
        let padded = cout.div_ceil(BLOCK) * BLOCK;
        let (mut q, mut scales, mut bias) = (vec![0i16; cin * cout], vec![0.0f32; padded], vec![0.0f32; padded]);
        for o in 0..cout {
            let max = (0..cin).map(|i| f64::from(layer.hwio[i * cout + o]).abs()).fold(0.0, f64::max);
            let sigma = max / WEIGHT_LEVELS;
            scales[o] = sigma as f32;
            bias[o] = layer.bias2[o];
            for i in 0..cin {
                let v = f64::from(layer.hwio[i * cout + o]);
                let r = if sigma > 0.0 { (v / sigma).round().clamp(-WEIGHT_LEVELS, WEIGHT_LEVELS) } else { 0.0 };
                q[i * cout + o] = r as i16;
            }
        }
        let pairs = pack_pairs(&q, cin, cout);
        Pairs1x1 { cin, cout, q, scales, bias, pairs }
    }

    pub(crate) fn panels(&self) -> PairPanels<'_> {
        PairPanels { cin: self.cin, cout: self.cout, pairs: &self.pairs, scales: &self.scales, bias: &self.bias }
    }
}

/// Each of `pixels` pixels of `channels` non-negative values (ReLU outputs)
/// as `round(x / s_p)` in 0…511 with `s_p = max_p / 511`, and `s_p` into
/// `steps`. Rounding is to nearest, ties to even. A pixel whose max is 0 or
/// not finite gets step 0 and all-zero values (its layer output is then the
/// bias alone). One loop for every tier, on 16-lane vectors: an integer max,
/// then a multiply, a clamp and the 2²³ rounding trick, whose result is read
/// from the mantissa bits — lane-wise operations with the same bits on every
/// ISA, bit for bit [`quantise_pixels_reference`]. (The compiler's own
/// vectorisation of the scalar loop left 48- and 96-channel pixels in scalar
/// and 8-lane tails.)
pub fn quantise_pixels(x: &[f32], pixels: usize, channels: usize, out: &mut [u16], steps: &mut [f32]) {
    check_quantise(x, pixels, channels, out, steps);
    let whole = channels / LANES * LANES;
    let (abs, levels, round) = (u32x16::splat(0x7fff_ffff), V::splat(ACT_LEVELS), V::splat(ROUND));
    for p in 0..pixels {
        let row = &x[p * channels..(p + 1) * channels];
        let dst = &mut out[p * channels..(p + 1) * channels];
        // |x| as bits is monotone in |x|, so the max is exact and order-free.
        let mut m = u32x16::ZERO;
        for c in (0..whole).step_by(LANES) {
            m = m.max(bytemuck::cast::<V, u32x16>(load(row, c)) & abs);
        }
        let tail = row[whole..].iter().map(|v| v.to_bits() & 0x7fff_ffff);
        let max = f32::from_bits(m.to_array().into_iter().chain(tail).max().unwrap_or(0));
        let Some((step, inv)) = pixel_step(max) else {
            steps[p] = 0.0;
            dst.fill(0);
            continue;
        };
        steps[p] = step;
        let inv_v = V::splat(inv);
        for c in (0..whole).step_by(LANES) {
            // max then min: NaN-free here (finite inputs times a finite inverse).
            let y = (load(row, c) * inv_v).fast_max(V::ZERO).fast_min(levels);
            let bits = bytemuck::cast::<V, u32x16>(y + round).to_array();
            for (o, b) in dst[c..c + LANES].iter_mut().zip(bits) {
                *o = (b & 0xffff) as u16;
            }
        }
        for (o, &v) in dst[whole..].iter_mut().zip(&row[whole..]) {
            *o = quantise_value(v, inv);
        }
    }
}

/// `0 ≤ y ≤ 511`: `y + 2²³` rounds `y` to the nearest integer (ties to even)
/// and holds it in the low mantissa bits.
const ROUND: f32 = 8_388_608.0;

/// `(s_p, 1 / s_p)` of a pixel whose largest value is `max`; `None` for 0 or
/// a max that is not finite.
fn pixel_step(max: f32) -> Option<(f32, f32)> {
    (max > 0.0 && max.is_finite()).then(|| (max / ACT_LEVELS, ACT_LEVELS / max))
}

/// One value on its pixel's inverse step: `round(clamp(v · inv, 0, 511))`.
fn quantise_value(v: f32, inv: f32) -> u16 {
    let y = (v * inv).clamp(0.0, ACT_LEVELS);
    ((y + ROUND).to_bits() & 0xffff) as u16
}

fn check_quantise(x: &[f32], pixels: usize, channels: usize, out: &[u16], steps: &[f32]) {
    assert!(x.len() >= pixels * channels && out.len() >= pixels * channels, "pixels × channels values");
    assert!(steps.len() >= pixels, "one step a pixel");
}

/// Scalar oracle of [`quantise_pixels`], one value at a time.
pub fn quantise_pixels_reference(x: &[f32], pixels: usize, channels: usize, out: &mut [u16], steps: &mut [f32]) {
    check_quantise(x, pixels, channels, out, steps);
    for p in 0..pixels {
        let row = &x[p * channels..(p + 1) * channels];
        let dst = &mut out[p * channels..(p + 1) * channels];
        let max = f32::from_bits(row.iter().map(|v| v.to_bits() & 0x7fff_ffff).max().unwrap_or(0));
        let (step, inv) = pixel_step(max).unwrap_or((0.0, 0.0));
        steps[p] = step;
        for (o, &v) in dst.iter_mut().zip(row) {
            *o = if step > 0.0 { quantise_value(v, inv) } else { 0 };
        }
    }
}

/// Scalar oracle of [`pairs_1x1_with`]: `relu(b + σ_o · (s_p · f32(Σ_i x·q)))`
/// from the reference layout of `q`.
pub fn pairs_1x1_reference(x: &[u16], pixels: usize, w: &Pairs1x1, steps: &[f32], out: &mut [f32]) {
    check_layer(x, pixels, w.panels(), out);
    assert!(steps.len() >= pixels, "one step a pixel");
    let (cin, cout) = (w.cin, w.cout);
    for p in 0..pixels {
        for o in 0..cout {
            let mut acc = 0i32;
            for i in 0..cin {
                acc += i32::from(x[p * cin + i]) * i32::from(w.q[i * cout + o]);
            }
            let value = w.bias[o] + w.scales[o] * (steps[p] * acc as f32);
            out[p * cout + o] = value.max(0.0);
        }
    }
}

/// A 1×1 layer on [`quantise_pixels`]' output with `isa`'s pair instruction,
/// bit for bit [`pairs_1x1_reference`]. Panics if the CPU lacks it.
pub fn pairs_1x1_with(isa: Enc0Isa, x: &[u16], pixels: usize, w: &Pairs1x1, steps: &[f32], out: &mut [f32]) {
    assert!(steps.len() >= pixels, "one step a pixel");
    run(isa, x, pixels, w.panels(), steps, out);
}

/// [`pairs_1x1_with`] on AVX2.
pub fn pairs_1x1_avx2(x: &[u16], pixels: usize, w: &Pairs1x1, steps: &[f32], out: &mut [f32]) {
    pairs_1x1_with(Enc0Isa::Avx2, x, pixels, w, steps, out)
}

/// [`pairs_1x1_with`] on AVX-VNNI.
pub fn pairs_1x1_avx_vnni(x: &[u16], pixels: usize, w: &Pairs1x1, steps: &[f32], out: &mut [f32]) {
    pairs_1x1_with(Enc0Isa::AvxVnni, x, pixels, w, steps, out)
}

/// [`pairs_1x1_with`] on AVX512-VNNI.
pub fn pairs_1x1_avx512_vnni(x: &[u16], pixels: usize, w: &Pairs1x1, steps: &[f32], out: &mut [f32]) {
    pairs_1x1_with(Enc0Isa::Avx512Vnni, x, pixels, w, steps, out)
}

fn check_layer(x: &[u16], pixels: usize, w: PairPanels, out: &[f32]) {
    assert!(x.len() >= pixels * w.cin, "cin values a pixel");
    assert_eq!(out.len(), pixels * w.cout, "output size");
    assert!(w.cin.is_multiple_of(2), "pairs of inputs");
    assert_eq!(w.pairs.len(), w.cout.div_ceil(BLOCK) * (w.cin / 2) * BLOCK * 2, "packed pairs");
    assert!(w.scales.len() >= w.cout.div_ceil(BLOCK) * BLOCK && w.bias.len() == w.scales.len(), "padded σ and b");
}

/// The dot-product ISA of an int8 tier's signature kernels (enc0 in
/// `int8_split`, enc1…enc3 here).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Enc0Isa {
    /// `vpmaddwd` + `vpaddd` on 16-bit pairs.
    Avx2,
    /// VEX `vpdpbusd` (bytes) and `vpdpwssd` (pairs) on ymm.
    AvxVnni,
    /// EVEX `vpdpbusd` and `vpdpwssd` on zmm (ymm for the ragged pixels; AVX512-VNNI with VL).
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

/// The pair loop of `isa` on a checked layer; `steps: None` is `s_p = 1`.
fn run(isa: Enc0Isa, x: &[u16], pixels: usize, w: PairPanels, steps: &[f32], out: &mut [f32]) {
    check_layer(x, pixels, w, out);
    assert!(isa.available(), "{isa:?} kernel on a CPU without it");
    #[cfg(target_arch = "x86_64")]
    // SAFETY: the CPU has the instructions of each function (asserted just
    // above); the sizes each reads and writes were checked by `check_layer`
    // (and `steps` holds a step a pixel: the callers assert it).
    unsafe {
        match isa {
            Enc0Isa::Avx2 => x86::pairs_avx2(x, pixels, w, steps, out),
            Enc0Isa::AvxVnni => x86::pairs_avx_vnni(x, pixels, w, steps, out),
            Enc0Isa::Avx512Vnni => x86::pairs_avx512_vnni(x, pixels, w, steps, out),
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (x, pixels, w, steps, out);
}

#[cfg(target_arch = "x86_64")]
pub(crate) mod x86 {
    use super::{BLOCK, PairPanels, TILE_PIXELS};
    use std::arch::x86_64::*;

    /// `acc + Σ pairs a·b` in each i32 lane, however the ISA does it (the
    /// split enc0's ymm kernels too, `int8_split`).
    pub(crate) trait PairDot {
        unsafe fn dot(acc: __m256i, a: __m256i, b: __m256i) -> __m256i;
    }

    pub(crate) struct Avx2;
    pub(crate) struct AvxVnni;
    pub(crate) struct Avx512Vnni;

    impl PairDot for Avx2 {
        #[inline(always)]
        unsafe fn dot(acc: __m256i, a: __m256i, b: __m256i) -> __m256i {
            // SAFETY: only inlined into `pairs_avx2` (avx2 enabled). Inputs
            // ≤ 511 never reach vpmaddwd's one saturating case (both words −32768).
            unsafe { _mm256_add_epi32(acc, _mm256_madd_epi16(a, b)) }
        }
    }

    impl PairDot for AvxVnni {
        #[inline(always)]
        unsafe fn dot(acc: __m256i, a: __m256i, b: __m256i) -> __m256i {
            // Through `asm!` because LLVM's machine combiner splits the
            // intrinsic into `vpmaddwd` + `vpaddd` in short runtime-length
            // loops (enc3's 24 pairs), which measured slower than fp32 there.
            let mut acc = acc;
            // SAFETY: only inlined into `pairs_avx_vnni` (avxvnni enabled);
            // a register-only instruction.
            unsafe {
                std::arch::asm!("{{vex}} vpdpwssd {acc}, {a}, {b}", acc = inout(ymm_reg) acc, a = in(ymm_reg) a,
                    b = in(ymm_reg) b, options(pure, nomem, nostack, preserves_flags));
            }
            acc
        }
    }

    impl PairDot for Avx512Vnni {
        #[inline(always)]
        unsafe fn dot(acc: __m256i, a: __m256i, b: __m256i) -> __m256i {
            // SAFETY: only inlined into `pairs_avx512_vnni` (avx512vnni + vl enabled).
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
        unsafe { store_relu_f32(_mm256_cvtepi32_ps(acc), scale, bias, dst, lanes) }
    }

    /// `relu(b' + σ · x)` for float sums `x`, stored as [`store_relu`] does.
    ///
    /// # Safety
    /// As [`store_relu`].
    #[inline(always)]
    unsafe fn store_relu_f32(x: __m256, scale: *const f32, bias: *const f32, dst: *mut f32, lanes: usize) {
        // SAFETY: the caller's contract.
        unsafe {
            let v = _mm256_max_ps(
                _mm256_add_ps(_mm256_loadu_ps(bias), _mm256_mul_ps(_mm256_loadu_ps(scale), x)),
                _mm256_setzero_ps(),
            );
            if lanes == BLOCK {
                _mm256_storeu_ps(dst, v);
            } else {
                let mut tmp = [0.0f32; BLOCK];
                _mm256_storeu_ps(tmp.as_mut_ptr(), v);
                std::ptr::copy_nonoverlapping(tmp.as_ptr(), dst, lanes);
            }
        }
    }

    /// The epilogue of outputs `o .. o + 8` of pixel `p`: [`store_relu_f32`]
    /// of `s_p · f32(acc)`.
    ///
    /// # Safety
    /// As [`store_relu`] for `w`'s scales and biases at `o`; `steps` holds pixel `p`.
    #[inline(always)]
    unsafe fn store_pixel(acc: __m256i, steps: &[f32], p: usize, w: PairPanels, o: usize, dst: *mut f32) {
        // SAFETY: the caller's contract.
        unsafe {
            let (scale, bias, lanes) = (w.scales.as_ptr().add(o), w.bias.as_ptr().add(o), (w.cout - o).min(BLOCK));
            let x = _mm256_mul_ps(_mm256_set1_ps(*steps.get_unchecked(p)), _mm256_cvtepi32_ps(acc));
            store_relu_f32(x, scale, bias, dst, lanes)
        }
    }

    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn pairs_avx2(x: &[u16], pixels: usize, w: PairPanels, steps: &[f32], out: &mut [f32]) {
        // SAFETY: the caller's contract (sizes checked, CPU has AVX2).
        unsafe { layer::<Avx2>(x, pixels, w, steps, out) }
    }

    #[target_feature(enable = "avx2,avxvnni")]
    pub(super) unsafe fn pairs_avx_vnni(x: &[u16], pixels: usize, w: PairPanels, steps: &[f32], out: &mut [f32]) {
        // SAFETY: as above, with AVX-VNNI.
        unsafe { layer::<AvxVnni>(x, pixels, w, steps, out) }
    }

    #[target_feature(enable = "avx2,avx512f,avx512vl,avx512vnni")]
    pub(super) unsafe fn pairs_avx512_vnni(x: &[u16], pixels: usize, w: PairPanels, steps: &[f32], out: &mut [f32]) {
        // Whole 12-pixel × 32-output tiles on zmm; the ragged pixels and an odd
        // last block on the ymm loop (the same integers, so the same bits).
        let (whole, blocks) = (pixels / ZMM_PIXELS * ZMM_PIXELS, w.cout.div_ceil(BLOCK));
        // SAFETY: as above, with AVX512-VNNI and VL; each tile's pixels and
        // blocks are inside the checked sizes.
        unsafe {
            for p in (0..whole).step_by(ZMM_PIXELS) {
                let mut b = 0;
                while b + 4 <= blocks {
                    tile_zmm::<2>(x, p, w, steps, b, out);
                    b += 4;
                }
                if b + 2 <= blocks {
                    tile_zmm::<1>(x, p, w, steps, b, out);
                    b += 2;
                }
                if b < blocks {
                    tile::<Avx512Vnni, 6, 1>(x, p, w, steps, b, out);
                    tile::<Avx512Vnni, 6, 1>(x, p + 6, w, steps, b, out);
                }
            }
            if whole < pixels {
                let rest = &steps[whole..];
                layer::<Avx512Vnni>(&x[whole * w.cin..], pixels - whole, w, rest, &mut out[whole * w.cout..]);
            }
        }
    }

    /// Pixels of the zmm tile: 24 accumulators, two weight vectors and a
    /// broadcast of AVX-512's 32 registers.
    const ZMM_PIXELS: usize = 12;

    /// Pixels `p0 .. p0 + 12` × blocks `b0 .. b0 + 2·NZ`, two blocks a zmm
    /// (their pair panels side by side): the ymm tile's sums, so its bits.
    #[inline(always)]
    unsafe fn tile_zmm<const NZ: usize>(
        input: &[u16],
        p0: usize,
        w: PairPanels,
        steps: &[f32],
        b0: usize,
        out: &mut [f32],
    ) {
        // SAFETY (whole body): the caller's bounds — input reads are pixels
        // p0 .. p0 + 12 < pixels, pairs < cin / 2; weight reads blocks
        // b0 .. b0 + 2·NZ ≤ blocks; stores clipped to `cout`.
        unsafe {
            let (cin, pairs) = (w.cin, w.cin / 2);
            let x = input.as_ptr().add(p0 * cin);
            let wp = w.pairs.as_ptr().add(b0 * pairs * BLOCK * 2);
            let mut acc = [[_mm512_setzero_si512(); NZ]; ZMM_PIXELS];
            for j in 0..pairs {
                let mut wv = [_mm512_setzero_si512(); NZ];
                for (k, v) in wv.iter_mut().enumerate() {
                    let lo = _mm256_loadu_si256(wp.add((2 * k * pairs + j) * BLOCK * 2).cast());
                    let hi = _mm256_loadu_si256(wp.add(((2 * k + 1) * pairs + j) * BLOCK * 2).cast());
                    *v = _mm512_inserti64x4::<1>(_mm512_castsi256_si512(lo), hi);
                }
                for (p, row) in acc.iter_mut().enumerate() {
                    let pair = _mm512_set1_epi32(x.add(p * cin + 2 * j).cast::<i32>().read_unaligned());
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
                        store_pixel(sums, steps, p0 + p, w, o, dst);
                    }
                }
            }
        }
    }

    /// Tiles of up to 6 pixels × 16 outputs over every pixel and output.
    #[inline(always)]
    unsafe fn layer<D: PairDot>(x: &[u16], pixels: usize, w: PairPanels, steps: &[f32], out: &mut [f32]) {
        let blocks = w.cout.div_ceil(BLOCK);
        let mut p = 0;
        while p < pixels {
            let n = (pixels - p).min(TILE_PIXELS);
            let mut b = 0;
            while b < blocks {
                // SAFETY: pixels p .. p + n and blocks b, b + 1 (when < blocks)
                // are inside `x`, `steps`, the panels and `out` (sizes checked).
                unsafe {
                    match (n, blocks - b >= 2) {
                        (6, true) => tile::<D, 6, 2>(x, p, w, steps, b, out),
                        (6, false) => tile::<D, 6, 1>(x, p, w, steps, b, out),
                        (5, true) => tile::<D, 5, 2>(x, p, w, steps, b, out),
                        (5, false) => tile::<D, 5, 1>(x, p, w, steps, b, out),
                        (4, true) => tile::<D, 4, 2>(x, p, w, steps, b, out),
                        (4, false) => tile::<D, 4, 1>(x, p, w, steps, b, out),
                        (3, true) => tile::<D, 3, 2>(x, p, w, steps, b, out),
                        (3, false) => tile::<D, 3, 1>(x, p, w, steps, b, out),
                        (2, true) => tile::<D, 2, 2>(x, p, w, steps, b, out),
                        (2, false) => tile::<D, 2, 1>(x, p, w, steps, b, out),
                        (_, true) => tile::<D, 1, 2>(x, p, w, steps, b, out),
                        (_, false) => tile::<D, 1, 1>(x, p, w, steps, b, out),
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
        input: &[u16],
        p0: usize,
        w: PairPanels,
        steps: &[f32],
        b0: usize,
        out: &mut [f32],
    ) {
        // SAFETY (whole body): the caller's bounds — every input read is pixel
        // p0 + p < pixels, pair j < cin / 2 (4 bytes at 2j of a cin-value
        // pixel); every weight read is block b0 + k < blocks, pair j; stores
        // are clipped to the `cout` outputs of pixels < pixels.
        unsafe {
            let (cin, pairs) = (w.cin, w.cin / 2);
            let x = input.as_ptr().add(p0 * cin);
            let wp = w.pairs.as_ptr().add(b0 * pairs * BLOCK * 2);
            let mut acc = [[_mm256_setzero_si256(); NB]; P];
            for j in 0..pairs {
                let mut wv = [_mm256_setzero_si256(); NB];
                for (k, v) in wv.iter_mut().enumerate() {
                    *v = _mm256_loadu_si256(wp.add((k * pairs + j) * BLOCK * 2).cast());
                }
                for (p, row) in acc.iter_mut().enumerate() {
                    let pair = _mm256_set1_epi32(x.add(p * cin + 2 * j).cast::<i32>().read_unaligned());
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
                    store_pixel(*a, steps, p0 + p, w, o, dst);
                }
            }
        }
    }
}
