//! The int8 tiers without AMX (docs/fast-path.md): raw u8 costs into enc0
//! on bytes (`crate::int8_split`: one int8 weight a cost, error-diffused
//! along the disparities, a step an output and cost kind), enc1…enc3 on
//! bytes with each pixel quantised on its own step (`crate::int8`),
//! the 3×3 layers on fp32 Winograd F(4×4, 3×3) (`crate::winograd2d`: rows in
//! tiles of 4), then the exact path's fp32 kernels for every other layer.
//! One entry per ISA; they differ only in their dot-product instructions and
//! compute the same bits.
//!
//! `avx512-bf16` keeps 15-bit Hamming weights in enc0 (the colour bytes int8,
//! as above) and runs the 3×3 layers on bf16 Winograd F(2, 3)
//! (`crate::winograd_bf16`), their weights rounded against the calibration's
//! input means: a tier of its own, with its own bits.

use super::isa::Isa;
use super::{KernelSet, Kernels, Tuning};
use crate::amx::int8::{self as quant, Enc0Int8};
use crate::int8::{self as bytes, Bytes1x1, Enc0Isa};
use crate::int8_split::{
    enc0_split, enc0_split_avx_vnni, enc0_split_avx2, enc0_split_neon_dotprod, enc0_split_reference,
};
use crate::signature::signature_tile_int8_split;
use crate::signature::{Bytes1x1Kernel, Enc0SplitKernel, RawCostKernel, SignatureKernels};
use crate::winograd_bf16::{conv3x3_winograd_bf16, conv3x3_winograd_bf16_reference};
use crate::winograd2d::{ROW_ALIGN, conv3x3_winograd_2d, conv3x3_winograd_2d_reference};
use crate::{ConvWeights, LayerRole};

/// The exact path's layouts, but enc0…enc3's fp32 panels (their int8 forms,
/// `quantise_enc0` and `quantise_enc1_3`, replace them) and the 3×3 layers'
/// panels (their F(4×4, 3×3) form replaces them).
fn prepare_simd(w: &mut ConvWeights, role: LayerRole) {
    if (w.kh, w.kw) == (3, 3) {
        w.pack_winograd_2d();
        w.packed = Vec::new();
        w.drop_reference_layout();
        return;
    }
    prepare_simd_exact_3x3(w, role);
}

/// The exact path's layouts but enc0…enc3's fp32 panels: every layer but the
/// int8 tiers' 3×3 ones, and the bf16 tier's layers without a bf16 form (its
/// kernel hands those to the exact path's 3×3 kernel).
fn prepare_simd_exact_3x3(w: &mut ConvWeights, role: LayerRole) {
    super::fp32::prepare_simd(w, role);
    if matches!(role, LayerRole::CostInput | LayerRole::SignatureTail) {
        w.packed = Vec::new();
    }
}

/// The bf16 tier's layouts: a layer with the bf16 form (packed before, by
/// `calibrate`) keeps only that: no fp32 panels, no F(4, 3) form.
fn prepare_simd_bf16(w: &mut ConvWeights, role: LayerRole) {
    if w.has_winograd_bf16() {
        w.packed = Vec::new();
        w.drop_reference_layout();
    } else {
        prepare_simd_exact_3x3(w, role);
    }
}

/// The bf16 form of a 3×3 layer, its `U₁` rounded against `means`.
fn pack_bf16_balanced(w: &mut ConvWeights, means: &[f64]) {
    w.pack_winograd_bf16(Some(means));
}

/// The entry of `tier` (one of the int8 tiers without AMX: `tier.enc0()` is `Some`).
pub fn kernels(set: KernelSet, tier: Isa) -> Kernels {
    let entry = int8_kernels(set, tier);
    if tier != Isa::Avx512Bf16 {
        return entry;
    }
    let (name, conv3x3, prepare): (_, super::Conv3x3Kernel, _) = match set {
        KernelSet::Simd => (tier.name(), conv3x3_winograd_bf16, prepare_simd_bf16 as fn(&mut ConvWeights, LayerRole)),
        KernelSet::Reference => ("avx512-bf16-reference", conv3x3_winograd_bf16_reference, entry.prepare_weights),
    };
    Kernels {
        tier: name,
        // 15-bit Hamming weights: with its bf16 3×3 layers, int8 ones moved
        // Tsukuba +0.34 pp (docs/fast-path.md).
        quantise_enc0: Some(Enc0Int8::new_split),
        conv3x3,
        prepare_weights: prepare,
        calibrate: Some(pack_bf16_balanced),
        reserve_scratch: crate::winograd_bf16::reserve_scratch,
        // Its 3×3 kernels go row by row.
        tuning: super::fp32::kernels(set).tuning,
        ..entry
    }
}

fn int8_kernels(set: KernelSet, tier: Isa) -> Kernels {
    let exact = super::fp32::kernels(set);
    let enc0_isa = tier.enc0().expect("an int8 tier without AMX");
    type Quantise = fn(&ConvWeights) -> Enc0Int8;
    let (tier, raw, enc0, quantise, layer, conv3x3): (
        _,
        RawCostKernel,
        Enc0SplitKernel,
        Quantise,
        Bytes1x1Kernel,
        super::Conv3x3Kernel,
    ) = match set {
        KernelSet::Simd => {
            // Each enc0 kernel with the weight layouts it reads (the same weights).
            let (enc0, quantise, layer): (Enc0SplitKernel, Quantise, Bytes1x1Kernel) = match enc0_isa {
                Enc0Isa::Avx2 => (enc0_split_avx2, Enc0Int8::new_bytes_widened, bytes::bytes_1x1_avx2),
                Enc0Isa::AvxVnni => (enc0_split_avx_vnni, Enc0Int8::new_bytes, bytes::bytes_1x1_avx_vnni),
                Enc0Isa::Avx512Vnni => (enc0_split, Enc0Int8::new_bytes, bytes::bytes_1x1_avx512_vnni),
                Enc0Isa::NeonDot => (enc0_split_neon_dotprod, Enc0Int8::new_bytes, bytes::bytes_1x1_neon_dotprod),
            };
            (tier.name(), quant::raw_costs, enc0, quantise, layer, conv3x3_winograd_2d)
        }
        KernelSet::Reference => (
            "int8-reference",
            quant::raw_costs_reference,
            enc0_split_reference,
            Enc0Int8::new_bytes,
            bytes::bytes_1x1_reference,
            conv3x3_winograd_2d_reference,
        ),
    };
    Kernels {
        tier,
        signature: SignatureKernels {
            tile: signature_tile_int8_split,
            clamped_enc0: None,
            int8_split: Some((raw, enc0, layer)),
            ..exact.signature
        },
        prepare_weights: if set == KernelSet::Simd { prepare_simd } else { exact.prepare_weights },
        quantise_enc0: Some(quantise),
        quantise_enc1_3: Some(Bytes1x1::new),
        conv3x3,
        reserve_scratch: crate::winograd2d::reserve_scratch,
        tuning: Tuning { row_align: ROW_ALIGN, chunks_per_thread: 1, ..exact.tuning },
        ..exact
    }
}
