//! The int8 tier without AMX (docs/fast-path.md): raw u8 costs into enc0 on
//! 16-bit pairs (`crate::int8`, the AMX tier's integers), then the exact path's
//! fp32 kernels for every other layer. One entry per ISA; they differ only in
//! enc0's instruction and compute the same bits.

use super::isa::Isa;
use super::{KernelSet, Kernels};
use crate::amx::int8::{self as quant, Enc0Int8};
use crate::int8::{Enc0Isa, enc0_pairs_avx_vnni, enc0_pairs_avx2, enc0_pairs_avx512_vnni, enc0_pairs_reference};
use crate::signature::{Enc0PairsKernel, RawCostKernel, SignatureKernels, signature_tile_int8_fp32};
use crate::{ConvWeights, LayerRole};

fn quantise_enc0(enc0: &ConvWeights) -> Enc0Int8 {
    Enc0Int8::new(enc0)
}

/// The exact path's layouts, but enc0's fp32 panels: its int8 form replaces them.
fn prepare_simd(w: &mut ConvWeights, role: LayerRole) {
    super::fp32::prepare_simd(w, role);
    if role == LayerRole::CostInput {
        w.packed = Vec::new();
    }
}

/// The entry of `tier` (one of the int8 tiers without AMX: `tier.enc0()` is `Some`).
pub fn kernels(set: KernelSet, tier: Isa) -> Kernels {
    let exact = super::fp32::kernels(set);
    let enc0_isa = tier.enc0().expect("an int8 tier without AMX");
    let (tier, raw, enc0): (_, RawCostKernel, Enc0PairsKernel) = match set {
        KernelSet::Simd => (
            tier.name(),
            quant::raw_costs,
            match enc0_isa {
                Enc0Isa::Avx2 => enc0_pairs_avx2,
                Enc0Isa::AvxVnni => enc0_pairs_avx_vnni,
                Enc0Isa::Avx512Vnni => enc0_pairs_avx512_vnni,
            },
        ),
        KernelSet::Reference => ("int8-reference", quant::raw_costs_reference, enc0_pairs_reference),
    };
    Kernels {
        tier,
        signature: SignatureKernels {
            tile: signature_tile_int8_fp32,
            clamped_enc0: None,
            int8_enc0: Some((raw, enc0)),
            ..exact.signature
        },
        prepare_weights: if set == KernelSet::Simd { prepare_simd } else { exact.prepare_weights },
        quantise_enc0: Some(quantise_enc0),
        ..exact
    }
}
