//! enc0 on AMX-INT8 over raw costs (the fast path's first signature layer).
//!
//! The cost volume is produced as bytes, kind-major per pixel:
//! `raw[p][k·128 + d]` with `k = 0` the census Hamming count (0..=24, exact),
//! `k = 1, 2` |ΔU|, |ΔV| quantised as `min(255, round_even(|Δ| / STEP[k]))`.
//! The fixed steps come from the calibrated maxima in `docs/fast-path.md`
//! (|ΔU| ≤ 0.486, |ΔV| ≤ 0.809 on KITTI 2015 #000000), rounded up to 0.5 and
//! 0.82 and split in 255 steps; larger differences saturate (they are
//! non-matches whatever their size). Nothing is derived from the frame.
//!
//! model.md's normalisation `(c − MEAN[k]) · SCALE[k]` is folded into the weights
//! and bias (exact in real arithmetic): the real weight on raw kind-`k` input
//! `d` is `E = W[3d+k][o] · SCALE[k] · STEP[k]`, and `b' = 2b − Σ W · SCALE · MEAN`.
//! Each output has one scale `σ[o] = max |E| / 16319` and 15-bit integer
//! weights `q = round(E / σ)`, split in two int8 limbs `q = 128·hi + lo`
//! (`hi` in −127..=127, `lo` in −64..=63). The tiles sum each limb over all 384
//! inputs in its own int32 accumulator (exact), then
//! `out = relu(b' + σ · f32(128·acc_hi + acc_lo))` in fp32, multiply then add —
//! so the reference below is bit-exact to the tiles. (`|128·acc_hi + acc_lo|
//! ≤ (128·24 + 256·255) · 16319 < 2³¹`: no overflow.)
//!
//! Why two limbs and not int8 weights with finer scales: a 7-bit weight needs
//! its own scale per (output, kind, 64 disparities) to keep the small kinds,
//! and every scale group is an accumulator the tiles must store and fold after
//! a single 64-byte K step — the kernel was bound by those stores and folds.
//! Two limbs cost twice the products but let all six K steps accumulate in the
//! tiles (1.4× faster), and 15 bits an output are finer than 7 bits a group for
//! every group within 2⁸ of its output's largest weight.

use super::stage::{round_run, round16};
use super::tiles::TileScope;
use crate::aligned::OnCacheLine;
use crate::cost::{self, CostSide, DISPARITIES, FEATURES, MEAN, SCALE, load_first, match_columns};
use crate::{AlignedBuf, ConvWeights, LANES};
use wide::{f32x16, u32x16};

/// Quantisation step of each raw cost kind (count, |ΔU|, |ΔV|).
pub const STEP: [f32; 3] = [1.0, 0.5 / 255.0, 0.82 / 255.0];
/// Bytes of one K step of an int8 tile row.
const BYTES_PER_STEP: usize = 64;
/// K steps per cost kind (128 disparities).
const STEPS_PER_KIND: usize = DISPARITIES / BYTES_PER_STEP;
/// K steps of the whole layer (384 bytes a pixel).
const STEPS: usize = 3 * STEPS_PER_KIND;
/// The largest integer weight: `hi = (q + 64) div 128` stays within ±127.
const MAX_WEIGHT: f64 = 16319.0;
/// Bytes of one B tile (16 K quads × 16 outputs × 4).
const B_TILE: usize = 1024;
/// Pixels of one tile job (two A tiles).
pub const JOB_PIXELS: usize = 32;
/// Largest |weight| of the 15-bit single-limb form ([`Enc0Split`]'s Hamming
/// weights in the `avx512-bf16` tier).
pub const WEIGHT_LEVELS: f64 = 16383.0;
/// Outputs of one pair-kernel weight vector (8 i32 lanes of a ymm).
pub const PAIR_BLOCK: usize = 8;

/// enc0 quantised for the int8 tiles.
#[derive(Clone, Debug)]
pub struct Enc0Int8 {
    pub cout: usize,
    /// High limbs `[kind][d][o]`, the reference layout (empty in a split form).
    pub high: Vec<i8>,
    /// Low limbs, same layout.
    pub low: Vec<i8>,
    /// `σ[o]` (zero-padded to whole blocks; empty in a split form).
    pub scales: Vec<f32>,
    /// Folded `b'` (zero-padded).
    pub bias: Vec<f32>,
    /// B tiles: `[block][step 0..6][limb: high, low][K quad (16)][o (16)][4]`.
    tiles: AlignedBuf<i8>,
    /// enc0 split by cost kind ([`Enc0Split`]) for the tiers without AMX;
    /// `None` but from [`Enc0Int8::new_form`].
    pub split: Option<Enc0Split>,
}

/// The weights of an [`Enc0Split`] and the layouts its kernels read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Enc0Form {
    /// 15-bit Hamming weights as i16 pairs (`hamming`), int8 colour weights
    /// as quads (`colour`): the `avx512-bf16` tier's zmm kernel.
    Split,
    /// Every weight int8, as quads (`hamming_quads`, `colour`): the kernels
    /// with a byte dot product (AVX512-VNNI, AVX-VNNI).
    Bytes,
    /// [`Enc0Form::Bytes`]' weights, the colour ones as i16 pairs
    /// (`hamming_quads`, `colour_pairs`): the AVX2 kernel, whose byte dot
    /// product (`vpmaddubsw`) is exact for the counts but not the colour bytes.
    BytesWidened,
}

impl Enc0Form {
    /// The costs of a pixel (`k·128 + d`) its kernels read widened to u16,
    /// as 16-bit pairs: the 15-bit Hamming weights' counts, or AVX2's colour
    /// bytes; the rest they read as bytes.
    pub fn widened(self) -> std::ops::Range<usize> {
        match self {
            Enc0Form::Split => 0..DISPARITIES,
            Enc0Form::Bytes => 0..0,
            Enc0Form::BytesWidened => DISPARITIES..FEATURES,
        }
    }
}

/// enc0 split by cost kind (`crate::int8_split`): one integer sum an output
/// and cost kind, each kind with its own step an output. |ΔU| and |ΔV| get
/// int8 weights (`σ_k = max |E| / 127`), so that their 256 bytes run four a
/// lane on `vpdpbusd`; the Hamming counts get 15-bit weights
/// ([`Enc0Int8::new_split`], the `avx512-bf16` tier) or int8 ones too
/// ([`Enc0Int8::new_bytes`], the int8 tiers: every cost a byte).
///
/// The int8 weights are rounded along the disparities with the rounding
/// error carried to the next one (first-order error diffusion):
/// `t_d = E_d/σ + c_d`, `q_d = clamp(round(t_d), ±127)`, `c_{d+1} = t_d − q_d`,
/// so every partial sum `Σ_{d<D} (σ·q_d − E_d)` stays within `σ/2`. A cost curve
/// changes little from one disparity to the next, so the layer's error
/// `Σ_d x_d (σ·q_d − E_d)` is a sum over the curve's steps
/// `x_d − x_{d+1}` instead of its values: on the shared pairs it halves the
/// disparities' deviation from the exact engine against plain rounding
/// (docs/fast-path.md), with nothing fitted to any image.
#[derive(Clone, Debug)]
pub struct Enc0Split {
    pub cout: usize,
    /// Which weights and layouts (the table picks the form its kernels read).
    pub form: Enc0Form,
    /// Hamming weights `[d][o]` (the reference layout).
    pub q0: Vec<i16>,
    /// Colour weights `[k − 1][d][o]`.
    pub q12: Vec<i8>,
    /// `σ₀, σ₁, σ₂` an output, zero-padded to whole 16-output blocks.
    pub scales: [Vec<f32>; 3],
    /// Folded `b'` (as [`Enc0Int8::bias`]), zero-padded.
    pub bias: Vec<f32>,
    /// `q0` as `[block of 16][pair (64)][output (16)][2]`: one zmm a (block,
    /// pair); `Split` only.
    pub hamming: AlignedBuf<i16>,
    /// `q12` as `[block of 16][kind − 1][quad (32)][output (16)][4]`: one zmm a
    /// (block, kind, quad); `Split` and `Bytes` only.
    pub colour: AlignedBuf<i8>,
    /// `q0` as `colour` holds a kind, `[block of 16][quad (32)][output (16)][4]`;
    /// `Bytes` and `BytesWidened`.
    pub hamming_quads: AlignedBuf<i8>,
    /// `q12` widened to i16 as `[block of 16][kind − 1][pair (64)][output (16)][2]`:
    /// two ymm a (block, kind, pair); `BytesWidened` only.
    pub colour_pairs: AlignedBuf<i16>,
    /// `128 · Σ_{d < 4j} q_k[d][o]` as `[k − 1][j (0 ..= 32)][padded output]`:
    /// what a signed byte dot product (AArch64 `sdot`, `crate::int8_neon`)
    /// loses by reading each colour byte of the first `j` quads as `x − 128`;
    /// `Bytes` only.
    pub colour_offsets: Vec<i32>,
}

impl Enc0Split {
    /// `form`'s weights and the layouts its kernels read.
    fn new(enc0: &ConvWeights, bias: &[f32], form: Enc0Form) -> Enc0Split {
        let hamming_levels = if form == Enc0Form::Split { WEIGHT_LEVELS } else { 127.0 };
        let cout = enc0.cout;
        let padded = cout.div_ceil(LANES) * LANES;
        let real = |k: usize, d: usize, o: usize| {
            f64::from(enc0.hwio[(3 * d + k) * cout + o]) * f64::from(SCALE[k]) * f64::from(STEP[k])
        };
        let mut scales = [vec![0.0f32; padded], vec![0.0f32; padded], vec![0.0f32; padded]];
        let (mut q0, mut q12) = (vec![0i16; DISPARITIES * cout], vec![0i8; 2 * DISPARITIES * cout]);
        for o in 0..cout {
            for (k, top) in [(0, hamming_levels), (1, 127.0), (2, 127.0)] {
                let max = (0..DISPARITIES).map(|d| real(k, d, o).abs()).fold(0.0, f64::max);
                let sigma = max / top;
                scales[k][o] = sigma as f32;
                // 15-bit weights round on their own; int8 ones carry their error on.
                let diffuse = top <= 127.0;
                let mut carry = 0.0f64;
                for d in 0..DISPARITIES {
                    let target = if sigma > 0.0 { real(k, d, o) / sigma + carry } else { 0.0 };
                    let q = target.round().clamp(-top, top);
                    if diffuse {
                        carry = target - q;
                    }
                    match k {
                        0 => q0[d * cout + o] = q as i16,
                        _ => q12[((k - 1) * DISPARITIES + d) * cout + o] = q as i8,
                    }
                }
            }
        }
        let blocks = padded / LANES;
        // Only the layouts the form's kernels read (the others stay empty).
        let (pairs, quads) = (form == Enc0Form::BytesWidened, form != Enc0Form::BytesWidened);
        // int8 Hamming weights (every form but `Split`) run as byte quads.
        let bytes = form != Enc0Form::Split;
        let sized = |on: bool, kinds: usize| if on { blocks * kinds * DISPARITIES * LANES } else { 0 };
        // On a cache line, so that no weight vector load spans two (the
        // allocator put `colour` 48 bytes past one).
        let mut hamming = AlignedBuf::<i16>::zeroed(sized(!bytes, 1));
        let mut colour = AlignedBuf::<i8>::zeroed(sized(quads, 2));
        let mut hamming_quads = AlignedBuf::<i8>::zeroed(sized(bytes, 1));
        let mut colour_pairs = AlignedBuf::<i16>::zeroed(sized(pairs, 2));
        for o in 0..cout {
            let (b, l) = (o / LANES, o % LANES);
            for d in 0..DISPARITIES {
                if bytes {
                    hamming_quads[((b * DISPARITIES / 4 + d / 4) * LANES + l) * 4 + d % 4] = q0[d * cout + o] as i8;
                } else {
                    hamming[((b * DISPARITIES / 2 + d / 2) * LANES + l) * 2 + d % 2] = q0[d * cout + o];
                }
                for k in 0..2 {
                    let q = q12[(k * DISPARITIES + d) * cout + o];
                    if quads {
                        colour[(((b * 2 + k) * DISPARITIES / 4 + d / 4) * LANES + l) * 4 + d % 4] = q;
                    }
                    if pairs {
                        colour_pairs[(((b * 2 + k) * DISPARITIES / 2 + d / 2) * LANES + l) * 2 + d % 2] = i16::from(q);
                    }
                }
            }
        }
        let quads = DISPARITIES / 4;
        let mut colour_offsets = vec![0i32; if form == Enc0Form::Bytes { 2 * (quads + 1) * padded } else { 0 }];
        for (k, kind) in colour_offsets.chunks_exact_mut((quads + 1) * padded).enumerate() {
            for o in 0..cout {
                let mut sum = 0i32;
                for j in 0..=quads {
                    kind[j * padded + o] = 128 * sum;
                    for d in (4 * j..4 * j + 4).filter(|&d| d < DISPARITIES) {
                        sum += i32::from(q12[(k * DISPARITIES + d) * cout + o]);
                    }
                }
            }
        }
        Enc0Split {
            cout,
            form,
            q0,
            q12,
            scales,
            bias: bias.to_vec(),
            hamming,
            colour,
            colour_pairs,
            hamming_quads,
            colour_offsets,
        }
    }
}

/// enc0's inputs `(kind, disparity)` in the order their terms are folded.
fn enc0_inputs() -> impl Iterator<Item = (usize, usize)> {
    (0..3).flat_map(|k| (0..DISPARITIES).map(move |d| (k, d)))
}

/// `b'` of every output, zero-padded to whole blocks: `2b` less the cost
/// means' share, `Σ w · SCALE_k · MEAN_k`, summed in f64 (the raw costs the
/// integer forms read are not centred).
fn folded_bias(enc0: &ConvWeights) -> Vec<f32> {
    let cout = enc0.cout;
    let mut bias = vec![0.0f32; cout.div_ceil(LANES) * LANES];
    for (o, b) in bias.iter_mut().enumerate().take(cout) {
        let mut fold = f64::from(enc0.bias2[o]);
        for (k, d) in enc0_inputs() {
            fold -= f64::from(enc0.hwio[(3 * d + k) * cout + o]) * f64::from(SCALE[k]) * f64::from(MEAN[k]);
        }
        *b = fold as f32;
    }
    bias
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
        let mut high = vec![0i8; 3 * DISPARITIES * cout];
        let mut low = vec![0i8; 3 * DISPARITIES * cout];
        let mut scales = vec![0.0f32; padded];
        for o in 0..cout {
            let max = enc0_inputs().map(|(k, d)| real(k, d, o).abs()).fold(0.0, f64::max);
            let sigma = max / MAX_WEIGHT;
            scales[o] = sigma as f32;
            for (k, d) in enc0_inputs() {
                let q = if sigma > 0.0 { (real(k, d, o) / sigma).round().clamp(-MAX_WEIGHT, MAX_WEIGHT) } else { 0.0 };
                let q = q as i32;
                let hi = (q + 64).div_euclid(128);
                high[(k * DISPARITIES + d) * cout + o] = hi as i8;
                low[(k * DISPARITIES + d) * cout + o] = (q - 128 * hi) as i8;
            }
        }
        let bias = folded_bias(enc0);
        let blocks = padded / LANES;
        let mut tiles = AlignedBuf::<i8>::zeroed(blocks * STEPS * 2 * B_TILE);
        for b in 0..blocks {
            for s in 0..STEPS {
                let (k, d0) = (s / STEPS_PER_KIND, (s % STEPS_PER_KIND) * BYTES_PER_STEP);
                for (limb, weights) in [&high, &low].into_iter().enumerate() {
                    let tile = ((b * STEPS + s) * 2 + limb) * B_TILE;
                    for quad in 0..16 {
                        for l in 0..LANES {
                            for j in 0..4 {
                                let o = b * LANES + l;
                                if o < cout {
                                    tiles[tile + quad * 64 + l * 4 + j] =
                                        weights[(k * DISPARITIES + d0 + 4 * quad + j) * cout + o];
                                }
                            }
                        }
                    }
                }
            }
        }
        Enc0Int8 { cout, high, low, scales, bias, tiles, split: None }
    }

    /// The [`Enc0Split`] form `form` and the bias it folds; its kernels read
    /// nothing else, so the B tiles and the limbs are freed.
    pub fn new_form(enc0: &ConvWeights, form: Enc0Form) -> Enc0Int8 {
        assert_eq!((enc0.kh, enc0.kw, enc0.cin), (1, 1, FEATURES), "enc0 is a 1×1 layer over the 384 costs");
        assert!(!enc0.hwio.is_empty(), "quantise before dropping the HWIO layout");
        let bias = folded_bias(enc0);
        let split = Some(Enc0Split::new(enc0, &bias, form));
        let (high, low, scales, tiles) = (Vec::new(), Vec::new(), Vec::new(), AlignedBuf::new());
        Enc0Int8 { cout: enc0.cout, high, low, scales, bias, tiles, split }
    }

    /// [`Enc0Form::Split`] (the `avx512-bf16` tier).
    pub fn new_split(enc0: &ConvWeights) -> Enc0Int8 {
        Enc0Int8::new_form(enc0, Enc0Form::Split)
    }

    /// [`Enc0Form::Bytes`] (the int8 tiers with VNNI).
    pub fn new_bytes(enc0: &ConvWeights) -> Enc0Int8 {
        Enc0Int8::new_form(enc0, Enc0Form::Bytes)
    }

    /// [`Enc0Form::BytesWidened`] (the `avx2` tier).
    pub fn new_bytes_widened(enc0: &ConvWeights) -> Enc0Int8 {
        Enc0Int8::new_form(enc0, Enc0Form::BytesWidened)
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
/// bytes stored contiguously. A pixel `x < d` matches the same pair of
/// columns for every `x` (model.md's clamp: left `min(d, w − 1)`, right `lx − d`
/// or 0), so those costs are computed once a call (`clamped_costs`) and
/// copied; the block holding `d = x, x + 1` computes its inside lanes and
/// then takes the copy for the rest.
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
    let clamped = (x0 < DISPARITIES - 1).then(|| clamped_costs(&left, &right, row, width, x0 + 1));
    let f = bytemuck::cast::<u32x16, f32x16>;
    for p in 0..n {
        let x = x0 + p;
        let dst: &mut [u8; FEATURES] = (&mut out[p * FEATURES..(p + 1) * FEATURES]).try_into().expect("one pixel");
        let lc = u32x16::splat(left.census[row + x]);
        let lu = f32x16::splat(left.yuv[(row + x) * 3 + 1]);
        let lv = f32x16::splat(left.yuv[(row + x) * 3 + 2]);
        // The block of 16 disparities from d0 against right pixels x − d0 − l.
        let mut block = |d0: usize, rc: u32x16, ru: u32x16, rv: u32x16| {
            let hamming = cost::popcount(lc ^ rc);
            store_saturated(bytemuck::cast(hamming), &mut dst[d0..d0 + 16]);
            store_saturated(round_even((lu - f(ru)).abs() * inv[0]), &mut dst[DISPARITIES + d0..][..16]);
            store_saturated(round_even((lv - f(rv)).abs() * inv[1]), &mut dst[2 * DISPARITIES + d0..][..16]);
        };
        if x >= DISPARITIES - 1 {
            // Every disparity matches inside the row: right pixels x − 127 ..= x
            // are one run of the reversed row, so the blocks need no branch (and
            // the fixed lengths let the bounds checks go).
            let at = width - 1 - x;
            fn run(r: &[u32], at: usize) -> &[u32; DISPARITIES] {
                r[at..at + DISPARITIES].try_into().expect("128 columns")
            }
            let (rc, ru, rv) = (run(rev_census, at), run(rev_u, at), run(rev_v, at));
            let lanes =
                |r: &[u32; DISPARITIES], d0: usize| u32x16::from(<[u32; 16]>::try_from(&r[d0..d0 + 16]).expect("16"));
            for d0 in (0..DISPARITIES).step_by(16) {
                block(d0, lanes(rc, d0), lanes(ru, d0), lanes(rv, d0));
            }
            continue;
        }
        // Disparities 0 ..= x match inside the row, x + 1 .. 128 are clamped.
        let inside = x + 1;
        for d0 in (0..inside).step_by(16) {
            let at = width - 1 - x + d0;
            // Lanes past `inside` read nothing and are overwritten below.
            let load = |r: &[u32]| load_first(r, at, inside - d0);
            block(d0, load(rev_census), load(rev_u), load(rev_v));
        }
        let clamped = clamped.as_ref().expect("a tile with pixels x < 127 has the clamped costs");
        for kind in 0..3 {
            let span = kind * DISPARITIES + inside..(kind + 1) * DISPARITIES;
            dst[span.clone()].copy_from_slice(&clamped[span]);
        }
    }
}

/// The raw costs at disparities `d ≥ first` of a pixel `x < d` (which do not
/// depend on `x`): `[kind][d]`, by the reference's rule; a tile from `x0`
/// needs `first = x0 + 1` (the entries below stay zero).
fn clamped_costs(left: &CostSide, right: &CostSide, row: usize, width: usize, first: usize) -> [u8; FEATURES] {
    let mut costs = [0u8; FEATURES];
    // Pixel x = 0 < d stands for every x < d (first ≥ 1: d = 0 is never clamped).
    for d in first..DISPARITIES {
        let (l, r) = match_columns(0, d, width);
        let (l, r) = (row + l, row + r);
        costs[d] = (left.census[l] ^ right.census[r]).count_ones() as u8;
        costs[DISPARITIES + d] = quantise((left.yuv[l * 3 + 1] - right.yuv[r * 3 + 1]).abs(), 1);
        costs[2 * DISPARITIES + d] = quantise((left.yuv[l * 3 + 2] - right.yuv[r * 3 + 2]).abs(), 2);
    }
    costs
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

/// Stores 16 lanes as bytes, saturating at 255 (`vpmovusdb` with AVX-512):
/// Hamming counts (≤ 32) as they are, and for the rounded |ΔU|, |ΔV| the
/// reference's `min(255, ·)`. Lanes are read as unsigned, so a NaN or an
/// out-of-range product — which `vcvtps2dq` turns into `i32::MIN` — also
/// stores 255, as the reference's `min` does.
#[inline(always)]
fn store_saturated(v: wide::i32x16, dst: &mut [u8]) {
    let dst: &mut [u8; 16] = dst.try_into().expect("16 bytes");
    #[cfg(all(target_arch = "x86_64", target_feature = "avx512f"))]
    {
        use std::arch::x86_64::{__m128i, __m512i, _mm512_cvtusepi32_epi8};
        // SAFETY: avx512f is enabled at compile time (cfg); i32x16 and __m512i
        // are both 64 plain bytes, and __m128i and [u8; 16] 16.
        unsafe {
            let packed: __m128i = _mm512_cvtusepi32_epi8(std::mem::transmute::<wide::i32x16, __m512i>(v));
            *dst = std::mem::transmute::<__m128i, [u8; 16]>(packed);
        }
    }
    #[cfg(not(all(target_arch = "x86_64", target_feature = "avx512f")))]
    for (d, l) in dst.iter_mut().zip(v.to_array()) {
        *d = (l as u32).min(255) as u8;
    }
}

// ---- enc0 ------------------------------------------------------------------

fn check_enc0(raw: &[u8], pixels: usize) {
    assert!(raw.len() >= pixels.div_ceil(JOB_PIXELS) * JOB_PIXELS * FEATURES, "raw costs in whole 32-pixel jobs");
}

/// Reference of [`enc0_int8`]: integer sums per limb, then the fp32 combination.
/// `raw` holds `pixels` rounded up to 32 (the rows past `pixels` are not read).
pub fn enc0_int8_reference(raw: &[u8], pixels: usize, w: &Enc0Int8, out: &mut [f32]) {
    check_enc0(raw, pixels);
    assert_eq!(out.len(), pixels * w.cout, "output size");
    let cout = w.cout;
    for p in 0..pixels {
        for o in 0..cout {
            let (mut hi, mut lo) = (0i32, 0i32);
            for i in 0..FEATURES {
                let x = i32::from(raw[p * FEATURES + i]);
                hi += x * i32::from(w.high[i * cout + o]);
                lo += x * i32::from(w.low[i * cout + o]);
            }
            let value = w.bias[o] + w.scales[o] * (128 * hi + lo) as f32;
            out[p * cout + o] = value.max(0.0);
        }
    }
}

/// enc0 on AMX-INT8 (`tdpbusd`, u8 costs × s8 weights), ReLU fused. The raw
/// costs are the A tiles as they are (384 bytes a pixel), so nothing is staged.
/// Per 32-pixel job and output block, four int32 tiles (two pixel halves × two
/// limbs) accumulate all six K steps, then are combined, scaled and stored.
pub fn enc0_int8(raw: &[u8], pixels: usize, w: &Enc0Int8, out: &mut [f32]) {
    check_enc0(raw, pixels);
    assert_eq!(out.len(), pixels * w.cout, "output size");
    let cout = w.cout;
    enc0_tiles(raw, pixels, w, |p, co, v| {
        let n = (cout - co).min(LANES);
        if n == LANES {
            let dst: &mut [f32; 16] = (&mut out[p * cout + co..][..LANES]).try_into().expect("16");
            *dst = v.to_array();
        } else {
            out[p * cout + co..p * cout + co + n].copy_from_slice(&v.to_array()[..n]);
        }
    });
}

/// As [`enc0_int8`], into the staged input of enc1 (bf16, see
/// [`super::layout::staged_flat_len`]; padding channels and pixels zero).
pub fn enc0_int8_staged(raw: &[u8], pixels: usize, w: &Enc0Int8, out: &mut [u16]) {
    let cout = w.cout;
    check_enc0(raw, pixels);
    assert_eq!(out.len(), super::layout::staged_flat_len(pixels, cout), "staged output size");
    super::layout::zero_flat_padding(out, pixels, cout);
    let padded = super::padded_channels(cout);
    enc0_tiles(raw, pixels, w, |p, co, v| {
        let (n, at) = ((cout - co).min(LANES), p * padded + co);
        if n == LANES {
            round16(v, &mut out[at..at + LANES]);
        } else {
            round_run(&v.to_array()[..n], &mut out[at..at + n]);
        }
    });
}

/// Reference of [`enc0_int8_staged`]: the reference's outputs rounded to bf16.
pub fn enc0_int8_staged_reference(raw: &[u8], pixels: usize, w: &Enc0Int8, out: &mut [u16]) {
    let mut fp32 = vec![0.0; pixels * w.cout];
    enc0_int8_reference(raw, pixels, w, &mut fp32);
    super::layout::StagedLayout::Flat.stage(&fp32, w.cout, out);
}

/// The tiles of [`enc0_int8`], each finished (ReLU'd) 16-output group of a
/// pixel handed to `store(pixel, first output, values)`.
fn enc0_tiles(raw: &[u8], pixels: usize, w: &Enc0Int8, mut store: impl FnMut(usize, usize, f32x16)) {
    let blocks = w.padded() / LANES;
    assert_eq!(w.tiles.len(), blocks * STEPS * 2 * B_TILE, "packed tiles");
    let jobs = pixels.div_ceil(JOB_PIXELS);
    let scope = TileScope::begin();
    // One block's int32 tiles: [high, low] × [pixels 0..16, 16..32].
    let mut acc = OnCacheLine([[0i32; 256]; 4]);
    // The epilogue of each block runs while the tile unit accumulates the
    // next one: block (job, b)'s products are issued, then the previous
    // block's stored sums are finished, then this block's tiles stored.
    let mut previous = None;
    for job in 0..jobs {
        let a = raw[job * JOB_PIXELS * FEATURES..].as_ptr();
        for b in 0..blocks {
            // SAFETY: the scope configures 16 × 64-byte tiles; A rows are
            // `raw[(32·job + r)·384 + 64·s ..][..64]`, r < 32, s < 6, inside `raw`
            // (checked: whole jobs); B tiles are 1 KB at `((b·6 + s)·2 + limb)·1024`,
            // b < blocks (length asserted).
            unsafe { accumulate_block(&scope, a, w, b) };
            if let Some((pj, pb)) = previous {
                finish_block(&acc.0, w, pixels, pj, pb, &mut store);
            }
            // SAFETY: the scope is live and the tiles hold this block's sums;
            // the stores fill `acc`'s four 1 KB arrays.
            unsafe { store_block(&scope, &mut acc.0) };
            previous = Some((job, b));
        }
    }
    if let Some((pj, pb)) = previous {
        finish_block(&acc.0, w, pixels, pj, pb, &mut store);
    }
}

/// The epilogue of block `b` of job `job` from its stored sums: the limbs
/// combined, scaled, biased and ReLU'd, each pixel's 16 outputs to `store`.
#[inline(always)]
fn finish_block(
    acc: &[[i32; 256]; 4],
    w: &Enc0Int8,
    pixels: usize,
    job: usize,
    b: usize,
    store: &mut impl FnMut(usize, usize, f32x16),
) {
    let lanes = |v: &[f32], at: usize| f32x16::from(<[f32; 16]>::try_from(&v[at..at + LANES]).expect("16 lanes"));
    let job_pixels = (pixels - job * JOB_PIXELS).min(JOB_PIXELS);
    let sigma = lanes(&w.scales, b * LANES);
    let bias = lanes(&w.bias, b * LANES);
    for p in 0..job_pixels {
        let (half, r) = (p / 16, p % 16);
        let row = |t: &[i32; 256]| wide::i32x16::from(<[i32; 16]>::try_from(&t[r * LANES..][..LANES]).expect("16"));
        let sum = (row(&acc[half]) << 7) + row(&acc[2 + half]);
        // b' + σ·acc: multiply, then add — the reference's roundings.
        let v = bias + sigma * f32x16::from_i32x16(sum);
        store(job * JOB_PIXELS + p, b * LANES, v.max(f32x16::ZERO));
    }
}

/// Output block `b` of one job: tiles 0, 1 (high limb) and 2, 3 (low limb)
/// over pixels 0..16 and 16..32, all six K steps (A in tiles 4, 5; B in 6, 7).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn accumulate_block(_tiles: &TileScope, a: *const u8, w: &Enc0Int8, b: usize) {
    use super::tiles::tile;
    // SAFETY: the caller's contract (see `enc0_tiles`).
    unsafe {
        let bt = w.tiles.as_ptr().add(b * STEPS * 2 * B_TILE);
        tile!(zero 0);
        tile!(zero 1);
        tile!(zero 2);
        tile!(zero 3);
        for s in 0..STEPS {
            let pa = a.add(s * BYTES_PER_STEP);
            tile!(load 4, pa, FEATURES);
            tile!(load 5, pa.add(16 * FEATURES), FEATURES);
            tile!(load 6, bt.add(s * 2 * B_TILE), 64usize);
            tile!(load 7, bt.add((s * 2 + 1) * B_TILE), 64usize);
            tile!(u8s8 0 += 4 * 6);
            tile!(u8s8 1 += 5 * 6);
            tile!(u8s8 2 += 4 * 7);
            tile!(u8s8 3 += 5 * 7);
        }
    }
}

/// Stores accumulators 0..4 of [`accumulate_block`] into `acc`.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn store_block(_tiles: &TileScope, acc: &mut [[i32; 256]; 4]) {
    use super::tiles::tile;
    // SAFETY: the caller holds the scope; each array is 16 rows × 64 bytes.
    unsafe {
        tile!(store 0, acc[0].as_mut_ptr(), 64usize);
        tile!(store 1, acc[1].as_mut_ptr(), 64usize);
        tile!(store 2, acc[2].as_mut_ptr(), 64usize);
        tile!(store 3, acc[3].as_mut_ptr(), 64usize);
    }
}

#[cfg(not(target_arch = "x86_64"))]
unsafe fn accumulate_block(_tiles: &TileScope, _a: *const u8, _w: &Enc0Int8, _b: usize) {
    unreachable!("TileScope::begin refuses to start without AMX")
}

#[cfg(not(target_arch = "x86_64"))]
unsafe fn store_block(_tiles: &TileScope, _acc: &mut [[i32; 256]; 4]) {
    unreachable!("TileScope::begin refuses to start without AMX")
}
