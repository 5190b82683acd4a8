//! The fast path on AMX tiles (docs/fast-path.md): raw u8 costs into an int8
//! enc0, bf16 inputs and weights with fp32 sums for the other convolutions,
//! `out` in fp32 — the SIMD entry on the tiles, the reference entry its
//! scalar emulation (the same rounding and quantisation).

use super::{ChainKernels, KernelSet, Kernels, Tuning};
use crate::amx::conv as tiles;
use crate::amx::int8;
use crate::signature::signature_tile_int8_bf16;
use crate::{AlignedBuf, ConvWeights, LayerRole, pad, pool};

/// Signature tiles of whole 32-pixel tile jobs; bands of at least 4 rows,
/// since the kernels stage a halo row each side of every call.
const TUNING: Tuning =
    Tuning { signature_tile: 128, min_band_rows: 4, band_rows: 4, row_align: 1, chunks_per_thread: 2 };

/// The tile kernels read only B tiles, but for `out` (the fp32 kernel's
/// panels) and enc0 (quantised apart: `quantise_enc0`).
fn prepare_tiles(w: &mut ConvWeights, role: LayerRole) {
    w.pack_tiles();
    match role {
        LayerRole::Output => w.tiles = AlignedBuf::new(),
        LayerRole::CostInput => {
            w.tiles = AlignedBuf::new();
            w.packed = Vec::new();
        }
        LayerRole::SignatureTail | LayerRole::Hidden => w.packed = Vec::new(),
    }
    w.drop_reference_layout();
}

/// The emulation reads HWIO (and the fp32 `out` its panels): B tiles packed, nothing freed.
fn prepare_emulation(w: &mut ConvWeights, _: LayerRole) {
    w.pack_tiles();
}

fn quantise_enc0(enc0: &ConvWeights) -> int8::Enc0Int8 {
    int8::Enc0Int8::new(enc0)
}

pub fn kernels(set: KernelSet) -> Kernels {
    let exact = super::fp32::kernels(set);
    match set {
        KernelSet::Simd => Kernels {
            tier: "amx",
            signature: crate::signature::SignatureKernels {
                tile: signature_tile_int8_bf16,
                int8: Some((int8::raw_costs, int8::enc0_int8_staged, tiles::conv1x1_bf16_staged)),
                int8_split: None,
                ..exact.signature
            },
            conv3x3: tiles::conv3x3_bf16,
            learned_upsampling: tiles::conv1x1_depth_to_space_bf16,
            chains: Some(ChainKernels {
                to_staged: tiles::conv3x3_bf16_to_staged,
                to_bf16_rows: tiles::conv3x3_bf16_to_bf16_rows,
                from_staged: tiles::conv3x3_bf16_staged,
                stage_row: crate::amx::stage_row,
                stage_row_bf16_f32: crate::amx::stage_row_bf16_f32,
                maxpool_bf16: pool::maxpool2x2_bf16,
                to_staged_bf16_body: tiles::conv3x3_bf16_to_staged_bf16_body,
                pad_lrl: pad::reflect_pad16_map,
                pad_context: pad::reflect_pad16_map,
            }),
            reserve_scratch: tiles::reserve_staging,
            prepare_weights: prepare_tiles,
            quantise_enc0: Some(quantise_enc0),
            quantise_enc1_3: None,
            calibrate: Some(ConvWeights::round_to_bf16_balanced),
            tuning: TUNING,
            ..exact
        },
        KernelSet::Reference => Kernels {
            tier: "amx-emulated",
            signature: crate::signature::SignatureKernels {
                tile: signature_tile_int8_bf16,
                int8: Some((
                    int8::raw_costs_reference,
                    int8::enc0_int8_staged_reference,
                    tiles::conv1x1_bf16_staged_reference,
                )),
                int8_split: None,
                ..exact.signature
            },
            conv3x3: tiles::conv3x3_bf16_reference,
            learned_upsampling: tiles::conv1x1_depth_to_space_bf16_reference,
            chains: Some(ChainKernels {
                to_staged: tiles::conv3x3_bf16_to_staged_reference,
                to_bf16_rows: tiles::conv3x3_bf16_to_bf16_rows_reference,
                from_staged: tiles::conv3x3_bf16_staged_reference,
                stage_row: crate::amx::stage_row_reference,
                stage_row_bf16_f32: crate::amx::stage_row_bf16_f32_reference,
                maxpool_bf16: pool::maxpool2x2_bf16_reference,
                to_staged_bf16_body: tiles::conv3x3_bf16_to_staged_bf16_body_reference,
                pad_lrl: pad::reflect_pad16_map_reference,
                pad_context: pad::reflect_pad16_map_reference,
            }),
            reserve_scratch: tiles::reserve_staging,
            prepare_weights: prepare_emulation,
            quantise_enc0: Some(quantise_enc0),
            quantise_enc1_3: None,
            calibrate: Some(ConvWeights::round_to_bf16_balanced),
            tuning: TUNING,
            ..exact
        },
    }
}
