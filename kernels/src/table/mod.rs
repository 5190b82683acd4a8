//! The kernel table: which kernel runs each stage of the pipeline, for each
//! [`KernelSet`] × [`Precision`], as function pointers, with the tile and band
//! sizes those kernels want. The engine's driver takes every kernel from one
//! entry and never names a kernel, a precision or an ISA itself.
//!
//! Each precision or tier is one module that fills its entries — [`fp32`]
//! (the exact contract, SIMD and scalar reference), [`int8`] (int8 enc0…enc3 on
//! AVX2, AVX-VNNI or AVX512-VNNI, the 3×3 layers in fp32 Winograd F(4×4, 3×3),
//! fp32 elsewhere; with AVX512-BF16 the 3×3 layers in bf16 Winograd) and [`amx`] (the AMX tier,
//! and its scalar emulation) — and [`isa`] picks the tier the CPU runs; so a
//! new precision or ISA is one more module, its entry in [`Kernels::of_tier`],
//! and its kernels' proptests.

pub mod amx;
pub mod fp32;
pub mod int8;
pub mod isa;

use crate::amx::conv::LayerOut;
use crate::amx::int8::Enc0Int8;
use crate::int8::Bytes1x1;
use crate::signature::SignatureKernels;
use crate::{Concat, ConvWeights, Epilogue, LayerRole};

pub use crate::signature::{Conv1x1Kernel, CostKernel};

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
    /// fp32 throughout: the numerical contract of docs/model.md (golden-tested).
    #[default]
    Exact,
    /// The fastest low-precision tier this CPU has ([`isa::Isa`]): on AMX int8
    /// enc0, bf16 inputs and weights with fp32 sums for every other convolution
    /// but `out` (fp32); on AVX512-VNNI, AVX-VNNI or AVX2 the same int8 enc0,
    /// enc1…enc3 on bytes with each pixel quantised on its own step, the
    /// 3×3 layers in fp32 Winograd F(4×4, 3×3) and fp32 elsewhere; with AVX512-BF16 too, that signature and the 3×3 layers
    /// in bf16 Winograd F(2, 3). Without one the engine runs `Exact` and says
    /// so in its notice. Accuracy: docs/PERFORMANCE.md.
    Fast,
}

impl Precision {
    /// The name reports use: "exact" or "fast".
    pub fn name(self) -> &'static str {
        match self {
            Precision::Exact => "exact",
            Precision::Fast => "fast",
        }
    }
}

/// The kernels of one [`KernelSet`] at one [`Precision`], as function pointers.
#[derive(Clone, Copy)]
pub struct Kernels {
    /// The tier's name, as reports show it: "fp32", "amx", or a reference entry's.
    pub tier: &'static str,
    pub half_res_yuv: fn(&[u8], usize, usize, &mut [f32], &mut [f32]),
    pub census: fn(&[f32], usize, usize, &mut [u32], &mut [f32]),
    /// The fused cost → enc0…enc3 stage, tile by tile.
    pub signature: SignatureKernels,
    /// The `out` layer: fp32 in every precision.
    pub output_layer: Conv1x1Kernel,
    pub conv3x3: Conv3x3Kernel,
    /// The kernels of the bf16 chains of 3×3 layers (`None`: fp32 carried rows).
    pub chains: Option<ChainKernels>,
    pub maxpool: fn(&[f32], usize, usize, usize, &mut [f32]),
    pub learned_upsampling: fn(&[f32], usize, &ConvWeights, Epilogue, &mut [f32]),
    pub reflect_pad: fn(Concat, usize, usize, &mut [f32], usize),
    pub upsample: UpsampleKernel,
    /// The one-pass confidence map at half resolution (`confidence.rs`), and
    /// its nearest, cropped copy at full resolution.
    pub confidence: ConfidenceKernel,
    pub confidence_full: UpsampleKernel,
    /// Run on every worker thread after a first frame at a new size: grows
    /// the kernels' per-thread scratch to the largest any thread needed, so
    /// that no later frame allocates.
    pub reserve_scratch: fn(),
    /// Packs a layer's weights into the layouts these kernels read and frees
    /// the others (run once, when an engine is built).
    pub prepare_weights: fn(&mut ConvWeights, LayerRole),
    /// enc0 quantised for an int8 signature tile (`None`: the tile is fp32).
    pub quantise_enc0: Option<fn(&ConvWeights) -> Enc0Int8>,
    /// enc1…enc3 quantised for the int8 pair tile (`None`: not quantised).
    pub quantise_enc1_3: Option<fn(&ConvWeights) -> Bytes1x1>,
    /// Rounds a bf16 layer's weights against its calibrated input means (one
    /// a channel), before the weights are packed (`None`: nothing is
    /// calibrated). The engine measures the means first (`calibration.rs`),
    /// for the 3×3 and learned-upsampling layers.
    pub calibrate: Option<fn(&mut ConvWeights, &[f64])>,
    /// Tile and band sizes that suit these kernels.
    pub tuning: Tuning,
}

impl Kernels {
    pub fn of(set: KernelSet, precision: Precision) -> Kernels {
        match precision {
            Precision::Exact => Kernels::of_tier(set, isa::Isa::Fp32),
            Precision::Fast => Kernels::of_tier(set, isa::Isa::Amx),
        }
    }

    /// The entry of one tier of `Precision::Fast` (`Isa::Fp32`: the exact path).
    pub fn of_tier(set: KernelSet, tier: isa::Isa) -> Kernels {
        match tier {
            isa::Isa::Fp32 => fp32::kernels(set),
            isa::Isa::Amx => amx::kernels(set),
            int8_tier => int8::kernels(set, int8_tier),
        }
    }

    /// The row tiles a chain of `layers` is computed in: the tier's
    /// `Tuning::row_align` when one of them is a 3×3 layer (the int8 tiers'
    /// 2-D Winograd kernel computes tiles of 4 rows), else 1 — the other
    /// kernels compute each row the same way whatever range it is in.
    pub fn row_align(&self, layers: &[&ConvWeights]) -> usize {
        let tiled = layers.iter().any(|w| (w.kh, w.kw) == (3, 3));
        if tiled { self.tuning.row_align } else { 1 }
    }
}

/// Tile and band sizes that suit a table's kernels: the arithmetic of an
/// output never depends on them (measurements: docs/perf-log.md).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Tuning {
    /// Pixels of a row the fused cost → signature stage takes at once.
    pub signature_tile: usize,
    /// Smallest band of a whole-map 3×3 layer (the fast kernels stage a halo
    /// row each side of every call, so they get at least this many rows).
    pub min_band_rows: usize,
    /// Band height of the chains that carry rows between bands: small, so
    /// that a band's windows, staging and output stay in L2.
    pub band_rows: usize,
    /// The 3×3 kernel's rows come in tiles of this many (1: row by row): the
    /// row ranges it is handed start at a multiple of it and end at one or at
    /// the map's last row, so that each output is computed the same way
    /// whichever band and thread computes it (`winograd2d::ROW_ALIGN`). For
    /// the layers with a Winograd form only: [`Kernels::row_align`].
    pub row_align: usize,
    /// Chunks of rows a thread's streamed chains take: two balance the load,
    /// but each chunk recomputes its chains' halo rows — `row_align` of them
    /// a layer each side — so kernels with tiles of rows take one.
    pub chunks_per_thread: usize,
}

/// Half-res disparity (`h`, `w`) to output rows `row0 ..` of the `height × width` map.
pub type UpsampleKernel = fn(&[f32], usize, usize, usize, usize, &mut [f32], usize);
/// (half-res disparity, left census, right census, h, w, output rows, first row).
pub type ConfidenceKernel = fn(&[f32], &[u32], &[u32], usize, usize, &mut [f32], usize);
/// Signature of the 3×3 kernels (input, height, width, weights, epilogue, output rows, first row).
pub type Conv3x3Kernel = fn(Concat, usize, usize, &ConvWeights, Epilogue, &mut [f32], usize);

/// The kernels of the bf16 chains: a 3×3 layer storing its rows staged (the
/// layout the next layer's tiles read) and one reading staged rows, and the
/// kernels around the bf16 maps.
#[derive(Clone, Copy)]
pub struct ChainKernels {
    pub to_staged: fn(Concat, usize, usize, &ConvWeights, Epilogue, &mut [u16], usize),
    /// A chain's last 3×3 layer on fp32 rows into bf16 map rows.
    pub to_bf16_rows: ToBf16Rows,
    pub from_staged: fn(&[u16], usize, &ConvWeights, Epilogue, LayerOut),
    /// One row of fp32 maps into one staged row.
    pub stage_row: fn(Concat, usize, &mut [u16]),
    /// The same with the first map already bf16.
    pub stage_row_bf16_f32: StageRowBf16F32,
    /// 2×2 max-pool of bf16 rows into fp32: skip₅.
    pub maxpool_bf16: fn(&[u16], usize, usize, usize, usize, &mut [f32]),
    /// A head layer on [fp32 head, bf16 body] into staged rows.
    pub to_staged_bf16_body: ToStagedBf16Body,
    /// Reflect padding of `lrl` (fp32) and of the bf16 context map, apart.
    pub pad_lrl: PadMap<f32>,
    pub pad_context: PadMap<u16>,
}

/// (input, height, width, weights, epilogue, bf16 rows, their stride, first row).
pub type ToBf16Rows = fn(Concat, usize, usize, &ConvWeights, Epilogue, &mut [u16], usize, usize);
/// (map, channels, row stride, height, width, padded rows, first row).
pub type PadMap<T> = fn(&[T], usize, usize, usize, usize, &mut [T], usize);
/// (bf16 map, its channels, fp32 map, its channels, width, staged row).
pub type StageRowBf16F32 = fn(&[u16], usize, &[f32], usize, usize, &mut [u16]);
/// (head map, bf16 body, body row stride, height, width, weights, epilogue, staged out, first row).
pub type ToStagedBf16Body = fn(&[f32], &[u16], usize, usize, usize, &ConvWeights, Epilogue, &mut [u16], usize);
