//! 3×3 convolution by Winograd's minimal filtering F(4, 3) along each row:
//! the exact path's 3×3 layers with half the multiply-adds of [`crate::conv3x3`].
//!
//! Contract: [`crate::conv3x3::conv3x3_reference`]'s (same signature, same
//! zero padding, bias and epilogue), in a different order of operations, so
//! results agree to rounding (a few ulps of the dot product; proptest bounds
//! it), not bit for bit. Runs on the weights' Winograd form
//! ([`ConvWeights::pack_winograd`]); weights without one go to the direct kernel.
//!
//! The maths (Lavin & Gray, "Fast Algorithms for Convolutional Neural
//! Networks", 2016): four outputs `x = 4q … 4q+3` of a row of taps read six
//! inputs `d_j = in[4q − 1 + j]`; with `Bᵀ` (6 × 6), `G` (6 × 3) and `Aᵀ` (4 × 6)
//! below, `out[4q + i] = Σ_c Aᵀ[i][c] · Σ_{ty, ci} (Bᵀ d)_c · (G g)_c`, where the
//! inner sum is a GEMM over input channels and the three rows of taps — 6
//! multiply-adds for 4 outputs where the direct kernel does 12. Only the
//! columns are transformed: rows of taps are summed directly, in order, and
//! quads start at x = 0 in every row, so each output is computed the same way
//! whichever rows a thread is handed (results independent of the split).
//!
//! Numerics: `G` holds 1/4, 1/6, 1/12, 1/24 (rounded once, from f64, into the
//! packed weights); `Bᵀ` and `Aᵀ` hold small integers (×2, ×4, ×5, ×8). The
//! error is about twice the direct kernel's (the proptest's bound; the golden
//! tensors in docs/kernels.md), far inside the golden tolerances.

use crate::aligned::OnCacheLine;
use crate::conv1x1::with_bias;
use crate::conv3x3::check;
use crate::microkernel::{TileInput, accumulate, pixels_for, tile_pixels};
use crate::vector::{V, load_partial, store};
use crate::weights::{PANEL_BLOCKS, WIDEST_PANEL_BLOCKS};
use crate::{Concat, ConvWeights, Epilogue, LANES};

/// Transformed values per quad of outputs.
const COMPONENTS: usize = 6;
/// Outputs per quad.
const QUAD: usize = 4;
/// Input channels a ring slot groups together (`[chunk][component][quad][CHUNK]`):
/// a constant stride between a tile's quads lets the micro-kernel address its
/// broadcasts by immediate offsets.
const CHUNK: usize = 32;

/// `G` of F(4, 3): component `c` of the transformed taps is `Σ_tx G[c][tx] · g[tx]`.
pub(crate) const G: [[f64; 3]; COMPONENTS] = [
    [0.25, 0.0, 0.0],
    [-1.0 / 6.0, -1.0 / 6.0, -1.0 / 6.0],
    [-1.0 / 6.0, 1.0 / 6.0, -1.0 / 6.0],
    [1.0 / 24.0, 1.0 / 12.0, 1.0 / 6.0],
    [1.0 / 24.0, -1.0 / 12.0, 1.0 / 6.0],
    [0.0, 0.0, 1.0],
];

impl ConvWeights {
    /// Packs the Winograd form of a 3×3 layer into `winograd` (from `hwio`:
    /// call it before [`ConvWeights::drop_reference_layout`]): a weight set
    /// with `kh = 6` components and `kw = 3` rows of taps, tap `c·3 + ty`
    /// holding `Σ_tx G[c][tx] · W[ty][tx]`, in the usual panel layout (so the
    /// shared micro-kernel reads it), and the layer's own bias. A layer whose
    /// tiles would not fit the ring ([`fits`]) gets none and keeps running the
    /// direct kernel. Nothing happens for other kernel sizes.
    pub fn pack_winograd(&mut self) {
        if (self.kh, self.kw) != (3, 3) || !fits(self) {
            return;
        }
        assert!(!self.hwio.is_empty(), "pack_winograd needs the HWIO weights");
        let (cin, cout) = (self.cin, self.cout);
        let mut transformed = vec![0.0f32; COMPONENTS * 3 * cin * cout];
        for (c, g) in G.iter().enumerate() {
            for ty in 0..3 {
                for ci in 0..cin {
                    for co in 0..cout {
                        let tap = |tx: usize| f64::from(self.hwio[((ty * 3 + tx) * cin + ci) * cout + co]);
                        let v = g[0] * tap(0) + g[1] * tap(1) + g[2] * tap(2);
                        transformed[((c * 3 + ty) * cin + ci) * cout + co] = v as f32;
                    }
                }
            }
        }
        let half_bias: Vec<f32> = self.bias2.iter().map(|b| b * 0.5).collect();
        let mut winograd = ConvWeights::new(COMPONENTS, 3, cin, cout, &transformed, &half_bias);
        // Only the packed panels are read.
        winograd.drop_reference_layout();
        self.winograd = Some(Box::new(winograd));
    }
}

/// Floats of the transformed-row ring a tile column carries down its rows
/// (`3 rows × 6 components × quads × cin`, 55 KB, on the stack): layers whose
/// ring would not fit have no Winograd form and run the direct kernel (in
/// FDSCS, levels 1 and 2 of the U-Net: 1 % of the multiply-adds). The
/// largest that fit: 12 quads × 64 channels (u4_5), 8 × 96 (u4_4), 6 × 128 (u4_3).
pub const RING_FLOATS: usize = 3 * COMPONENTS * 12 * 64;

/// Whether a layer's tiles fit the ring, so that [`ConvWeights::pack_winograd`]
/// gives it a Winograd form ([`conv3x3_winograd`] hands layers without one
/// to the direct [`crate::conv3x3::conv3x3`]).
pub fn fits(w: &ConvWeights) -> bool {
    // The last panel is the narrowest, so its tiles have the most quads.
    // The widest build's panels, so that every build gives a layer the same form.
    let last_panel = match w.blocks() % WIDEST_PANEL_BLOCKS {
        0 => WIDEST_PANEL_BLOCKS,
        rest => rest,
    };
    3 * COMPONENTS * pixels_for(last_panel) * w.cin.next_multiple_of(CHUNK) <= RING_FLOATS
}

/// The SIMD kernel (see the module docs). For each panel of output channels
/// and each column of `P` quads (a tile), it walks down the rows: each input
/// row's transform is computed once and kept in a three-row ring, then per
/// output row one GEMM per component (the shared register-blocked
/// micro-kernel, three rows of taps in order) and the output transform with
/// bias and epilogue.
pub fn conv3x3_winograd(
    src: Concat,
    height: usize,
    width: usize,
    w: &ConvWeights,
    epilogue: Epilogue,
    out_rows: &mut [f32],
    row0: usize,
) {
    match w.winograd.as_deref() {
        Some(wg) => by_winograd(src, height, width, w, wg, epilogue, out_rows, row0),
        None => crate::conv3x3::conv3x3(src, height, width, w, epilogue, out_rows, row0),
    }
}

/// The kernel proper, apart so that the direct kernel's callers (layers
/// without a Winograd form: U-Net levels 1–2, many small calls) do not pay
/// for this frame's 55 KB ring (its stack probes).
#[inline(never)]
#[allow(clippy::too_many_arguments)]
fn by_winograd(
    src: Concat,
    height: usize,
    width: usize,
    w: &ConvWeights,
    wg: &ConvWeights,
    epilogue: Epilogue,
    out_rows: &mut [f32],
    row0: usize,
) {
    let rows = check(&src, height, width, w, out_rows, row0);
    let blocks = w.blocks();
    let job = Job { src: &src, height, width, w, wg, row0, rows, epilogue };
    // On a cache line (a plain array is only 4-byte aligned): no 64-byte
    // access to it splits across two lines.
    let mut ring = OnCacheLine([0.0f32; RING_FLOATS]);
    let ring = &mut ring.0;
    let mut b = 0;
    while b < blocks {
        let nb = (blocks - b).min(PANEL_BLOCKS);
        match nb {
            4 => job.run::<{ tile_pixels(4) }, 4>(b, out_rows, ring),
            3 => job.run::<{ tile_pixels(3) }, 3>(b, out_rows, ring),
            2 => job.run::<{ tile_pixels(2) }, 2>(b, out_rows, ring),
            _ => job.run::<{ tile_pixels(1) }, 1>(b, out_rows, ring),
        }
        b += nb;
    }
}

/// One call's map, weights (`wg`: the Winograd form) and rows; the 2-D
/// kernel (`winograd2d.rs`) runs on it too.
pub(crate) struct Job<'a> {
    pub src: &'a Concat<'a>,
    pub height: usize,
    pub width: usize,
    pub w: &'a ConvWeights,
    pub wg: &'a ConvWeights,
    pub row0: usize,
    pub rows: usize,
    pub epilogue: Epilogue,
}

impl Job<'_> {
    /// The tile columns of `P` quads (the last one ragged) for the panel from block `b0`.
    #[inline(always)]
    fn run<const P: usize, const NB: usize>(&self, b0: usize, out_rows: &mut [f32], ring: &mut [f32; RING_FLOATS]) {
        let (width, cin) = (self.width, self.w.cin);
        let chunk_len = COMPONENTS * P * CHUNK;
        let slot_len = chunk_len * cin.div_ceil(CHUNK);
        let row_len = width * self.w.cout;
        for q0 in (0..width.div_ceil(QUAD)).step_by(P) {
            // Which map row each ring slot holds.
            let mut held = [usize::MAX; 3];
            let mut sums = [[[V::ZERO; NB]; P]; COMPONENTS];
            for r in 0..self.rows {
                let y = self.row0 + r;
                let taps = tap_rows(y, self.height);
                for ty in taps.clone() {
                    let sy = y + ty - 1;
                    if held[sy % 3] != sy {
                        let slot = &mut ring[sy % 3 * slot_len..(sy % 3 + 1) * slot_len];
                        transform_inputs(self.src, width, sy, q0, P, slot);
                        held[sy % 3] = sy;
                    }
                }
                for (c, sum) in sums.iter_mut().enumerate() {
                    // A local tile, so that the accumulators stay in registers.
                    let mut acc = [[V::ZERO; NB]; P];
                    for c0 in (0..cin).step_by(CHUNK) {
                        for ty in taps.clone() {
                            let base = (y + ty - 1) % 3 * slot_len + c0 / CHUNK * chunk_len + c * P * CHUNK;
                            let channels = CHUNK.min(cin - c0);
                            let run = TileInput { data: &ring[..], base, stride: CHUNK, channels };
                            accumulate::<P, NB>(&mut acc, run, self.wg, b0, c * 3 + ty, c0);
                        }
                    }
                    *sum = acc;
                }
                self.finish::<P, NB>(&sums, q0, b0, &mut out_rows[r * row_len..(r + 1) * row_len]);
            }
        }
    }

    /// `Aᵀ`, bias and epilogue; stores the outputs inside the row.
    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // q and j index the six components at once
    fn finish<const P: usize, const NB: usize>(
        &self,
        m: &[[[V; NB]; P]; COMPONENTS],
        q0: usize,
        b0: usize,
        out_row: &mut [f32],
    ) {
        let (width, cout) = (self.width, self.w.cout);
        for q in 0..P {
            let x0 = (q0 + q) * QUAD;
            if x0 >= width {
                break;
            }
            for j in 0..NB {
                let bias = crate::vector::load(&self.w.packed_bias2, (b0 + j) * LANES);
                let outputs = output_transform(std::array::from_fn(|c| m[c][q][j]));
                let co = (b0 + j) * LANES;
                let lanes = (cout - co).min(LANES);
                for (i, &v) in outputs.iter().enumerate().take(width - x0) {
                    store(out_row, (x0 + i) * cout + co, with_bias(self.epilogue, v, bias), lanes);
                }
            }
        }
    }
}

/// Rows of taps of output row `y` inside a map of `height` rows.
pub(crate) fn tap_rows(y: usize, height: usize) -> std::ops::Range<usize> {
    usize::from(y == 0)..(if y + 1 == height { 2 } else { 3 })
}

/// `Bᵀ d` for quads `q0 .. q0 + quads` of input row `y`, every channel of
/// the concatenated input, into `plane[ch / CHUNK][c][q][ch % CHUNK]`. Inputs left of 0 and right
/// of the row are zeros; so are quads past the row's end.
#[inline(always)]
fn transform_inputs(src: &Concat, width: usize, y: usize, q0: usize, quads: usize, plane: &mut [f32]) {
    let sources = [(src.first, 0, src.first_channels), (src.second, src.first_channels, src.second_channels)];
    // Quads whose six inputs are all inside the row: q0 + q in 1 ..= (width − 5) / 4.
    let inner =
        (1usize.saturating_sub(q0)).min(quads)..(width.saturating_sub(5) / QUAD + 1).saturating_sub(q0).min(quads);
    for (data, offset, count) in sources {
        let row = &data[y * width * count..(y + 1) * width * count];
        let mut ch = offset;
        while ch < offset + count {
            // Vectors never straddle a chunk of the ring.
            let lanes = (offset + count - ch).min(LANES).min(CHUNK - ch % CHUNK);
            let at = ch / CHUNK * COMPONENTS * quads * CHUNK + ch % CHUNK;
            let column = ch - offset;
            for q in 0..quads {
                if lanes == LANES && inner.contains(&q) {
                    continue;
                }
                let x0 = ((q0 + q) * QUAD) as isize - 1;
                let mut d = [V::ZERO; COMPONENTS];
                for (j, dj) in d.iter_mut().enumerate() {
                    let x = x0 + j as isize;
                    if x >= 0 && x < width as isize {
                        *dj = load_partial(row, x as usize * count + column, lanes);
                    }
                }
                let t = input_transform(d);
                for (c, &tc) in t.iter().enumerate() {
                    store(plane, at + (c * quads + q) * CHUNK, tc, lanes);
                }
            }
            if lanes == LANES && !inner.is_empty() {
                // The common case, without per-element bounds checks: the last
                // inner quad reads pixels up to 4·(q0 + end) < width, channels
                // column … column + 15 < count, and writes component 5 of quad
                // end − 1 — the two asserts' bounds.
                assert!(4 * (q0 + inner.end) * count + column + LANES <= row.len());
                assert!(at + (5 * quads + inner.end - 1) * CHUNK + LANES <= plane.len());
                let (input, output) = (row.as_ptr(), plane.as_mut_ptr());
                for q in inner.clone() {
                    let first = (4 * (q0 + q) - 1) * count + column;
                    // SAFETY: pixels 4(q0 + q) − 1 + j (j < 6) ≤ 4(q0 + inner.end)
                    // and channels column … column + 15 are inside `row` (first
                    // assert), and every store's 16 floats end inside `plane`
                    // (second assert: q < inner.end, c ≤ 5).
                    unsafe {
                        let d: [V; COMPONENTS] =
                            std::array::from_fn(|j| V::from(*(input.add(first + j * count) as *const [f32; LANES])));
                        for (c, tc) in input_transform(d).into_iter().enumerate() {
                            *(output.add(at + (c * quads + q) * CHUNK) as *mut [f32; LANES]) = tc.to_array();
                        }
                    }
                }
            }
            ch += lanes;
        }
    }
}

/// What the transforms compute on: a vector of 16 lanes in the kernels, one
/// `f32` in the scalar references — the same operations, so the same bits.
pub(crate) trait Lane: Copy + std::ops::Add<Output = Self> + std::ops::Sub<Output = Self> {
    /// `self · k + c`, fused.
    fn fma(self, k: f32, c: Self) -> Self;
}

impl Lane for V {
    #[inline(always)]
    fn fma(self, k: f32, c: V) -> V {
        self.mul_add(V::splat(k), c)
    }
}

impl Lane for f32 {
    #[inline(always)]
    fn fma(self, k: f32, c: f32) -> f32 {
        self.mul_add(k, c)
    }
}

/// `Bᵀ d` of F(4, 3):
/// `[4d0 − 5d2 + d4, −4d1 − 4d2 + d3 + d4, 4d1 − 4d2 − d3 + d4,
///   −2d1 − d2 + 2d3 + d4, 2d1 − d2 − 2d3 + d4, 4d1 − 5d3 + d5]`.
#[inline(always)]
pub(crate) fn input_transform<T: Lane>(d: [T; COMPONENTS]) -> [T; COMPONENTS] {
    let [d0, d1, d2, d3, d4, d5] = d;
    let a = d2.fma(-4.0, d4); // d4 − 4d2
    let b = d1.fma(-4.0, d3); // d3 − 4d1
    let e = d4 - d2;
    let f = d3 - d1;
    [d0.fma(4.0, d2.fma(-5.0, d4)), a + b, a - b, f.fma(2.0, e), f.fma(-2.0, e), d1.fma(4.0, d3.fma(-5.0, d5))]
}

/// `Aᵀ m` of F(4, 3): `[m0 + m1 + m2 + m3 + m4, m1 − m2 + 2(m3 − m4),
/// m1 + m2 + 4(m3 + m4), m1 − m2 + 8(m3 − m4) + m5]`.
#[inline(always)]
pub(crate) fn output_transform<T: Lane>(m: [T; COMPONENTS]) -> [T; QUAD] {
    let [m0, m1, m2, m3, m4, m5] = m;
    let (sum12, diff12, sum34, diff34) = (m1 + m2, m1 - m2, m3 + m4, m3 - m4);
    [m0 + sum12 + sum34, diff34.fma(2.0, diff12), sum34.fma(4.0, sum12), diff34.fma(8.0, diff12) + m5]
}
