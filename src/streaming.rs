//! Bands and carried rows: how a chain of 3×3 layers walks down a thread's
//! rows band by band, keeping the rows the next band needs instead of
//! recomputing them.

use crate::buffers::BandScratch;
use fdscs_kernels::amx::conv::{self as amx, LayerOut};
use fdscs_kernels::table::{ChainKernels, Conv3x3Kernel, Kernels};
use fdscs_kernels::{Concat, ConvWeights, Epilogue};

/// Rows `start .. end` of a map.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Rows {
    pub start: usize,
    pub end: usize,
}

impl Rows {
    pub fn len(&self) -> usize {
        self.end - self.start
    }

    /// These rows grown by `k` on each side, clipped to `0 .. height`: the rows a
    /// chain of `k` 3×3 layers needs to produce these.
    pub fn grow(&self, k: usize, height: usize) -> Rows {
        Rows { start: self.start.saturating_sub(k), end: (self.end + k).min(height) }
    }

    /// The rows a chain of `k` 3×3 layers needs to produce these when each
    /// layer computes whole tiles of `align` rows (`Tuning::row_align`): `k`
    /// times, grown by one and widened to tile bounds. `grow(k)` when `align` is 1.
    pub fn reach(&self, k: usize, height: usize, align: usize) -> Rows {
        (0..k).fold(*self, |r, _| r.grow(1, height).aligned(height, align))
    }

    /// What a band's two-link chain needs for these output rows: the rows of
    /// the layer two before the output (`reach(2)`), of the layer just before
    /// (`reach(1)`), and the first row of the latter that the output layer
    /// reads (one above these rows) — what its link must still carry.
    pub fn chain(&self, height: usize, align: usize) -> (Rows, Rows, usize) {
        (self.reach(2, height, align), self.reach(1, height, align), self.grow(1, height).start)
    }

    /// These rows widened to tile bounds of `align` rows (clipped to the map).
    pub fn aligned(&self, height: usize, align: usize) -> Rows {
        Rows { start: self.start / align * align, end: self.end.next_multiple_of(align).min(height) }
    }
}

/// The rows `rows` of one layer's output, kept at the front of `buf` while a
/// thread walks down its chunk of rows band by band: rows still needed by the
/// next band are moved to the front instead of being recomputed.
pub(crate) struct CarriedBuf<'a, T = f32> {
    buf: &'a mut [T],
    row_len: usize,
    rows: Rows,
}

impl<'a, T: Copy> CarriedBuf<'a, T> {
    pub fn new(buf: &'a mut [T], row_len: usize) -> CarriedBuf<'a, T> {
        CarriedBuf { buf, row_len, rows: Rows { start: 0, end: 0 } }
    }

    /// Makes the window hold `need` (rows only ever move down): keeps the rows
    /// already computed, and returns the rows still to compute.
    pub fn slide(&mut self, need: Rows) -> Rows {
        self.slide_keeping(need, 0)
    }

    /// As [`CarriedBuf::slide`], but the held rows above `keep` — rows of
    /// `need` that the consumer has read already — are dropped instead of
    /// carried down, so that fewer rows move to the front. A window that
    /// starts over still computes all of `need`, whose start is aligned.
    pub fn slide_keeping(&mut self, need: Rows, keep: usize) -> Rows {
        if self.starts_over(need, keep) {
            self.rows = Rows { start: need.start, end: need.start };
        } else if need.start > self.rows.start {
            // Rows move anyway: move only those still to be read.
            let start = need.start.max(keep);
            let drop = (start - self.rows.start) * self.row_len;
            self.buf.copy_within(drop..self.rows.len() * self.row_len, 0);
            self.rows.start = start;
        }
        Rows { start: self.rows.end, end: need.end }
    }

    /// The rows `slide_keeping(need, keep)` would return to compute, without sliding.
    pub fn pending(&self, need: Rows, keep: usize) -> Rows {
        if self.starts_over(need, keep) { need } else { Rows { start: self.rows.end, end: need.end } }
    }

    /// Whether the held rows cannot serve `need` from `keep` on: the window
    /// then starts over at `need`'s (aligned) start.
    fn starts_over(&self, need: Rows, keep: usize) -> bool {
        let start = need.start.max(keep);
        start < self.rows.start || start >= self.rows.end
    }

    /// Room for rows `todo` (which `slide` returned); they count as held afterwards.
    pub fn append(&mut self, todo: Rows) -> &mut [T] {
        let at = (todo.start - self.rows.start) * self.row_len;
        self.rows.end = todo.end;
        &mut self.buf[at..at + todo.len() * self.row_len]
    }

    /// Elements of one row.
    pub fn row_len(&self) -> usize {
        self.row_len
    }

    /// Rows `r` (held by the window).
    pub fn rows(&self, r: Rows) -> &[T] {
        self.rows_and_spare(r, 0)
    }

    /// Rows `r` and the `spare` buffer rows after them (whatever they hold).
    pub fn rows_and_spare(&self, r: Rows, spare: usize) -> &[T] {
        debug_assert!(r.start >= self.rows.start && r.end <= self.rows.end, "rows held");
        &self.buf[(r.start - self.rows.start) * self.row_len..(r.end + spare - self.rows.start) * self.row_len]
    }
}

/// A 3×3 layer on a window: `src` holds rows `src_rows` of the input map, which
/// must be `out_rows` grown by one row each side (clipped to the map), and `out`
/// receives rows `out_rows`. The kernel sees the window as the whole map: the
/// window's first/last row is an image border exactly when it is the map's.
pub(crate) fn conv_window(
    k: Conv3x3Kernel,
    w: &ConvWeights,
    src: Concat,
    src_rows: Rows,
    width: usize,
    out: &mut [f32],
    out_rows: Rows,
) {
    debug_assert!(src_rows.start == out_rows.start.saturating_sub(1) && src_rows.end >= out_rows.end);
    k(src, src_rows.len(), width, w, Epilogue::Relu, out, out_rows.start - src_rows.start);
}

/// The U-Net's input `[lrl, context]`, reflect-padded (model.md §6), in windows a
/// thread carries down its chunk: one fp32 window of 35 channels — or, with
/// the context map stored as bf16 (fast path), `lrl` (fp32) and the context
/// (bf16) padded apart, which u1u1_5's head-layer kernel reads as they are:
/// no fp32 copy of the context and no rounding when u1u1_5 stages its input.
pub(crate) enum PaddedInput<'a> {
    F32(CarriedBuf<'a>),
    Split { lrl: CarriedBuf<'a>, context: CarriedBuf<'a, u16>, chains: ChainKernels },
}

impl<'a> PaddedInput<'a> {
    /// Windows in `buf` for padded rows `pw` wide, for a context map stored as `context`.
    pub(crate) fn new(buf: &'a mut [f32], pw: usize, context: MapFormat, k: &Kernels) -> PaddedInput<'a> {
        match context {
            MapFormat::F32 => PaddedInput::F32(CarriedBuf::new(buf, pw * 35)),
            MapFormat::Bf16InSlots => {
                let chains = k.chains.expect("a bf16 context map goes with the chain kernels");
                // A row takes 3 fp32 and 32 bf16 values: the room of 19 floats.
                let rows = buf.len() / (pw * 19);
                let (lrl, context) = buf.split_at_mut(rows * pw * 3);
                let context = CarriedBuf::new(&mut bytemuck::cast_slice_mut(context)[..rows * pw * 32], pw * 32);
                PaddedInput::Split { lrl: CarriedBuf::new(lrl, pw * 3), context, chains }
            }
        }
    }

    /// Makes the windows hold padded rows `need`, padding the rows they lack
    /// from the `h × w` maps `lrl` and `context`; the fp32 window carries only
    /// its rows from `keep` on ([`CarriedBuf::slide_keeping`]).
    pub(crate) fn hold(
        &mut self,
        (need, keep): (Rows, usize),
        k: &Kernels,
        lrl: &[f32],
        context: &[f32],
        h: usize,
        w: usize,
    ) {
        match self {
            PaddedInput::F32(window) => {
                let todo = window.slide_keeping(need, keep);
                if todo.len() > 0 {
                    (k.reflect_pad)(Concat::pair(lrl, 3, context, 32), h, w, window.append(todo), todo.start);
                }
            }
            PaddedInput::Split { lrl: lrl_window, context: context_window, chains } => {
                let todo = lrl_window.slide(need);
                context_window.slide(need);
                if todo.len() > 0 {
                    (chains.pad_lrl)(lrl, 3, w * 3, h, w, lrl_window.append(todo), todo.start);
                    // Each context row is bf16 in its fp32 slot: rows 2·w·32 values apart.
                    let bf16 = bytemuck::cast_slice::<f32, u16>(context);
                    (chains.pad_context)(bf16, 32, 2 * w * 32, h, w, context_window.append(todo), todo.start);
                }
            }
        }
    }

    /// u1u1_5 (`weights`) on the held padded rows around `todo` (a band of the
    /// `ph × pw` padded map) into `out`.
    pub(crate) fn first_layer(
        &self,
        k: &Kernels,
        weights: &ConvWeights,
        todo: Rows,
        ph: usize,
        pw: usize,
        out: CarriedSlots,
    ) {
        let src_rows = todo.grow(1, ph);
        match (self, out) {
            (PaddedInput::F32(window), out) => {
                conv_into(k, weights, Concat::single(window.rows(src_rows), 35), src_rows, pw, out.into(), todo)
            }
            (PaddedInput::Split { lrl, context, chains }, CarriedSlots::Staged(o)) => {
                let (head, body, row0) = (lrl.rows(src_rows), context.rows(src_rows), todo.start - src_rows.start);
                (chains.to_staged_bf16_body)(head, body, pw * 32, src_rows.len(), pw, weights, Epilogue::Relu, o, row0)
            }
            (PaddedInput::Split { .. }, CarriedSlots::Map(_)) => {
                unreachable!("a bf16 context goes with a staged u1u1_5 link")
            }
        }
    }
}

/// A level's up path, streamed over rows with carried windows: the learned
/// upsampling of the output of the level below (whole coarse rows: each gives
/// two fine rows; ±2 rows), `merge` on [skip, upsampled] (±1 row), then
/// `refine`. Only the refined rows leave it, band by band.
pub(crate) struct UpPath<'a> {
    pub(crate) kernels: &'a Kernels,
    /// Learned upsampling, merge, refine.
    pub(crate) layers: [&'a ConvWeights; 3],
    pub(crate) coarse: &'a [f32],
    pub(crate) coarse_width: usize,
    pub(crate) skip: &'a [f32],
    pub(crate) height: usize,
    pub(crate) width: usize,
    /// Probing: fp32 carried rows, so that the merged map can be read whole.
    pub(crate) probing: bool,
    /// How `skip` is stored (bf16 in its fp32 row slots: level 5 on the fast
    /// path, read by the staged path only).
    pub(crate) skip_format: MapFormat,
}

impl UpPath<'_> {
    /// Walks rows `span` down in bands of `band_rows`, handing each band's
    /// refined rows to `sink(rows, values)`. The refined rows go to `out` (the
    /// rows of `span` of the level's output map) when given, else to `s.third`.
    /// Windows: `s.first` (upsampled), `s.second` (merged).
    pub(crate) fn stream(
        &self,
        span: Rows,
        band_rows: usize,
        s: &mut BandScratch,
        mut out: Option<&mut [f32]>,
        mut sink: impl FnMut(Rows, &[f32]),
    ) {
        if self.kernels.chains.is_some() && !self.probing {
            return self.stream_staged(span, band_rows, s, out, sink);
        }
        assert!(self.skip_format == MapFormat::F32, "a bf16 skip map is read by the staged path");
        let [up_layer, merge, refine] = self.layers;
        let (height, width, n) = (self.height, self.width, merge.cin / 2);
        let coarse_row = self.coarse_width * up_layer.cin;
        let (kernels, kup) = (self.kernels, self.kernels.learned_upsampling);
        let mut upsampled = CarriedBuf::new(&mut s.first, width * n);
        let align = kernels.row_align(&[merge, refine]);
        let held = (!self.probing).then_some(band_rows + 2 * align);
        let mut merged = Carried::new(kernels, &mut s.second, height, width, merge.cout, held);
        for y0 in (span.start..span.end).step_by(band_rows) {
            let rows = Rows { start: y0, end: (y0 + band_rows).min(span.end) };
            // refine reads the merged rows from `read` on.
            let (r2, r1, read) = rows.chain(height, align);
            // Whole coarse rows: pairs of fine rows.
            let keep = merged.first_read(r1, read) / 2 * 2;
            let todo = upsampled.slide_keeping(Rows { start: r2.start / 2 * 2, end: r2.end.div_ceil(2) * 2 }, keep);
            if todo.len() > 0 {
                let coarse = &self.coarse[todo.start / 2 * coarse_row..todo.end / 2 * coarse_row];
                kup(coarse, self.coarse_width, up_layer, Epilogue::Relu, upsampled.append(todo));
            }
            merged.fill_keeping(r1, read, |todo, out| {
                let src_rows = todo.grow(1, height);
                let skip = &self.skip[src_rows.start * width * n..src_rows.end * width * n];
                let src = Concat::pair(skip, n, upsampled.rows(src_rows), n);
                conv_into(kernels, merge, src, src_rows, width, out.into(), todo);
            });
            let row_len = width * refine.cout;
            let refined = match out.as_deref_mut() {
                Some(map) => &mut map[(rows.start - span.start) * row_len..(rows.end - span.start) * row_len],
                None => &mut s.third[..rows.len() * row_len],
            };
            merged.feed(kernels, refine, rows, width, LayerOut::Map(refined));
            sink(rows, refined);
        }
    }

    /// [`UpPath::stream`] on the fast path: the merge layer's input rows
    /// `[skip, upsampled]` are staged once each, as they enter a link of their
    /// own (`s.first`) that carries them down the bands — where staging the
    /// fp32 rows inside every merge call staged each row 1.5 times (the halo
    /// rows of 4-row bands) and the upsampled rows went through fp32 maps. Each
    /// coarse row is upsampled once into `s.up_pair`, its two fine rows staged
    /// as they are needed. The same arithmetic: each value rounded to bf16 once,
    /// where the merge kernel would have rounded it.
    fn stream_staged(
        &self,
        span: Rows,
        band_rows: usize,
        s: &mut BandScratch,
        mut out: Option<&mut [f32]>,
        mut sink: impl FnMut(Rows, &[f32]),
    ) {
        let [up_layer, merge, refine] = self.layers;
        let (height, width, n) = (self.height, self.width, merge.cin / 2);
        let coarse_row = self.coarse_width * up_layer.cin;
        let (kernels, kup) = (self.kernels, self.kernels.learned_upsampling);
        let chains = kernels.chains.expect("the staged up path runs with chains");
        // The staged links' sizes assume a row-by-row 3×3 kernel (the chain tiers').
        debug_assert_eq!(kernels.tuning.row_align, 1, "staged chains with tiles of rows");
        let BandScratch { first, second, third, up_pair } = s;
        let up_pair = &mut up_pair[..2 * width * n];
        let mut upsampled_coarse_row = None;
        let mut merge_in = Carried::new(kernels, first, height, width, 2 * n, Some(band_rows + 4));
        let mut merged = Carried::new(kernels, second, height, width, merge.cout, Some(band_rows + 2));
        for y0 in (span.start..span.end).step_by(band_rows) {
            let rows = Rows { start: y0, end: (y0 + band_rows).min(span.end) };
            merge_in.fill(rows.grow(2, height), |todo, dst| {
                let row_len = match &dst {
                    CarriedSlots::Staged(_) => amx::staged_row_len(width, 2 * n),
                    CarriedSlots::Map(_) => width * 2 * n,
                };
                let mut dst = dst;
                for (i, y) in (todo.start..todo.end).enumerate() {
                    if upsampled_coarse_row != Some(y / 2) {
                        let coarse = &self.coarse[y / 2 * coarse_row..(y / 2 + 1) * coarse_row];
                        kup(coarse, self.coarse_width, up_layer, Epilogue::Relu, up_pair);
                        upsampled_coarse_row = Some(y / 2);
                    }
                    let up = &up_pair[(y % 2) * width * n..(y % 2 + 1) * width * n];
                    let skip = &self.skip[y * width * n..(y + 1) * width * n];
                    match &mut dst {
                        CarriedSlots::Staged(o) => {
                            let o = &mut o[i * row_len..(i + 1) * row_len];
                            if self.skip_format == MapFormat::Bf16InSlots {
                                (chains.stage_row_bf16_f32)(bf16_in_slot(skip), n, up, n, width, o);
                            } else {
                                (chains.stage_row)(Concat::pair(skip, n, up, n), width, o);
                            }
                        }
                        CarriedSlots::Map(o) => {
                            // A link too narrow to stage holds fp32 rows: the pairs side by side.
                            let o = &mut o[i * row_len..(i + 1) * row_len];
                            for (x, pixel) in o.chunks_exact_mut(2 * n).enumerate() {
                                if self.skip_format == MapFormat::Bf16InSlots {
                                    for (d, &h) in pixel[..n].iter_mut().zip(&bf16_in_slot(skip)[x * n..(x + 1) * n]) {
                                        *d = fdscs_kernels::amx::bf16_to_f32(h);
                                    }
                                } else {
                                    pixel[..n].copy_from_slice(&skip[x * n..(x + 1) * n]);
                                }
                                pixel[n..].copy_from_slice(&up[x * n..(x + 1) * n]);
                            }
                        }
                    }
                }
            });
            merged.fill(rows.grow(1, height), |todo, dst| merge_in.feed(kernels, merge, todo, width, dst.into()));
            let row_len = width * refine.cout;
            let refined = match out.as_deref_mut() {
                Some(map) => &mut map[(rows.start - span.start) * row_len..(rows.end - span.start) * row_len],
                None => &mut third[..rows.len() * row_len],
            };
            merged.feed(kernels, refine, rows, width, LayerOut::Map(refined));
            sink(rows, refined);
        }
    }
}

/// A 3×3 layer on rows `src_rows` of a map (see [`conv_window`]) into either
/// kind of output: fp32 rows, or the staged rows of a bf16 link.
pub(crate) fn conv_into(
    k: &Kernels,
    w: &ConvWeights,
    src: Concat,
    src_rows: Rows,
    width: usize,
    out: LayerOut,
    out_rows: Rows,
) {
    match out {
        LayerOut::Map(o) => conv_window(k.conv3x3, w, src, src_rows, width, o, out_rows),
        LayerOut::Staged(o) => {
            let to_staged = k.chains.expect("staged chains need the link kernels").to_staged;
            to_staged(src, src_rows.len(), width, w, Epilogue::Relu, o, out_rows.start - src_rows.start);
        }
        LayerOut::Bf16Rows { rows, stride } => {
            let to_bf16_rows = k.chains.expect("bf16 rows need the link kernels").to_bf16_rows;
            to_bf16_rows(src, src_rows.len(), width, w, Epilogue::Relu, rows, stride, out_rows.start - src_rows.start);
        }
    }
}

/// The rows a [`Carried`] has a producer write: fp32 map rows, or staged bf16
/// rows — the two kinds of [`LayerOut`] a link holds.
pub(crate) enum CarriedSlots<'a> {
    Map(&'a mut [f32]),
    Staged(&'a mut [u16]),
}

impl<'a> From<CarriedSlots<'a>> for LayerOut<'a> {
    fn from(rows: CarriedSlots<'a>) -> LayerOut<'a> {
        match rows {
            CarriedSlots::Map(o) => LayerOut::Map(o),
            CarriedSlots::Staged(o) => LayerOut::Staged(o),
        }
    }
}

/// What one 3×3 layer of a chain hands the next, kept while a thread walks
/// down its rows band by band: the rows of the layer's output in a `CarriedBuf`,
/// as fp32 — or, on the fast path, as bf16 rows in the staged layout the next
/// layer's tiles read (no staging there, half the bytes), with a zero row
/// standing for the row above the map and one for the row below it.
pub(crate) enum Carried<'a> {
    F32 { rows: CarriedBuf<'a>, channels: usize, height: usize },
    Staged { rows: CarriedBuf<'a, u16>, height: usize },
}

impl<'a> Carried<'a> {
    /// A link for a `height × width × channels` map in `buf`, holding up to
    /// `held` rows at once (`None`: probing, fp32 so that the map can be read).
    /// Staged when the kernels have links and `buf` has room for the staged
    /// rows (the two zero rows and a spare row included: staged rows are
    /// padded to 32 pixels and 32 channels, so on narrow maps they can take
    /// more room than fp32 rows).
    pub(crate) fn new(
        k: &Kernels,
        buf: &'a mut [f32],
        height: usize,
        width: usize,
        channels: usize,
        held: Option<usize>,
    ) -> Carried<'a> {
        if Carried::stages(k, buf.len(), width, channels, held) {
            let row_len = amx::staged_row_len(width, channels);
            Carried::Staged { rows: CarriedBuf::new(bytemuck::cast_slice_mut(buf), row_len), height }
        } else {
            Carried::F32 { rows: CarriedBuf::new(buf, width * channels), channels, height }
        }
    }

    /// Whether [`Carried::new`] makes a staged link with a buffer of `buf_len` floats.
    pub(crate) fn stages(k: &Kernels, buf_len: usize, width: usize, channels: usize, held: Option<usize>) -> bool {
        let row_len = amx::staged_row_len(width, channels);
        k.chains.is_some() && held.is_some_and(|rows| (rows + 3) * row_len <= 2 * buf_len)
    }

    /// Makes the link hold map rows `need`; `produce(todo, out)` computes the
    /// rows `todo` it lacks into `out`.
    pub(crate) fn fill(&mut self, need: Rows, produce: impl FnOnce(Rows, CarriedSlots)) {
        self.fill_keeping(need, 0, produce)
    }

    /// As [`Carried::fill`], carrying only the held rows from `keep` on: the
    /// consumer reads no row above it again (fp32 links; staged links carry
    /// every held row, as `fill`).
    pub(crate) fn fill_keeping(&mut self, need: Rows, keep: usize, produce: impl FnOnce(Rows, CarriedSlots)) {
        match self {
            Carried::F32 { rows, .. } => {
                let todo = rows.slide_keeping(need, keep);
                if todo.len() > 0 {
                    produce(todo, CarriedSlots::Map(rows.append(todo)));
                }
            }
            Carried::Staged { rows, height } => {
                // Staged row e holds map row e − 1: rows 0 and height + 1 are the zero rows.
                let h = *height;
                let start = if need.start == 0 { 0 } else { need.start + 1 };
                let end = if need.end == h { h + 2 } else { need.end + 1 };
                let todo = rows.slide(Rows { start, end });
                if todo.len() == 0 {
                    return;
                }
                let row_len = rows.row_len();
                let dst = rows.append(todo);
                if todo.start == 0 {
                    dst[..row_len].fill(0);
                }
                if todo.end == h + 2 {
                    let last = dst.len() - row_len;
                    dst[last..].fill(0);
                }
                let map = Rows { start: todo.start.max(1) - 1, end: todo.end.min(h + 1) - 1 };
                if map.len() > 0 {
                    let at = (map.start + 1 - todo.start) * row_len;
                    produce(map, CarriedSlots::Staged(&mut dst[at..at + map.len() * row_len]));
                }
            }
        }
    }

    /// The first row of the layer before that `fill_keeping(need, keep)`
    /// reads (each row it computes reads the row above): what that layer's
    /// link must still hold. 0 for a staged link, which does not tell.
    pub(crate) fn first_read(&self, need: Rows, keep: usize) -> usize {
        match self {
            Carried::F32 { rows, height, .. } => rows.pending(need, keep).grow(1, *height).start,
            Carried::Staged { .. } => 0,
        }
    }

    /// Runs `w` over the rows around `out_rows` (which the link must hold, grown
    /// by one each side) into `out`.
    pub(crate) fn feed(&self, k: &Kernels, w: &ConvWeights, out_rows: Rows, width: usize, out: LayerOut) {
        match self {
            Carried::F32 { rows, channels, height } => {
                let src_rows = out_rows.grow(1, *height);
                conv_into(k, w, Concat::single(rows.rows(src_rows), *channels), src_rows, width, out, out_rows);
            }
            Carried::Staged { rows, .. } => {
                // Staged rows out_rows.start ..= out_rows.end + 1 are map rows
                // out_rows.start − 1 ..= out_rows.end; an odd count reads a spare.
                let around = Rows { start: out_rows.start, end: out_rows.end + 2 };
                let staged = rows.rows_and_spare(around, out_rows.len() % 2);
                let from_staged = k.chains.expect("staged chains need the link kernels").from_staged;
                from_staged(staged, width, w, Epilogue::Relu, out);
            }
        }
    }
}

/// How a map that only bf16 kernels read later is stored: fp32, or each row
/// as bf16 in the first half of its fp32 row slot ([`bf16_in_slot`]), so the
/// plan is the same for both and each row stays in its own slot (the chunks a
/// thread writes stay its own).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(crate) enum MapFormat {
    #[default]
    F32,
    Bf16InSlots,
}

impl MapFormat {
    /// Where a layer writes `rows` of such a map, rows of `row_len` fp32 slots.
    pub fn rows_out(self, rows: &mut [f32], row_len: usize) -> LayerOut<'_> {
        match self {
            MapFormat::F32 => LayerOut::Map(rows),
            MapFormat::Bf16InSlots => LayerOut::Bf16Rows { rows: bytemuck::cast_slice_mut(rows), stride: 2 * row_len },
        }
    }

    /// Where a layer writes the values `range` of one row of such a map.
    pub fn pixels_out(self, row: &mut [f32], range: std::ops::Range<usize>) -> LayerOut<'_> {
        match self {
            MapFormat::F32 => LayerOut::Map(&mut row[range]),
            MapFormat::Bf16InSlots => {
                let rows = &mut bf16_in_slot_mut(row)[range];
                let stride = rows.len();
                LayerOut::Bf16Rows { rows, stride }
            }
        }
    }
}

/// A 3×3 layer on `[head, body]` — `head` an fp32 map, `body` a map stored as
/// its format says, both `width` wide — for the rows `todo` a carried layer
/// lacks, into its slots `out`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn conv_on_pair(
    k: &Kernels,
    w: &ConvWeights,
    (head, head_channels): (&[f32], usize),
    (body, body_channels, format): (&[f32], usize, MapFormat),
    todo: Rows,
    height: usize,
    width: usize,
    out: CarriedSlots,
) {
    let src_rows = todo.grow(1, height);
    match (format, out) {
        (MapFormat::F32, out) => {
            let src = Concat::pair(head, head_channels, body, body_channels)
                .pixels(src_rows.start * width..src_rows.end * width);
            conv_into(k, w, src, src_rows, width, out.into(), todo);
        }
        (MapFormat::Bf16InSlots, CarriedSlots::Staged(o)) => {
            // Each body row is bf16 in the first half of its fp32 slot.
            let chains = k.chains.expect("a bf16 map goes with the chain kernels");
            let head = &head[src_rows.start * width * head_channels..src_rows.end * width * head_channels];
            let body = bytemuck::cast_slice::<f32, u16>(&body[src_rows.start * width * body_channels..]);
            let row0 = todo.start - src_rows.start;
            let f = chains.to_staged_bf16_body;
            f(head, body, 2 * width * body_channels, src_rows.len(), width, w, Epilogue::Relu, o, row0);
        }
        (MapFormat::Bf16InSlots, CarriedSlots::Map(_)) => unreachable!("a bf16 map is read by staged carried rows"),
    }
}

/// The 2×2 max-pool of the rows `rows` of a map stored as `format` (`band`:
/// those rows, `width × channels` each; `rows.start` even) into `pooled` — the
/// pooled rows of the chunk that starts at map row `c0` (even) — when given.
#[allow(clippy::too_many_arguments)]
pub(crate) fn pool_rows(
    k: &Kernels,
    format: MapFormat,
    band: &[f32],
    rows: Rows,
    c0: usize,
    width: usize,
    channels: usize,
    pooled: Option<&mut [f32]>,
) {
    let Some(p) = pooled else { return };
    debug_assert!(rows.start.is_multiple_of(2) && c0.is_multiple_of(2) && rows.len().is_multiple_of(2));
    let pooled_row = width / 2 * channels;
    let at = (rows.start - c0) / 2 * pooled_row;
    let p = &mut p[at..at + rows.len() / 2 * pooled_row];
    match format {
        MapFormat::F32 => (k.maxpool)(band, rows.len(), width, channels, p),
        MapFormat::Bf16InSlots => {
            let chains = k.chains.expect("a bf16 map goes with the chain kernels");
            (chains.maxpool_bf16)(bytemuck::cast_slice(band), 2 * width * channels, rows.len(), width, channels, p);
        }
    }
}

/// A map row kept as bf16 in the first half of its fp32 slot — the fast path's
/// signature and skip₅, which only bf16 kernels read later. Each row stays in
/// its own slot, so the chunks a thread writes stay its own; rows of such a
/// map are `2 ·` (the fp32 row length) bf16 values apart.
pub(crate) fn bf16_in_slot(slot: &[f32]) -> &[u16] {
    &bytemuck::cast_slice(slot)[..slot.len()]
}

/// [`bf16_in_slot`], writable.
pub(crate) fn bf16_in_slot_mut(slot: &mut [f32]) -> &mut [u16] {
    let len = slot.len();
    &mut bytemuck::cast_slice_mut(slot)[..len]
}

#[cfg(test)]
mod tests {
    //! Which held row is which map row: a producer writes each map row's
    //! number into it, and the consumers must see exactly the rows they ask for.
    use super::*;
    use fdscs_kernels::table::{KernelSet, Precision};
    use std::cell::RefCell;

    /// Marks map row `y` as `y + 1`, so that 0 stands for a zero row.
    fn mark(y: usize) -> f32 {
        (y + 1) as f32
    }

    /// A window that drops the rows its consumer has read still holds every
    /// row the consumer reads next, computes each row once, and moves fewer
    /// rows than one that carries all it was asked for (4-row tiles, as the
    /// int8 tiers' chains: the producer's rows reach two tiles past the band).
    #[test]
    fn a_window_keeping_only_unread_rows_serves_its_consumer() {
        for (height, band, align) in [(30, 4, 4), (13, 4, 4), (9, 4, 1), (47, 8, 4), (5, 4, 4)] {
            let row_len = 2;
            let mut moved = [0usize; 2];
            for (k, keeping) in [false, true].into_iter().enumerate() {
                let mut buf = vec![0.0f32; (band + 4 * align + 2) * row_len];
                let mut window = CarriedBuf::new(&mut buf, row_len);
                let mut consumer = Rows { start: 0, end: 0 };
                let mut computed = vec![0; height];
                for y0 in (0..height).step_by(band) {
                    let rows = Rows { start: y0, end: (y0 + band).min(height) };
                    // The consumer (one 3×3 layer) computes its rows of `rows.reach(1)` it lacks.
                    let want = rows.reach(1, height, align);
                    let from = want.start.max(if keeping { rows.start.saturating_sub(1) } else { 0 });
                    let todo_c = if from < consumer.start || from >= consumer.end {
                        want
                    } else {
                        Rows { start: consumer.end, end: want.end }
                    };
                    let keep = if keeping { todo_c.start.saturating_sub(1) } else { 0 };
                    let before = window.rows;
                    let todo = window.slide_keeping(rows.reach(2, height, align), keep);
                    if window.rows.start > before.start && window.rows.start < before.end {
                        moved[k] += before.end - window.rows.start;
                    }
                    let out = window.append(todo);
                    for (i, y) in (todo.start..todo.end).enumerate() {
                        out[i * row_len..(i + 1) * row_len].fill(mark(y));
                        computed[y] += 1;
                    }
                    let read = todo_c.grow(1, height);
                    let expect: Vec<f32> = (read.start..read.end).flat_map(|y| [mark(y); 2]).collect();
                    assert_eq!(window.rows(read), &expect[..], "height {height} band {band} at {y0}");
                    consumer = if todo_c == want { want } else { Rows { start: from, end: want.end } };
                }
                assert!(computed.iter().all(|&c| c == 1), "each row computed once: {computed:?}");
            }
            assert!(moved[1] <= moved[0], "keeping fewer rows moves fewer: {moved:?}");
            if height > 3 * band && align > 1 {
                assert!(moved[1] < moved[0], "and strictly fewer with tiles of rows: {moved:?}");
            }
        }
    }

    #[test]
    fn a_window_holds_the_rows_asked_for_and_computes_each_once() {
        for (height, band, halo) in [(1, 1, 1), (7, 2, 1), (13, 4, 2), (30, 4, 3), (9, 20, 2)] {
            let row_len = 3;
            let mut buf = vec![0.0f32; (band + 2 * halo) * row_len];
            let mut window = CarriedBuf::new(&mut buf, row_len);
            let mut computed = vec![0; height];
            for y0 in (0..height).step_by(band) {
                let need = Rows { start: y0, end: (y0 + band).min(height) }.grow(halo, height);
                let todo = window.slide(need);
                let rows = window.append(todo);
                for (i, y) in (todo.start..todo.end).enumerate() {
                    rows[i * row_len..(i + 1) * row_len].fill(mark(y));
                    computed[y] += 1;
                }
                let held = window.rows(need);
                let expect: Vec<f32> = (need.start..need.end).flat_map(|y| [mark(y); 3]).collect();
                assert_eq!(held, &expect[..], "height {height} band {band} halo {halo} at {y0}");
            }
            assert!(computed.iter().all(|&c| c == 1), "each row computed once: {computed:?}");
        }
    }

    #[test]
    fn reach_is_grow_row_by_row_and_whole_tiles_with_tiles() {
        for (height, start, end) in [(1, 0, 1), (9, 0, 4), (30, 8, 12), (30, 24, 30), (61, 28, 32), (7, 4, 7)] {
            let rows = Rows { start, end };
            for k in 0..4 {
                assert_eq!(rows.reach(k, height, 1), rows.grow(k, height));
                let r = rows.reach(k, height, 4);
                assert!(r.start <= rows.grow(k, height).start && r.end >= rows.grow(k, height).end, "{r:?} covers");
                assert!(r.start.is_multiple_of(4) && (r.end.is_multiple_of(4) || r.end == height), "{r:?} whole tiles");
                // Each layer's source rows (its tiles grown by one) are held by the one before.
                let next = rows.reach(k + 1, height, 4);
                assert!(next.start <= r.grow(1, height).start && next.end >= r.grow(1, height).end);
            }
        }
    }

    thread_local! {
        /// The first value of each row a fake kernel was handed.
        static SEEN: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
    }

    fn record_staged(staged: &[u16], width: usize, w: &ConvWeights, _: Epilogue, _: LayerOut) {
        let row_len = amx::staged_row_len(width, w.cin);
        // The first pixel's first channel sits one zero column in.
        let padded = row_len / (width.div_ceil(32) * 32 + 2);
        let seen = staged.chunks_exact(row_len).map(|r| f32::from(r[padded])).collect();
        SEEN.with(|s| *s.borrow_mut() = seen);
    }

    fn record_f32(src: Concat, height: usize, width: usize, w: &ConvWeights, _: Epilogue, _: &mut [f32], row0: usize) {
        let seen: Vec<f32> = src.first.chunks_exact(width * w.cin).map(|r| r[0]).collect();
        assert_eq!(seen.len(), height);
        SEEN.with(|s| *s.borrow_mut() = [vec![row0 as f32], seen].concat());
    }

    /// Fast reference kernels whose chain kernels record what they read.
    fn recording_kernels() -> Kernels {
        let real = Kernels::of(KernelSet::Reference, Precision::Fast);
        let chains = ChainKernels { from_staged: record_staged, ..real.chains.unwrap() };
        Kernels { chains: Some(chains), conv3x3: record_f32, ..real }
    }

    #[test]
    fn a_staged_link_holds_map_row_y_in_staged_row_y_plus_1_between_zero_rows() {
        let k = recording_kernels();
        let (width, channels) = (5, 32);
        let weights = ConvWeights::new(3, 3, channels, channels, &vec![0.0; 9 * channels * channels], &[0.0; 32]);
        let row_len = amx::staged_row_len(width, channels);
        for (height, band) in [(1, 4), (2, 1), (9, 4), (12, 3)] {
            let mut buf = vec![0.0f32; (band + 2 + 3) * row_len];
            let mut link = Carried::new(&k, &mut buf, height, width, channels, Some(band + 2));
            assert!(matches!(link, Carried::Staged { .. }), "room for staged rows");
            for y0 in (0..height).step_by(band) {
                let rows = Rows { start: y0, end: (y0 + band).min(height) };
                link.fill(rows.grow(1, height), |todo, out| {
                    let CarriedSlots::Staged(o) = out else { panic!("staged rows") };
                    assert_eq!(o.len(), todo.len() * row_len, "room for exactly the rows to compute");
                    for (i, y) in (todo.start..todo.end).enumerate() {
                        o[i * row_len..(i + 1) * row_len].fill(mark(y) as u16);
                    }
                });
                let mut out = vec![0.0; rows.len() * width * channels];
                link.feed(&k, &weights, rows, width, LayerOut::Map(&mut out));
                // Map rows start − 1 ..= end (zero rows beyond the map), and a spare for an odd count.
                let mut expect: Vec<f32> = (rows.start as isize - 1..=rows.end as isize)
                    .map(|y| if y < 0 || y as usize >= height { 0.0 } else { mark(y as usize) })
                    .collect();
                let seen = SEEN.with(|s| s.borrow().clone());
                if rows.len() % 2 == 1 {
                    expect.push(seen[seen.len() - 1]); // whatever the spare holds
                }
                assert_eq!(seen, expect, "height {height} band {band}, rows {rows:?}");
            }
        }
    }

    #[test]
    fn an_f32_link_hands_the_kernel_its_rows_grown_by_one_and_where_the_band_starts() {
        let k = recording_kernels();
        let (width, channels) = (3, 2);
        let weights = ConvWeights::new(3, 3, channels, channels, &vec![0.0; 9 * channels * channels], &[0.0; 2]);
        for (height, band) in [(1, 4), (6, 4), (10, 3)] {
            let mut buf = vec![0.0f32; (band + 2) * width * channels];
            // Probing (`None`): always fp32 rows.
            let mut link = Carried::new(&k, &mut buf, height, width, channels, None);
            for y0 in (0..height).step_by(band) {
                let rows = Rows { start: y0, end: (y0 + band).min(height) };
                link.fill(rows.grow(1, height), |todo, out| {
                    let CarriedSlots::Map(o) = out else { panic!("fp32 rows") };
                    for (i, y) in (todo.start..todo.end).enumerate() {
                        o[i * width * channels..(i + 1) * width * channels].fill(mark(y));
                    }
                });
                let mut out = vec![0.0; rows.len() * width * channels];
                link.feed(&k, &weights, rows, width, LayerOut::Map(&mut out));
                let src = rows.grow(1, height);
                let expect: Vec<f32> =
                    [vec![(rows.start - src.start) as f32], (src.start..src.end).map(mark).collect()].concat();
                assert_eq!(SEEN.with(|s| s.borrow().clone()), expect, "height {height} band {band}, rows {rows:?}");
            }
        }
    }
}
