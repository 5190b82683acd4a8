//! The tile job: 32 pixels × 32 output channels over K steps, and the
//! store of its finished tiles.

use crate::aligned::OnCacheLine;
use crate::amx::layout::JOB_PIXELS;
use crate::amx::stage::{round_pair, round_run};
use crate::amx::tiles::TileScope;
use crate::amx::{B_TILE_ELEMENTS, BF16_CHANNELS_PER_STEP, PIXELS_PER_TILE};
use crate::{ConvWeights, Epilogue, LANES};
use wide::f32x16;

/// Jobs that share one pass over the output blocks: their A rows (≤ 8 × 32
/// pixels) stay in L1/L2 while every block pair's B tiles are applied, however
/// large the call (a whole-map 1×1 layer otherwise streams its input once a pair).
pub(super) const JOBS_PER_CHUNK: usize = 8;

/// Stores the first `min(16, room)` of `values` at `at`: a fixed-size copy when
/// all 16 fit (a variable-length one is a libc call per 64 bytes).
#[inline(always)]
pub(super) fn store16(out: &mut [f32], at: usize, values: &[f32; 16], room: usize) {
    if room >= LANES {
        let dst: &mut [f32; 16] = (&mut out[at..at + LANES]).try_into().expect("16 lanes");
        *dst = *values;
    } else {
        out[at..at + room].copy_from_slice(&values[..room]);
    }
}

// ---- the tile job ----------------------------------------------------------

/// One K step's products for all four accumulators: A tiles already in
/// registers `$first` (accumulators 0, 2) and `$second` (1, 3) times the B tile
/// of the first block at `$b` (tmm6) and, when `$two`, of the second block at
/// `$b + $next` (tmm7). Needs a live `TileScope` and in-bounds B tiles.
#[cfg(target_arch = "x86_64")]
macro_rules! times_b {
    ($first:literal, $second:literal, $b:expr, $next:expr, $two:expr) => {{
        let b = $b;
        tile!(load 6, b, 64usize);
        tile!(bf16 0 += $first * 6);
        tile!(bf16 1 += $second * 6);
        if $two {
            tile!(load 7, b.add($next), 64usize);
            tile!(bf16 2 += $first * 7);
            tile!(bf16 3 += $second * 7);
        }
    }};
}

/// Stores accumulators tmm0, tmm1 (and tmm2, tmm3 when `two_blocks`) into `acc`.
///
/// # Safety
/// After a job has accumulated into those tiles.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn store_accumulators(_tiles: &TileScope, acc: &mut [[f32; 256]; 4], two_blocks: bool) {
    use crate::amx::tiles::tile;
    for (t, out) in acc.iter_mut().enumerate() {
        let p = out.as_mut_ptr();
        // SAFETY: each `out` is 1 KB = 16 rows × 64 bytes; the caller holds the scope.
        unsafe {
            match t {
                0 => tile!(store 0, p, 64usize),
                1 => tile!(store 1, p, 64usize),
                2 if two_blocks => tile!(store 2, p, 64usize),
                3 if two_blocks => tile!(store 3, p, 64usize),
                _ => {}
            }
        }
    }
}

#[cfg(not(target_arch = "x86_64"))]
unsafe fn store_accumulators(_tiles: &TileScope, _acc: &mut [[f32; 256]; 4], _two_blocks: bool) {
    unreachable!("TileScope::begin refuses to start without AMX")
}

/// One stored accumulator tile (16 pixels × 16 outputs) whose bias and
/// epilogue are applied row by row as its consumer stores it: each finished
/// row goes from registers to its destination, not back through the tile
/// buffer (faster by about a tenth on a 1×1 layer; docs/perf-log.md).
#[derive(Clone, Copy)]
pub(super) struct Finished<'t> {
    tile: &'t [[f32; 16]; 16],
    bias: f32x16,
    epilogue: Epilogue,
}

impl Finished<'_> {
    /// Hands the finished outputs of pixels `0 .. min(n, 16)` to `store(pixel, values)`.
    #[inline(always)]
    pub(super) fn for_rows(&self, n: usize, mut store: impl FnMut(usize, &[f32; 16])) {
        Finished::rows_of([self], n, |i, [v]| store(i, &v.to_array()));
    }

    /// As [`Finished::for_rows`] for the tiles of two adjacent output blocks
    /// (same pixels, same epilogue): `store(pixel, first block's 16 values,
    /// second block's)`, so that a consumer can round the 32 channels to bf16
    /// with one `vcvtne2ps2bf16` and one 64-byte store.
    #[inline(always)]
    pub(super) fn for_row_pairs(pair: [&Finished; 2], n: usize, mut store: impl FnMut(usize, f32x16, f32x16)) {
        Finished::rows_of(pair, n, |i, [low, high]| store(i, low, high));
    }

    /// Pixel by pixel (`0 .. min(n, 16)`), the finished rows of `N` tiles of the
    /// same pixels and epilogue; the epilogue is chosen once, outside the loop.
    #[inline(always)]
    fn rows_of<const N: usize>(tiles: [&Finished; N], n: usize, mut store: impl FnMut(usize, [f32x16; N])) {
        #[inline(always)]
        fn each<const N: usize>(
            tiles: [&Finished; N],
            n: usize,
            f: impl Fn(f32x16) -> f32x16,
            store: &mut impl FnMut(usize, [f32x16; N]),
        ) {
            for i in 0..n.min(PIXELS_PER_TILE) {
                store(i, tiles.map(|t| f(f32x16::from(t.tile[i]) + t.bias)));
            }
        }
        match tiles[0].epilogue {
            Epilogue::Relu => each(tiles, n, |v| v.max(f32x16::ZERO), &mut store),
            Epilogue::Linear => each(tiles, n, |v| v, &mut store),
            Epilogue::ReluAfterOffset(o) => each(tiles, n, |v| (v + f32x16::splat(o)).max(f32x16::ZERO), &mut store),
        }
    }
}

/// What every tile job of one call shares.
pub(super) struct Jobs<'a> {
    pub(super) w: &'a ConvWeights,
    /// K steps of 32 channels (taps × steps per tap).
    pub(super) steps: usize,
    /// Staged elements between consecutive pixels (A rows).
    pub(super) a_stride: usize,
    pub(super) epilogue: Epilogue,
}

impl Jobs<'_> {
    /// `jobs` tile jobs of 32 pixels × all output channels. K step `s` of job
    /// `j` reads its first pixel's 32 channels at `a[at(j, s)]` and the next
    /// pixels every `a_stride` elements (`at` increases with `j` for every `s`);
    /// `emit(job, first pixel in job (0 or 16), first channel, 16 pixels × 16
    /// finished values)` receives every result. Output blocks are the outer
    /// loop, so a block pair's B tiles stay in L1 across all jobs.
    #[inline(always)]
    pub(super) fn run(
        &self,
        tiles: &TileScope,
        a: &[u16],
        jobs: usize,
        at: impl Fn(usize, usize) -> usize,
        mut emit: impl FnMut(usize, usize, usize, &[Finished]),
    ) {
        if jobs == 0 {
            return;
        }
        // Every A row the last job reads, at every step: its second block's last pixel, 32 channels.
        let last_start = (0..self.steps).map(|s| at(jobs - 1, s)).max().unwrap_or(0);
        let a_end = last_start + (JOB_PIXELS - 1) * self.a_stride + BF16_CHANNELS_PER_STEP;
        assert!(a_end <= a.len(), "staged input covers the jobs");
        let half_pixels = |half: usize| half * PIXELS_PER_TILE;
        self.run_with(
            tiles,
            jobs,
            |job, b, next_block, two| {
                // SAFETY: A loads read rows `at(job, s) + (16·i + r)·a_stride .. + 32`
                // elements, all below `a_end <= a.len()` (asserted for the last job,
                // every step; `at` increases with the job); `run_with` vouches for B.
                unsafe { self.accumulate(a.as_ptr(), &|s| at(job, s), b, next_block, two) }
            },
            |job, half, co, tiles| emit(job, half_pixels(half), co, tiles),
        );
    }

    /// The frame of every call: chunks of jobs, block pairs, then each job's
    /// `accumulate(job, B tiles of the pair's first block, elements to the
    /// second block's, two blocks?)` into the accumulator tiles and the
    /// epilogue; `emit(job, half (accumulator tile 0 or 1 of a block), first
    /// channel, the tiles of the pair's one or two blocks)`. Each job's
    /// epilogue runs while the tile unit accumulates the next job: its
    /// products are issued, then the previous job's stored sums are emitted,
    /// then its own tiles are stored (one buffer: the emit reads it first).
    #[inline(always)]
    fn run_with(
        &self,
        tiles: &TileScope,
        jobs: usize,
        accumulate: impl Fn(usize, *const u16, usize, bool),
        mut emit: impl FnMut(usize, usize, usize, &[Finished]),
    ) {
        let w = self.w;
        assert!(!w.tiles.is_empty(), "AMX kernel without packed tiles (call ConvWeights::pack_tiles)");
        let blocks = w.blocks();
        let tiles_per_block = self.steps * B_TILE_ELEMENTS;
        assert_eq!(w.tiles.len(), blocks * tiles_per_block, "packed tiles match the layer");
        let mut acc = OnCacheLine([[0.0f32; 256]; 4]);
        // The job whose sums `acc` holds: (job, first block, two blocks?, biases).
        let mut stored: Option<(usize, usize, bool, [f32x16; 2])> = None;
        let mut finish = |acc: &[[f32; 256]; 4], (job, b0, two, bias): (usize, usize, bool, [f32x16; 2])| {
            for half in 0..2 {
                let tiles: [Finished; 2] = std::array::from_fn(|j| Finished {
                    tile: bytemuck::cast_ref(&acc[2 * j + half]),
                    bias: bias[j],
                    epilogue: self.epilogue,
                });
                emit(job, half, b0 * LANES, &tiles[..1 + usize::from(two)]);
            }
        };
        for chunk in (0..jobs).step_by(JOBS_PER_CHUNK) {
            for b0 in (0..blocks).step_by(2) {
                let two = b0 + 1 < blocks;
                let bias: [f32x16; 2] = std::array::from_fn(|j| {
                    let co = (b0 + j).min(blocks - 1) * LANES;
                    f32x16::from(<[f32; 16]>::try_from(&w.packed_bias2[co..co + LANES]).expect("16 lanes"))
                });
                // B tiles of blocks b0 (and b0 + 1 when `two`): inside `w.tiles` (length asserted).
                let b = w.tiles[b0 * tiles_per_block..].as_ptr();
                for job in chunk..(chunk + JOBS_PER_CHUNK).min(jobs) {
                    // The live TileScope `tiles` configures the tiles `accumulate` uses.
                    accumulate(job, b, tiles_per_block, two);
                    if let Some(previous) = stored {
                        finish(&acc.0, previous);
                    }
                    // SAFETY: the scope is live and the accumulator tiles hold this job's sums.
                    unsafe { store_accumulators(tiles, &mut acc.0, two) };
                    stored = Some((job, b0, two, bias));
                }
            }
        }
        if let Some(previous) = stored {
            finish(&acc.0, previous);
        }
    }

    /// As [`Jobs::run`] for a 3×3 layer, each job 16 pixels of *two* output
    /// rows: staged rows `r .. r + 4` feed both rows, so the A tile of tap row
    /// `dy + 1` of the first output row is reloaded as tap row `dy` of the
    /// second only once — 4 A loads for 12 multiply-accumulates a (dx, step),
    /// against 6 with jobs along a row (the tile unit is load-bound here).
    /// Job `j`'s top-left staged pixel is `a[base(j)]`; staged rows are `row`
    /// elements apart; `emit(job, output row in pair (0 or 1), first channel,
    /// the tiles of the pair's one or two blocks)`.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    pub(super) fn run_row_pairs(
        &self,
        tiles: &TileScope,
        a: &[u16],
        jobs: usize,
        base: impl Fn(usize) -> usize,
        row: usize,
        head: Option<(&dyn Fn(usize) -> usize, usize)>,
        emit: impl FnMut(usize, usize, usize, &[Finished]),
    ) {
        if jobs == 0 {
            return;
        }
        let head_steps = usize::from(head.is_some());
        let per_tap = (self.steps - head_steps) / 9;
        if let Some((head_at, head_row)) = head {
            let end = head_at(jobs - 1) + head_row + (PIXELS_PER_TILE - 1) * self.a_stride + BF16_CHANNELS_PER_STEP;
            assert!(end <= a.len(), "staged head taps cover the row pairs");
        }
        // The last job's furthest A row: staged row r + 3, tap dx = 2, last step, 16th pixel.
        let a_end = base(jobs - 1)
            + 3 * row
            + 2 * self.a_stride
            + (per_tap - 1) * BF16_CHANNELS_PER_STEP
            + (PIXELS_PER_TILE - 1) * self.a_stride
            + BF16_CHANNELS_PER_STEP;
        assert!(a_end <= a.len(), "staged input covers the row pairs");
        self.run_with(
            tiles,
            jobs,
            |job, b, next_block, two| {
                // SAFETY: every A row read is below `a_end <= a.len()` (asserted
                // for the last job; `base` increases with the job); `run_with`
                // vouches for B.
                unsafe {
                    let head = head.map(|(at, head_row)| (a.as_ptr().add(at(job)), head_row));
                    self.accumulate_row_pair(a.as_ptr().add(base(job)), row, head, per_tap, b, next_block, two)
                }
            },
            emit,
        );
    }

    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    unsafe fn accumulate(
        &self,
        a: *const u16,
        offset: &impl Fn(usize) -> usize,
        b: *const u16,
        next_block: usize,
        two_blocks: bool,
    ) {
        use crate::amx::tiles::tile;
        let a_bytes = self.a_stride * 2;
        let second = PIXELS_PER_TILE * self.a_stride;
        // SAFETY: the caller's contract (see `run`).
        unsafe {
            tile!(zero 0);
            tile!(zero 1);
            tile!(zero 2);
            tile!(zero 3);
            for s in 0..self.steps {
                let pa = a.add(offset(s));
                let pb = b.add(s * B_TILE_ELEMENTS);
                tile!(load 4, pa, a_bytes);
                tile!(load 5, pa.add(second), a_bytes);
                times_b!(4, 5, pb, next_block, two_blocks);
            }
        }
    }

    /// Two output rows × 16 pixels: accumulators tmm0/tmm2 (row 0, blocks
    /// 0/1) and tmm1/tmm3 (row 1); A tiles tmm4/tmm5 alternate between staged
    /// rows, B tiles tmm6/tmm7. Sums run dx, then the step's channels, then dy.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn accumulate_row_pair(
        &self,
        a: *const u16,
        row: usize,
        head: Option<(*const u16, usize)>,
        per_tap: usize,
        b: *const u16,
        next_block: usize,
        two_blocks: bool,
    ) {
        use crate::amx::tiles::tile;
        let a_bytes = self.a_stride * 2;
        // SAFETY: the caller's contract (see `run_row_pairs`); B tiles
        // `((dy·3 + dx)·per_tap + k)·512` are inside the pair's blocks.
        unsafe {
            tile!(zero 0);
            tile!(zero 1);
            tile!(zero 2);
            tile!(zero 3);
            // K step 0 of an input with a head: each output row's own im2col'd tile.
            if let Some((pa, head_row)) = head {
                tile!(load 4, pa, a_bytes);
                tile!(load 5, pa.add(head_row), a_bytes);
                times_b!(4, 5, b, next_block, two_blocks);
            }
            let b = b.add(usize::from(head.is_some()) * B_TILE_ELEMENTS);
            for dx in 0..3 {
                for k in 0..per_tap {
                    let pa = a.add(dx * self.a_stride + k * BF16_CHANNELS_PER_STEP);
                    let pb = |dy: usize| b.add(((dy * 3 + dx) * per_tap + k) * B_TILE_ELEMENTS);
                    tile!(load 4, pa, a_bytes);
                    tile!(load 5, pa.add(row), a_bytes);
                    // dy = 0: row 0 reads staged row 0 (tmm4), row 1 staged row 1 (tmm5).
                    times_b!(4, 5, pb(0), next_block, two_blocks);
                    // dy = 1: staged rows 1 (tmm5) and 2 (now tmm4).
                    tile!(load 4, pa.add(2 * row), a_bytes);
                    times_b!(5, 4, pb(1), next_block, two_blocks);
                    // dy = 2: staged rows 2 (tmm4) and 3 (now tmm5).
                    tile!(load 5, pa.add(3 * row), a_bytes);
                    times_b!(4, 5, pb(2), next_block, two_blocks);
                }
            }
        }
    }

    #[cfg(not(target_arch = "x86_64"))]
    #[allow(clippy::too_many_arguments)]
    unsafe fn accumulate_row_pair(
        &self,
        _a: *const u16,
        _row: usize,
        _head: Option<(*const u16, usize)>,
        _per_tap: usize,
        _b: *const u16,
        _next_block: usize,
        _two_blocks: bool,
    ) {
        unreachable!("TileScope::begin refuses to start without AMX")
    }

    #[cfg(not(target_arch = "x86_64"))]
    unsafe fn accumulate(
        &self,
        _a: *const u16,
        _offset: &impl Fn(usize) -> usize,
        _b: *const u16,
        _next_block: usize,
        _two_blocks: bool,
    ) {
        unreachable!("TileScope::begin refuses to start without AMX")
    }
}

/// Stores the finished tiles of a block pair (`tiles`: one or two blocks from
/// the same first channel, `channels` of the layer's outputs from there on)
/// rounded to bf16, pixel `i < n` at `o[at(i)..]`: with two whole blocks each
/// pixel's 32 channels in one `vcvtne2ps2bf16` and one 64-byte store, else
/// block by block — only the layer's channels, so padding channels stay zero.
#[inline(always)]
pub(super) fn store_staged(tiles: &[Finished], n: usize, channels: usize, o: &mut [u16], at: impl Fn(usize) -> usize) {
    match tiles {
        [a, b] if channels >= 2 * LANES => Finished::for_row_pairs([a, b], n, |i, low, high| {
            let at = at(i);
            round_pair(low, high, &mut o[at..at + 2 * LANES]);
        }),
        _ => {
            for (j, tile) in tiles.iter().enumerate() {
                let lanes = (channels - j * LANES).min(LANES);
                tile.for_rows(n, |i, values| {
                    let at = at(i) + j * LANES;
                    round_run(&values[..lanes], &mut o[at..at + lanes]);
                });
            }
        }
    }
}
