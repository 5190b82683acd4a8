//! The exact contract (docs/model.md): fp32 throughout, SIMD kernels or their
//! scalar references.

use super::{KernelSet, Kernels, Tuning};
use crate::signature::{SignatureKernels, signature_tile_fp32};
use crate::{ConvWeights, LayerRole};
use crate::{census, clamped, confidence, conv1x1, conv3x3, cost, pad, pool, preprocess, shuffle, upsample, winograd};

/// A signature tile of 24 pixels: a multiple of enc0…enc3's register-tile
/// widths (6, 8, 12), small enough that a 64-channel chunk of the tile, its
/// sums and its weights share L1.
const TUNING: Tuning =
    Tuning { signature_tile: 24, min_band_rows: 1, band_rows: 4, row_align: 1, chunks_per_thread: 2 };

fn census_reference(yuv: &[f32], h: usize, w: usize, codes: &mut [u32], _scratch: &mut [f32]) {
    census::census_reference(yuv, h, w, codes)
}

/// Nothing to grow: the fp32 kernels keep no per-thread scratch.
fn no_scratch() {}

/// The SIMD kernels read the packed panels, and the 3×3 layers that have a
/// Winograd form (`winograd::fits`) only that: keep one copy of the weights.
pub(super) fn prepare_simd(w: &mut ConvWeights, _: LayerRole) {
    w.pack_winograd();
    if w.winograd.is_some() {
        w.packed = Vec::new();
    }
    w.drop_reference_layout();
}

/// The references read the HWIO layout, kept as loaded.
fn prepare_reference(_: &mut ConvWeights, _: LayerRole) {}

pub fn kernels(set: KernelSet) -> Kernels {
    match set {
        KernelSet::Simd => Kernels {
            tier: "fp32",
            half_res_yuv: preprocess::half_res_yuv,
            census: census::census,
            signature: SignatureKernels {
                tile: signature_tile_fp32,
                cost: cost::cost_volume,
                conv1x1: conv1x1::conv1x1,
                clamped_enc0: Some((clamped::clamped_suffix_sums, clamped::enc0_clamped_tile)),
                int8: None,
                int8_split: None,
            },
            output_layer: conv1x1::conv1x1,
            conv3x3: winograd::conv3x3_winograd,
            chains: None,
            maxpool: pool::maxpool2x2,
            learned_upsampling: shuffle::conv1x1_depth_to_space,
            reflect_pad: pad::reflect_pad16,
            upsample: upsample::upsample_select_crop,
            confidence: confidence::confidence_half,
            confidence_full: confidence::confidence_full,
            reserve_scratch: no_scratch,
            prepare_weights: prepare_simd,
            quantise_enc0: None,
            quantise_enc1_3: None,
            calibrate: None,
            tuning: TUNING,
        },
        KernelSet::Reference => Kernels {
            tier: "fp32-reference",
            half_res_yuv: preprocess::half_res_yuv_reference,
            census: census_reference,
            signature: SignatureKernels {
                tile: signature_tile_fp32,
                cost: cost::cost_volume_reference,
                conv1x1: conv1x1::conv1x1_reference,
                clamped_enc0: Some((clamped::clamped_suffix_sums_reference, clamped::enc0_clamped_tile_reference)),
                int8: None,
                int8_split: None,
            },
            output_layer: conv1x1::conv1x1_reference,
            conv3x3: conv3x3::conv3x3_reference,
            chains: None,
            maxpool: pool::maxpool2x2_reference,
            learned_upsampling: shuffle::conv1x1_depth_to_space_reference,
            reflect_pad: pad::reflect_pad16_reference,
            upsample: upsample::upsample_select_crop_reference,
            confidence: confidence::confidence_half_reference,
            confidence_full: confidence::confidence_full,
            reserve_scratch: no_scratch,
            prepare_weights: prepare_reference,
            quantise_enc0: None,
            quantise_enc1_3: None,
            calibrate: None,
            tuning: TUNING,
        },
    }
}
