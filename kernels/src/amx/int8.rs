//! enc0 on AMX-INT8 over raw costs (the fast path's first signature layer).
//!
//! The cost volume is produced as bytes, kind-major per pixel:
//! `raw[p][k·128 + d]` with `k = 0` the census Hamming count (0..=24, exact),
//! `k = 1, 2` |ΔU|, |ΔV| quantised as `min(255, round_even(|Δ| / STEP[k]))`.
//! The fixed steps come from the calibrated maxima in `docs/LOWPREC.md`
//! (|ΔU| ≤ 0.486, |ΔV| ≤ 0.809 on KITTI 2015 #000000), rounded up to 0.5 and
//! 0.82 and split in 255 steps; larger differences saturate (they are
//! non-matches whatever their size). Nothing is derived from the frame.
//!
//! SPEC's normalisation `(c − MEAN[k]) · SCALE[k]` is folded into the weights
//! and bias (exact in real arithmetic): the real weight on raw kind-`k` input
//! `d` is `E = W[3d+k][o] · SCALE[k] · STEP[k]`, quantised per (output, scale
//! group) — a group is one kind's 64 disparities — with `σ[g][o] = max |E| / 127`
//! over the group, and `b' = 2b − Σ W · SCALE · MEAN`. The tiles sum each group
//! in its own int32 accumulator (exact), then
//! `out = relu(b' + σ0·acc0 + … + σ5·acc5)` in fp32, multiply then add, in
//! group order — so the reference below is bit-exact to the tiles.

use super::stage::round_run;
use super::tiles::TileScope;
use crate::aligned::OnCacheLine;
use crate::cost::{self, CostSide, DISPARITIES, FEATURES, MEAN, SCALE, load_u32, match_columns};
use crate::{AlignedBuf, ConvWeights, LANES};
use wide::{f32x16, u32x16};

/// Quantisation step of each raw cost kind (count, |ΔU|, |ΔV|).
pub const STEP: [f32; 3] = [1.0, 0.5 / 255.0, 0.82 / 255.0];
/// Bytes of one K step of an int8 tile row.
const BYTES_PER_STEP: usize = 64;
/// K steps per cost kind (128 disparities).
const STEPS_PER_KIND: usize = DISPARITIES / BYTES_PER_STEP;
/// Weight-scale groups per cost kind: each group of disparities has its own
/// scale (and int32 accumulator) per output.
pub const SCALE_GROUPS_PER_KIND: usize = 2;
/// Scale groups per output (kind-major, disparities ascending).
pub const SCALE_GROUPS: usize = 3 * SCALE_GROUPS_PER_KIND;
const GROUP_DISPARITIES: usize = DISPARITIES / SCALE_GROUPS_PER_KIND;
const STEPS_PER_GROUP: usize = STEPS_PER_KIND / SCALE_GROUPS_PER_KIND;
/// Pixels of one tile job (two A tiles).
pub const JOB_PIXELS: usize = 32;

/// enc0 quantised for the int8 tiles.
#[derive(Clone, Debug)]
pub struct Enc0Int8 {
    pub cout: usize,
    /// `[kind][d][o]`, the reference layout.
    pub weights: Vec<i8>,
    /// `[scale group][o]` (zero-padded to whole blocks).
    pub scales: Vec<f32>,
    /// Folded `b'` (zero-padded).
    pub bias: Vec<f32>,
    /// B tiles: `[block][step 0..6][K quad (16)][o (16)][4]`.
    tiles: AlignedBuf<i8>,
}

impl Enc0Int8 {
    /// Quantises enc0 (`384 → cout`, HWIO still present).
    pub fn new(enc0: &ConvWeights) -> Enc0Int8 {
        assert_eq!((enc0.kh, enc0.kw, enc0.cin), (1, 1, FEATURES), "enc0 is a 1×1 layer over the 384 costs");
        assert!(!enc0.hwio.is_empty(), "quantise before dropping the HWIO layout");
        let cout = enc0.cout;
        let padded = cout.div_ceil(LANES) * LANES;
        let real = |k: usize, d: usize, o: usize| {
            f64::from(enc0.hwio[(3 * d + k) * cout + o]) * f64::from(SCALE[k]) * f64::from(STEP[k])
        };
        let mut weights = vec![0i8; 3 * DISPARITIES * cout];
        let mut scales = vec![0.0f32; SCALE_GROUPS * padded];
        let mut bias = vec![0.0f32; padded];
        for o in 0..cout {
            let mut fold = f64::from(enc0.bias2[o]);
            for g in 0..SCALE_GROUPS {
                let (k, group) = (g / SCALE_GROUPS_PER_KIND, g % SCALE_GROUPS_PER_KIND);
                let range = group * GROUP_DISPARITIES..(group + 1) * GROUP_DISPARITIES;
                let max = range.clone().map(|d| real(k, d, o).abs()).fold(0.0, f64::max);
                let sigma = max / 127.0;
                scales[g * padded + o] = sigma as f32;
                for d in range {
                    let q = if sigma > 0.0 { (real(k, d, o) / sigma).round().clamp(-127.0, 127.0) } else { 0.0 };
                    weights[(k * DISPARITIES + d) * cout + o] = q as i8;
                    fold -= f64::from(enc0.hwio[(3 * d + k) * cout + o]) * f64::from(SCALE[k]) * f64::from(MEAN[k]);
                }
            }
            bias[o] = fold as f32;
        }
        let blocks = padded / LANES;
        let steps = 3 * STEPS_PER_KIND;
        let mut tiles = AlignedBuf::<i8>::zeroed(blocks * steps * 1024);
        for b in 0..blocks {
            for s in 0..steps {
                let (k, d0) = (s / STEPS_PER_KIND, (s % STEPS_PER_KIND) * BYTES_PER_STEP);
                for quad in 0..16 {
                    for l in 0..LANES {
                        for j in 0..4 {
                            let o = b * LANES + l;
                            if o < cout {
                                tiles[((b * steps + s) * 16 + quad) * 64 + l * 4 + j] =
                                    weights[(k * DISPARITIES + d0 + 4 * quad + j) * cout + o];
                            }
                        }
                    }
                }
            }
        }
        Enc0Int8 { cout, weights, scales, bias, tiles }
    }

    fn padded(&self) -> usize {
        self.bias.len()
    }
}

// ---- raw costs -------------------------------------------------------------

#[inline(always)]
fn quantise(delta: f32, kind: usize) -> u8 {
    (delta * (1.0 / STEP[kind])).round_ties_even().min(255.0) as u8
}

/// Reference of [`raw_costs`]: the raw costs of pixels `x0 .. x0 + n` of row `y`
/// (`n = out.len() / 384`), matched as in `cost::cost_volume`.
pub fn raw_costs_reference(
    left: CostSide,
    right: CostSide,
    width: usize,
    y: usize,
    x0: usize,
    out: &mut [u8],
    _scratch: &mut [u32],
) {
    let n = cost::check(&left, &right, width, y, x0, out.len());
    let row = y * width;
    for p in 0..n {
        for d in 0..DISPARITIES {
            let (l, r) = match_columns(x0 + p, d, width);
            let (l, r) = (row + l, row + r);
            let dst = &mut out[p * FEATURES..(p + 1) * FEATURES];
            dst[d] = (left.census[l] ^ right.census[r]).count_ones() as u8;
            dst[DISPARITIES + d] = quantise((left.yuv[l * 3 + 1] - right.yuv[r * 3 + 1]).abs(), 1);
            dst[2 * DISPARITIES + d] = quantise((left.yuv[l * 3 + 2] - right.yuv[r * 3 + 2]).abs(), 2);
        }
    }
}

/// SIMD kernel: 16 disparities at once from the right row laid out reversed in
/// `scratch` (as `cost::cost_volume` does, same scratch size), each kind's 16
/// bytes stored contiguously.
pub fn raw_costs(
    left: CostSide,
    right: CostSide,
    width: usize,
    y: usize,
    x0: usize,
    out: &mut [u8],
    scratch: &mut [u32],
) {
    let n = cost::check(&left, &right, width, y, x0, out.len());
    let row = y * width;
    let [rev_census, rev_u, rev_v] = cost::reversed_right_row(&right, width, y, x0, n, scratch);
    let inv = [f32x16::splat(1.0 / STEP[1]), f32x16::splat(1.0 / STEP[2])];
    let max = wide::i32x16::splat(255);
    // Pixels x < d match left column d with right column 0 (SPEC's clamp); the
    // left row's U and V of those columns, de-interleaved for vector loads.
    let border = BorderColumns::new(&left, row, width, x0);
    let quantised = |du: f32x16, dv: f32x16| (round_even(du * inv[0]).min(max), round_even(dv * inv[1]).min(max));
    for p in 0..n {
        let x = x0 + p;
        let dst: &mut [u8; FEATURES] = (&mut out[p * FEATURES..(p + 1) * FEATURES]).try_into().expect("one pixel");
        let lc = u32x16::splat(left.census[row + x]);
        let lu = f32x16::splat(left.yuv[(row + x) * 3 + 1]);
        let lv = f32x16::splat(left.yuv[(row + x) * 3 + 2]);
        if x >= DISPARITIES - 1 {
            // Every disparity matches inside the row: right pixels x − 127 ..= x
            // are one run of the reversed row, so the blocks need no branch (and
            // the fixed lengths let the bounds checks go).
            let at = width - 1 - x;
            let run = |r: &[u32]| -> [u32; DISPARITIES] { r[at..at + DISPARITIES].try_into().expect("128 columns") };
            let (rc, ru, rv) = (run(rev_census), run(rev_u), run(rev_v));
            let (hamming, rest) = dst.split_at_mut(DISPARITIES);
            let (qu_out, qv_out) = rest.split_at_mut(DISPARITIES);
            for d0 in (0..DISPARITIES).step_by(16) {
                let lanes = |r: &[u32; DISPARITIES]| u32x16::from(<[u32; 16]>::try_from(&r[d0..d0 + 16]).expect("16"));
                let f = bytemuck::cast::<u32x16, f32x16>;
                let (qu, qv) = quantised((lu - f(lanes(&ru))).abs(), (lv - f(lanes(&rv))).abs());
                store_bytes(bytemuck::cast(cost::popcount(lc ^ lanes(&rc))), &mut hamming[d0..d0 + 16]);
                store_bytes(qu, &mut qu_out[d0..d0 + 16]);
                store_bytes(qv, &mut qv_out[d0..d0 + 16]);
            }
            continue;
        }
        for d0 in (0..DISPARITIES).step_by(16) {
            let mixed = x < d0 + 15;
            let (hamming, du, dv) = if let Some(pairs) = border.lanes(x, d0).filter(|_| mixed) {
                let [lc, rc, lu, ru, lv, rv] = pairs(&left, &right, row, [rev_census, rev_u, rev_v]);
                let f = bytemuck::cast::<u32x16, f32x16>;
                (cost::popcount(lc ^ rc), (f(lu) - f(ru)).abs(), (f(lv) - f(rv)).abs())
            } else if mixed {
                // Some lanes match past the left border (x < d): gather each
                // lane's pair by the clamp rule, then the same vector arithmetic.
                let columns: [(usize, usize); 16] = std::array::from_fn(|l| {
                    let (lx, rx) = match_columns(x, d0 + l, width);
                    (row + lx, row + rx)
                });
                let gather = |f: &dyn Fn(usize, usize) -> u32| u32x16::from(columns.map(|(lp, rp)| f(lp, rp)));
                let (lc, rc) = (gather(&|lp, _| left.census[lp]), gather(&|_, rp| right.census[rp]));
                let (lu, ru) =
                    (gather(&|lp, _| left.yuv[lp * 3 + 1].to_bits()), gather(&|_, rp| right.yuv[rp * 3 + 1].to_bits()));
                let (lv, rv) =
                    (gather(&|lp, _| left.yuv[lp * 3 + 2].to_bits()), gather(&|_, rp| right.yuv[rp * 3 + 2].to_bits()));
                let f = bytemuck::cast::<u32x16, f32x16>;
                (cost::popcount(lc ^ rc), (f(lu) - f(ru)).abs(), (f(lv) - f(rv)).abs())
            } else {
                let at = width - 1 - x + d0;
                (
                    cost::popcount(lc ^ load_u32(rev_census, at)),
                    (lu - bytemuck::cast::<u32x16, f32x16>(load_u32(rev_u, at))).abs(),
                    (lv - bytemuck::cast::<u32x16, f32x16>(load_u32(rev_v, at))).abs(),
                )
            };
            let (qu, qv) = quantised(du, dv);
            store_bytes(bytemuck::cast(hamming), &mut dst[d0..d0 + 16]);
            store_bytes(qu, &mut dst[DISPARITIES + d0..DISPARITIES + d0 + 16]);
            store_bytes(qv, &mut dst[2 * DISPARITIES + d0..2 * DISPARITIES + d0 + 16]);
        }
    }
}

/// The left row's census, U and V of columns `0 .. 144` (what a pixel `x < d`
/// matches), de-interleaved so that 16 disparities load as vectors.
struct BorderColumns {
    u: [f32; DISPARITIES + 16],
    v: [f32; DISPARITIES + 16],
    /// Columns filled: `min(width, 144)`, or 0 when the tile starts past them.
    filled: usize,
}

impl BorderColumns {
    fn new(left: &CostSide, row: usize, width: usize, x0: usize) -> BorderColumns {
        let mut columns = BorderColumns { u: [0.0; DISPARITIES + 16], v: [0.0; DISPARITIES + 16], filled: 0 };
        if x0 < DISPARITIES + 15 {
            columns.filled = width.min(DISPARITIES + 16);
            for c in 0..columns.filled {
                columns.u[c] = left.yuv[(row + c) * 3 + 1];
                columns.v[c] = left.yuv[(row + c) * 3 + 2];
            }
        }
        columns
    }

    /// For pixel `x` and disparities `d0 .. d0 + 16` of a block that crosses the
    /// border, a function giving the (left, right) census, U and V of every lane:
    /// lanes `d ≤ x` as usual (right pixel `x − d`, from the reversed row),
    /// lanes `d > x` left column `d`, right column 0 — SPEC's clamp, valid while
    /// `d0 + 16 ≤ width` (else `None`: the caller gathers lane by lane).
    #[allow(clippy::type_complexity)]
    fn lanes(
        &self,
        x: usize,
        d0: usize,
    ) -> Option<impl Fn(&CostSide, &CostSide, usize, [&[u32]; 3]) -> [u32x16; 6] + '_> {
        if d0 + 16 > self.filled {
            return None;
        }
        Some(move |left: &CostSide, right: &CostSide, row: usize, rev: [&[u32]; 3]| {
            // Lanes 0 .. k match inside the row; their right pixels are rev[at .. at + k].
            let k = (x + 1).saturating_sub(d0);
            let inside = |r: &[u32]| {
                let mut lanes = [0u32; 16];
                if k > 0 {
                    let at = r.len() - 1 - x + d0;
                    lanes[..k].copy_from_slice(&r[at..at + k]);
                }
                u32x16::from(lanes)
            };
            let lane = u32x16::from(std::array::from_fn::<u32, 16, _>(|l| l as u32));
            let is_inside = lane.simd_lt(u32x16::splat(k as u32));
            let pick = |inside: u32x16, border: u32x16| is_inside.select(inside, border);
            let to_bits = |v: &[f32]| u32x16::from(<[f32; 16]>::try_from(v).expect("16 lanes").map(f32::to_bits));
            let left_census: [u32; 16] = left.census[row + d0..row + d0 + 16].try_into().expect("16 lanes");
            [
                pick(u32x16::splat(left.census[row + x]), u32x16::from(left_census)),
                pick(inside(rev[0]), u32x16::splat(right.census[row])),
                pick(u32x16::splat(left.yuv[(row + x) * 3 + 1].to_bits()), to_bits(&self.u[d0..d0 + 16])),
                pick(inside(rev[1]), u32x16::splat(right.yuv[row * 3 + 1].to_bits())),
                pick(u32x16::splat(left.yuv[(row + x) * 3 + 2].to_bits()), to_bits(&self.v[d0..d0 + 16])),
                pick(inside(rev[2]), u32x16::splat(right.yuv[row * 3 + 2].to_bits())),
            ]
        })
    }
}

/// Lanes (small and non-negative here) rounded half to even to i32, as the
/// reference's `round_ties_even` (wide's `round()` rounds half away from zero).
/// With AVX-512, one `vcvtps2dq` (MXCSR's default rounding, which Rust never
/// changes); wide's `round_int` adds an overflow fix-up these values never need.
#[inline(always)]
fn round_even(v: f32x16) -> wide::i32x16 {
    #[cfg(all(target_arch = "x86_64", target_feature = "avx512f"))]
    {
        use std::arch::x86_64::{__m512, __m512i, _mm512_cvtps_epi32};
        // SAFETY: avx512f is enabled at compile time (cfg); f32x16/__m512 and
        // __m512i/i32x16 are both 64 plain bytes.
        return unsafe {
            std::mem::transmute::<__m512i, wide::i32x16>(_mm512_cvtps_epi32(std::mem::transmute::<f32x16, __m512>(v)))
        };
    }
    #[allow(unreachable_code)]
    v.round_int()
}

/// Stores 16 lanes, each in 0..=255, as 16 bytes (`vpmovdb` with AVX-512).
#[inline(always)]
fn store_bytes(v: wide::i32x16, dst: &mut [u8]) {
    let dst: &mut [u8; 16] = dst.try_into().expect("16 bytes");
    #[cfg(all(target_arch = "x86_64", target_feature = "avx512f"))]
    {
        use std::arch::x86_64::{__m128i, __m512i, _mm512_cvtepi32_epi8};
        // SAFETY: avx512f is enabled at compile time (cfg); i32x16 and __m512i
        // are both 64 plain bytes, and __m128i and [u8; 16] 16.
        unsafe {
            let packed: __m128i = _mm512_cvtepi32_epi8(std::mem::transmute::<wide::i32x16, __m512i>(v));
            *dst = std::mem::transmute::<__m128i, [u8; 16]>(packed);
        }
    }
    #[cfg(not(all(target_arch = "x86_64", target_feature = "avx512f")))]
    for (d, l) in dst.iter_mut().zip(v.to_array()) {
        *d = l as u8;
    }
}

// ---- enc0 ------------------------------------------------------------------

/// Output blocks of 16 the int8 kernel holds sums for (enc0 has 12).
const MAX_BLOCKS: usize = 16;

fn check_enc0(raw: &[u8], pixels: usize, w: &Enc0Int8) {
    assert!(w.padded() <= MAX_BLOCKS * LANES, "at most {} outputs", MAX_BLOCKS * LANES);
    assert!(raw.len() >= pixels.div_ceil(JOB_PIXELS) * JOB_PIXELS * FEATURES, "raw costs in whole 32-pixel jobs");
}

/// Reference of [`enc0_int8`]: integer sums per kind, then the fp32 combination.
/// `raw` holds `pixels` rounded up to 32 (the rows past `pixels` are not read).
pub fn enc0_int8_reference(raw: &[u8], pixels: usize, w: &Enc0Int8, out: &mut [f32]) {
    check_enc0(raw, pixels, w);
    assert_eq!(out.len(), pixels * w.cout, "output size");
    let (cout, padded) = (w.cout, w.padded());
    for p in 0..pixels {
        for o in 0..cout {
            let mut value = w.bias[o];
            for g in 0..SCALE_GROUPS {
                // Group g is raw bytes g·64 .. (kind-major, disparities ascending).
                let mut acc = 0i32;
                for i in g * GROUP_DISPARITIES..(g + 1) * GROUP_DISPARITIES {
                    acc += i32::from(raw[p * FEATURES + i]) * i32::from(w.weights[i * cout + o]);
                }
                value += w.scales[g * padded + o] * acc as f32;
            }
            out[p * cout + o] = value.max(0.0);
        }
    }
}

/// enc0 on AMX-INT8 (`tdpbusd`, u8 costs × s8 weights), ReLU fused. The raw
/// costs are the A tiles as they are (384 bytes a pixel), so nothing is staged.
/// Per 32-pixel job, scale group by group: the group's two A tiles are loaded
/// once and serve every output block (one K step a group, so reloading them
/// per block pair cost as many loads as products), and each block's int32
/// tiles are folded straight into the job's fp32 sums.
pub fn enc0_int8(raw: &[u8], pixels: usize, w: &Enc0Int8, out: &mut [f32]) {
    check_enc0(raw, pixels, w);
    assert_eq!(out.len(), pixels * w.cout, "output size");
    let cout = w.cout;
    enc0_tiles(raw, pixels, w, |p, co, v| {
        let n = (cout - co).min(LANES);
        if n == LANES {
            let dst: &mut [f32; 16] = (&mut out[p * cout + co..][..LANES]).try_into().expect("16");
            *dst = *v;
        } else {
            out[p * cout + co..p * cout + co + n].copy_from_slice(&v[..n]);
        }
    });
}

/// As [`enc0_int8`], into the staged input of enc1 (bf16, see
/// [`super::conv::staged_flat_len`]; padding channels and pixels zero).
pub fn enc0_int8_staged(raw: &[u8], pixels: usize, w: &Enc0Int8, out: &mut [u16]) {
    let cout = w.cout;
    check_enc0(raw, pixels, w);
    assert_eq!(out.len(), super::conv::staged_flat_len(pixels, cout), "staged output size");
    super::conv::zero_flat_padding(out, pixels, cout);
    let padded = super::padded_channels(cout);
    enc0_tiles(raw, pixels, w, |p, co, v| {
        let n = (cout - co).min(LANES);
        round_run(&v[..n], &mut out[p * padded + co..p * padded + co + n]);
    });
}

/// Reference of [`enc0_int8_staged`]: the reference's outputs rounded to bf16.
pub fn enc0_int8_staged_reference(raw: &[u8], pixels: usize, w: &Enc0Int8, out: &mut [u16]) {
    let mut fp32 = vec![0.0; pixels * w.cout];
    enc0_int8_reference(raw, pixels, w, &mut fp32);
    super::conv::StagedLayout::Flat.stage(&fp32, w.cout, out);
}

/// The tiles of [`enc0_int8`], each finished (ReLU'd) 16-output group of a
/// pixel handed to `store(pixel, first output, values)`.
fn enc0_tiles(raw: &[u8], pixels: usize, w: &Enc0Int8, mut store: impl FnMut(usize, usize, &[f32; 16])) {
    let padded = w.padded();
    let blocks = padded / LANES;
    let steps = 3 * STEPS_PER_KIND;
    assert_eq!(w.tiles.len(), blocks * steps * 1024, "packed tiles");
    let jobs = pixels.div_ceil(JOB_PIXELS);
    let scope = TileScope::begin();
    // One block pair's four int32 tiles, and the job's fp32 sums `[block][pixel]`.
    let mut acc = OnCacheLine([[0i32; 256]; 4]);
    let mut sums = OnCacheLine([[[0.0f32; LANES]; JOB_PIXELS]; MAX_BLOCKS]);
    let lanes = |v: &[f32], at: usize| f32x16::from(<[f32; 16]>::try_from(&v[at..at + LANES]).expect("16 lanes"));
    for job in 0..jobs {
        let a = raw[job * JOB_PIXELS * FEATURES..].as_ptr();
        let job_pixels = (pixels - job * JOB_PIXELS).min(JOB_PIXELS);
        for g in 0..SCALE_GROUPS {
            // SAFETY: the scope configures 16 × 64-byte tiles; A rows are
            // `raw[(32·job + r)·384 + 64·g ..][..64]`, r < 32, inside `raw` (checked: whole jobs).
            unsafe { load_group_rows(&scope, a, g) };
            for b0 in (0..blocks).step_by(2) {
                let two = b0 + 1 < blocks;
                // SAFETY: the scope is live and the group's A tiles loaded; B tiles
                // are 1 KB at `((b·6 + g)·1024)`, b < blocks (length asserted);
                // the stores fill `acc`'s 1 KB arrays.
                unsafe { accumulate_blocks(&scope, w, b0, two, g, &mut acc.0) };
                for (t, tile) in acc.0.iter().enumerate().take(if two { 4 } else { 2 }) {
                    let (b, half) = (b0 + t / 2, t % 2);
                    let sigma = lanes(&w.scales, g * padded + b * LANES);
                    let bias = lanes(&w.bias, b * LANES);
                    for r in 0..LANES {
                        let p = half * 16 + r;
                        let products: [i32; 16] = tile[r * LANES..(r + 1) * LANES].try_into().expect("16 lanes");
                        // b' + σ0·acc0 + σ1·acc1 + …: multiply, then add, in group
                        // order — the reference's roundings.
                        let before = if g == 0 { bias } else { f32x16::from(sums.0[b][p]) };
                        let v = before + sigma * f32x16::from_i32x16(wide::i32x16::from(products));
                        sums.0[b][p] = v.to_array();
                    }
                }
            }
        }
        for (b, block) in sums.0.iter().enumerate().take(blocks) {
            for (i, v) in block.iter().enumerate().take(job_pixels) {
                store(job * JOB_PIXELS + i, b * LANES, &f32x16::from(*v).max(f32x16::ZERO).to_array());
            }
        }
    }
}

/// Loads scale group `group`'s A tiles of one job: pixels 0..16 into tmm4,
/// 16..32 into tmm5.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn load_group_rows(_tiles: &TileScope, a: *const u8, group: usize) {
    use super::tiles::tile;
    // SAFETY: the caller's contract (see `enc0_int8`).
    unsafe {
        let pa = a.add(group * STEPS_PER_GROUP * BYTES_PER_STEP);
        tile!(load 4, pa, FEATURES);
        tile!(load 5, pa.add(16 * FEATURES), FEATURES);
    }
}

/// The loaded group times blocks `b0` (and `b0 + 1` when `two`) into four int32
/// tiles: `acc[2j + half]` = pixels `16·half ..` × block `b0 + j`.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn accumulate_blocks(
    _tiles: &TileScope,
    w: &Enc0Int8,
    b0: usize,
    two: bool,
    group: usize,
    acc: &mut [[i32; 256]; 4],
) {
    use super::tiles::tile;
    let steps = 3 * STEPS_PER_KIND;
    // SAFETY: the caller's contract (see `enc0_int8`).
    unsafe {
        let b = w.tiles.as_ptr();
        let s = group * STEPS_PER_GROUP;
        tile!(zero 0);
        tile!(zero 1);
        tile!(load 6, b.add((b0 * steps + s) * 1024), 64usize);
        tile!(u8s8 0 += 4 * 6);
        tile!(u8s8 1 += 5 * 6);
        if two {
            tile!(zero 2);
            tile!(zero 3);
            tile!(load 7, b.add(((b0 + 1) * steps + s) * 1024), 64usize);
            tile!(u8s8 2 += 4 * 7);
            tile!(u8s8 3 += 5 * 7);
        }
        tile!(store 0, acc[0].as_mut_ptr(), 64usize);
        tile!(store 1, acc[1].as_mut_ptr(), 64usize);
        if two {
            tile!(store 2, acc[2].as_mut_ptr(), 64usize);
            tile!(store 3, acc[3].as_mut_ptr(), 64usize);
        }
    }
}

#[cfg(not(target_arch = "x86_64"))]
unsafe fn load_group_rows(_tiles: &TileScope, _a: *const u8, _group: usize) {
    unreachable!("TileScope::begin refuses to start without AMX")
}

#[cfg(not(target_arch = "x86_64"))]
unsafe fn accumulate_blocks(
    _tiles: &TileScope,
    _w: &Enc0Int8,
    _b0: usize,
    _two: bool,
    _group: usize,
    _acc: &mut [[i32; 256]; 4],
) {
    unreachable!("TileScope::begin refuses to start without AMX")
}
