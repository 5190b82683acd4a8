//! Every buffer of one frame at one image size, built once and reused.

use crate::buffers::{BandScratch, BufferPlan, Slabs};
use fdscs_kernels::cost::{FEATURES, cost_scratch_len};
use fdscs_kernels::pad::padded_len;
use fdscs_kernels::table::Tuning;
use fdscs_kernels::{AlignedBuf, clamped};
use std::sync::Mutex;

/// Per-thread scratch of the fused cost → signature stage.
pub(crate) struct SignatureScratch {
    pub costs: AlignedBuf<f32>,
    /// The fast path's raw u8 costs (whole 32-pixel jobs).
    pub raw_costs: AlignedBuf<u8>,
    /// The row's clamped-disparity sums of enc0, pixels x < 127 (`clamped`).
    pub clamped: AlignedBuf<f32>,
    pub enc0: AlignedBuf<f32>,
    pub enc1: AlignedBuf<f32>,
    pub enc2: AlignedBuf<f32>,
    pub cost_words: Vec<u32>,
}

/// Every buffer of one frame at one image size: the three slabs that the
/// [`BufferPlan`] carves for every map, and the per-thread tile scratch.
pub(crate) struct Workspace {
    pub height: usize,
    pub width: usize,
    pub h: usize,
    pub w: usize,
    pub half_disp: Vec<f32>,
    pub plan: BufferPlan,
    pub slabs: Slabs,
    pub signature_scratch: Vec<Mutex<SignatureScratch>>,
    pub band_scratch: Vec<Mutex<BandScratch>>,
}

impl Workspace {
    pub(crate) fn new(height: usize, width: usize, threads: usize, tuning: Tuning) -> Workspace {
        let tile = tuning.signature_tile;
        let (h, w) = (height.div_ceil(2), width.div_ceil(2));
        let (plan, slabs) = BufferPlan::new(h, w, padded_len(h), padded_len(w));
        let scratch = || SignatureScratch {
            costs: AlignedBuf::zeroed(tile * FEATURES),
            raw_costs: AlignedBuf::zeroed(tile * FEATURES),
            clamped: AlignedBuf::zeroed(clamped::CLAMPED_PIXELS * 192),
            enc0: AlignedBuf::zeroed(tile * 192),
            enc1: AlignedBuf::zeroed(tile * 96),
            enc2: AlignedBuf::zeroed(tile * 48),
            cost_words: vec![0; cost_scratch_len(w)],
        };
        Workspace {
            height,
            width,
            h,
            w,
            half_disp: vec![0.0; h * w],
            plan,
            slabs,
            signature_scratch: (0..threads.max(1)).map(|_| Mutex::new(scratch())).collect(),
            band_scratch: (0..threads.max(1))
                .map(|_| Mutex::new(BandScratch::new(tuning.band_rows, padded_len(w))))
                .collect(),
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
