//! 3×3 convolution by two-dimensional Winograd F(4×4, 3×3): the int8 tiers'
//! 3×3 layers with half the multiply-adds of the exact path's row-wise
//! F(4, 3) ([`crate::winograd`]) and a quarter of the direct kernel's.
//!
//! Contract: [`crate::conv3x3::conv3x3_reference`]'s signature, zero padding,
//! bias and epilogue, in another order of operations; its scalar reference,
//! [`conv3x3_winograd_2d_reference`], gives the same bits (the SIMD kernel is
//! that loop with 16 output channels a vector).
//!
//! The maths (Lavin & Gray 2016): a tile of 4×4 outputs at rows `y0 … y0+3`
//! and columns `x0 … x0+3` reads the 6×6 inputs `d` from `(y0 − 1, x0 − 1)`;
//! with the F(4, 3) matrices `Bᵀ`, `G`, `Aᵀ` of [`crate::winograd`],
//! `out = Aᵀ [ Σ_ci (Bᵀ d B) ⊙ (G g Gᵀ) ] A` — a GEMM over input channels for
//! each of the 36 components: 36 multiply-adds for 16 outputs, where the
//! row-wise kernel does 72 and the direct kernel 144.
//!
//! Tiles and bits: an output's value depends on which 4×4 tile holds it (the
//! rows of a tile are summed together), so tiles start at multiples of 4 of
//! the map's rows and columns: a caller hands row ranges that start at a
//! multiple of [`ROW_ALIGN`] of the map (the first output row, `row0`, is
//! taken as such) and end at one or at the map's last row — the table's
//! `Tuning::row_align`, which the engine's bands and windows follow — so that
//! each output is the same bits whichever thread and band computes it.
//! Inputs outside the map are zeros, as everywhere.
//!
//! Per channel, the order is fixed: the input transform rows first, then
//! columns; the GEMM over channels in increasing order from zero, one fused
//! multiply-add a term; the output transform rows first, then columns; then
//! bias and epilogue. Nothing depends on the vector width, so an AVX2 build
//! and an AVX-512 build give the same bits.

use crate::aligned::AlignedBuf;
use crate::conv1x1::with_bias;
use crate::conv3x3::check;
use crate::microkernel::{TileInput, accumulate, tile_pixels};
use crate::vector::{V, load_partial, store};
use crate::weights::PANEL_BLOCKS;
use crate::winograd::{G, Job, input_transform, output_transform};
use crate::{Concat, ConvWeights, Epilogue, LANES};

/// Transformed values per axis of a tile, and per tile.
const N: usize = 6;
const COMPONENTS: usize = N * N;
/// Outputs per axis of a tile.
const QUAD: usize = 4;
/// The most input channels transformed at once (the GEMM's inner run between
/// two visits to the sums): three vector runs, so that `[lrl, features]`
/// (3 + 32) and the 48-channel layers take one pass each, not two.
const CHUNK: usize = 48;
/// The plane's stride for layers whose chunks hold at most 32 channels.
const NARROW: usize = 32;
/// The most tiles a register tile spans (AVX-512, one 16-channel block).
const MAX_TILES: usize = 16;
/// Floats of the transformed chunk a tile column holds: `[component][tile][channel]`,
/// a tile's channels [`chunk_limit`] apart.
const PLANE_FLOATS: usize = COMPONENTS * MAX_TILES * CHUNK;

/// The rows a call's output range starts at (a multiple of, in map rows).
pub const ROW_ALIGN: usize = QUAD;

/// The transformed weights `U = G g Gᵀ` of a 3×3 layer, `[component][cin][cout]`
/// (component `cy·6 + cx`), each summed in f64 and rounded once; subnormals
/// flushed, as [`ConvWeights::new`] flushes the weights it is given.
fn transformed(w: &ConvWeights) -> Vec<f32> {
    assert!(!w.hwio.is_empty(), "the F(4×4, 3×3) weights are made from the HWIO weights");
    let (cin, cout) = (w.cin, w.cout);
    let mut u = vec![0.0f32; COMPONENTS * cin * cout];
    for (cy, gy) in G.iter().enumerate() {
        for (cx, gx) in G.iter().enumerate() {
            for ci in 0..cin {
                for co in 0..cout {
                    let mut s = 0.0f64;
                    for (ty, &a) in gy.iter().enumerate() {
                        for (tx, &b) in gx.iter().enumerate() {
                            s += a * b * f64::from(w.hwio[((ty * 3 + tx) * cin + ci) * cout + co]);
                        }
                    }
                    let v = s as f32;
                    u[((cy * N + cx) * cin + ci) * cout + co] = if v.is_subnormal() { 0.0 } else { v };
                }
            }
        }
    }
    u
}

impl ConvWeights {
    /// Packs the F(4×4, 3×3) form of a 3×3 layer (from `hwio`: call it before
    /// [`ConvWeights::drop_reference_layout`]): a weight set of 36 taps, one
    /// a component, in the usual panel layout; other kernel sizes get none.
    /// Every 3×3 layer gets it, U-Net levels 1–2 too (which the exact path
    /// runs on the direct kernel): their small maps ran the direct kernel at
    /// 35–46 GMAC/s, their weights are 55 % of the 3×3 weights, and the form
    /// quadruples them (+5 MB, docs/fast-path.md "Memory").
    pub fn pack_winograd_2d(&mut self) {
        if (self.kh, self.kw) != (3, 3) {
            return;
        }
        let mut form = ConvWeights::new(COMPONENTS, 1, self.cin, self.cout, &transformed(self), &vec![0.0; self.cout]);
        form.drop_reference_layout();
        self.winograd_2d = Some(Box::new(form));
    }

    /// Whether `pack_winograd_2d` gave this layer its F(4×4, 3×3) form.
    pub fn has_winograd_2d(&self) -> bool {
        self.winograd_2d.is_some()
    }
}

/// The SIMD kernel (see the module docs): for each column of tiles a register
/// tile spans and each row of tiles, up to 48 input channels at a time,
/// transforms the inputs into a plane once, runs every panel's 36 GEMMs into
/// sums kept across chunks, then the output transform. The layer must have
/// its form ([`ConvWeights::pack_winograd_2d`], which every 3×3 layer gets).
pub fn conv3x3_winograd_2d(
    src: Concat,
    height: usize,
    width: usize,
    w: &ConvWeights,
    epilogue: Epilogue,
    out_rows: &mut [f32],
    row0: usize,
) {
    // Another kernel here would compute other bits than the tier's reference.
    let wg = w.winograd_2d.as_deref().expect("a 3×3 layer packed with pack_winograd_2d");
    let rows = check(&src, height, width, w, out_rows, row0);
    let job = Job { src: &src, height, width, w, wg, row0, rows, epilogue };
    SCRATCH.with_borrow_mut(|s| {
        // The plane's stride a constant of the loops: the GEMM's loads then
        // take their tiles' offsets as immediates (docs/perf-log.md, session 19).
        if chunk_limit(w.cin) > NARROW { job.panels::<CHUNK>(out_rows, s) } else { job.panels::<NARROW>(out_rows, s) }
    })
}

/// The most accumulators of a register tile (`P · NB`), any build.
const MAX_ACC: usize = 24;
/// The most sums a component holds for a tile column (`P` times the blocks of
/// the panels that share a transform): 128 outputs at AVX-512's 6-tile
/// columns, every FDSCS layer in one group; wider layers take groups.
const MAX_COLUMN: usize = 48;

/// One thread's buffers, allocated by its first call and reused (on the stack
/// they were zeroed every call, a measurable `memset`). Nothing is read
/// before it is written: the plane by the chunk's transform, the sums by the
/// first chunk's GEMM.
struct Scratch {
    /// The transformed inputs of one chunk, `[component][tile][channel]`, on a
    /// cache line: the allocator put it 16 or 48 bytes past one, which split
    /// every 64-byte store of the input transform across two lines.
    plane: AlignedBuf<f32>,
    /// A tile column's sums, each panel's `[component][tile][block in panel]`
    /// after the group's panels before it (`COMPONENTS · MAX_COLUMN`).
    sums: Box<[V]>,
}

thread_local! {
    static SCRATCH: std::cell::RefCell<Scratch> = std::cell::RefCell::new(Scratch {
        plane: AlignedBuf::zeroed(PLANE_FLOATS),
        sums: vec![V::ZERO; COMPONENTS * MAX_COLUMN].into_boxed_slice(),
    });
}

/// Creates this thread's buffers (the table's `reserve_scratch`: run on every
/// worker thread after a first frame, so that no later frame allocates them).
pub fn reserve_scratch() {
    SCRATCH.with(|_| ());
}

/// The 2-D kernel's steps, on the row-wise kernel's call record.
impl Job<'_> {
    /// Every panel of output channels on one plane of stride `S`, in tile
    /// columns of as many tiles as the first (widest) panel's register tile holds.
    fn panels<const S: usize>(&self, out_rows: &mut [f32], s: &mut Scratch) {
        match self.w.blocks().min(PANEL_BLOCKS) {
            4 => self.run_2d::<{ tile_pixels(4) }, S>(out_rows, s),
            3 => self.run_2d::<{ tile_pixels(3) }, S>(out_rows, s),
            2 => self.run_2d::<{ tile_pixels(2) }, S>(out_rows, s),
            _ => self.run_2d::<{ tile_pixels(1) }, S>(out_rows, s),
        }
    }

    /// The panels `(first block, blocks)` of the output blocks `blocks`.
    fn panel_list(blocks: std::ops::Range<usize>) -> impl Iterator<Item = (usize, usize)> {
        blocks.clone().step_by(PANEL_BLOCKS).map(move |b| (b, (blocks.end - b).min(PANEL_BLOCKS)))
    }

    /// The tile columns of `P` tiles (the last one ragged): each chunk of
    /// input channels is transformed once for all the panels of a group
    /// (AVX2 builds have one-block panels, so a 64-output layer took four
    /// transforms), the groups as wide as the scratch's sums hold.
    #[inline(always)]
    fn run_2d<const P: usize, const S: usize>(&self, out_rows: &mut [f32], Scratch { plane, sums }: &mut Scratch) {
        const { assert!(P <= MAX_TILES && S <= CHUNK) };
        let (cin, stride, blocks) = (self.w.cin, S, self.w.blocks());
        debug_assert!(chunk_limit(cin) <= S, "each chunk fits its stride");
        // P ≥ 8 only for layers of at most 3 blocks (one panel), which fit.
        let group = (MAX_COLUMN / P / PANEL_BLOCKS).max(1) * PANEL_BLOCKS;
        for g0 in (0..blocks).step_by(group) {
            let panels = g0..(g0 + group).min(blocks);
            assert!(P * panels.len() <= MAX_COLUMN, "a group's sums fit the scratch");
            for q0 in (0..self.width.div_ceil(QUAD)).step_by(P) {
                for r0 in (0..self.rows).step_by(QUAD) {
                    for (c0, channels) in chunks(cin, self.src.first_channels) {
                        self.transform_tiles::<P>(self.row0 + r0, q0, (c0, channels, stride), &mut plane[..]);
                        for (b0, nb) in Self::panel_list(panels.clone()) {
                            let (at, run) = (COMPONENTS * P * (b0 - g0), (&plane[..], c0, channels));
                            match nb {
                                4 => self.gemm::<P, 4, S>(run, b0, &mut sums[at..]),
                                3 => self.gemm::<P, 3, S>(run, b0, &mut sums[at..]),
                                2 => self.gemm::<P, 2, S>(run, b0, &mut sums[at..]),
                                _ => self.gemm::<P, 1, S>(run, b0, &mut sums[at..]),
                            }
                        }
                    }
                    for (b0, nb) in Self::panel_list(panels.clone()) {
                        let m = &mut sums[COMPONENTS * P * (b0 - g0)..];
                        match nb {
                            4 => self.finish_tiles::<P, 4>(panel_sums(m), q0, r0, b0, out_rows),
                            3 => self.finish_tiles::<P, 3>(panel_sums(m), q0, r0, b0, out_rows),
                            2 => self.finish_tiles::<P, 2>(panel_sums(m), q0, r0, b0, out_rows),
                            _ => self.finish_tiles::<P, 1>(panel_sums(m), q0, r0, b0, out_rows),
                        }
                    }
                }
            }
        }
    }

    /// The 36 GEMMs of one chunk `(plane, c0, channels)` into the sums of the
    /// panel from block `b0` (`NB` blocks).
    #[inline(always)]
    fn gemm<const P: usize, const NB: usize, const S: usize>(
        &self,
        (plane, c0, channels): (&[f32], usize, usize),
        b0: usize,
        sums: &mut [V],
    ) {
        debug_assert!(P * NB <= MAX_ACC, "the register tile of the first panel is the widest");
        // As an array, so that the component loops index without bounds checks.
        let sums: &mut [[[V; NB]; P]; COMPONENTS] = panel_sums(sums);
        for (c, sum) in sums.iter_mut().enumerate() {
            // A local tile, so that the accumulators stay in registers.
            let mut acc = if c0 == 0 { [[V::ZERO; NB]; P] } else { *sum };
            let run = TileInput { data: plane, base: c * P * S, stride: S, channels };
            accumulate::<P, NB>(&mut acc, run, self.wg, b0, c, c0);
            *sum = acc;
        }
    }

    /// `Bᵀ d B` of input channels `c0 .. c0 + channels` for the tiles
    /// `q0 .. q0 + P` of the row of tiles whose first output row is map row
    /// `y0`, into `plane[component][tile][channel − c0]`, a tile's channels
    /// `stride` apart.
    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // the indices address components across arrays
    fn transform_tiles<const P: usize>(
        &self,
        y0: usize,
        q0: usize,
        (c0, channels, stride): (usize, usize, usize),
        plane: &mut [f32],
    ) {
        let src = self.src;
        let sources = [(src.first, 0, src.first_channels), (src.second, src.first_channels, src.second_channels)];
        let (height, width) = (self.height, self.width);
        // Tiles whose 6 input columns are all inside the map: q0 + q in 1 ..= (width − 5) / 4.
        let inner = (1usize.saturating_sub(q0)).min(P)..(width.saturating_sub(5) / QUAD + 1).saturating_sub(q0).min(P);
        for (data, offset, count) in sources {
            // This source's channels inside the chunk, in runs of at most 16.
            let (lo, hi) = (offset.max(c0), (offset + count).min(c0 + channels));
            let mut ch = lo;
            while ch < hi {
                let lanes = (hi - ch).min(LANES);
                let column = ch - offset;
                let rows_inside = y0 >= 1 && y0 + 5 <= height;
                for q in 0..P {
                    let at = q * stride + ch - c0;
                    if rows_inside && inner.contains(&q) {
                        let first = ((y0 - 1) * width + (q0 + q) * QUAD - 1) * count + column;
                        if lanes == LANES {
                            transform_inner(data, first, width * count, count, (&mut *plane, at, P * stride));
                        } else {
                            let to = (&mut *plane, at, P * stride);
                            transform_inner_partial(data, first, width * count, count, lanes, to);
                        }
                        continue;
                    }
                    let x0 = ((q0 + q) * QUAD) as isize - 1;
                    let mut t = [[V::ZERO; N]; N];
                    for (j, tj) in t.iter_mut().enumerate() {
                        let sy = y0 as isize - 1 + j as isize;
                        if sy < 0 || sy >= height as isize {
                            continue;
                        }
                        let row = &data[sy as usize * width * count..(sy as usize + 1) * width * count];
                        *tj = input_transform(std::array::from_fn(|i| {
                            let x = x0 + i as isize;
                            if x >= 0 && x < width as isize {
                                load_partial(row, x as usize * count + column, lanes)
                            } else {
                                V::ZERO
                            }
                        }));
                    }
                    for cx in 0..N {
                        let v = input_transform(std::array::from_fn(|j| t[j][cx]));
                        for (cy, &vc) in v.iter().enumerate() {
                            store(plane, (cy * N + cx) * P * stride + at, vc, lanes);
                        }
                    }
                }
                ch += lanes;
            }
        }
    }

    /// `Aᵀ M A`, bias and epilogue; stores the outputs inside the map and the call's rows.
    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // the indices address components across arrays
    fn finish_tiles<const P: usize, const NB: usize>(
        &self,
        m: &[[[V; NB]; P]; COMPONENTS],
        q0: usize,
        r0: usize,
        b0: usize,
        out_rows: &mut [f32],
    ) {
        let (width, cout) = (self.width, self.w.cout);
        let row_len = width * cout;
        for q in 0..P {
            let x0 = (q0 + q) * QUAD;
            if x0 >= width {
                break;
            }
            for j in 0..NB {
                let bias = crate::vector::load(&self.w.packed_bias2, (b0 + j) * LANES);
                // A loop, not `array::from_fn`: x86-64-v3 builds called that out of line.
                let mut by_row = [[V::ZERO; QUAD]; N];
                for (cy, row) in by_row.iter_mut().enumerate() {
                    *row = output_transform(std::array::from_fn(|cx| m[cy * N + cx][q][j]));
                }
                let co = (b0 + j) * LANES;
                let lanes = (cout - co).min(LANES);
                for ix in 0..QUAD.min(width - x0) {
                    let column = output_transform(std::array::from_fn(|cy| by_row[cy][ix]));
                    for (iy, &v) in column.iter().enumerate().take(self.rows - r0) {
                        store(
                            out_rows,
                            (r0 + iy) * row_len + (x0 + ix) * cout + co,
                            with_bias(self.epilogue, v, bias),
                            lanes,
                        );
                    }
                }
            }
        }
    }
}

/// One panel's sums, `[component][tile][block]`, at the front of `sums`.
fn panel_sums<const P: usize, const NB: usize>(sums: &mut [V]) -> &mut [[[V; NB]; P]; COMPONENTS] {
    bytemuck::cast_slice_mut(&mut sums[..COMPONENTS * P * NB]).try_into().expect("a panel's sums")
}

/// `Bᵀ d B` of one tile whose 6×6 inputs are all inside the map, 16
/// channels: pixel `(j, i)` of the tile at `data[first + j·row + i·pixel ..]`,
/// component `c` stored at `plane[c·component + at ..]` — the common case, its
/// bounds checked once instead of per load and store.
#[inline(always)]
#[allow(clippy::needless_range_loop)] // the indices address components across arrays
fn transform_inner(data: &[f32], first: usize, row: usize, pixel: usize, (plane, at, component): Plane) {
    assert!(first + 5 * row + 5 * pixel + LANES <= data.len(), "tile inputs inside the map");
    assert!((COMPONENTS - 1) * component + at + LANES <= plane.len(), "tile inside the plane");
    let (input, output) = (data.as_ptr(), plane.as_mut_ptr());
    // SAFETY: every load reads 16 floats from `first + j·row + i·pixel`
    // (j, i ≤ 5) and every store writes 16 floats at `c·component + at`
    // (c ≤ 35): the two asserts bound the last of each.
    unsafe {
        let t: [[V; N]; N] = std::array::from_fn(|j| {
            input_transform(std::array::from_fn(|i| {
                V::from(*(input.add(first + j * row + i * pixel) as *const [f32; LANES]))
            }))
        });
        for cx in 0..N {
            let v = input_transform(std::array::from_fn(|j| t[j][cx]));
            for (cy, vc) in v.into_iter().enumerate() {
                *(output.add((cy * N + cx) * component + at) as *mut [f32; LANES]) = vc.to_array();
            }
        }
    }
}

/// [`transform_inner`] for a run of fewer than 16 channels (the 3 `lrl`
/// channels of a concatenated input): masked loads and stores, no copies.
#[inline(always)]
#[allow(clippy::needless_range_loop)] // the indices address components across arrays
fn transform_inner_partial(data: &[f32], first: usize, row: usize, pixel: usize, lanes: usize, to: Plane) {
    let (plane, at, component) = to;
    // Loops, not `array::from_fn`: its closures around the masked loads were
    // called out of line (docs/perf-log.md, session 25).
    let mut t = [[V::ZERO; N]; N];
    for (j, tj) in t.iter_mut().enumerate() {
        let mut d = [V::ZERO; N];
        for (i, di) in d.iter_mut().enumerate() {
            *di = load_partial(data, first + j * row + i * pixel, lanes);
        }
        *tj = input_transform(d);
    }
    for cx in 0..N {
        let mut column = [V::ZERO; N];
        for (j, cj) in column.iter_mut().enumerate() {
            *cj = t[j][cx];
        }
        let v = input_transform(column);
        for (cy, vc) in v.into_iter().enumerate() {
            store(plane, (cy * N + cx) * component + at, vc, lanes);
        }
    }
}

/// Where a tile's transformed values go: the plane, the tile's first
/// channel in it, and the floats between two components.
type Plane<'a> = (&'a mut [f32], usize, usize);

/// The most channels a chunk of a layer with `cin` inputs holds, and the
/// floats between two tiles' runs in the plane: as even as whole vector runs
/// allow (64 channels: 32 + 32, not 48 + 16), so that a 32-channel layer's
/// plane is as dense as its chunk.
fn chunk_limit(cin: usize) -> usize {
    cin.div_ceil(cin.div_ceil(CHUNK)).next_multiple_of(LANES).min(CHUNK)
}

/// The input channel chunks `(c0, channels)` of a layer with `cin` inputs,
/// the first `first` from one map: each map's channels in vector runs of 16
/// from its own start (`[lrl, features]`: 3, then 16s), grouped in order into
/// as few chunks of at most [`CHUNK`] as they fit, about even, so that a
/// chunk holds at most one partial run a map. The GEMM sums the channels in the same increasing order whatever
/// the chunks.
fn chunks(cin: usize, first: usize) -> impl Iterator<Item = (usize, usize)> {
    let (first, limit) = (first.min(cin), chunk_limit(cin));
    let runs = |lo: usize, hi: usize| (lo..hi).step_by(LANES).map(move |c| (c, LANES.min(hi - c)));
    let mut runs = runs(0, first).chain(runs(first, cin)).peekable();
    std::iter::from_fn(move || {
        let (c0, mut n) = runs.next()?;
        while let Some(&(_, m)) = runs.peek() {
            if n + m > limit {
                break;
            }
            n += m;
            runs.next();
        }
        Some((c0, n))
    })
}

/// Scalar oracle of [`conv3x3_winograd_2d`] on a layer given its form, bit
/// for bit: the same transforms and sums, one output channel at a time
/// (weights from `hwio`).
#[allow(clippy::needless_range_loop)] // the indices address components across arrays
pub fn conv3x3_winograd_2d_reference(
    src: Concat,
    height: usize,
    width: usize,
    w: &ConvWeights,
    epilogue: Epilogue,
    out_rows: &mut [f32],
    row0: usize,
) {
    let rows = check(&src, height, width, w, out_rows, row0);
    let u = transformed(w);
    let (cin, cout) = (w.cin, w.cout);
    let input = |y: isize, x: isize, ci: usize| -> f32 {
        let inside = y >= 0 && x >= 0 && y < height as isize && x < width as isize;
        if inside { src.at(y as usize * width + x as usize, ci) } else { 0.0 }
    };
    let mut v = vec![0.0f32; COMPONENTS * cin];
    for r0 in (0..rows).step_by(QUAD) {
        let y0 = (row0 + r0) as isize;
        for x0 in (0..width).step_by(QUAD) {
            for ci in 0..cin {
                let t: [[f32; N]; N] = std::array::from_fn(|j| {
                    input_transform(std::array::from_fn(|i| {
                        input(y0 - 1 + j as isize, x0 as isize - 1 + i as isize, ci)
                    }))
                });
                for cx in 0..N {
                    let col = input_transform(std::array::from_fn(|j| t[j][cx]));
                    for cy in 0..N {
                        v[(cy * N + cx) * cin + ci] = col[cy];
                    }
                }
            }
            for co in 0..cout {
                let m: [f32; COMPONENTS] = std::array::from_fn(|c| {
                    (0..cin).fold(0.0f32, |s, ci| v[c * cin + ci].mul_add(u[(c * cin + ci) * cout + co], s))
                });
                let by_row: [[f32; QUAD]; N] =
                    std::array::from_fn(|cy| output_transform(std::array::from_fn(|cx| m[cy * N + cx])));
                for ix in 0..QUAD.min(width - x0) {
                    let column = output_transform(std::array::from_fn(|cy| by_row[cy][ix]));
                    for (iy, &o) in column.iter().enumerate().take(rows - r0) {
                        out_rows[((r0 + iy) * width + x0 + ix) * cout + co] = epilogue.apply(o + w.bias2[co]);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The chunks cover the channels in order, each at most [`CHUNK`] and made
    /// of whole vector runs of its map (so at most one partial run a map), and
    /// `[lrl, features]` and a 48-channel layer take one pass.
    #[test]
    fn chunks_are_whole_runs_in_order() {
        for cin in 1..=130 {
            for first in [0, 1, 3, 16, 17, 32, 48, cin / 2, cin] {
                let list: Vec<_> = chunks(cin, first).collect();
                let mut next = 0;
                for &(c0, n) in &list {
                    assert!(c0 == next && n > 0 && n <= CHUNK, "{cin}/{first}: {list:?}");
                    let first = first.min(cin);
                    for boundary in [c0, c0 + n] {
                        let from = if boundary <= first { 0 } else { first };
                        let whole = (boundary - from).is_multiple_of(LANES);
                        assert!(whole || boundary == first || boundary == cin, "{cin}/{first}: {list:?}");
                    }
                    next = c0 + n;
                }
                assert_eq!(next, cin);
            }
        }
        assert_eq!(chunks(35, 3).collect::<Vec<_>>(), [(0, 35)]);
        assert_eq!(chunks(48, 48).collect::<Vec<_>>(), [(0, 48)]);
        assert_eq!(chunks(96, 48).collect::<Vec<_>>(), [(0, 48), (48, 48)]);
        assert_eq!(chunks(64, 32).collect::<Vec<_>>(), [(0, 32), (32, 32)]);
        assert_eq!(chunks(128, 64).count(), 3);
    }
}
