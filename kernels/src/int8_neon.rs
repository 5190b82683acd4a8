//! The int8 tiers' signature kernels on AArch64 with the dot-product
//! extension (FEAT_DotProd: Cortex-A55, A76 and later, Neoverse N1 and
//! later, Apple M1 and later), behind the public entries beside their scalar
//! references, as the x86 kernels are: enc0 split by cost kind
//! (`crate::int8_split::enc0_split_neon_dotprod`) and enc1…enc3 on bytes
//! (`crate::int8::bytes_1x1_neon_dotprod`), bit for bit those references,
//! so the x86 int8 tiers' bits. A leaf module: it takes plain views of the
//! layers, so that those two modules can call it.
//!
//! `sdot` multiplies signed bytes and the inputs are unsigned (0…255): each
//! input byte is read as `x − 128` (one `eor` with 0x80 for 16 bytes) and the
//! sum gets back `128 · Σ q` over the weights it ran over, precomputed when
//! the layer is quantised (`Bytes1x1::offsets`, `Enc0Split::colour_offsets`)
//! — the same i32 sums, so the same bits (i32 wraps, and the true sum fits).
//! The Hamming counts (≤ 32) are signed bytes as they are. (FEAT_I8MM's
//! `usdot` takes unsigned × signed directly, but Cortex-A76 — Raspberry Pi
//! 5 — lacks it.)
//!
//! One register tile is 4 pixels × 16 outputs: 16 accumulators of 4 i32, four
//! weight registers (4 outputs × a quad of 4 bytes each) and 16 input bytes a
//! pixel, whose four quads the by-element form `sdot v.4s, w.16b, x.4b[l]`
//! reads in turn — 24 of the 32 vector registers. `sdot` goes through
//! `asm!`: its intrinsic is not stable Rust yet.
//!
//! The module exists on AArch64 only. These kernels are compiled and tested
//! under qemu-aarch64 (`tests/aarch64.sh`); they have not been timed on ARM
//! hardware.

use crate::LANES;
use crate::amx::int8::Enc0Split;
use crate::amx::int8::PAIR_BLOCK as BLOCK;
use crate::cost::{DISPARITIES, FEATURES};
use std::arch::aarch64::*;

/// Quads of disparities a kind holds.
const QUADS: usize = DISPARITIES / 4;

/// Whether this CPU runs these kernels (FEAT_DotProd, as the OS reports it).
pub(crate) fn available() -> bool {
    std::arch::is_aarch64_feature_detected!("dotprod")
}

/// What the enc1…enc3 kernel reads of a layer (`int8::Bytes1x1`'s fields):
/// `cin` inputs (a multiple of 4), `cout` outputs, the weights as
/// `[block of 8 outputs][quad][output lane][4]`, and per output (zero-padded
/// to whole blocks of 8) `128·Σq`, `σ` and `b`.
#[derive(Clone, Copy)]
pub(crate) struct BytesLayer<'a> {
    pub cin: usize,
    pub cout: usize,
    pub quads: &'a [i8],
    pub offsets: &'a [i32],
    pub scales: &'a [f32],
    pub bias: &'a [f32],
}

/// The first pixel's column and the row's clamped-disparity suffix sums
/// (`int8_split::Clamped`).
type Clamped<'a> = Option<(usize, &'a [i32])>;

/// Pixels of a register tile.
const P: usize = 4;

/// `acc[i] += Σ_t w[4i + t] · x[4·lane + t]` (signed bytes), in place.
/// A macro, not a function: the instruction must land in the
/// `dotprod`-enabled function that uses it, inside its `unsafe` block
/// (a register-only instruction: safe wherever `dotprod` is).
macro_rules! sdot_lane {
    ($acc:expr, $w:expr, $x:expr, $lane:literal) => {
        std::arch::asm!(concat!("sdot {acc:v}.4s, {w:v}.16b, {x:v}.4b[", $lane, "]"),
            acc = inout(vreg) $acc, w = in(vreg) $w, x = in(vreg) $x,
            options(pure, nomem, nostack, preserves_flags))
    };
}

/// `acc[i] += Σ_t w[4i + t] · x[4i + t]` (signed bytes), in place.
macro_rules! sdot {
    ($acc:expr, $w:expr, $x:expr) => {
        std::arch::asm!("sdot {acc:v}.4s, {w:v}.16b, {x:v}.16b",
            acc = inout(vreg) $acc, w = in(vreg) $w, x = in(vreg) $x,
            options(pure, nomem, nostack, preserves_flags))
    };
}

/// `Σ_j quad(p, j) · weights[j]` over the first `count` quads for each
/// pixel `p` and group of 4 outputs `h < H`: `input(p)` points at the
/// pixel's bytes (quad `j` at `4j`), `weight(j, h)` at the 16 bytes of
/// quad `j` for outputs `4h … 4h + 3` (`[output][4]`). With `FLIP` each
/// byte is read as `x − 128` (the caller adds the weights' offsets).
///
/// # Safety
/// `dotprod`; `4 · count` bytes readable at every `input(p)`, 16 at
/// every `weight(j, h)` for `j < count`.
#[inline(always)]
unsafe fn quad_dots<const PX: usize, const H: usize, const FLIP: bool>(
    count: usize,
    input: impl Fn(usize) -> *const u8,
    weight: impl Fn(usize, usize) -> *const i8,
) -> [[int32x4_t; H]; PX] {
    // SAFETY (whole body): the caller's contract (`dotprod`, which the
    // `sdot` macros need, and the readable bytes); NEON is baseline AArch64.
    unsafe {
        let mut acc = [[vdupq_n_s32(0); H]; PX];
        let flip = vdupq_n_u8(if FLIP { 0x80 } else { 0 });
        let mut j = 0;
        // Four quads a load: the by-element form takes each in turn.
        while j + 4 <= count {
            let x: [int8x16_t; PX] =
                std::array::from_fn(|p| vreinterpretq_s8_u8(veorq_u8(vld1q_u8(input(p).add(4 * j)), flip)));
            macro_rules! step {
                ($l:literal) => {
                    let wv: [int8x16_t; H] = std::array::from_fn(|h| vld1q_s8(weight(j + $l, h)));
                    for (row, &xp) in acc.iter_mut().zip(&x) {
                        for (a, &wh) in row.iter_mut().zip(&wv) {
                            sdot_lane!(*a, wh, xp, $l);
                        }
                    }
                };
            }
            step!(0);
            step!(1);
            step!(2);
            step!(3);
            j += 4;
        }
        // The last 1–3 quads (enc0's clamped tiles, inputs not a multiple of 16): a broadcast each.
        let flip32 = if FLIP { 0x8080_8080u32 } else { 0 };
        while j < count {
            let x: [int8x16_t; PX] = std::array::from_fn(|p| {
                let quad = input(p).add(4 * j).cast::<u32>().read_unaligned() ^ flip32;
                vreinterpretq_s8_u32(vdupq_n_u32(quad))
            });
            let wv: [int8x16_t; H] = std::array::from_fn(|h| vld1q_s8(weight(j, h)));
            for (row, &xp) in acc.iter_mut().zip(&x) {
                for (a, &wh) in row.iter_mut().zip(&wv) {
                    sdot!(*a, wh, xp);
                }
            }
            j += 1;
        }
        acc
    }
}

/// `acc += v[at .. at + 4·H]`, a group of 4 lanes a register (panics
/// past the end of `v`).
#[inline(always)]
fn add_lanes<const H: usize>(acc: &mut [int32x4_t; H], v: &[i32], at: usize) {
    let v = &v[at..at + 4 * H];
    for (h, a) in acc.iter_mut().enumerate() {
        // SAFETY: 4 i32 inside `v` (sliced above).
        unsafe { *a = vaddq_s32(*a, vld1q_s32(v.as_ptr().add(4 * h))) };
    }
}

/// `relu(v)` into the first `lanes ≤ 4` floats at `dst`.
///
/// # Safety
/// `lanes` floats writable at `dst`.
#[inline(always)]
unsafe fn store_relu(v: float32x4_t, dst: *mut f32, lanes: usize) {
    // SAFETY: the caller's contract.
    unsafe {
        let v = vmaxq_f32(v, vdupq_n_f32(0.0));
        if lanes == 4 {
            vst1q_f32(dst, v);
        } else {
            let mut tmp = [0.0f32; 4];
            vst1q_f32(tmp.as_mut_ptr(), v);
            std::ptr::copy_nonoverlapping(tmp.as_ptr(), dst, lanes);
        }
    }
}

/// enc0 on every pixel and 16-output block (`Bytes` form): tiles of 4
/// pixels, single pixels for the ragged end.
///
/// # Safety
/// `dotprod`; sizes as `int8_split::enc0_split_neon_dotprod` asserts.
#[target_feature(enable = "neon,dotprod")]
pub(crate) unsafe fn enc0(raw: &[u8], pixels: usize, w: &Enc0Split, clamped: Clamped, out: &mut [f32]) {
    let blocks = w.cout.div_ceil(LANES);
    let mut p0 = 0;
    while p0 < pixels {
        let whole = pixels - p0 >= P;
        for b in 0..blocks {
            // SAFETY: the caller's contract; pixels p0 .. p0 + P (or 1) are inside.
            unsafe {
                if whole {
                    enc0_tile::<P>(raw, p0, w, clamped, b, out)
                } else {
                    enc0_tile::<1>(raw, p0, w, clamped, b, out)
                }
            }
        }
        p0 += if whole { P } else { 1 };
    }
}

/// Pixels `p0 .. p0 + PX` × the 16 outputs of block `b`: each kind's
/// exact sum (the colour kinds' offsets and the clamped suffix added),
/// then the reference's fp32 sequence `σ₀·a₀`, `fma(σ₁, a₁, ·)`,
/// `fma(σ₂, a₂, ·)`, `relu(b' + ·)`.
///
/// # Safety
/// `dotprod`; as [`enc0`].
#[inline(always)]
unsafe fn enc0_tile<const PX: usize>(
    raw: &[u8],
    p0: usize,
    w: &Enc0Split,
    clamped: Clamped,
    b: usize,
    out: &mut [f32],
) {
    const H: usize = LANES / 4;
    assert!((p0 + PX) * FEATURES <= raw.len());
    let padded = w.cout.div_ceil(LANES) * LANES;
    // Quads up to the one holding the tile's last `d = x`; the rest are
    // the row's clamped costs, whose sums are the suffix sums.
    let count = clamped.map_or(QUADS, |(x0, _)| (x0 + p0 + PX).div_ceil(4).min(QUADS));
    // SAFETY (whole body): reads stay inside the sizes the caller
    // asserted — pixel p < PX of `raw`, quad j < count ≤ 32 of a kind,
    // block b of the weights, scales, biases and offsets (padded to whole
    // blocks); stores are clipped to `cout`.
    unsafe {
        let mut f = [[vdupq_n_f32(0.0); H]; PX];
        for k in 0..3 {
            let input = |p: usize| raw.as_ptr().add((p0 + p) * FEATURES + k * DISPARITIES);
            let mut sums = if k == 0 {
                let weights = w.hamming_quads.as_ptr().add(b * DISPARITIES * LANES);
                quad_dots::<PX, H, false>(count, input, |j, h| weights.add((j * LANES + 4 * h) * 4))
            } else {
                let weights = w.colour.as_ptr().add((b * 2 + k - 1) * DISPARITIES * LANES);
                let mut s = quad_dots::<PX, H, true>(count, input, |j, h| weights.add((j * LANES + 4 * h) * 4));
                let at = ((k - 1) * (QUADS + 1) + count) * padded + b * LANES;
                for row in s.iter_mut() {
                    add_lanes(row, &w.colour_offsets, at);
                }
                s
            };
            if let Some((_, suffix)) = clamped.filter(|_| count < QUADS) {
                for row in sums.iter_mut() {
                    add_lanes(row, suffix, (count * 3 + k) * padded + b * LANES);
                }
            }
            for (fp, sp) in f.iter_mut().zip(&sums) {
                for h in 0..H {
                    let scale = vld1q_f32(w.scales[k][b * LANES + 4 * h..][..4].as_ptr());
                    let x = vcvtq_f32_s32(sp[h]);
                    fp[h] = if k == 0 { vmulq_f32(scale, x) } else { vfmaq_f32(fp[h], scale, x) };
                }
            }
        }
        let cout = w.cout;
        for (p, fp) in f.iter().enumerate() {
            for (h, &fh) in fp.iter().enumerate() {
                let o = b * LANES + 4 * h;
                if o >= cout {
                    break;
                }
                let at = (p0 + p) * cout + o;
                let lanes = (cout - o).min(4);
                assert!(at + lanes <= out.len());
                let bias = vld1q_f32(w.bias[o..o + 4].as_ptr());
                store_relu(vaddq_f32(bias, fh), out.as_mut_ptr().add(at), lanes);
            }
        }
    }
}

/// enc1…enc3: `relu(b + σ_o · (s_p · f32(Σ_i x·q)))` on every pixel, in
/// tiles of 4 pixels × 16 outputs (two 8-output blocks of `w.quads`).
///
/// # Safety
/// `dotprod`; sizes as `int8::bytes_1x1_with` asserts, a step a pixel.
#[target_feature(enable = "neon,dotprod")]
pub(crate) unsafe fn bytes_1x1(x: &[u8], pixels: usize, w: BytesLayer, steps: &[f32], out: &mut [f32]) {
    let blocks = w.cout.div_ceil(BLOCK);
    assert!(w.offsets.len() >= blocks * BLOCK, "padded offsets");
    let mut p0 = 0;
    while p0 < pixels {
        let whole = pixels - p0 >= P;
        let mut b = 0;
        while b < blocks {
            let pair = blocks - b >= 2;
            // SAFETY: the caller's contract; pixels p0 .. p0 + P (or 1)
            // and blocks b .. b + 2 (or 1) are inside.
            unsafe {
                match (whole, pair) {
                    (true, true) => bytes_tile::<P, 4>(x, p0, w, steps, b, out),
                    (true, false) => bytes_tile::<P, 2>(x, p0, w, steps, b, out),
                    (false, true) => bytes_tile::<1, 4>(x, p0, w, steps, b, out),
                    (false, false) => bytes_tile::<1, 2>(x, p0, w, steps, b, out),
                }
            }
            b += 2;
        }
        p0 += if whole { P } else { 1 };
    }
}

/// Pixels `p0 .. p0 + PX` × outputs `8·b0 .. 8·b0 + 4·H` (`H / 2` blocks).
///
/// # Safety
/// `dotprod`; as [`bytes_1x1`].
#[inline(always)]
unsafe fn bytes_tile<const PX: usize, const H: usize>(
    x: &[u8],
    p0: usize,
    w: BytesLayer,
    steps: &[f32],
    b0: usize,
    out: &mut [f32],
) {
    let (cin, cout, quads) = (w.cin, w.cout, w.cin / 4);
    assert!((p0 + PX) * cin <= x.len() && p0 + PX <= steps.len() && (p0 + PX) * cout <= out.len());
    assert!((b0 + H / 2) * quads * BLOCK * 4 <= w.quads.len());
    // SAFETY (whole body): reads inside the sizes asserted — pixel p < PX
    // of `cin` bytes, quad j < cin / 4 of blocks b0 .. b0 + H / 2 (each
    // `[quad][8 outputs][4]`), scales, biases and offsets padded to whole
    // blocks; stores clipped to `cout`.
    unsafe {
        let input = |p: usize| x.as_ptr().add((p0 + p) * cin);
        let panel = w.quads.as_ptr();
        let weight = |j: usize, h: usize| panel.add((((b0 + h / 2) * quads + j) * BLOCK + 4 * (h % 2)) * 4);
        let mut sums = quad_dots::<PX, H, true>(quads, input, weight);
        for (p, row) in sums.iter_mut().enumerate() {
            add_lanes(row, w.offsets, b0 * BLOCK);
            let step = vdupq_n_f32(steps[p0 + p]);
            for (h, &a) in row.iter().enumerate() {
                let o = b0 * BLOCK + 4 * h;
                if o >= cout {
                    break;
                }
                let (scale, bias) = (vld1q_f32(w.scales[o..o + 4].as_ptr()), vld1q_f32(w.bias[o..o + 4].as_ptr()));
                let v = vaddq_f32(bias, vmulq_f32(scale, vmulq_f32(step, vcvtq_f32_s32(a))));
                store_relu(v, out.as_mut_ptr().add((p0 + p) * cout + o), (cout - o).min(4));
            }
        }
    }
}
