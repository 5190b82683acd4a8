//! Every buffer of one frame at one image size, built once and reused.

use crate::buffers::{BandScratch, BufferPlan, Slabs};
use crate::streaming::Carried;
use fdscs_kernels::cost::{FEATURES, cost_scratch_len};
use fdscs_kernels::pad::padded_len;
use fdscs_kernels::table::Kernels;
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
    /// How the maps only bf16 kernels read are stored (decided here, once).
    pub formats: MapFormats,
}

impl Workspace {
    pub(crate) fn new(height: usize, width: usize, threads: usize, kernels: &Kernels) -> Workspace {
        let tuning = kernels.tuning;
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
            formats: MapFormats::of(kernels, w),
            signature_scratch: (0..threads.max(1)).map(|_| Mutex::new(scratch())).collect(),
            band_scratch: (0..threads.max(1))
                .map(|_| Mutex::new(BandScratch::new(tuning.band_rows, padded_len(w))))
                .collect(),
        }
    }
}

/// How the maps that only bf16 kernels read later are stored: each `true` is
/// a map kept as bf16 in its fp32 row slots ([`bf16_in_slot`]). Decided once
/// per workspace from the kernel table and the map width; all `false` (fp32)
/// for the exact path and for whole-map probes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(crate) struct MapFormats {
    /// The signature, when cenc's carried rows (the band scratch's first window) are staged: their staging would round it anyway.
    pub signature_bf16: bool,
    /// The context, when u1u1_5's carried rows (the second window) are staged: u1u1_5 then reads the padded context as it is.
    pub context_bf16: bool,
    /// skip₅ (the U-Net head's output), read by the staged tail only.
    pub skip5_bf16: bool,
}

impl MapFormats {
    /// The formats for a half-resolution map `w` wide with `kernels`.
    pub fn of(kernels: &Kernels, w: usize) -> MapFormats {
        let (band, pw) = (kernels.tuning.band_rows, padded_len(w));
        let first_window = BandScratch::first_len(band, pw);
        let second_window = BandScratch::second_len(band, pw);
        MapFormats {
            signature_bf16: kernels.int8_enc0.is_some()
                && Carried::stages(kernels, first_window, w, 32, Some(band + 4)),
            context_bf16: kernels.chains.is_some() && Carried::stages(kernels, second_window, pw, 32, Some(band + 2)),
            skip5_bf16: kernels.chains.is_some(),
        }
    }
}
