//! 3×3 convolution by Winograd's F(2, 3) along each row, with the transformed
//! inputs and weights in bf16 and fp32 sums (`vdpbf16ps`, AVX512-BF16): the
//! `avx512-bf16` tier's 3×3 layers (docs/fast-path.md).
//!
//! Why F(2, 3) and not the exact path's F(4, 3): bf16 keeps 8 bits of a value,
//! and F(4, 3)'s transforms (×4, ×5, ×8, 1/24) amplify that rounding — tried
//! on the shared pairs (emulated) it moved KITTI D1 by +0.17 pp. F(2, 3)'s transforms are
//! sums and differences of two values (`Bᵀ`, `Aᵀ` hold 0 and ±1; `G` ½), so
//! the error stays near a direct bf16 convolution's. Four products for two
//! outputs of a row of taps, where the direct kernel does six, and `vdpbf16ps`
//! makes two products a lane where an FMA makes one: 1.5× fewer instructions
//! than the fp32 F(4, 3) kernel.
//!
//! The maths: two outputs `x = 2q, 2q+1` read `d_j = in[2q − 1 + j]`, `j < 4`;
//! `V = Bᵀd = [d0 − d2, d1 + d2, d2 − d1, d1 − d3]`, `U = G g =
//! [g0, (g0 + g1 + g2)/2, (g0 − g1 + g2)/2, g2]`, `M_c = Σ_{ty, ci} V_c · U_c`
//! (fp32 sums of bf16 products), `out = [(M0 + M1) + M2, (M1 − M2) − M3] + 2b`
//! and the epilogue. Only columns are transformed; rows of taps are summed
//! directly, so an output's arithmetic does not depend on the rows a call gets.
//!
//! Rounding: `V` to nearest even (`vcvtneps2bf16`; subnormals to zero); `U`
//! likewise, except `U_1`, whose input `d1 + d2` has twice the mean of a
//! non-negative map: it rounds up or down so that the errors cancel on the
//! calibration's input means ([`ConvWeights::pack_winograd_bf16`]), the drift
//! that the AMX tier's bf16 weights cancel the same way. With nearest rounding
//! everywhere Tsukuba's D1 moved −0.35 pp (emulated); balanced, the tier moves
//! it by less than ±0.3 pp (docs/PERFORMANCE.md).
//!
//! Order of the sums (the reference follows it, so the two agree bit for bit):
//! per component, chunks of 32 input channels, then rows of taps, then channel
//! pairs; a pair adds its odd channel's product, then its even one's (what
//! `vdpbf16ps` does, each step rounded, subnormals flushed).

use crate::amx::{bf16_to_f32, f32_to_bf16};
use crate::conv3x3::check;
use crate::winograd::tap_rows;
use crate::{Concat, ConvWeights, Epilogue, LANES};

/// Transformed values per pair of outputs.
const COMPONENTS: usize = 4;
/// Input channels a ring chunk holds (16 bf16 pairs: one 32-bit broadcast each).
const CHUNK: usize = 32;
/// Output blocks of 16 channels a panel (a register tile) spans.
const PANEL_BLOCKS: usize = 4;
/// bf16 values of the transformed-row ring (3 rows × 4 components × pairs ×
/// channels, 46 KB on the stack): layers whose ring would not fit run the fp32
/// kernels. The largest that fit: 12 pairs × 160 channels (u4_2).
const RING: usize = 3 * COMPONENTS * 12 * 160;

/// Column pairs of a register tile of `blocks` blocks (≤ 24 accumulators).
const fn tile_pairs(blocks: usize) -> usize {
    match blocks {
        4 => 6,
        3 => 8,
        _ => 12,
    }
}

/// bf16 values of one ring row for tiles of `pairs` pairs and `cin` channels.
fn ring_row(pairs: usize, cin: usize) -> usize {
    cin.div_ceil(CHUNK) * COMPONENTS * pairs * CHUNK
}

/// Whether a layer gets a bf16 F(2, 3) form: a 3×3 layer whose widest tile's ring fits.
pub fn fits(w: &ConvWeights) -> bool {
    let blocks = w.cout.div_ceil(LANES);
    let narrowest = match blocks % PANEL_BLOCKS {
        0 => PANEL_BLOCKS,
        rest => rest,
    };
    (w.kh, w.kw) == (3, 3) && 3 * ring_row(tile_pairs(narrowest), w.cin) <= RING
}

/// Position of `U[ty][c][pair][output]` in the packed form: panels of up to
/// four blocks, each `[ty][c][pair][block in panel][16 outputs][2 channels]`.
fn packed_at(cin: usize, cout: usize, ty: usize, c: usize, pair: usize, co: usize) -> usize {
    let blocks = cout.div_ceil(LANES);
    let (b, lane) = (co / LANES, co % LANES);
    let (b0, nb) = (b / PANEL_BLOCKS * PANEL_BLOCKS, (blocks - b / PANEL_BLOCKS * PANEL_BLOCKS).min(PANEL_BLOCKS));
    let pairs = cin.div_ceil(2);
    b0 * 3 * COMPONENTS * pairs * 2 * LANES
        + ((((ty * COMPONENTS + c) * pairs + pair) * nb + (b - b0)) * LANES + lane) * 2
}

impl ConvWeights {
    /// Packs the bf16 F(2, 3) form of a 3×3 layer that [`fits`] (from `hwio`,
    /// so before [`ConvWeights::drop_reference_layout`]); `input_means`, one
    /// per input channel, balances `U_1`'s rounding (module docs), `None`
    /// rounds it to nearest. Other layers get none.
    pub fn pack_winograd_bf16(&mut self, input_means: Option<&[f64]>) {
        if !fits(self) {
            return;
        }
        assert!(!self.hwio.is_empty(), "pack_winograd_bf16 needs the HWIO weights");
        let (cin, cout) = (self.cin, self.cout);
        if let Some(m) = input_means {
            assert_eq!(m.len(), cin, "one mean per input channel");
        }
        let mut packed = vec![0u16; cout.div_ceil(LANES) * LANES * 3 * COMPONENTS * cin.div_ceil(2) * 2];
        for co in 0..cout {
            for ty in 0..3 {
                let mut residual = 0.0f64;
                for ci in 0..cin {
                    let g = |tx: usize| f64::from(self.hwio[((ty * 3 + tx) * cin + ci) * cout + co]);
                    let u = [g(0), 0.5 * (g(0) + g(1) + g(2)), 0.5 * (g(0) - g(1) + g(2)), g(2)].map(|v| v as f32);
                    for (c, &v) in u.iter().enumerate() {
                        let mut h = f32_to_bf16(v);
                        if let (1, Some(m)) = (c, input_means) {
                            let nearest = bf16_to_f32(h);
                            let other = crate::amx::conv::other_bf16_neighbour(v, nearest);
                            let error = |r: f32| (f64::from(r) - f64::from(v)) * 2.0 * m[ci];
                            if (residual + error(other)).abs() < (residual + error(nearest)).abs() {
                                h = f32_to_bf16(other);
                            }
                            residual += error(bf16_to_f32(h));
                        }
                        packed[packed_at(cin, cout, ty, c, ci / 2, co) + ci % 2] = h;
                    }
                }
            }
        }
        self.winograd_bf16 = packed;
    }

    /// Whether [`ConvWeights::pack_winograd_bf16`] gave this layer a bf16 form.
    pub fn has_winograd_bf16(&self) -> bool {
        !self.winograd_bf16.is_empty()
    }
}

/// Whether this CPU runs [`conv3x3_winograd_bf16`].
pub fn available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        is_x86_feature_detected!("avx512f")
            && is_x86_feature_detected!("avx512bw")
            && is_x86_feature_detected!("avx512vl")
            && is_x86_feature_detected!("avx512bf16")
    }
    #[cfg(not(target_arch = "x86_64"))]
    false
}

/// `x` with a subnormal flushed to a zero of its sign, as `vdpbf16ps` does.
fn flushed(x: f32) -> f32 {
    if x.is_subnormal() { 0.0f32.copysign(x) } else { x }
}

/// `acc + Σ` over a channel pair, odd channel first: one `vdpbf16ps` lane.
fn dot_pair(acc: f32, v: [u16; 2], u: [u16; 2]) -> f32 {
    let odd = flushed(bf16_to_f32(v[1]).mul_add(bf16_to_f32(u[1]), acc));
    flushed(bf16_to_f32(v[0]).mul_add(bf16_to_f32(u[0]), odd))
}

/// Scalar oracle of [`conv3x3_winograd_bf16`], bit for bit (layers without a
/// bf16 form: [`crate::conv3x3::conv3x3_reference`]).
pub fn conv3x3_winograd_bf16_reference(
    src: Concat,
    height: usize,
    width: usize,
    w: &ConvWeights,
    epilogue: Epilogue,
    out_rows: &mut [f32],
    row0: usize,
) {
    if !w.has_winograd_bf16() {
        return crate::conv3x3::conv3x3_reference(src, height, width, w, epilogue, out_rows, row0);
    }
    let rows = check(&src, height, width, w, out_rows, row0);
    let (cin, cout) = (w.cin, w.cout);
    let input = |y: usize, x: isize, ci: usize| {
        if x < 0 || x >= width as isize { 0.0 } else { src.at(y * width + x as usize, ci) }
    };
    // V of row y, pair q, channel ci (the channel past an odd cin is zero).
    let v = |y: usize, q: usize, ci: usize| -> [u16; COMPONENTS] {
        if ci >= cin {
            return [0; COMPONENTS];
        }
        let d: [f32; 4] = std::array::from_fn(|j| input(y, 2 * q as isize - 1 + j as isize, ci));
        [d[0] - d[2], d[1] + d[2], d[2] - d[1], d[1] - d[3]].map(f32_to_bf16)
    };
    let u =
        |ty: usize, c: usize, ci: usize, co: usize| w.winograd_bf16[packed_at(cin, cout, ty, c, ci / 2, co) + ci % 2];
    for r in 0..rows {
        let y = row0 + r;
        for q in 0..width.div_ceil(2) {
            for co in 0..cout {
                let mut m = [0.0f32; COMPONENTS];
                for (c, mc) in m.iter_mut().enumerate() {
                    for c0 in (0..cin).step_by(CHUNK) {
                        for ty in tap_rows(y, height) {
                            let sy = y + ty - 1;
                            for ci in (c0..(c0 + CHUNK).min(cin)).step_by(2) {
                                let (a, b) = (v(sy, q, ci), v(sy, q, ci + 1));
                                *mc = dot_pair(*mc, [a[c], b[c]], [u(ty, c, ci, co), u(ty, c, ci + 1, co)]);
                            }
                        }
                    }
                }
                let outputs = [(m[0] + m[1]) + m[2], (m[1] - m[2]) - m[3]];
                for (i, &o) in outputs.iter().enumerate() {
                    let x = 2 * q + i;
                    if x < width {
                        out_rows[(r * width + x) * cout + co] = epilogue.apply(o + w.packed_bias2[co]);
                    }
                }
            }
        }
    }
}

/// The SIMD kernel (module docs): for each panel of up to four output blocks
/// and each column of pairs (a tile), it walks down the rows, transforming
/// each input row once into a three-row ring, then per output row one GEMM a
/// component and the output transform. Layers without a bf16 form run the
/// exact path's [`crate::winograd::conv3x3_winograd`]. Panics if the CPU
/// lacks AVX512-BF16 ([`available`]).
pub fn conv3x3_winograd_bf16(
    src: Concat,
    height: usize,
    width: usize,
    w: &ConvWeights,
    epilogue: Epilogue,
    out_rows: &mut [f32],
    row0: usize,
) {
    if !w.has_winograd_bf16() {
        return crate::winograd::conv3x3_winograd(src, height, width, w, epilogue, out_rows, row0);
    }
    assert!(available(), "conv3x3_winograd_bf16 needs AVX512-BF16");
    let rows = check(&src, height, width, w, out_rows, row0);
    #[cfg(target_arch = "x86_64")]
    // SAFETY: the features the kernel is compiled for were detected above.
    unsafe {
        x86::conv(&src, height, width, w, epilogue, out_rows, row0, rows)
    };
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (rows, epilogue);
}

/// Creates this thread's ring (the table's `reserve_scratch`: run on every
/// worker thread after a first frame, so that no later frame allocates it).
pub fn reserve_scratch() {
    #[cfg(target_arch = "x86_64")]
    x86::RING_BUF.with(|_| ());
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::{CHUNK, COMPONENTS, PANEL_BLOCKS, RING, packed_at, ring_row, tile_pairs};
    use crate::winograd::tap_rows;
    use crate::{Concat, ConvWeights, Epilogue, LANES};
    use std::arch::x86_64::*;

    struct Job<'a> {
        src: &'a Concat<'a>,
        height: usize,
        width: usize,
        w: &'a ConvWeights,
        epilogue: Epilogue,
        row0: usize,
        rows: usize,
    }

    #[allow(clippy::too_many_arguments)]
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512bf16")]
    pub(super) fn conv(
        src: &Concat,
        height: usize,
        width: usize,
        w: &ConvWeights,
        epilogue: Epilogue,
        out_rows: &mut [f32],
        row0: usize,
        rows: usize,
    ) {
        let job = Job { src, height, width, w, epilogue, row0, rows };
        RING_BUF.with(|ring| {
            let mut ring = ring.borrow_mut();
            let ring: &mut [u16; RING] = (&mut ring[..]).try_into().expect("RING values");
            let blocks = w.cout.div_ceil(LANES);
            for b0 in (0..blocks).step_by(PANEL_BLOCKS) {
                match (blocks - b0).min(PANEL_BLOCKS) {
                    4 => job.panel::<{ tile_pairs(4) }, 4>(b0, out_rows, ring),
                    3 => job.panel::<{ tile_pairs(3) }, 3>(b0, out_rows, ring),
                    2 => job.panel::<{ tile_pairs(2) }, 2>(b0, out_rows, ring),
                    _ => job.panel::<{ tile_pairs(1) }, 1>(b0, out_rows, ring),
                }
            }
        })
    }

    thread_local! {
        /// Each thread's ring, allocated by its first call and reused: on the
        /// stack the 46 KB array was zeroed every call (`memset` took 3 % of
        /// the samples on 4-row maps, as the streamed bands are). Every value
        /// the kernel reads is written first (a slot is filled before it is held).
        /// On a cache line, so that no 64-byte access splits across two.
        pub(super) static RING_BUF: std::cell::RefCell<crate::AlignedBuf<u16>> =
            std::cell::RefCell::new(crate::AlignedBuf::zeroed(RING));
    }

    impl Job<'_> {
        #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512bf16")]
        fn panel<const P: usize, const NB: usize>(&self, b0: usize, out_rows: &mut [f32], ring: &mut [u16; RING]) {
            let (width, cin, cout) = (self.width, self.w.cin, self.w.cout);
            let slot_len = ring_row(P, cin);
            assert!(3 * slot_len <= RING, "the layer fits the ring (fits)");
            let row_len = width * cout;
            let weights = &self.w.winograd_bf16;
            let pairs = cin.div_ceil(2);
            for q0 in (0..width.div_ceil(2)).step_by(P) {
                let mut held = [usize::MAX; 3];
                for r in 0..self.rows {
                    let y = self.row0 + r;
                    let taps = tap_rows(y, self.height);
                    for ty in taps.clone() {
                        let sy = y + ty - 1;
                        if held[sy % 3] != sy {
                            self.transform(sy, q0, P, &mut ring[sy % 3 * slot_len..(sy % 3 + 1) * slot_len]);
                            held[sy % 3] = sy;
                        }
                    }
                    let mut m = [[[_mm512_setzero_ps(); NB]; P]; COMPONENTS];
                    for (c, mc) in m.iter_mut().enumerate() {
                        let mut acc = [[_mm512_setzero_ps(); NB]; P];
                        for c0 in (0..cin).step_by(CHUNK) {
                            let chunk_pairs = (cin - c0).min(CHUNK).div_ceil(2);
                            for ty in taps.clone() {
                                let base = (y + ty - 1) % 3 * slot_len + (c0 / CHUNK * COMPONENTS + c) * P * CHUNK;
                                let first = packed_at(cin, cout, ty, c, c0 / 2, b0 * LANES);
                                // Bounds of the loop below, once: the last pixel's last
                                // pair, and the last pair's last block of weights.
                                assert!(base + ((P - 1) * CHUNK + 2 * chunk_pairs) <= ring.len());
                                assert!(first + ((chunk_pairs - 1) * NB + NB) * 2 * LANES <= weights.len());
                                assert!(c0 / 2 + chunk_pairs <= pairs);
                                let (x, wp) = (ring.as_ptr(), weights.as_ptr());
                                for j in 0..chunk_pairs {
                                    // SAFETY: `first + (j·NB + b)·32 + 31` and
                                    // `base + p·32 + 2j + 1` are inside the slices
                                    // (asserted above for the largest j, b, p).
                                    unsafe {
                                        // __m512i and __m512bh are the same 64 bytes.
                                        let wv: [__m512bh; NB] = std::array::from_fn(|b| {
                                            let at = wp.add(first + (j * NB + b) * 2 * LANES);
                                            std::mem::transmute(_mm512_loadu_si512(at as *const __m512i))
                                        });
                                        for (p, row) in acc.iter_mut().enumerate() {
                                            let pair = (x.add(base + p * CHUNK + 2 * j) as *const i32).read_unaligned();
                                            let xv: __m512bh = std::mem::transmute(_mm512_set1_epi32(pair));
                                            for (a, &wb) in row.iter_mut().zip(wv.iter()) {
                                                *a = _mm512_dpbf16_ps(*a, xv, wb);
                                            }
                                        }
                                    }
                                }
                            }
                        }
                        *mc = acc;
                    }
                    self.finish::<P, NB>(&m, q0, b0, &mut out_rows[r * row_len..(r + 1) * row_len]);
                }
            }
        }

        /// The output transform, bias and epilogue of a tile's pairs.
        #[allow(clippy::needless_range_loop)] // p and j index the four components at once
        #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512bf16")]
        fn finish<const P: usize, const NB: usize>(
            &self,
            m: &[[[__m512; NB]; P]; COMPONENTS],
            q0: usize,
            b0: usize,
            out_row: &mut [f32],
        ) {
            let (width, cout) = (self.width, self.w.cout);
            for p in 0..P {
                let x0 = (q0 + p) * 2;
                if x0 >= width {
                    break;
                }
                for j in 0..NB {
                    let co = (b0 + j) * LANES;
                    let lanes = (cout - co).min(LANES);
                    let mask = ((1u32 << lanes) - 1) as u16;
                    // SAFETY: `packed_bias2` holds whole blocks, so 16 floats from `co`.
                    let bias = unsafe { _mm512_maskz_loadu_ps(mask, self.w.packed_bias2[co..co + LANES].as_ptr()) };
                    let [m0, m1, m2, m3] = [m[0][p][j], m[1][p][j], m[2][p][j], m[3][p][j]];
                    let outputs = [_mm512_add_ps(_mm512_add_ps(m0, m1), m2), _mm512_sub_ps(_mm512_sub_ps(m1, m2), m3)];
                    for (i, &v) in outputs.iter().enumerate().take(width - x0) {
                        let sum = _mm512_add_ps(v, bias);
                        let value = match self.epilogue {
                            Epilogue::Relu => _mm512_max_ps(sum, _mm512_setzero_ps()),
                            Epilogue::Linear => sum,
                            Epilogue::ReluAfterOffset(o) => {
                                _mm512_max_ps(_mm512_add_ps(sum, _mm512_set1_ps(o)), _mm512_setzero_ps())
                            }
                        };
                        let at = (x0 + i) * cout + co;
                        assert!(at + lanes <= out_row.len());
                        // SAFETY: the mask covers `lanes` floats from `at`, inside the row.
                        unsafe { _mm512_mask_storeu_ps(out_row.as_mut_ptr().add(at), mask, value) };
                    }
                }
            }
        }

        /// `Bᵀ d` in bf16 for pairs `q0 .. q0 + pairs` of input row `y`, every
        /// channel, into `slot[chunk][c][pair][channel % 32]`.
        #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512bf16")]
        fn transform(&self, y: usize, q0: usize, pairs: usize, slot: &mut [u16]) {
            let (src, width, cin) = (self.src, self.width, self.w.cin);
            let maps = [(src.first, 0, src.first_channels), (src.second, src.first_channels, src.second_channels)];
            for (data, offset, count) in maps {
                if count == 0 {
                    continue;
                }
                let row = &data[y * width * count..(y + 1) * width * count];
                let mut ch = offset;
                while ch < offset + count {
                    let lanes = (offset + count - ch).min(LANES).min(CHUNK - ch % CHUNK);
                    let mask = ((1u32 << lanes) - 1) as u16;
                    let column = ch - offset;
                    let at = ch / CHUNK * COMPONENTS * pairs * CHUNK + ch % CHUNK;
                    let load = |x: isize| {
                        if x >= 0 && x < width as isize {
                            let from = x as usize * count + column;
                            assert!(from + lanes <= row.len());
                            // SAFETY: the mask reads `lanes` floats from `from`, inside the row.
                            unsafe { _mm512_maskz_loadu_ps(mask, row.as_ptr().add(from)) }
                        } else {
                            _mm512_setzero_ps()
                        }
                    };
                    // Pair p reads pixels 2(q0 + p) − 1 … + 2: two of them are the last pair's.
                    let first = 2 * q0 as isize - 1;
                    let mut carried = [load(first), load(first + 1)];
                    for p in 0..pairs {
                        let x0 = first + 2 * p as isize;
                        let d = [carried[0], carried[1], load(x0 + 2), load(x0 + 3)];
                        carried = [d[2], d[3]];
                        let v = [
                            _mm512_sub_ps(d[0], d[2]),
                            _mm512_add_ps(d[1], d[2]),
                            _mm512_sub_ps(d[2], d[1]),
                            _mm512_sub_ps(d[1], d[3]),
                        ];
                        for (c, &vc) in v.iter().enumerate() {
                            let to = at + (c * pairs + p) * CHUNK;
                            assert!(to + lanes <= slot.len());
                            // SAFETY: __m256bh and __m256i are the same 32 bytes.
                            let h: __m256i = unsafe { std::mem::transmute(_mm512_cvtneps_pbh(vc)) };
                            // SAFETY: the mask writes `lanes` values from `to`, inside the slot.
                            unsafe { _mm256_mask_storeu_epi16(slot.as_mut_ptr().add(to) as *mut i16, mask, h) };
                        }
                    }
                    ch += lanes;
                }
            }
            if cin % 2 == 1 {
                // The kernel reads whole pairs: the channel past an odd cin is zero.
                let at = cin / CHUNK * COMPONENTS * pairs * CHUNK + cin % CHUNK;
                for cp in 0..COMPONENTS * pairs {
                    slot[at + cp * CHUNK] = 0;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Balanced rounding keeps each (output, row of taps)'s drift on the means,
    /// `Σ_ci (U₁ − ū₁) · 2·m_ci`, within one rounding step's worth, where
    /// nearest rounding lets it grow with the channel count.
    #[test]
    fn balanced_rounding_cancels_the_drift_on_the_means() {
        let (cin, cout) = (64, 16);
        let hwio: Vec<f32> = (0..9 * cin * cout).map(|i| ((i * 7919 % 1000) as f32 / 1000.0 - 0.3) * 0.37).collect();
        let means: Vec<f64> = (0..cin).map(|i| 0.5 + (i % 3) as f64).collect();
        let drift = |balanced: bool| {
            let mut w = ConvWeights::new(3, 3, cin, cout, &hwio, &vec![0.0; cout]);
            w.pack_winograd_bf16(balanced.then_some(&means[..]));
            let mut worst = 0.0f64;
            for co in 0..cout {
                for ty in 0..3 {
                    let mut sum = 0.0f64;
                    for ci in 0..cin {
                        let g = |tx: usize| f64::from(hwio[((ty * 3 + tx) * cin + ci) * cout + co]);
                        let exact = f64::from((0.5 * (g(0) + g(1) + g(2))) as f32);
                        let rounded =
                            f64::from(bf16_to_f32(w.winograd_bf16[packed_at(cin, cout, ty, 1, ci / 2, co) + ci % 2]));
                        sum += (rounded - exact) * 2.0 * means[ci];
                    }
                    worst = worst.max(sum.abs());
                }
            }
            worst
        };
        // One bf16 step of the largest |U₁| (< 0.6) times the largest 2·mean (5): 0.6 · 2⁻⁸ · 5.
        let step = 0.6 * 5.0 / 256.0;
        let (balanced, nearest) = (drift(true), drift(false));
        assert!(balanced <= step, "balanced drift {balanced} > {step}");
        assert!(nearest > 2.0 * balanced, "nearest {nearest} vs balanced {balanced}: the test data must show a drift");
    }
}
