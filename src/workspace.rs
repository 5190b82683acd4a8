//! Every buffer of one frame at one image size, built once and reused.

use crate::buffers::{BandScratch, BufferPlan, Slabs};
use crate::streaming::{Carried, MapFormat};
use fdscs_kernels::pad::padded_len;
use fdscs_kernels::signature::SignatureScratch;
use fdscs_kernels::table::Kernels;
use std::sync::Mutex;

/// Every buffer of one frame at one image size: the three slabs that the
/// [`BufferPlan`] carves for every map, and the per-thread tile scratch.
pub(crate) struct Workspace {
    pub height: usize,
    pub width: usize,
    pub h: usize,
    pub w: usize,
    pub half_disp: Vec<f32>,
    /// What the confidence map reads after the maps that held it are reused:
    /// both census images and the half-resolution map (sized by the first
    /// frame that asks for confidence).
    pub confidence: ConfidenceBuffers,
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
        let scratch = || SignatureScratch::new(tile, w);
        Workspace {
            height,
            width,
            h,
            w,
            half_disp: vec![0.0; h * w],
            confidence: ConfidenceBuffers::default(),
            plan,
            slabs,
            formats: MapFormats::of(kernels, w),
            signature_scratch: (0..threads.max(1)).map(|_| Mutex::new(scratch())).collect(),
            band_scratch: (0..threads.max(1))
                .map(|_| Mutex::new(BandScratch::new(tuning.band_rows, tuning.row_align, padded_len(w))))
                .collect(),
        }
    }
}

#[derive(Default)]
pub(crate) struct ConfidenceBuffers {
    pub census_l: Vec<u32>,
    pub census_r: Vec<u32>,
    pub half: Vec<f32>,
}

/// How the maps that only bf16 kernels read later are stored. Decided once
/// per workspace from the kernel table and the map width; fp32 for the exact
/// path and for whole-map probes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(crate) struct MapFormats {
    /// bf16 when cenc's carried rows (the band scratch's first window) are staged: their staging would round it anyway.
    pub signature: MapFormat,
    /// bf16 when u1u1_5's carried rows (the second window) are staged: u1u1_5 then reads the padded context as it is.
    pub context: MapFormat,
    /// skip₅ (the U-Net head's output), bf16 when the staged tail reads it.
    pub skip5: MapFormat,
}

impl MapFormats {
    /// The formats for a half-resolution map `w` wide with `kernels`.
    pub fn of(kernels: &Kernels, w: usize) -> MapFormats {
        let (band, align, pw) = (kernels.tuning.band_rows, kernels.tuning.row_align, padded_len(w));
        let first_window = BandScratch::first_len(band, align, pw);
        let second_window = BandScratch::second_len(band, align, pw);
        let bf16 = |yes: bool| if yes { MapFormat::Bf16InSlots } else { MapFormat::F32 };
        let stores_bf16 = kernels.signature.int8.is_some();
        MapFormats {
            signature: bf16(stores_bf16 && Carried::stages(kernels, first_window, w, 32, Some(band + 4))),
            context: bf16(kernels.chains.is_some() && Carried::stages(kernels, second_window, pw, 32, Some(band + 2))),
            skip5: bf16(kernels.chains.is_some()),
        }
    }
}
