//! The buffer plan: two slabs sized once per image size, carved into the
//! regions each stage reads and writes, reusing memory once its data is dead,
//! plus per-thread band scratch for the streamed chains of 3×3 layers.
//!
//! With `P` the pixels of the padded U-Net map, slab A holds 32·P floats and
//! slab B 36·P. Which region lives where, stage by stage:
//!
//! | stage                         | reads                 | writes                          |
//! |-------------------------------|-----------------------|---------------------------------|
//! | half res                      | images                | B: yuv, lrl                     |
//! | census                        | B: yuv                | B: census (luma scratch in B)   |
//! | signature                     | B: yuv, census        | A: signature                    |
//! | context (streamed)            | A: signature, B: lrl  | B: context (over yuv, census)   |
//! | U-Net head (streamed)         | B: lrl, context       | A: skip₅ (over signature)       |
//! | max-pool of skip₅             | A: skip₅              | B: L4 input (context dead)      |
//! | levels 4…1                    | A: skip₅              | B: carved as below              |
//! | U-Net tail + out (streamed)   | A: skip₅, B: L4 up    | half-res disparity              |
//!
//! A level's down pair (two 3×3 layers) and its up path (learned upsampling,
//! merge, refine) are streamed through band windows, so a level keeps three
//! maps: its input, its skip and its `up` (the up path's output, read by the
//! level above). Each down pair max-pools its output band by band into the
//! next level's input, so that input must not overlap what the pair reads.
//! Levels 4…1 in B, in units of P: `[0, 12)` L4 skip, `[24, 36)` L4 up with
//! L4's input in its first 8 (dead before L4's up path writes it), and L3,
//! L2, L1 carved from 12·P on (all dead but L3's up by the time L4's up path
//! runs; L3's up, carved first, is `[12, 16)`). The head pools skip₅ in a
//! pass of its own, once context and lrl are dead: pooled band by band, L4's
//! input had to lie past them, and B held 43·P (3.4 MB more at KITTI's size).
//!
//! On the fast path the signature, context and skip₅ regions hold their rows as bf16,
//! each in the first half of its fp32 row slot (`streaming::bf16_in_slot`): the
//! plan is the same for both precisions, and the fast path leaves the other
//! halves' pages untouched.
//!
//! Every level's maps are in fixed proportion to `P` (sizes are multiples of 16),
//! so the carving fits for every image size; [`Slabs::regions`] checks at run
//! time that the regions a stage uses at once are disjoint.

use crate::layers::unet_channels;
use fdscs_kernels::AlignedBuf;

/// Which slab a region lives in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Slab {
    A,
    B,
}

/// A run of floats inside a slab.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Region {
    pub slab: Slab,
    pub start: usize,
    pub len: usize,
}

impl Region {
    fn overlaps(&self, other: &Region) -> bool {
        self.slab == other.slab && self.start < other.start + other.len && other.start < self.start + self.len
    }
}

/// Hands out consecutive regions of one slab from a starting offset.
struct Carver {
    slab: Slab,
    next: usize,
    capacity: usize,
}

impl Carver {
    fn new(slab: Slab, start: usize, capacity: usize) -> Carver {
        Carver { slab, next: start, capacity }
    }

    fn take(&mut self, len: usize) -> Region {
        let r = Region { slab: self.slab, start: self.next, len };
        self.next += len;
        assert!(self.next <= self.capacity, "buffer plan exceeds slab {:?}", self.slab);
        r
    }
}

/// The two slabs.
pub(crate) struct Slabs {
    a: AlignedBuf<f32>,
    b: AlignedBuf<f32>,
}

impl Slabs {
    /// Mutable views of `N` regions at once. Panics if two of them overlap (a
    /// bug in the plan, never a property of the input).
    pub fn regions<const N: usize>(&mut self, regions: [Region; N]) -> [&mut [f32]; N] {
        for i in 0..N {
            for j in i + 1..N {
                assert!(!regions[i].overlaps(&regions[j]), "regions {:?} and {:?} overlap", regions[i], regions[j]);
            }
        }
        let bases = [(Slab::A, &mut self.a), (Slab::B, &mut self.b)].map(|(s, v)| (s, v.as_mut_ptr(), v.len()));
        regions.map(|r| {
            let (_, ptr, len) = bases.iter().find(|(s, _, _)| *s == r.slab).copied().expect("slab");
            assert!(r.start + r.len <= len, "region inside its slab");
            // SAFETY: the region lies inside its slab (asserted), the regions are
            // pairwise disjoint (asserted above), and all borrow `self` mutably for
            // the returned lifetime, so no other access to the slabs can overlap.
            unsafe { std::slice::from_raw_parts_mut(ptr.add(r.start), r.len) }
        })
    }
}

/// Regions of one U-Net level below the top (levels 4…1).
#[derive(Clone, Copy, Debug)]
pub(crate) struct LevelPlan {
    pub height: usize,
    pub width: usize,
    pub channels: usize,
    pub input_channels: usize,
    pub input: Region,
    pub skip: Region,
    pub up: Region,
}

/// Every region of a frame at one image size.
pub(crate) struct BufferPlan {
    pub yuv_l: Region,
    pub yuv_r: Region,
    pub lrl: Region,
    /// u32 codes stored in f32 slots (same size and alignment).
    pub census_l: Region,
    pub census_r: Region,
    pub luma_l: Region,
    pub luma_r: Region,
    pub signature: Region,
    pub context: Region,
    /// U-Net level 5's skip map (after u2_5), `ph × pw × 32`.
    pub skip5: Region,
    /// Index 0 is level 1 (coarsest), index 3 level 4.
    pub levels: [LevelPlan; 4],
}

impl BufferPlan {
    /// The plan and the slabs for an `h × w` half-resolution map padded to `ph × pw`.
    pub fn new(h: usize, w: usize, ph: usize, pw: usize) -> (BufferPlan, Slabs) {
        let p = ph * pw;
        let (cap_a, cap_b) = (32 * p, 36 * p);
        let hw = h * w;
        // B: the context map, with the short-lived inputs of census and signature
        // inside it (dead before context is written), then lrl after it.
        let mut early = Carver::new(Slab::B, 0, cap_b);
        let (yuv_l, yuv_r) = (early.take(3 * hw), early.take(3 * hw));
        let (census_l, census_r) = (early.take(hw), early.take(hw));
        let luma = fdscs_kernels::census::census_scratch_len(h, w);
        let (luma_l, luma_r) = (early.take(luma), early.take(luma));
        let context = Region { slab: Slab::B, start: 0, len: 32 * hw };
        let lrl = Region { slab: Slab::B, start: 32 * hw, len: 3 * hw };
        assert!(early.next <= context.len && lrl.start + lrl.len <= cap_b, "early regions fit");

        let level = |l: usize, input: Region, skip: Region, up: Region| {
            let scale = 1 << (5 - l);
            LevelPlan {
                height: ph / scale,
                width: pw / scale,
                channels: unet_channels(l),
                input_channels: unet_channels(l + 1),
                input,
                skip,
                up,
            }
        };
        let px = |l: usize| p >> (2 * (5 - l));
        let l4 = {
            let n = unet_channels(4) * px(4); // 12·P
            let skip = Region { slab: Slab::B, start: 0, len: n };
            let up = Region { slab: Slab::B, start: 2 * n, len: n };
            // Inside `up`: written after the head (context dead), read by the down pair before `up` is written.
            let input = Region { slab: Slab::B, start: up.start, len: unet_channels(5) * px(4) };
            level(4, input, skip, up)
        };
        let mut lower = Carver::new(Slab::B, l4.skip.len, cap_b);
        let mut carve = |l: usize| {
            let (n, cin) = (unet_channels(l) * px(l), unet_channels(l + 1) * px(l));
            let up = if l > 1 { lower.take(n) } else { Region { slab: Slab::B, start: 0, len: 0 } };
            let (input, skip) = (lower.take(cin), lower.take(n));
            level(l, input, skip, up)
        };
        let (l3, l2, l1) = (carve(3), carve(2), carve(1));
        let plan = BufferPlan {
            yuv_l,
            yuv_r,
            lrl,
            census_l,
            census_r,
            luma_l,
            luma_r,
            signature: Region { slab: Slab::A, start: 0, len: 32 * hw },
            context,
            skip5: Region { slab: Slab::A, start: 0, len: 32 * p },
            levels: [l1, l2, l3, l4],
        };
        let slabs = Slabs { a: AlignedBuf::zeroed(cap_a), b: AlignedBuf::zeroed(cap_b) };
        (plan, slabs)
    }
}

/// Per-thread windows for a streamed chain: `first` up to 35 channels (or, on
/// the fast path's up paths, the staged rows of a merge layer's 64-channel
/// input), the others 32; `up_pair` the two fine rows of one learned-upsampled
/// coarse row.
pub(crate) struct BandScratch {
    pub first: AlignedBuf<f32>,
    pub second: AlignedBuf<f32>,
    pub third: AlignedBuf<f32>,
    pub up_pair: AlignedBuf<f32>,
}

impl BandScratch {
    /// Windows for bands of `band_rows` output rows of maps `width` wide, for
    /// 3×3 kernels whose row ranges are whole tiles of `align` rows
    /// (`Tuning::row_align`: each of a chain's layers widens its rows by
    /// `align` each side, not 1): `band_rows + 4·align` rows at most are
    /// ever needed (2 more row by row, for the tail's upsampled window, which
    /// holds whole coarse rows); a staged merge input
    /// holds `band_rows + 4` rows, two zero rows and a spare, of bf16 pairs.
    pub fn new(band_rows: usize, align: usize, width: usize) -> BandScratch {
        BandScratch {
            first: AlignedBuf::zeroed(BandScratch::first_len(band_rows, align, width)),
            second: AlignedBuf::zeroed(BandScratch::second_len(band_rows, align, width)),
            third: AlignedBuf::zeroed(band_rows * width * 32),
            up_pair: AlignedBuf::zeroed(2 * width * 32),
        }
    }

    /// Floats of the `first` window that [`BandScratch::new`] makes.
    pub fn first_len(band_rows: usize, align: usize, width: usize) -> usize {
        // Row by row, the tail's upsampled window (whole coarse rows) takes one row more each side.
        let rounding = if align % 2 == 1 { 2 } else { 0 };
        ((band_rows + 4 * align + rounding) * width * 35).max(merge_input_link(band_rows, width))
    }

    /// Floats of the `second` window that [`BandScratch::new`] makes.
    pub fn second_len(band_rows: usize, align: usize, width: usize) -> usize {
        (band_rows + 2 * align) * width * 32
    }
}

/// Floats a fast up path's merge-input link needs (see `UpPath::stream_staged`):
/// `band_rows + 4` rows of `[skip, upsampled]` at every level 2…5 of a map
/// `width` wide at level 5 — staged (two zero rows and a spare more) where that
/// fits, which `Carried::new` prefers, else fp32 (narrow levels, where staged rows
/// are padded to 32 pixels).
fn merge_input_link(band_rows: usize, width: usize) -> usize {
    (2..=5)
        .map(|level| {
            let (w, channels) = (width >> (5 - level), 2 * unet_channels(level));
            let staged = ((band_rows + 7) * fdscs_kernels::amx::conv::staged_row_len(w, channels)).div_ceil(2);
            staged.min((band_rows + 4) * w * channels)
        })
        .max()
        .unwrap_or(0)
}
