//! The buffer plan: three slabs sized once per image size, carved into the
//! regions each stage reads and writes, reusing memory once its data is dead.
//!
//! Slab sizes, with `P` the pixels of the padded U-Net map: A holds 35·P floats,
//! B and C 32·P. Which region lives where, stage by stage:
//!
//! | stage              | reads            | writes                        |
//! |--------------------|------------------|-------------------------------|
//! | half res           | images           | C: yuv, lrl                   |
//! | census             | C: yuv           | C: census (luma scratch in B) |
//! | signature          | census, yuv      | A: signature                  |
//! | cenc / cenc1 / cenc2 | C+A / B / A    | B / A / B                     |
//! | reflect pad        | C: lrl, B        | A: U-Net input (35 ch)        |
//! | u1u1_5, u2_5       | A, B             | B: first₅, C: skip₅           |
//! | levels 4…1         | C, carved A, B   | A: L4 input/first/skip, L1; B: L4 up, L3, L2 |
//! | u1u3_5             | B (L4 up)        | A: up₅                        |
//! | u4_5, u1u5_5       | C + A, B         | B: first₅, A: up₅ (output)    |
//!
//! Every level's maps are in fixed proportion to `P` (sizes are multiples of 16),
//! so the carving fits for every image size; [`Slabs::regions`] checks at run
//! time that the regions a stage uses at once are disjoint.

use crate::model::unet_channels;

/// Which slab a region lives in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Slab {
    A,
    B,
    C,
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

/// Hands out consecutive regions of one slab.
struct Carver {
    slab: Slab,
    next: usize,
    capacity: usize,
}

impl Carver {
    fn new(slab: Slab, capacity: usize) -> Carver {
        Carver {
            slab,
            next: 0,
            capacity,
        }
    }

    fn take(&mut self, len: usize) -> Region {
        let r = Region {
            slab: self.slab,
            start: self.next,
            len,
        };
        self.next += len;
        assert!(self.next <= self.capacity, "buffer plan exceeds slab {:?}", self.slab);
        r
    }
}

/// The three slabs.
pub(crate) struct Slabs {
    a: Vec<f32>,
    b: Vec<f32>,
    c: Vec<f32>,
}

impl Slabs {
    /// Mutable views of `N` regions at once. Panics if two of them overlap (a
    /// bug in the plan, never a property of the input).
    pub fn regions<const N: usize>(&mut self, regions: [Region; N]) -> [&mut [f32]; N] {
        for i in 0..N {
            for j in i + 1..N {
                assert!(
                    !regions[i].overlaps(&regions[j]),
                    "regions {:?} and {:?} overlap",
                    regions[i],
                    regions[j]
                );
            }
        }
        let bases = [(Slab::A, &mut self.a), (Slab::B, &mut self.b), (Slab::C, &mut self.c)]
            .map(|(s, v)| (s, v.as_mut_ptr(), v.len()));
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

/// Regions of one U-Net level (see [`crate::network`] for the data flow).
#[derive(Clone, Copy, Debug)]
pub(crate) struct LevelPlan {
    pub height: usize,
    pub width: usize,
    pub channels: usize,
    pub input_channels: usize,
    pub input: Region,
    pub first: Region,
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
    pub context: [Region; 3],
    /// Index 0 is level 1 (coarsest), index 4 level 5.
    pub levels: [LevelPlan; 5],
}

impl BufferPlan {
    /// The plan and the slabs for an `h × w` half-resolution map padded to `ph × pw`.
    pub fn new(h: usize, w: usize, ph: usize, pw: usize) -> (BufferPlan, Slabs) {
        let p = ph * pw;
        let (cap_a, cap_b, cap_c) = (35 * p, 32 * p, 32 * p);
        let whole = |slab, len| Region { slab, start: 0, len };
        let size = |level: usize| (ph >> (5 - level), pw >> (5 - level));
        let level5 = {
            let n = unet_channels(5);
            LevelPlan {
                height: ph,
                width: pw,
                channels: n,
                input_channels: 35,
                input: whole(Slab::A, 35 * p),
                first: whole(Slab::B, n * p),
                skip: whole(Slab::C, n * p),
                up: whole(Slab::A, n * p),
            }
        };
        // Lower levels: L4's input/first/skip and all of L1 in A; L4's up, L3, L2 in B.
        let (mut in_a, mut in_b) = (Carver::new(Slab::A, cap_a), Carver::new(Slab::B, cap_b));
        let lower = |level: usize, carver_main: &mut Carver, carver_up: Option<&mut Carver>| {
            let (lh, lw) = size(level);
            let (n, cin) = (unet_channels(level), unet_channels(level + 1));
            let px = lh * lw;
            let input = carver_main.take(cin * px);
            let first = carver_main.take(n * px);
            let skip = carver_main.take(n * px);
            let up = match (level, carver_up) {
                (1, _) => Region {
                    slab: Slab::A,
                    start: 0,
                    len: 0,
                },
                (_, Some(c)) => c.take(n * px),
                (_, None) => carver_main.take(n * px),
            };
            LevelPlan {
                height: lh,
                width: lw,
                channels: n,
                input_channels: cin,
                input,
                first,
                skip,
                up,
            }
        };
        let l4 = lower(4, &mut in_a, Some(&mut in_b));
        let l3 = lower(3, &mut in_b, None);
        let l2 = lower(2, &mut in_b, None);
        let l1 = lower(1, &mut in_a, None);
        let map32 = h * w * 32;
        // The half-resolution inputs live in C until u2_5 first writes there.
        let mut in_c = Carver::new(Slab::C, cap_c);
        let hw = h * w;
        let plan = BufferPlan {
            yuv_l: in_c.take(3 * hw),
            yuv_r: in_c.take(3 * hw),
            lrl: in_c.take(3 * hw),
            census_l: in_c.take(hw),
            census_r: in_c.take(hw),
            luma_l: Region {
                slab: Slab::B,
                start: 0,
                len: h * w,
            },
            luma_r: Region {
                slab: Slab::B,
                start: h * w,
                len: h * w,
            },
            signature: whole(Slab::A, map32),
            context: [whole(Slab::B, map32), whole(Slab::A, map32), whole(Slab::B, map32)],
            levels: [l1, l2, l3, l4, level5],
        };
        let slabs = Slabs {
            a: vec![0.0; cap_a],
            b: vec![0.0; cap_b],
            c: vec![0.0; cap_c],
        };
        (plan, slabs)
    }
}
