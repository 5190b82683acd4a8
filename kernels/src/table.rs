//! The kernel table: which kernel runs each stage of the pipeline, for each
//! [`KernelSet`] × [`Precision`], as function pointers. The engine's driver
//! takes its kernels from here and never names a kernel itself.

use crate::amx::conv::{self as amx, LayerOut};
use crate::amx::int8::{self, Enc0Int8};
use crate::cost::CostSide;
use crate::{Concat, ConvWeights, Epilogue};
use crate::{census, clamped, conv1x1, conv3x3, cost, pad, pool, preprocess, shuffle, upsample, winograd};

/// Which implementation of each stage runs: the SIMD kernels (default) or their
/// scalar references (slow; for checking and porting).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum KernelSet {
    #[default]
    Simd,
    Reference,
}

/// Arithmetic of the convolutions.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Precision {
    /// fp32 throughout: the numerical contract of SPEC.md (golden-tested).
    #[default]
    Exact,
    /// AMX: bf16 inputs and weights with fp32 sums for every convolution but
    /// `out` (fp32). Needs AMX; without it the engine runs `Exact` and says so
    /// in [`Engine::notice`]. Accuracy against `Exact`: docs/PERFORMANCE.md.
    Fast,
}

/// Signature of the cost-volume kernels (left, right, width, row, first column, out, scratch).
pub type CostKernel = fn(CostSide, CostSide, usize, usize, usize, &mut [f32], &mut [u32]);

/// The kernels of one [`KernelSet`] at one [`Precision`], as function pointers.
pub struct Kernels {
    pub half_res_yuv: fn(&[u8], usize, usize, &mut [f32], &mut [f32]),
    pub census: fn(&[f32], usize, usize, &mut [u32], &mut [f32]),
    pub cost: CostKernel,
    pub conv1x1: Conv1x1Kernel,
    /// The `out` layer: fp32 in every precision.
    pub output_layer: Conv1x1Kernel,
    pub conv3x3: Conv3x3Kernel,
    /// The fast path's kernels of the bf16 chains of 3×3 layers (`None`: fp32 carried rows).
    pub chains: Option<ChainKernels>,
    /// The fast path's enc0: raw u8 costs, then the int8 layer (`None`: fp32 costs and `conv1x1`).
    pub int8_enc0: Option<(RawCostKernel, Enc0Int8Kernel)>,
    /// The exact path's enc0 for pixels `x < 127`: the row's clamped-disparity
    /// sums, then only the in-row disparities (`clamped`; `None`: every tile whole).
    pub clamped_enc0: Option<(SuffixSumsKernel, ClampedTileKernel)>,
    pub maxpool: fn(&[f32], usize, usize, usize, &mut [f32]),
    pub learned_upsampling: fn(&[f32], usize, &ConvWeights, Epilogue, &mut [f32]),
    pub reflect_pad: fn(Concat, usize, usize, &mut [f32], usize),
    pub upsample: UpsampleKernel,
    /// Tile and band sizes that suit these kernels.
    pub tuning: Tuning,
}

/// Tile and band sizes that suit a table's kernels: the arithmetic of an
/// output never depends on them (measurements: docs/perf-log.md).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Tuning {
    /// Pixels of a row the fused cost → signature stage takes at once. Exact:
    /// a multiple of enc0…enc3's tile widths (6, 8, 12), small enough that a
    /// 64-channel chunk of the tile, its sums and its weights share L1. Fast:
    /// whole 32-pixel tile jobs.
    pub signature_tile: usize,
    /// Smallest band of a whole-map 3×3 layer (the fast kernels stage a halo
    /// row each side of every call, so they get at least this many rows).
    pub min_band_rows: usize,
    /// Band height of the chains that carry rows between bands: small, so
    /// that a band's windows, staging and output stay in L2.
    pub band_rows: usize,
}

const EXACT_TUNING: Tuning = Tuning { signature_tile: 24, min_band_rows: 1, band_rows: 4 };
const FAST_TUNING: Tuning = Tuning { signature_tile: 128, min_band_rows: 4, band_rows: 4 };

fn census_reference(yuv: &[f32], h: usize, w: usize, codes: &mut [u32], _scratch: &mut [f32]) {
    census::census_reference(yuv, h, w, codes)
}

pub type Conv1x1Kernel = fn(&[f32], usize, &ConvWeights, Epilogue, &mut [f32]);
/// Half-res disparity (`h`, `w`) to output rows `row0 ..` of the `height × width` map.
pub type UpsampleKernel = fn(&[f32], usize, usize, usize, usize, &mut [f32], usize);

/// The fast path's kernels of the chains: a bf16 link (a 3×3 layer storing
/// its rows staged, `amx::conv3x3_bf16_to_staged`, and one reading staged
/// rows, `…_staged`), and the kernels around the bf16 maps.
#[derive(Clone, Copy)]
pub struct ChainKernels {
    pub to_staged: fn(Concat, usize, usize, &ConvWeights, Epilogue, &mut [u16], usize),
    /// A chain's last 3×3 layer on an fp32 window into bf16 map rows (`amx::conv3x3_bf16_to_bf16_rows`).
    pub to_bf16_rows: ToBf16Rows,
    pub from_staged: fn(&[u16], usize, &ConvWeights, Epilogue, LayerOut),
    /// The signature chain's 1×1 layers on staged input (`amx::conv1x1_bf16_staged`).
    pub conv1x1_from_staged: fn(&[u16], usize, &ConvWeights, Epilogue, LayerOut),
    /// One row of fp32 maps into one staged row (`fdscs_kernels::amx::stage_row`).
    pub stage_row: fn(Concat, usize, &mut [u16]),
    /// The same with the first map already bf16 (`…::stage_row_bf16_f32`).
    pub stage_row_bf16_f32: StageRowBf16F32,
    /// 2×2 max-pool of bf16 rows into fp32 (`pool::maxpool2x2_bf16`): skip₅.
    pub maxpool_bf16: fn(&[u16], usize, usize, usize, usize, &mut [f32]),
    /// A head layer on [fp32 head, bf16 body] into staged rows (`amx::conv3x3_bf16_to_staged_bf16_body`).
    pub to_staged_bf16_body: ToStagedBf16Body,
    /// Reflect padding of `lrl` (fp32) and of the bf16 context map, apart (`pad::reflect_pad16_map`).
    pub pad_lrl: PadMap<f32>,
    pub pad_context: PadMap<u16>,
}

/// Signature of `amx::conv3x3_bf16_to_bf16_rows`: (input, height, width,
/// weights, epilogue, bf16 rows, their stride, first row).
pub type ToBf16Rows = fn(Concat, usize, usize, &ConvWeights, Epilogue, &mut [u16], usize, usize);
/// Signature of `pad::reflect_pad16_map`: (map, channels, row stride, height, width, padded rows, first row).
pub type PadMap<T> = fn(&[T], usize, usize, usize, usize, &mut [T], usize);
pub type RawCostKernel = fn(CostSide, CostSide, usize, usize, usize, &mut [u8], &mut [u32]);
/// enc0 on int8, into enc1's staged bf16 input.
pub type Enc0Int8Kernel = fn(&[u8], usize, &Enc0Int8, &mut [u16]);
pub type SuffixSumsKernel = fn(CostSide, CostSide, usize, usize, &ConvWeights, &mut [f32]);
pub type ClampedTileKernel = fn(&mut [f32], usize, &[f32], &ConvWeights, &mut [f32]);

impl Kernels {
    pub fn of(set: KernelSet, precision: Precision) -> Kernels {
        let exact = Kernels::exact(set);
        match (precision, set) {
            (Precision::Exact, _) => exact,
            (Precision::Fast, KernelSet::Simd) => Kernels {
                conv1x1: amx::conv1x1_bf16,
                conv3x3: amx::conv3x3_bf16,
                learned_upsampling: amx::conv1x1_depth_to_space_bf16,
                chains: Some(ChainKernels {
                    to_staged: amx::conv3x3_bf16_to_staged,
                    to_bf16_rows: amx::conv3x3_bf16_to_bf16_rows,
                    from_staged: amx::conv3x3_bf16_staged,
                    conv1x1_from_staged: amx::conv1x1_bf16_staged,
                    stage_row: crate::amx::stage_row,
                    stage_row_bf16_f32: crate::amx::stage_row_bf16_f32,
                    maxpool_bf16: pool::maxpool2x2_bf16,
                    to_staged_bf16_body: amx::conv3x3_bf16_to_staged_bf16_body,
                    pad_lrl: pad::reflect_pad16_map,
                    pad_context: pad::reflect_pad16_map,
                }),
                int8_enc0: Some((int8::raw_costs, int8::enc0_int8_staged)),
                tuning: FAST_TUNING,
                ..exact
            },
            (Precision::Fast, KernelSet::Reference) => Kernels {
                conv1x1: amx::conv1x1_bf16_reference,
                conv3x3: amx::conv3x3_bf16_reference,
                learned_upsampling: amx::conv1x1_depth_to_space_bf16_reference,
                chains: Some(ChainKernels {
                    to_staged: amx::conv3x3_bf16_to_staged_reference,
                    to_bf16_rows: amx::conv3x3_bf16_to_bf16_rows_reference,
                    from_staged: amx::conv3x3_bf16_staged_reference,
                    conv1x1_from_staged: amx::conv1x1_bf16_staged_reference,
                    stage_row: crate::amx::stage_row_reference,
                    stage_row_bf16_f32: crate::amx::stage_row_bf16_f32_reference,
                    maxpool_bf16: pool::maxpool2x2_bf16_reference,
                    to_staged_bf16_body: amx::conv3x3_bf16_to_staged_bf16_body_reference,
                    pad_lrl: pad::reflect_pad16_map_reference,
                    pad_context: pad::reflect_pad16_map_reference,
                }),
                int8_enc0: Some((int8::raw_costs_reference, int8::enc0_int8_staged_reference)),
                tuning: FAST_TUNING,
                ..exact
            },
        }
    }

    pub fn exact(set: KernelSet) -> Kernels {
        match set {
            KernelSet::Simd => Kernels {
                half_res_yuv: preprocess::half_res_yuv,
                census: census::census,
                cost: cost::cost_volume,
                conv1x1: conv1x1::conv1x1,
                output_layer: conv1x1::conv1x1,
                conv3x3: winograd::conv3x3_winograd,
                chains: None,
                int8_enc0: None,
                clamped_enc0: Some((clamped::clamped_suffix_sums, clamped::enc0_clamped_tile)),
                maxpool: pool::maxpool2x2,
                learned_upsampling: shuffle::conv1x1_depth_to_space,
                reflect_pad: pad::reflect_pad16,
                upsample: upsample::upsample_select_crop,
                tuning: EXACT_TUNING,
            },
            KernelSet::Reference => Kernels {
                half_res_yuv: preprocess::half_res_yuv_reference,
                census: census_reference,
                cost: cost::cost_volume_reference,
                conv1x1: conv1x1::conv1x1_reference,
                output_layer: conv1x1::conv1x1_reference,
                conv3x3: conv3x3::conv3x3_reference,
                chains: None,
                int8_enc0: None,
                clamped_enc0: Some((clamped::clamped_suffix_sums_reference, clamped::enc0_clamped_tile_reference)),
                maxpool: pool::maxpool2x2_reference,
                learned_upsampling: shuffle::conv1x1_depth_to_space_reference,
                reflect_pad: pad::reflect_pad16_reference,
                upsample: upsample::upsample_select_crop_reference,
                tuning: EXACT_TUNING,
            },
        }
    }
}

/// Signature of `fdscs_kernels::amx::stage_row_bf16_f32`: (bf16 map, its
/// channels, fp32 map, its channels, width, staged row).
pub type StageRowBf16F32 = fn(&[u16], usize, &[f32], usize, usize, &mut [u16]);

/// Signature of `amx::conv3x3_bf16_to_staged_bf16_body`: (head map, bf16 body,
/// body row stride, height, width, weights, epilogue, staged out, first row).
pub type ToStagedBf16Body = fn(&[f32], &[u16], usize, usize, usize, &ConvWeights, Epilogue, &mut [u16], usize);

/// Signature of the 3×3 kernels.
pub type Conv3x3Kernel = fn(Concat, usize, usize, &ConvWeights, Epilogue, &mut [f32], usize);
