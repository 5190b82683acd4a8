//! enc1…enc3 of the int8 tiers without AMX: 1×1 layers on bytes.
//!
//! Each input pixel is quantised to 0…255 with its own step
//! ([`quantise_pixels`]: a step from the data, so nothing is calibrated), the
//! weights to int8 with one step an output ([`Bytes1x1`]), and the integer
//! sums `acc[p][o] = Σ_i x[p][i] · q[i][o]` are exact in i32
//! (`192 · 255 · 127 < 2³¹`), so every ISA gives the same sums: `vpdpbusd`
//! (u8 × s8, four products a lane) on AVX512-VNNI (zmm) and AVX-VNNI (VEX
//! ymm); on AVX2, whose `vpmaddubsw` would saturate an i16 on two products of
//! 255 · 127, each group of pixels widened to u16 and the weights to 16-bit
//! pairs on `vpmaddwd` + `vpaddd`. Then `out = relu(b + σ_o · (s_p · f32(acc)))`
//! in fp32, the same on every ISA.
//!
//! One register tile is 6 pixels × 16 outputs (two ymm of 8 i32 sums each):
//! 12 accumulators, two weight vectors and a broadcast in AVX2's 16 registers.
//! AVX512-VNNI takes 12 pixels × 32 outputs on zmm (24 accumulators of its 32
//! registers; the ymm tile for the ragged ends). Each ISA is a
//! `#[target_feature]` function over the same loop, chosen at run time
//! ([`Enc0Isa`]), so one `x86-64-v3` binary carries all three. On AArch64
//! with the dot-product extension, `crate::int8_neon`'s `sdot` kernel
//! computes the same sums ([`bytes_1x1_neon_dotprod`]). (enc0 of these
//! tiers is `crate::int8_split`'s, on bytes too, and `int8_neon`'s on ARM.)

pub use crate::amx::int8::PAIR_BLOCK as BLOCK;
use crate::vector::load;
use crate::{AlignedBuf, ConvWeights};
use crate::{LANES, vector::V};
use wide::u32x16;

/// Largest quantised activation (u8).
pub const ACT_LEVELS: f32 = 255.0;
/// Largest |weight| (int8, symmetric: −128 is not used).
pub const WEIGHT_LEVELS: f64 = 127.0;
/// Most inputs a [`Bytes1x1`] layer may have (enc1's 192): the widened
/// pixels of the AVX2 kernel live in a stack buffer of that size.
pub const MAX_CIN: usize = 192;

/// Pixels of one register tile.
#[cfg(target_arch = "x86_64")]
const TILE_PIXELS: usize = 6;

/// Bytes as u16 (the pair kernels' input: raw costs, and AVX2's enc1…enc3 pixels).
pub fn widen_costs(raw: &[u8], out: &mut [u16]) {
    assert_eq!(raw.len(), out.len(), "one u16 a cost");
    for (o, &r) in out.iter_mut().zip(raw) {
        *o = u16::from(r);
    }
}

/// What the loops read of a layer: `cin` inputs (a multiple of 4), `cout`
/// outputs, the weights as byte quads (`[block of 8 outputs][quad][output
/// lane][4]`) and as 16-bit pairs (`[block][pair][lane][2]`, for AVX2) —
/// 32 bytes a block and step either way — `σ` and `b` (zero-padded to whole
/// blocks).
#[derive(Clone, Copy)]
pub(crate) struct Panels<'a> {
    pub cin: usize,
    pub cout: usize,
    pub quads: &'a [i8],
    pub pairs: &'a [i16],
    pub scales: &'a [f32],
    pub bias: &'a [f32],
}

/// A 1×1 layer (enc1…enc3) as int8 weights:
/// `q[i][o] = round(w[i][o] / σ_o)`, `σ_o = max_i |w[i][o]| / 127`.
#[derive(Clone, Debug)]
pub struct Bytes1x1 {
    pub cin: usize,
    pub cout: usize,
    /// `q` in the reference layout `[i][o]`.
    pub q: Vec<i8>,
    /// `σ_o` (zero-padded to whole blocks).
    pub scales: Vec<f32>,
    /// The layer's `bias2` (zero-padded).
    pub bias: Vec<f32>,
    /// `q` packed `[block of 8 outputs][quad][output lane][4]` (the `vpdpbusd`
    /// kernels), on a cache line as `pairs` (from the allocator they sat 32 or
    /// 48 bytes past one, so a block's 32-byte loads could span two).
    pub quads: AlignedBuf<i8>,
    /// `q` widened and packed `[block of 8 outputs][pair][output lane][2]` (AVX2).
    pub pairs: AlignedBuf<i16>,
    /// `128 · Σ_i q[i][o]` (zero-padded): what a signed byte dot product
    /// (AArch64 `sdot`, `crate::int8_neon`) loses by reading each input
    /// byte as `x − 128`.
    pub offsets: Vec<i32>,
}

impl Bytes1x1 {
    /// Quantises a 1×1 layer of a multiple of 4 inputs, at most [`MAX_CIN`]
    /// (HWIO still present).
    pub fn new(layer: &ConvWeights) -> Bytes1x1 {
        let (cin, cout) = (layer.cin, layer.cout);
        assert_eq!((layer.kh, layer.kw), (1, 1), "a 1×1 layer");
        assert!(cin.is_multiple_of(4) && cin <= MAX_CIN, "a multiple of 4 inputs, at most {MAX_CIN}");
        assert!(!layer.hwio.is_empty(), "quantise before dropping the HWIO layout");
        let padded = cout.div_ceil(BLOCK) * BLOCK;
        let (mut q, mut scales, mut bias) = (vec![0i8; cin * cout], vec![0.0f32; padded], vec![0.0f32; padded]);
        for o in 0..cout {
            let max = (0..cin).map(|i| f64::from(layer.hwio[i * cout + o]).abs()).fold(0.0, f64::max);
            let sigma = max / WEIGHT_LEVELS;
            scales[o] = sigma as f32;
            bias[o] = layer.bias2[o];
            for i in 0..cin {
                let v = f64::from(layer.hwio[i * cout + o]);
                let r = if sigma > 0.0 { (v / sigma).round().clamp(-WEIGHT_LEVELS, WEIGHT_LEVELS) } else { 0.0 };
                q[i * cout + o] = r as i8;
            }
        }
        let wide: Vec<i16> = q.iter().map(|&v| i16::from(v)).collect();
        let (quads, pairs) = (pack_groups::<_, 4>(&q, cin, cout), pack_groups::<_, 2>(&wide, cin, cout));
        let mut offsets = vec![0i32; padded];
        for (o, offset) in offsets.iter_mut().enumerate().take(cout) {
            *offset = 128 * (0..cin).map(|i| i32::from(q[i * cout + o])).sum::<i32>();
        }
        Bytes1x1 { cin, cout, q, scales, bias, quads, pairs, offsets }
    }

    pub(crate) fn panels(&self) -> Panels<'_> {
        Panels {
            cin: self.cin,
            cout: self.cout,
            quads: &self.quads,
            pairs: &self.pairs,
            scales: &self.scales,
            bias: &self.bias,
        }
    }
}

/// `q` (`[i][o]`, `cin` a multiple of `G`) as `[block of 8 outputs][group of
/// G inputs][lane][G]`, zero-padded to whole blocks: the quads (`G = 4`) and
/// the pairs (`G = 2`) the kernels read, 32 bytes a block and group either way.
fn pack_groups<T: bytemuck::Pod, const G: usize>(q: &[T], cin: usize, cout: usize) -> AlignedBuf<T> {
    let (blocks, groups) = (cout.div_ceil(BLOCK), cin / G);
    let mut panels = AlignedBuf::zeroed(blocks * groups * BLOCK * G);
    for b in 0..blocks {
        for j in 0..groups {
            for l in 0..BLOCK.min(cout - b * BLOCK) {
                for t in 0..G {
                    panels[((b * groups + j) * BLOCK + l) * G + t] = q[(G * j + t) * cout + b * BLOCK + l];
                }
            }
        }
    }
    panels
}

/// Each of `pixels` pixels of `channels` non-negative values (ReLU outputs)
/// as `round(x / s_p)` in 0…255 with `s_p = max_p / 255`, and `s_p` into
/// `steps`. Rounding is to nearest, ties to even. A pixel whose max is 0 or
/// not finite gets step 0 and all-zero values (its layer output is then the
/// bias alone). One loop for every tier, on 16-lane vectors: an integer max,
/// then a multiply, a clamp and the 2²³ rounding trick, whose result is read
/// from the mantissa bits — lane-wise operations with the same bits on every
/// ISA, bit for bit [`quantise_pixels_reference`]. (The compiler's own
/// vectorisation of the scalar loop left 48- and 96-channel pixels in scalar
/// and 8-lane tails.)
pub fn quantise_pixels(x: &[f32], pixels: usize, channels: usize, out: &mut [u8], steps: &mut [f32]) {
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
                *o = (b & 0xff) as u8;
            }
        }
        for (o, &v) in dst[whole..].iter_mut().zip(&row[whole..]) {
            *o = quantise_value(v, inv);
        }
    }
}

/// `0 ≤ y ≤ 255`: `y + 2²³` rounds `y` to the nearest integer (ties to even)
/// and holds it in the low mantissa bits.
const ROUND: f32 = 8_388_608.0;

/// `(s_p, 1 / s_p)` of a pixel whose largest value is `max`; `None` for 0 or
/// a max that is not finite.
fn pixel_step(max: f32) -> Option<(f32, f32)> {
    (max > 0.0 && max.is_finite()).then(|| (max / ACT_LEVELS, ACT_LEVELS / max))
}

/// One value on its pixel's inverse step: `round(clamp(v · inv, 0, 255))`.
fn quantise_value(v: f32, inv: f32) -> u8 {
    let y = (v * inv).clamp(0.0, ACT_LEVELS);
    ((y + ROUND).to_bits() & 0xff) as u8
}

fn check_quantise(x: &[f32], pixels: usize, channels: usize, out: &[u8], steps: &[f32]) {
    assert!(x.len() >= pixels * channels && out.len() >= pixels * channels, "pixels × channels values");
    assert!(steps.len() >= pixels, "one step a pixel");
}

/// Scalar oracle of [`quantise_pixels`], one value at a time.
pub fn quantise_pixels_reference(x: &[f32], pixels: usize, channels: usize, out: &mut [u8], steps: &mut [f32]) {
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

/// Scalar oracle of [`bytes_1x1_with`]: `relu(b + σ_o · (s_p · f32(Σ_i x·q)))`
/// from the reference layout of `q`.
pub fn bytes_1x1_reference(x: &[u8], pixels: usize, w: &Bytes1x1, steps: &[f32], out: &mut [f32]) {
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

/// A 1×1 layer on [`quantise_pixels`]' output with `isa`'s dot product,
/// bit for bit [`bytes_1x1_reference`]. Panics if the CPU lacks it.
pub fn bytes_1x1_with(isa: Enc0Isa, x: &[u8], pixels: usize, w: &Bytes1x1, steps: &[f32], out: &mut [f32]) {
    let panels = w.panels();
    check_layer(x, pixels, panels, out);
    assert!(steps.len() >= pixels, "one step a pixel");
    assert!(isa.available(), "{isa:?} kernel on a CPU without it");
    #[cfg(target_arch = "x86_64")]
    // SAFETY: the CPU has the instructions of each function (asserted just
    // above); the sizes each reads and writes were checked by `check_layer`,
    // and `steps` holds a step a pixel.
    unsafe {
        match isa {
            Enc0Isa::Avx2 => x86::bytes_avx2(x, pixels, panels, steps, out),
            Enc0Isa::AvxVnni => x86::bytes_avx_vnni(x, pixels, panels, steps, out),
            Enc0Isa::Avx512Vnni => x86::bytes_avx512_vnni(x, pixels, panels, steps, out),
            Enc0Isa::NeonDot => unreachable!("an AArch64 kernel on x86-64"),
        }
    }
    #[cfg(target_arch = "aarch64")]
    {
        let layer = crate::int8_neon::BytesLayer {
            cin: w.cin,
            cout: w.cout,
            quads: &w.quads,
            offsets: &w.offsets,
            scales: &w.scales,
            bias: &w.bias,
        };
        // SAFETY: the CPU has FEAT_DotProd (asserted above: the only ISA
        // available on AArch64); the sizes were checked by `check_layer` (the
        // padded offsets by the kernel itself), and `steps` holds a step a pixel.
        unsafe { crate::int8_neon::bytes_1x1(x, pixels, layer, steps, out) }
    }
    #[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
    let _ = (x, pixels, w, steps, out);
}

/// [`bytes_1x1_with`] on AVX2.
pub fn bytes_1x1_avx2(x: &[u8], pixels: usize, w: &Bytes1x1, steps: &[f32], out: &mut [f32]) {
    bytes_1x1_with(Enc0Isa::Avx2, x, pixels, w, steps, out)
}

/// [`bytes_1x1_with`] on AVX-VNNI.
pub fn bytes_1x1_avx_vnni(x: &[u8], pixels: usize, w: &Bytes1x1, steps: &[f32], out: &mut [f32]) {
    bytes_1x1_with(Enc0Isa::AvxVnni, x, pixels, w, steps, out)
}

/// [`bytes_1x1_with`] on AVX512-VNNI.
pub fn bytes_1x1_avx512_vnni(x: &[u8], pixels: usize, w: &Bytes1x1, steps: &[f32], out: &mut [f32]) {
    bytes_1x1_with(Enc0Isa::Avx512Vnni, x, pixels, w, steps, out)
}

/// [`bytes_1x1_with`] on AArch64 with the dot-product extension.
pub fn bytes_1x1_neon_dotprod(x: &[u8], pixels: usize, w: &Bytes1x1, steps: &[f32], out: &mut [f32]) {
    bytes_1x1_with(Enc0Isa::NeonDot, x, pixels, w, steps, out)
}

fn check_layer(x: &[u8], pixels: usize, w: Panels, out: &[f32]) {
    assert!(x.len() >= pixels * w.cin, "cin values a pixel");
    assert_eq!(out.len(), pixels * w.cout, "output size");
    assert!(w.cin.is_multiple_of(4) && w.cin <= MAX_CIN, "quads of inputs, at most {MAX_CIN}");
    let blocks = w.cout.div_ceil(BLOCK);
    assert_eq!(w.quads.len(), blocks * w.cin * BLOCK, "packed quads");
    assert_eq!(w.pairs.len(), blocks * w.cin * BLOCK, "packed pairs");
    assert!(w.scales.len() >= blocks * BLOCK && w.bias.len() == w.scales.len(), "padded σ and b");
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
    /// AArch64 `sdot` (FEAT_DotProd) on bytes read as `x − 128`, the
    /// weights' offsets added back (`crate::int8_neon`).
    NeonDot,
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
                Enc0Isa::NeonDot => false,
            }
        }
        #[cfg(target_arch = "aarch64")]
        {
            self == Enc0Isa::NeonDot && crate::int8_neon::available()
        }
        #[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
        {
            let _ = self;
            false
        }
    }
}

#[cfg(target_arch = "x86_64")]
pub(crate) mod x86 {
    use super::{BLOCK, MAX_CIN, Panels, TILE_PIXELS};
    use std::arch::x86_64::*;

    /// `acc + Σ pairs a·b` (i16 × i16) in each i32 lane, however the ISA
    /// does it (the split enc0's ymm kernels too, `int8_split`).
    pub(crate) trait PairDot {
        unsafe fn dot(acc: __m256i, a: __m256i, b: __m256i) -> __m256i;
    }

    pub(crate) struct Avx2;
    pub(crate) struct AvxVnni;
    pub(crate) struct Avx512Vnni;

    impl PairDot for Avx2 {
        #[inline(always)]
        unsafe fn dot(acc: __m256i, a: __m256i, b: __m256i) -> __m256i {
            // SAFETY: only inlined into AVX2 functions. Inputs ≤ 511 never
            // reach vpmaddwd's one saturating case (both words −32768).
            unsafe { _mm256_add_epi32(acc, _mm256_madd_epi16(a, b)) }
        }
    }

    impl PairDot for AvxVnni {
        #[inline(always)]
        unsafe fn dot(acc: __m256i, a: __m256i, b: __m256i) -> __m256i {
            // Through `asm!` because LLVM's machine combiner splits the
            // intrinsic into `vpmaddwd` + `vpaddd` in short runtime-length
            // loops, which measured slower than fp32 there.
            let mut acc = acc;
            // SAFETY: only inlined into avxvnni functions; a register-only instruction.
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
            // SAFETY: only inlined into avx512vnni + vl functions.
            unsafe { _mm256_dpwssd_epi32(acc, a, b) }
        }
    }

    /// `acc + Σ quads a·b` (u8 `a` × i8 `b`) in each i32 lane (enc1…enc3
    /// here, enc0's byte kinds in `int8_split`).
    pub(crate) trait QuadDot {
        /// Exact for any byte `a`; otherwise only for `a ≤ 129` (`2·129·127 <
        /// 2¹⁵`), which the Hamming counts (0…24) are and |ΔU|, |ΔV| are not.
        const ANY_BYTE: bool;
        unsafe fn dot(acc: __m256i, a: __m256i, b: __m256i) -> __m256i;
    }

    /// VEX `vpdpbusd` (AVX-VNNI).
    pub(crate) struct VexQuads;
    /// EVEX `vpdpbusd` ymm (AVX512-VNNI with VL).
    pub(crate) struct EvexQuads;

    impl QuadDot for VexQuads {
        const ANY_BYTE: bool = true;
        #[inline(always)]
        unsafe fn dot(acc: __m256i, a: __m256i, b: __m256i) -> __m256i {
            // Through `asm!` for the VEX encoding, as `AvxVnni`.
            let mut acc = acc;
            // SAFETY: only inlined into avxvnni functions; a register-only instruction.
            unsafe {
                std::arch::asm!("{{vex}} vpdpbusd {acc}, {a}, {b}", acc = inout(ymm_reg) acc, a = in(ymm_reg) a,
                    b = in(ymm_reg) b, options(pure, nomem, nostack, preserves_flags));
            }
            acc
        }
    }

    impl QuadDot for EvexQuads {
        const ANY_BYTE: bool = true;
        #[inline(always)]
        unsafe fn dot(acc: __m256i, a: __m256i, b: __m256i) -> __m256i {
            // SAFETY: only inlined into avx512vnni + vl functions.
            unsafe { _mm256_dpbusd_epi32(acc, a, b) }
        }
    }

    /// The ymm loop's view of a layer: the input values four bytes a lane
    /// hold (`In`), and the weight panel of the same 32 bytes a block and step.
    trait LaneDot {
        type In: Copy;
        /// Inputs a lane sums: 4 u8 or 2 u16.
        const PER_LANE: usize;
        unsafe fn dot(acc: __m256i, a: __m256i, b: __m256i) -> __m256i;
        fn panel(w: Panels) -> *const u8;
    }

    /// Byte quads on `Q` (the VNNI kernels).
    struct Quads<Q>(std::marker::PhantomData<Q>);
    /// The same integers widened to 16-bit pairs on `D` (AVX2).
    struct Pairs<D>(std::marker::PhantomData<D>);

    impl<Q: QuadDot> LaneDot for Quads<Q> {
        type In = u8;
        const PER_LANE: usize = 4;
        #[inline(always)]
        unsafe fn dot(acc: __m256i, a: __m256i, b: __m256i) -> __m256i {
            // SAFETY: as `Q::dot`.
            unsafe { Q::dot(acc, a, b) }
        }
        fn panel(w: Panels) -> *const u8 {
            w.quads.as_ptr().cast()
        }
    }

    impl<D: PairDot> LaneDot for Pairs<D> {
        type In = u16;
        const PER_LANE: usize = 2;
        #[inline(always)]
        unsafe fn dot(acc: __m256i, a: __m256i, b: __m256i) -> __m256i {
            // SAFETY: as `D::dot`.
            unsafe { D::dot(acc, a, b) }
        }
        fn panel(w: Panels) -> *const u8 {
            w.pairs.as_ptr().cast()
        }
    }

    /// Bytes of one block's weights for one step (8 outputs × 4 bytes).
    const STEP_BYTES: usize = 32;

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

    /// The epilogue of outputs `o .. o + 8` of a pixel of step `step`:
    /// [`store_relu_f32`] of `s_p · f32(acc)`.
    ///
    /// # Safety
    /// As [`store_relu`] for `w`'s scales and biases at `o`.
    #[inline(always)]
    unsafe fn store_pixel(acc: __m256i, step: f32, w: Panels, o: usize, dst: *mut f32) {
        // SAFETY: the caller's contract.
        unsafe {
            let (scale, bias, lanes) = (w.scales.as_ptr().add(o), w.bias.as_ptr().add(o), (w.cout - o).min(BLOCK));
            let x = _mm256_mul_ps(_mm256_set1_ps(step), _mm256_cvtepi32_ps(acc));
            store_relu_f32(x, scale, bias, dst, lanes)
        }
    }

    /// AVX2: each group of up to 6 pixels widened to u16 once (a stack
    /// buffer), then the 16-bit pair tiles over every output block.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn bytes_avx2(x: &[u8], pixels: usize, w: Panels, steps: &[f32], out: &mut [f32]) {
        let (cin, cout) = (w.cin, w.cout);
        let mut wide = [0u16; TILE_PIXELS * MAX_CIN];
        for p0 in (0..pixels).step_by(TILE_PIXELS) {
            let n = (pixels - p0).min(TILE_PIXELS);
            super::widen_costs(&x[p0 * cin..(p0 + n) * cin], &mut wide[..n * cin]);
            // SAFETY: the caller's contract (sizes checked, CPU has AVX2);
            // the group's pixels are inside `x`, `steps` and `out`.
            unsafe {
                layer::<Pairs<Avx2>>(&wide[..n * cin], n, w, &steps[p0..p0 + n], &mut out[p0 * cout..(p0 + n) * cout])
            }
        }
    }

    #[target_feature(enable = "avx2,avxvnni")]
    pub(super) unsafe fn bytes_avx_vnni(x: &[u8], pixels: usize, w: Panels, steps: &[f32], out: &mut [f32]) {
        // SAFETY: the caller's contract (sizes checked, CPU has AVX-VNNI).
        unsafe { layer::<Quads<VexQuads>>(x, pixels, w, steps, out) }
    }

    #[target_feature(enable = "avx2,avx512f,avx512vl,avx512vnni")]
    pub(super) unsafe fn bytes_avx512_vnni(x: &[u8], pixels: usize, w: Panels, steps: &[f32], out: &mut [f32]) {
        // Whole 12-pixel × 32-output tiles on zmm; the ragged pixels and an odd
        // last block on the ymm loop (the same integers, so the same bits).
        let (whole, blocks, cin, cout) = (pixels / ZMM_PIXELS * ZMM_PIXELS, w.cout.div_ceil(BLOCK), w.cin, w.cout);
        // SAFETY: the caller's contract (sizes checked, CPU has AVX512-VNNI
        // and VL); each tile's pixels and blocks are inside the checked sizes.
        unsafe {
            for p in (0..whole).step_by(ZMM_PIXELS) {
                let (xp, sp, op) = (x.as_ptr().add(p * cin), &steps[p..], out.as_mut_ptr().add(p * cout));
                let mut b = 0;
                while b + 4 <= blocks {
                    tile_zmm::<2>(xp, w, sp, b, op);
                    b += 4;
                }
                if b + 2 <= blocks {
                    tile_zmm::<1>(xp, w, sp, b, op);
                    b += 2;
                }
                if b < blocks {
                    tile::<Quads<EvexQuads>, 6, 1>(xp, w, sp, b, op);
                    tile::<Quads<EvexQuads>, 6, 1>(xp.add(6 * cin), w, &sp[6..], b, op.add(6 * cout));
                }
            }
            if whole < pixels {
                let rest = &steps[whole..];
                layer::<Quads<EvexQuads>>(&x[whole * cin..], pixels - whole, w, rest, &mut out[whole * cout..]);
            }
        }
    }

    /// Pixels of the zmm tile: 24 accumulators, two weight vectors and a
    /// broadcast of AVX-512's 32 registers.
    const ZMM_PIXELS: usize = 12;

    /// 12 pixels from `x` (steps from `steps[0]`, outputs from `out`) ×
    /// blocks `b0 .. b0 + 2·NZ`, two blocks a zmm (their quad panels side by
    /// side): the ymm tile's sums, so its bits.
    ///
    /// # Safety
    /// AVX512-VNNI; 12 pixels of `cin` bytes at `x` and of `cout` floats at
    /// `out`, 12 steps, blocks `b0 + 2·NZ ≤ blocks`.
    #[inline(always)]
    unsafe fn tile_zmm<const NZ: usize>(x: *const u8, w: Panels, steps: &[f32], b0: usize, out: *mut f32) {
        // SAFETY (whole body): the caller's bounds — input reads are pixels
        // p < 12, quads j < cin / 4; weight reads blocks b0 .. b0 + 2·NZ;
        // scales and biases 16 from a block pair's start (both blocks are
        // below `blocks`, and those vectors are padded to whole blocks);
        // stores clipped to `cout`.
        unsafe {
            let (cin, quads) = (w.cin, w.cin / 4);
            let wp = w.quads.as_ptr().cast::<u8>().add(b0 * quads * STEP_BYTES);
            let mut acc = [[_mm512_setzero_si512(); NZ]; ZMM_PIXELS];
            for j in 0..quads {
                let mut wv = [_mm512_setzero_si512(); NZ];
                for (k, v) in wv.iter_mut().enumerate() {
                    let lo = _mm256_loadu_si256(wp.add((2 * k * quads + j) * STEP_BYTES).cast());
                    let hi = _mm256_loadu_si256(wp.add(((2 * k + 1) * quads + j) * STEP_BYTES).cast());
                    *v = _mm512_inserti64x4::<1>(_mm512_castsi256_si512(lo), hi);
                }
                for (p, row) in acc.iter_mut().enumerate() {
                    let quad = _mm512_set1_epi32(x.add(p * cin + 4 * j).cast::<i32>().read_unaligned());
                    for (a, v) in row.iter_mut().zip(wv) {
                        *a = _mm512_dpbusd_epi32(*a, quad, v);
                    }
                }
            }
            // The epilogue on whole zmm (a zmm's two blocks are 16 consecutive
            // outputs): store_pixel's lane-wise steps, half the instructions.
            for (p, row) in acc.iter().enumerate() {
                let step = _mm512_set1_ps(steps[p]);
                for (k, a) in row.iter().enumerate() {
                    let o = (b0 + 2 * k) * BLOCK;
                    let x = _mm512_mul_ps(step, _mm512_cvtepi32_ps(*a));
                    let (scale, bias) =
                        (_mm512_loadu_ps(w.scales.as_ptr().add(o)), _mm512_loadu_ps(w.bias.as_ptr().add(o)));
                    let v = _mm512_max_ps(_mm512_add_ps(bias, _mm512_mul_ps(scale, x)), _mm512_setzero_ps());
                    let (dst, lanes) = (out.add(p * w.cout + o), (w.cout - o).min(2 * BLOCK));
                    if lanes == 2 * BLOCK {
                        _mm512_storeu_ps(dst, v);
                    } else {
                        _mm512_mask_storeu_ps(dst, (1u16 << lanes) - 1, v);
                    }
                }
            }
        }
    }

    /// Tiles of up to 6 pixels × 16 outputs over every pixel and output.
    ///
    /// # Safety
    /// `L`'s ISA; `x`, `steps` and `out` hold `pixels` pixels (checked sizes).
    #[inline(always)]
    unsafe fn layer<L: LaneDot>(x: &[L::In], pixels: usize, w: Panels, steps: &[f32], out: &mut [f32]) {
        let (blocks, cin, cout) = (w.cout.div_ceil(BLOCK), w.cin, w.cout);
        let mut p = 0;
        while p < pixels {
            let n = (pixels - p).min(TILE_PIXELS);
            let mut b = 0;
            while b < blocks {
                // SAFETY: pixels p .. p + n and blocks b, b + 1 (when < blocks)
                // are inside `x`, `steps`, the panels and `out` (sizes checked).
                unsafe {
                    let (xp, sp, op) = (x.as_ptr().add(p * cin), &steps[p..], out.as_mut_ptr().add(p * cout));
                    match (n, blocks - b >= 2) {
                        (6, true) => tile::<L, 6, 2>(xp, w, sp, b, op),
                        (6, false) => tile::<L, 6, 1>(xp, w, sp, b, op),
                        (5, true) => tile::<L, 5, 2>(xp, w, sp, b, op),
                        (5, false) => tile::<L, 5, 1>(xp, w, sp, b, op),
                        (4, true) => tile::<L, 4, 2>(xp, w, sp, b, op),
                        (4, false) => tile::<L, 4, 1>(xp, w, sp, b, op),
                        (3, true) => tile::<L, 3, 2>(xp, w, sp, b, op),
                        (3, false) => tile::<L, 3, 1>(xp, w, sp, b, op),
                        (2, true) => tile::<L, 2, 2>(xp, w, sp, b, op),
                        (2, false) => tile::<L, 2, 1>(xp, w, sp, b, op),
                        (_, true) => tile::<L, 1, 2>(xp, w, sp, b, op),
                        (_, false) => tile::<L, 1, 1>(xp, w, sp, b, op),
                    }
                }
                b += 2;
            }
            p += n;
        }
    }

    /// `P` pixels from `x` (steps from `steps[0]`, outputs from `out`) ×
    /// output blocks `b0 .. b0 + NB`: the steps summed in increasing order
    /// (integers: any order gives the same sums), then the reference's
    /// epilogue in fp32.
    ///
    /// # Safety
    /// `L`'s ISA; `P` pixels of `cin` values at `x` and of `cout` floats at
    /// `out`, `P` steps, blocks `b0 + NB ≤ blocks`.
    #[inline(always)]
    unsafe fn tile<L: LaneDot, const P: usize, const NB: usize>(
        x: *const L::In,
        w: Panels,
        steps: &[f32],
        b0: usize,
        out: *mut f32,
    ) {
        // SAFETY (whole body): the caller's bounds — every input read is pixel
        // p < P, step j < cin / PER_LANE (4 bytes at PER_LANE·j of a
        // cin-value pixel); every weight read is block b0 + k < blocks, step
        // j; stores are clipped to the `cout` outputs.
        unsafe {
            let (cin, count) = (w.cin, w.cin / L::PER_LANE);
            let wp = L::panel(w).add(b0 * count * STEP_BYTES);
            let mut acc = [[_mm256_setzero_si256(); NB]; P];
            for j in 0..count {
                let mut wv = [_mm256_setzero_si256(); NB];
                for (k, v) in wv.iter_mut().enumerate() {
                    *v = _mm256_loadu_si256(wp.add((k * count + j) * STEP_BYTES).cast());
                }
                for (p, row) in acc.iter_mut().enumerate() {
                    let lane = _mm256_set1_epi32(x.add(p * cin + L::PER_LANE * j).cast::<i32>().read_unaligned());
                    for (a, v) in row.iter_mut().zip(wv) {
                        *a = L::dot(*a, lane, v);
                    }
                }
            }
            for (p, row) in acc.iter().enumerate() {
                for (k, a) in row.iter().enumerate() {
                    let o = (b0 + k) * BLOCK;
                    store_pixel(*a, steps[p], w, o, out.add(p * w.cout + o));
                }
            }
        }
    }
}
