//! The FDSCS test-time pipeline, top to bottom, exactly as SPEC.md reads.
//!
//! ```text
//! left, right (u8 RGB, H×W)
//!  §1–2  half resolution + YUV          → yuv_l, yuv_r (h×w×3), lrl (h×w×3, left only)
//!  §3    census of Y                    → census_l, census_r (h×w, u32)
//!  §4–5  cost volume → enc0…enc3        → signature (h×w×32)   fused tile by tile:
//!                                          the 384-channel volume never exists whole
//!  §5    context cenc, cenc1, cenc2     → context (h×w×32), input [lrl, signature]
//!  §6    reflect pad [lrl, context]     → unet_in (Hp×Wp×35)
//!  §7    U-Net, 5 levels down then up   → level-5 output (Hp×Wp×32)
//!  §5    crop + out (1×1) + relu(·+128) → half_disp (h×w)
//!  §8    nearest / bilinear / select, crop → disparity (H×W)
//! ```
//! [`Precision::Fast`] runs the same stages with the AMX entries of the kernel
//! table (raw u8 costs into an int8 enc0, bf16 convolutions; docs/fast-path.md).
//! Every buffer lives in a `Workspace` sized once per image size and reused, so a
//! steady-state frame allocates nothing. Work is split across threads by row
//! bands only; each output value is computed by the same instructions whatever the
//! split, so results are bitwise identical for any thread count.

use crate::buffers::{BandScratch, BufferPlan, Rows, Slabs, Window};
use crate::error::{Error, Result};
use crate::model::Model;
use fdscs_kernels::cost::{CostSide, FEATURES, cost_scratch_len};
use fdscs_kernels::pad::{padded_len, reflect_pad_amounts};
use fdscs_kernels::{
    AlignedBuf, Concat, ConvWeights, Epilogue,
    amx::conv::{self as amx, LayerOut},
    amx::int8::{self, Enc0Int8},
    census, clamped, conv1x1, conv3x3, cost, pad, pool, preprocess, shuffle, upsample, winograd,
};
use rayon::prelude::*;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// Smallest side the network accepts (SPEC §0).
pub const MIN_SIDE: usize = 32;
/// Default pixel limit: a 4-megapixel frame keeps the workspace under about 1 GB.
pub const DEFAULT_MAX_PIXELS: usize = 4_000_000;
/// Pixels of a row the fused cost/signature stage processes at once: a multiple of
/// the tile widths enc0…enc3 use (6, 8, 12), and small enough that a 64-channel
/// chunk of the tile, its partial sums and its weights share L1 (measured ~6 %
/// faster than 48 on this stage).
const SIGNATURE_TILE: usize = 24;
/// The same on the fast path: whole 32-pixel AMX jobs.
const FAST_SIGNATURE_TILE: usize = 128;
/// The U-Net's depth.
const LEVELS: usize = 5;
/// Band height of chains whose windows carry rows between bands (no recompute):
/// small, so that a band's windows, staging and output stay in L2. On the fast
/// path too, although its kernels stage a halo row each side of every call:
/// 4-row bands ran the context and U-Net-head chains 10–15 % faster than 8 or
/// 16 (alternating runs); a 3×3 32 → 32 call runs ~425 GMAC/s on 4 or 8 rows
/// and ~240 on 16 (`microbench`), where its working set leaves L2.
const CARRIED_BAND_ROWS: usize = 4;
/// Smallest band of a whole-map 3×3 layer on the fast path (see [`Tuning`]).
const FAST_MIN_BAND_ROWS: usize = 4;

/// A borrowed 8-bit RGB image, rows top to bottom, `rgb.len() == width * height * 3`.
#[derive(Clone, Copy, Debug)]
pub struct Image<'a> {
    pub width: usize,
    pub height: usize,
    pub rgb: &'a [u8],
}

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

/// An intermediate tensor handed to a probe (for tests and debugging).
#[derive(Clone, Copy, Debug)]
pub enum Probe<'a> {
    F32(&'a [f32]),
    U32(&'a [u32]),
}

/// Signature of the cost-volume kernels (left, right, width, row, first column, out, scratch).
type CostKernel = fn(CostSide, CostSide, usize, usize, usize, &mut [f32], &mut [u32]);

/// A probe: called with each intermediate tensor's golden-file name.
pub type ProbeFn<'a> = dyn FnMut(&str, Probe) + Send + 'a;

/// The kernels of one [`KernelSet`] at one [`Precision`], as function pointers.
struct Kernels {
    half_res_yuv: fn(&[u8], usize, usize, &mut [f32], &mut [f32]),
    census: fn(&[f32], usize, usize, &mut [u32], &mut [f32]),
    cost: CostKernel,
    conv1x1: Conv1x1Kernel,
    /// The `out` layer: fp32 in every precision.
    output_layer: Conv1x1Kernel,
    conv3x3: Conv3x3Kernel,
    /// The fast path's bf16 links between the 3×3 layers of a chain (`None`: fp32 windows).
    links: Option<LinkKernels>,
    /// The fast path's enc0: raw u8 costs, then the int8 layer (`None`: fp32 costs and `conv1x1`).
    int8_enc0: Option<(RawCostKernel, Enc0Int8Kernel)>,
    /// The exact path's enc0 for pixels `x < 127`: the row's clamped-disparity
    /// sums, then only the in-row disparities (`clamped`; `None`: every tile whole).
    clamped_enc0: Option<(SuffixSumsKernel, ClampedTileKernel)>,
    maxpool: fn(&[f32], usize, usize, usize, &mut [f32]),
    learned_upsampling: fn(&[f32], usize, &ConvWeights, Epilogue, &mut [f32]),
    reflect_pad: fn(Concat, usize, usize, &mut [f32], usize),
    upsample: UpsampleKernel,
}

fn census_reference(yuv: &[f32], h: usize, w: usize, codes: &mut [u32], _scratch: &mut [f32]) {
    census::census_reference(yuv, h, w, codes)
}

type Conv1x1Kernel = fn(&[f32], usize, &ConvWeights, Epilogue, &mut [f32]);
/// Half-res disparity (`h`, `w`) to output rows `row0 ..` of the `height × width` map.
type UpsampleKernel = fn(&[f32], usize, usize, usize, usize, &mut [f32], usize);

/// The fast path's kernels of the chains: a bf16 link (a 3×3 layer storing
/// its rows staged, `amx::conv3x3_bf16_to_staged`, and one reading staged
/// rows, `…_staged`), and the kernels around the bf16 maps.
#[derive(Clone, Copy)]
struct LinkKernels {
    to_staged: fn(Concat, usize, usize, &ConvWeights, Epilogue, &mut [u16], usize),
    /// A chain's last 3×3 layer on an fp32 window into bf16 map rows (`amx::conv3x3_bf16_to_bf16_rows`).
    to_bf16_rows: ToBf16Rows,
    from_staged: fn(&[u16], usize, &ConvWeights, Epilogue, LayerOut),
    /// The signature chain's 1×1 layers on staged input (`amx::conv1x1_bf16_staged`).
    conv1x1_from_staged: fn(&[u16], usize, &ConvWeights, Epilogue, LayerOut),
    /// One row of fp32 maps into one staged row (`fdscs_kernels::amx::stage_row`).
    stage_row: fn(Concat, usize, &mut [u16]),
    /// The same with the first map already bf16 (`…::stage_row_bf16_f32`).
    stage_row_bf16_f32: StageRowBf16F32,
    /// 2×2 max-pool of bf16 rows into fp32 (`pool::maxpool2x2_bf16`): skip₅.
    maxpool_bf16: fn(&[u16], usize, usize, usize, usize, &mut [f32]),
    /// A head layer on [fp32 head, bf16 body] into staged rows (`amx::conv3x3_bf16_to_staged_bf16_body`).
    to_staged_bf16_body: ToStagedBf16Body,
    /// Reflect padding of `lrl` (fp32) and of the bf16 context map, apart (`pad::reflect_pad16_map`).
    pad_lrl: PadMap<f32>,
    pad_context: PadMap<u16>,
}

/// Signature of `amx::conv3x3_bf16_to_bf16_rows`: (input, height, width,
/// weights, epilogue, bf16 rows, their stride, first row).
type ToBf16Rows = fn(Concat, usize, usize, &ConvWeights, Epilogue, &mut [u16], usize, usize);
/// Signature of `pad::reflect_pad16_map`: (map, channels, row stride, height, width, padded rows, first row).
type PadMap<T> = fn(&[T], usize, usize, usize, usize, &mut [T], usize);
type RawCostKernel = fn(CostSide, CostSide, usize, usize, usize, &mut [u8], &mut [u32]);
/// enc0 on int8, into enc1's staged bf16 input.
type Enc0Int8Kernel = fn(&[u8], usize, &Enc0Int8, &mut [u16]);
type SuffixSumsKernel = fn(CostSide, CostSide, usize, usize, &ConvWeights, &mut [f32]);
type ClampedTileKernel = fn(&mut [f32], usize, &[f32], &ConvWeights, &mut [f32]);

impl Kernels {
    fn of(set: KernelSet, precision: Precision) -> Kernels {
        let exact = Kernels::exact(set);
        match (precision, set) {
            (Precision::Exact, _) => exact,
            (Precision::Fast, KernelSet::Simd) => Kernels {
                conv1x1: amx::conv1x1_bf16,
                conv3x3: amx::conv3x3_bf16,
                learned_upsampling: amx::conv1x1_depth_to_space_bf16,
                links: Some(LinkKernels {
                    to_staged: amx::conv3x3_bf16_to_staged,
                    to_bf16_rows: amx::conv3x3_bf16_to_bf16_rows,
                    from_staged: amx::conv3x3_bf16_staged,
                    conv1x1_from_staged: amx::conv1x1_bf16_staged,
                    stage_row: fdscs_kernels::amx::stage_row,
                    stage_row_bf16_f32: fdscs_kernels::amx::stage_row_bf16_f32,
                    maxpool_bf16: pool::maxpool2x2_bf16,
                    to_staged_bf16_body: amx::conv3x3_bf16_to_staged_bf16_body,
                    pad_lrl: pad::reflect_pad16_map,
                    pad_context: pad::reflect_pad16_map,
                }),
                int8_enc0: Some((int8::raw_costs, int8::enc0_int8_staged)),
                ..exact
            },
            (Precision::Fast, KernelSet::Reference) => Kernels {
                conv1x1: amx::conv1x1_bf16_reference,
                conv3x3: amx::conv3x3_bf16_reference,
                learned_upsampling: amx::conv1x1_depth_to_space_bf16_reference,
                links: Some(LinkKernels {
                    to_staged: amx::conv3x3_bf16_to_staged_reference,
                    to_bf16_rows: amx::conv3x3_bf16_to_bf16_rows_reference,
                    from_staged: amx::conv3x3_bf16_staged_reference,
                    conv1x1_from_staged: amx::conv1x1_bf16_staged_reference,
                    stage_row: fdscs_kernels::amx::stage_row_reference,
                    stage_row_bf16_f32: fdscs_kernels::amx::stage_row_bf16_f32_reference,
                    maxpool_bf16: pool::maxpool2x2_bf16_reference,
                    to_staged_bf16_body: amx::conv3x3_bf16_to_staged_bf16_body_reference,
                    pad_lrl: pad::reflect_pad16_map_reference,
                    pad_context: pad::reflect_pad16_map_reference,
                }),
                int8_enc0: Some((int8::raw_costs_reference, int8::enc0_int8_staged_reference)),
                ..exact
            },
        }
    }

    fn exact(set: KernelSet) -> Kernels {
        match set {
            KernelSet::Simd => Kernels {
                half_res_yuv: preprocess::half_res_yuv,
                census: census::census,
                cost: cost::cost_volume,
                conv1x1: conv1x1::conv1x1,
                output_layer: conv1x1::conv1x1,
                conv3x3: winograd::conv3x3_winograd,
                links: None,
                int8_enc0: None,
                clamped_enc0: Some((clamped::clamped_suffix_sums, clamped::enc0_clamped_tile)),
                maxpool: pool::maxpool2x2,
                learned_upsampling: shuffle::conv1x1_depth_to_space,
                reflect_pad: pad::reflect_pad16,
                upsample: upsample::upsample_select_crop,
            },
            KernelSet::Reference => Kernels {
                half_res_yuv: preprocess::half_res_yuv_reference,
                census: census_reference,
                cost: cost::cost_volume_reference,
                conv1x1: conv1x1::conv1x1_reference,
                output_layer: conv1x1::conv1x1_reference,
                conv3x3: conv3x3::conv3x3_reference,
                links: None,
                int8_enc0: None,
                clamped_enc0: Some((clamped::clamped_suffix_sums_reference, clamped::enc0_clamped_tile_reference)),
                maxpool: pool::maxpool2x2_reference,
                learned_upsampling: shuffle::conv1x1_depth_to_space_reference,
                reflect_pad: pad::reflect_pad16_reference,
                upsample: upsample::upsample_select_crop_reference,
            },
        }
    }
}

/// Where the network runs. `Gpu` needs a build with the `wgpu` feature; without
/// it, asking for it is the typed error [`Error::GpuNotCompiled`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Backend {
    #[default]
    Cpu,
    Gpu,
}

/// Options fixed when an engine is built.
#[derive(Clone, Copy, Debug)]
pub struct EngineOptions {
    pub backend: Backend,
    /// Worker threads; `None` = one per available core.
    pub threads: Option<usize>,
    pub kernels: KernelSet,
    pub precision: Precision,
    /// Largest `width × height` accepted; larger input is an error, not an out-of-memory abort.
    pub max_pixels: usize,
}

impl Default for EngineOptions {
    fn default() -> Self {
        EngineOptions {
            backend: Backend::Cpu,
            threads: None,
            kernels: KernelSet::Simd,
            precision: Precision::Exact,
            max_pixels: DEFAULT_MAX_PIXELS,
        }
    }
}

/// Time spent in one stage of the last frame, with its multiply-accumulates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StageTime {
    pub name: &'static str,
    pub time: Duration,
    pub macs: u64,
}

/// A loaded model plus the buffers and threads to run it. Reuse one engine for
/// many frames: buffers are kept for the last image size.
pub struct Engine {
    model: Model,
    kernels: Kernels,
    precision: Precision,
    notice: Option<String>,
    pool: rayon::ThreadPool,
    threads: usize,
    max_pixels: usize,
    workspace: Option<Workspace>,
    profile: Vec<StageTime>,
    #[cfg(feature = "wgpu")]
    gpu: Option<crate::gpu::GpuEngine>,
}

/// Per-thread scratch of the fused cost → signature stage.
struct SignatureScratch {
    costs: AlignedBuf<f32>,
    /// The fast path's raw u8 costs (whole 32-pixel jobs).
    raw_costs: AlignedBuf<u8>,
    /// The row's clamped-disparity sums of enc0, pixels x < 127 (`clamped`).
    clamped: AlignedBuf<f32>,
    enc0: AlignedBuf<f32>,
    enc1: AlignedBuf<f32>,
    enc2: AlignedBuf<f32>,
    cost_words: Vec<u32>,
}

/// Every buffer of one frame at one image size: the three slabs that the
/// [`BufferPlan`] carves for every map, and the per-thread tile scratch.
struct Workspace {
    height: usize,
    width: usize,
    h: usize,
    w: usize,
    half_disp: Vec<f32>,
    plan: BufferPlan,
    slabs: Slabs,
    signature_scratch: Vec<Mutex<SignatureScratch>>,
    band_scratch: Vec<Mutex<BandScratch>>,
}

impl Workspace {
    fn new(height: usize, width: usize, threads: usize) -> Workspace {
        let (h, w) = (height.div_ceil(2), width.div_ceil(2));
        let (plan, slabs) = BufferPlan::new(h, w, padded_len(h), padded_len(w));
        let scratch = || SignatureScratch {
            costs: AlignedBuf::zeroed(FAST_SIGNATURE_TILE * FEATURES),
            raw_costs: AlignedBuf::zeroed(FAST_SIGNATURE_TILE * FEATURES),
            clamped: AlignedBuf::zeroed(clamped::CLAMPED_PIXELS * 192),
            enc0: AlignedBuf::zeroed(FAST_SIGNATURE_TILE * 192),
            enc1: AlignedBuf::zeroed(FAST_SIGNATURE_TILE * 96),
            enc2: AlignedBuf::zeroed(FAST_SIGNATURE_TILE * 48),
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
                .map(|_| Mutex::new(BandScratch::new(CARRIED_BAND_ROWS, padded_len(w))))
                .collect(),
        }
    }
}

/// Checks a pair against SPEC §0 and the engine's limits.
pub fn validate_pair(left: &Image, right: &Image, max_pixels: usize) -> Result<()> {
    for img in [left, right] {
        let expected = img.width.checked_mul(img.height).and_then(|p| p.checked_mul(3)).unwrap_or(usize::MAX);
        if img.rgb.len() != expected {
            return Err(Error::BadPixelBuffer { expected, found: img.rgb.len() });
        }
    }
    if (left.width, left.height) != (right.width, right.height) {
        return Err(Error::SizeMismatch { left: (left.width, left.height), right: (right.width, right.height) });
    }
    if left.width < MIN_SIDE || left.height < MIN_SIDE {
        return Err(Error::ImageTooSmall { width: left.width, height: left.height, min: MIN_SIDE });
    }
    if left.width.saturating_mul(left.height) > max_pixels {
        return Err(Error::ImageTooLarge { width: left.width, height: left.height, limit: max_pixels });
    }
    Ok(())
}

impl Engine {
    /// An engine with default options (SIMD kernels, one thread per core).
    pub fn new(model: Model) -> Result<Engine> {
        Engine::with_options(model, EngineOptions::default())
    }

    pub fn with_options(model: Model, options: EngineOptions) -> Result<Engine> {
        Engine::build(model, options, false)
    }

    /// The fast path's calibration engine: exact, SIMD kernels, the model's
    /// HWIO layout kept so that [`Engine::into_model`] gives it back whole.
    pub(crate) fn for_calibration(model: Model, threads: usize) -> Result<Engine> {
        let options = EngineOptions { threads: Some(threads), ..EngineOptions::default() };
        Engine::build(model, options, true)
    }

    /// The engine's model (with both layouts when built by [`Engine::for_calibration`]).
    pub(crate) fn into_model(self) -> Model {
        self.model
    }

    /// `calibrating`: the fast path's calibration engine ([`Engine::for_calibration`]):
    /// the model keeps its HWIO layout, and the exact path runs its plain form
    /// (direct 3×3, whole enc0 tiles), so that the fast path's calibrated
    /// weights do not depend on the exact path's kernel choices.
    fn build(model: Model, options: EngineOptions, calibrating: bool) -> Result<Engine> {
        // A build for newer CPU features than this CPU has: a typed error, not SIGILL later.
        crate::cpu::check()?;
        let threads = match options.threads {
            Some(0) => {
                return Err(Error::InvalidArgument("thread count must be at least 1".into()));
            }
            Some(n) if n > 1024 => {
                return Err(Error::InvalidArgument(format!("{n} threads is more than 1024")));
            }
            Some(n) => n,
            None => std::thread::available_parallelism().map_or(1, |n| n.get()),
        };
        if options.max_pixels < MIN_SIDE * MIN_SIDE {
            return Err(Error::InvalidArgument(format!("pixel limit {} is below one 32×32 frame", options.max_pixels)));
        }
        #[cfg(feature = "wgpu")]
        let gpu = match options.backend {
            Backend::Gpu => Some(crate::gpu::GpuEngine::new(&model)?),
            Backend::Cpu => None,
        };
        #[cfg(not(feature = "wgpu"))]
        if options.backend == Backend::Gpu {
            return Err(Error::GpuNotCompiled);
        }
        let (precision, notice) = match (options.precision, options.backend) {
            (Precision::Fast, Backend::Gpu) => {
                return Err(Error::InvalidArgument("the fast precision runs on the CPU backend only".into()));
            }
            (Precision::Fast, Backend::Cpu)
                if options.kernels == KernelSet::Simd && !fdscs_kernels::amx::available() =>
            {
                (Precision::Exact, Some("no AMX on this CPU (or the kernel refused it): running fp32".to_string()))
            }
            (p, _) => (p, None),
        };
        let mut model = model;
        if precision == Precision::Fast {
            // The means do not depend on the thread count; a few threads suffice
            // for the small calibration frame.
            let (means, calibrated) = crate::calibration::InputMeans::measure(model, threads.min(4))?;
            model = calibrated;
            model.prepare_fast(&means);
        }
        if options.kernels == KernelSet::Simd && precision == Precision::Exact && !calibrating {
            // The exact path's 3×3 layers run by Winograd F(4, 3).
            model.prepare_exact();
        }
        if options.kernels == KernelSet::Simd && !calibrating {
            // The SIMD kernels read only the packed layout: keep one copy of the weights.
            model.drop_reference_layout();
            if precision == Precision::Fast {
                // ... and the fast path only the tiles, but for `out` (fp32).
                model.drop_unused_by_fast_path();
            }
        }
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("fdscs-{i}"))
            .build()
            .map_err(|e| Error::InvalidArgument(format!("cannot start {threads} threads: {e}")))?;
        let mut kernels = Kernels::of(options.kernels, precision);
        if calibrating {
            kernels.clamped_enc0 = None;
        }
        Ok(Engine {
            model,
            kernels,
            precision,
            notice,
            pool,
            threads,
            max_pixels: options.max_pixels,
            workspace: None,
            profile: Vec::with_capacity(64),
            #[cfg(feature = "wgpu")]
            gpu,
        })
    }

    pub fn threads(&self) -> usize {
        self.threads
    }

    /// The precision this engine runs (`Exact` when `Fast` was asked for without AMX).
    pub fn precision(&self) -> Precision {
        self.precision
    }

    /// Why the engine runs differently from what its options asked, if it does.
    pub fn notice(&self) -> Option<&str> {
        self.notice.as_deref()
    }

    /// The GPU adapter this engine runs on, if it runs on one.
    pub fn gpu_adapter(&self) -> Option<&str> {
        #[cfg(feature = "wgpu")]
        if let Some(g) = self.gpu.as_ref() {
            return Some(g.adapter_name());
        }
        None
    }

    /// The largest `width × height` this engine accepts.
    pub fn max_pixels(&self) -> usize {
        self.max_pixels
    }

    pub fn model(&self) -> &Model {
        &self.model
    }

    /// Per-stage times of the last frame.
    pub fn last_profile(&self) -> &[StageTime] {
        &self.profile
    }

    /// Disparity of a rectified pair: `height × width` f32, in left-image pixels.
    pub fn infer(&mut self, left: &Image, right: &Image) -> Result<Vec<f32>> {
        validate_pair(left, right, self.max_pixels)?;
        let mut out = vec![0.0; left.width * left.height];
        self.infer_into(left, right, &mut out)?;
        Ok(out)
    }

    /// As [`Engine::infer`], into a caller's `width × height` buffer (no allocation
    /// once the engine has seen this image size).
    pub fn infer_into(&mut self, left: &Image, right: &Image, out: &mut [f32]) -> Result<()> {
        self.run(left, right, out, None, false)
    }

    /// As [`Engine::infer_into`], handing every intermediate tensor to `probe`
    /// under its golden-file name. To make each tensor whole, the streamed chains
    /// run as one band with whole-map windows (allocated for the call): the same
    /// kernels and the same arithmetic, so the result equals `infer_into`'s bit for bit.
    pub fn infer_probed(&mut self, left: &Image, right: &Image, out: &mut [f32], probe: &mut ProbeFn) -> Result<()> {
        self.run(left, right, out, Some(probe), false)
    }

    /// As [`Engine::infer_into`] — the production path itself, in bands with
    /// carried rows — handing `probe` the tensors that path holds whole (the
    /// inputs, census codes, signature `enc3`, context `cenc2`, every U-Net
    /// level's skip, pooled input and output, `out_half`), so tests can check
    /// the streamed stages against the golden files and against
    /// [`Engine::infer_probed`]. Exact precision, CPU backend only.
    pub fn infer_probed_streamed(
        &mut self,
        left: &Image,
        right: &Image,
        out: &mut [f32],
        probe: &mut ProbeFn,
    ) -> Result<()> {
        if self.precision != Precision::Exact {
            return Err(Error::InvalidArgument("streamed probing runs on the exact precision only".into()));
        }
        self.run(left, right, out, Some(probe), true)
    }

    fn run(
        &mut self,
        left: &Image,
        right: &Image,
        out: &mut [f32],
        probe: Option<&mut ProbeFn>,
        streamed_probe: bool,
    ) -> Result<()> {
        validate_pair(left, right, self.max_pixels)?;
        if out.len() != left.width * left.height {
            return Err(Error::BadPixelBuffer { expected: left.width * left.height, found: out.len() });
        }
        #[cfg(feature = "wgpu")]
        if let Some(gpu) = self.gpu.as_mut() {
            let start = Instant::now();
            gpu.infer_into(left, right, out)?;
            self.profile.clear();
            self.profile.push(StageTime { name: "gpu frame", time: start.elapsed(), macs: 25_560_600_000 });
            return Ok(());
        }
        let reuse = self.workspace.as_ref().is_some_and(|ws| (ws.height, ws.width) == (left.height, left.width));
        if !reuse {
            self.workspace = None; // free the old size's buffers before allocating the new
            self.workspace = Some(Workspace::new(left.height, left.width, self.threads));
        }
        let mut ws = self.workspace.take().expect("workspace");
        self.profile.clear();
        let Engine { pool, model, kernels, profile, .. } = self;
        let tuning = Tuning::of(self.precision);
        let mut run = Frame { model, kernels, tuning, profile, probe, streamed_probe };
        pool.install(|| run.frame(&mut ws, left, right, out));
        if !reuse && self.precision == Precision::Fast {
            // The fast kernels' per-thread bf16 staging grew during this first
            // frame; give every worker the largest, so no later frame allocates.
            self.pool.broadcast(|_| amx::reserve_staging());
        }
        self.workspace = Some(ws);
        Ok(())
    }
}

/// One frame's run: the stages in order, borrowing the engine's parts.
struct Frame<'a, 'p> {
    model: &'a Model,
    kernels: &'a Kernels,
    tuning: Tuning,
    profile: &'a mut Vec<StageTime>,
    probe: Option<&'a mut ProbeFn<'p>>,
    /// The probe sees only the maps the production path holds whole, and the
    /// path is the production one (bands, links): [`Engine::infer_probed_streamed`].
    streamed_probe: bool,
}

/// Tile and band sizes that suit each precision's kernels (the arithmetic of
/// an output never depends on them).
#[derive(Clone, Copy)]
struct Tuning {
    signature_tile: usize,
    /// Smallest band of a whole-map 3×3 layer: the fast kernels stage a halo row
    /// each side of every band, so they get at least this many rows.
    min_band_rows: usize,
}

impl Tuning {
    fn of(precision: Precision) -> Tuning {
        match precision {
            Precision::Exact => Tuning { signature_tile: SIGNATURE_TILE, min_band_rows: 1 },
            Precision::Fast => Tuning { signature_tile: FAST_SIGNATURE_TILE, min_band_rows: FAST_MIN_BAND_ROWS },
        }
    }
}

/// Multiply-accumulates of a convolution layer over `pixels` output pixels.
fn layer_macs(weights: &ConvWeights, pixels: usize) -> u64 {
    (weights.kh * weights.kw * weights.cin * weights.cout * pixels) as u64
}

impl Frame<'_, '_> {
    fn frame(&mut self, ws: &mut Workspace, left: &Image, right: &Image, out: &mut [f32]) {
        self.half_resolution(ws, left, right);
        self.census(ws);
        self.signature(ws);
        self.context(ws);
        self.unet(ws);
        self.unet_tail(ws);
        self.full_resolution(ws, out);
    }

    /// Probing with whole maps: the streamed chains run as one band so that
    /// every tensor exists whole (the same arithmetic).
    fn whole_probe(&self) -> bool {
        self.probe.is_some() && !self.streamed_probe
    }

    fn probe(&mut self, name: &str, tensor: Probe) {
        if let Some(p) = self.probe.as_mut() {
            p(name, tensor);
        }
    }

    /// Band height of the streamed chains: whole maps while probing (so every
    /// tensor exists whole), else [`CARRIED_BAND_ROWS`].
    fn band_rows(&self) -> usize {
        if self.whole_probe() { usize::MAX / 4 } else { CARRIED_BAND_ROWS }
    }

    fn timed<T>(&mut self, name: &'static str, macs: u64, f: impl FnOnce() -> T) -> T {
        let start = Instant::now();
        let result = f();
        self.profile.push(StageTime { name, time: start.elapsed(), macs });
        result
    }

    /// §1–2: half resolution, lrl and YUV of both images.
    fn half_resolution(&mut self, ws: &mut Workspace, left: &Image, right: &Image) {
        let k = self.kernels.half_res_yuv;
        let (height, width) = (ws.height, ws.width);
        let [yuv_l, yuv_r, lrl] = ws.slabs.regions([ws.plan.yuv_l, ws.plan.yuv_r, ws.plan.lrl]);
        self.timed("half_res_yuv", 0, || {
            rayon::join(|| k(left.rgb, height, width, lrl, yuv_l), || k(right.rgb, height, width, &mut [], yuv_r))
        });
        self.probe("lrl", Probe::F32(lrl));
        self.probe("yuv_l", Probe::F32(yuv_l));
        self.probe("yuv_r", Probe::F32(yuv_r));
    }

    /// §3: census codes of Y.
    fn census(&mut self, ws: &mut Workspace) {
        let k = self.kernels.census;
        let (h, w) = (ws.h, ws.w);
        let p = &ws.plan;
        let [yl, yr, cl, cr, luma_l, luma_r] =
            ws.slabs.regions([p.yuv_l, p.yuv_r, p.census_l, p.census_r, p.luma_l, p.luma_r]);
        let (cl, cr) = (bytemuck::cast_slice_mut::<f32, u32>(cl), bytemuck::cast_slice_mut::<f32, u32>(cr));
        self.timed("census", 0, || rayon::join(|| k(yl, h, w, cl, luma_l), || k(yr, h, w, cr, luma_r)));
        self.probe("census_l", Probe::U32(cl));
        self.probe("census_r", Probe::U32(cr));
    }

    /// Whether the signature map is stored as bf16 ([`bf16_in_slot`]): on the
    /// fast path, when not probing and cenc's link (`context`, in the band
    /// scratch's first window) stages, whose staging would round it anyway.
    fn signature_in_bf16(&self, ws: &Workspace) -> bool {
        let first_window = BandScratch::first_len(CARRIED_BAND_ROWS, padded_len(ws.w));
        self.kernels.int8_enc0.is_some()
            && !self.whole_probe()
            && Link::stages(self.kernels, first_window, ws.w, 32, Some(self.band_rows() + 4))
    }

    /// Whether the context map is stored as bf16 ([`bf16_in_slot`]): on the
    /// fast path when not probing and u1u1_5's link (the head's, in the band
    /// scratch's second window) stages — then u1u1_5 reads the padded context
    /// as it is (written so by `context`, read so by `unet`).
    fn context_in_bf16(&self, ws: &Workspace) -> bool {
        let pw = padded_len(ws.w);
        self.kernels.links.is_some()
            && !self.whole_probe()
            && Link::stages(
                self.kernels,
                BandScratch::second_len(CARRIED_BAND_ROWS, pw),
                pw,
                32,
                Some(self.band_rows() + 2),
            )
    }

    /// Whether skip₅ is stored as bf16 ([`bf16_in_slot`]): on the fast path when
    /// not probing — written so by the head (`unet`), read so by the tail.
    fn skip5_in_bf16(&self) -> bool {
        self.kernels.links.is_some() && !self.whole_probe()
    }

    /// §4–5: cost volume and the four 1×1 signature layers, fused per tile of a row.
    fn signature(&mut self, ws: &mut Workspace) {
        let (h, w) = (ws.h, ws.w);
        let enc = ["enc0", "enc1", "enc2", "enc3"].map(|n| self.model.weights(n));
        let macs = enc.iter().map(|l| layer_macs(l, h * w)).sum();
        let (cost, conv) = (self.kernels.cost, self.kernels.conv1x1);
        let int8_enc0 = self.kernels.int8_enc0.zip(self.model.enc0_int8()).zip(self.kernels.links);
        let clamped_enc0 = self.kernels.clamped_enc0;
        let bf16_signature = self.signature_in_bf16(ws);
        let p = &ws.plan;
        let [yl, yr, cl, cr, signature] = ws.slabs.regions([p.yuv_l, p.yuv_r, p.census_l, p.census_r, p.signature]);
        let (cl, cr) = (bytemuck::cast_slice::<f32, u32>(cl), bytemuck::cast_slice::<f32, u32>(cr));
        let left = CostSide { census: cl, yuv: yl };
        let right = CostSide { census: cr, yuv: yr };
        let scratch = &ws.signature_scratch;
        let tile = self.tuning.signature_tile;
        self.timed("cost+enc0..enc3", macs, || {
            signature.par_chunks_mut(w * 32).enumerate().for_each(|(y, row)| {
                let slot = rayon::current_thread_index().unwrap_or(0) % scratch.len();
                let mut guard = scratch[slot].lock().unwrap_or_else(|e| e.into_inner());
                let s = &mut *guard;
                for x0 in (0..w).step_by(tile) {
                    let n = tile.min(w - x0);
                    if let Some((((raw_costs, enc0_int8), quantised), links)) = int8_enc0 {
                        // Fast path: raw u8 costs, int8 enc0, then the bf16 1×1s, each
                        // layer storing straight into the next one's staged input.
                        raw_costs(left, right, w, y, x0, &mut s.raw_costs[..n * FEATURES], &mut s.cost_words);
                        let jobs = n.div_ceil(int8::JOB_PIXELS) * int8::JOB_PIXELS;
                        fn staged(buf: &mut [f32], pixels: usize, channels: usize) -> &mut [u16] {
                            &mut bytemuck::cast_slice_mut(buf)[..amx::staged_flat_len(pixels, channels)]
                        }
                        let (e0, e1, e2) =
                            (staged(&mut s.enc0, n, 192), staged(&mut s.enc1, n, 96), staged(&mut s.enc2, n, 48));
                        enc0_int8(&s.raw_costs[..jobs * FEATURES], n, quantised, e0);
                        let k = links.conv1x1_from_staged;
                        k(e0, n, enc[1], Epilogue::Relu, LayerOut::Staged(e1));
                        k(e1, n, enc[2], Epilogue::Relu, LayerOut::Staged(e2));
                        if bf16_signature {
                            // Rounded as it is stored, as cenc's staging would round it (see `context`).
                            let bf16 = &mut bf16_in_slot_mut(row)[x0 * 32..(x0 + n) * 32];
                            let stride = bf16.len();
                            k(e2, n, enc[3], Epilogue::Relu, LayerOut::Bf16Rows { rows: bf16, stride });
                        } else {
                            k(e2, n, enc[3], Epilogue::Relu, LayerOut::Map(&mut row[x0 * 32..(x0 + n) * 32]));
                        }
                    } else {
                        let costs = &mut s.costs[..n * FEATURES];
                        cost(left, right, w, y, x0, costs, &mut s.cost_words);
                        match clamped_enc0 {
                            Some((suffix_sums, clamped_tile)) if x0 < clamped::CLAMPED_PIXELS => {
                                // Pixels x < 127: their clamped disparities' share is the
                                // row's suffix sum; enc0 runs on the in-row ones only.
                                if x0 == 0 {
                                    suffix_sums(left, right, w, y, enc[0], &mut s.clamped);
                                }
                                clamped_tile(costs, x0, &s.clamped, enc[0], &mut s.enc0[..n * 192]);
                            }
                            _ => conv(costs, n, enc[0], Epilogue::Relu, &mut s.enc0[..n * 192]),
                        }
                        conv(&s.enc0[..n * 192], n, enc[1], Epilogue::Relu, &mut s.enc1[..n * 96]);
                        conv(&s.enc1[..n * 96], n, enc[2], Epilogue::Relu, &mut s.enc2[..n * 48]);
                        conv(&s.enc2[..n * 48], n, enc[3], Epilogue::Relu, &mut row[x0 * 32..(x0 + n) * 32]);
                    }
                }
            });
        });
        self.probe("enc3", Probe::F32(signature));
    }

    /// A 3×3 layer over row bands in parallel.
    fn conv3x3(&mut self, name: &'static str, src: Concat, height: usize, width: usize, out: &mut [f32]) {
        let weights = self.model.weights(name);
        let k = self.kernels.conv3x3;
        let row_len = width * weights.cout;
        // Bands of at least ~0.5 MMAC keep rayon's overhead small on tiny levels.
        let band_rows =
            (500_000 / (row_len * 9 * weights.cin).max(1)).max(self.tuning.min_band_rows).clamp(1, height.max(1));
        self.timed(name, layer_macs(weights, height * width), || {
            out.par_chunks_mut(band_rows * row_len).enumerate().for_each(|(band, rows)| {
                k(src, height, width, weights, Epilogue::Relu, rows, band * band_rows);
            });
        });
        self.probe(name, Probe::F32(out));
    }

    /// Runs `task` on chunks of rows of `out` (rows of `row_len` floats), two
    /// chunks a thread, each with its thread's [`BandScratch`]; while probing, one
    /// chunk of every row with a whole-map scratch (allocated here).
    fn chunked(
        &self,
        ws_scratch: &[Mutex<BandScratch>],
        out: &mut [f32],
        row_len: usize,
        map_width: usize,
        task: impl Fn(usize, &mut [f32], &mut BandScratch) + Sync,
    ) {
        self.chunked_pooled(ws_scratch, out, row_len, map_width, None, |c0, chunk, _, s| task(c0, chunk, s));
    }

    /// As [`Frame::chunked`], with `pooled` — the 2×2 max-pool of `out`: half
    /// the rows, each half as long — split alongside: chunks of whole row
    /// pairs, each task given its chunk's pooled rows, so that a band can be
    /// pooled while it is still in cache.
    fn chunked_pooled(
        &self,
        ws_scratch: &[Mutex<BandScratch>],
        out: &mut [f32],
        row_len: usize,
        map_width: usize,
        pooled: Option<&mut [f32]>,
        task: impl Fn(usize, &mut [f32], Option<&mut [f32]>, &mut BandScratch) + Sync,
    ) {
        let rows = out.len() / row_len.max(1);
        if let Some(p) = &pooled {
            assert!(rows.is_multiple_of(2) && p.len() == rows / 2 * (row_len / 2), "a pooled map of whole row pairs");
        }
        if self.whole_probe() {
            let mut whole = BandScratch::new(rows, map_width);
            task(0, out, pooled, &mut whole);
            return;
        }
        let mut chunk_rows = rows.div_ceil(2 * ws_scratch.len()).max(1);
        if pooled.is_some() {
            chunk_rows = chunk_rows.next_multiple_of(2);
        }
        let run = |i: usize, chunk: &mut [f32], pooled: Option<&mut [f32]>| {
            let slot = rayon::current_thread_index().unwrap_or(0) % ws_scratch.len();
            let mut guard = ws_scratch[slot].lock().unwrap_or_else(|e| e.into_inner());
            task(i * chunk_rows, chunk, pooled, &mut guard);
        };
        let chunks = out.par_chunks_mut(chunk_rows * row_len);
        match pooled {
            Some(p) => chunks
                .zip(p.par_chunks_mut(chunk_rows / 2 * (row_len / 2)))
                .enumerate()
                .for_each(|(i, (chunk, p))| run(i, chunk, Some(p))),
            None => chunks.enumerate().for_each(|(i, chunk)| run(i, chunk, None)),
        }
    }

    /// §5: the three context layers, streamed: each band of context rows computes
    /// cenc (±2 rows) and cenc1 (±1 row) into its thread's windows, then cenc2.
    /// cenc reads [lrl, signature] without a copy.
    fn context(&mut self, ws: &mut Workspace) {
        let (h, w) = (ws.h, ws.w);
        let layers = ["cenc", "cenc1", "cenc2"].map(|n| self.model.weights(n));
        let macs = layers.iter().map(|l| layer_macs(l, h * w)).sum();
        let k = self.kernels.conv3x3;
        let bf16_signature = self.signature_in_bf16(ws);
        let bf16_context = self.context_in_bf16(ws);
        let [lrl, signature, context] = ws.slabs.regions([ws.plan.lrl, ws.plan.signature, ws.plan.context]);
        let (lrl, signature): (&[f32], &[f32]) = (lrl, signature);
        let start = Instant::now();
        let (band_rows, kernels, probing) = (self.band_rows(), self.kernels, self.whole_probe());
        let input = Concat::pair(lrl, 3, signature, 32);
        self.chunked(&ws.band_scratch, context, w * 32, w, |c0, chunk, s| {
            // Walk down this chunk in small bands; cenc (±2 rows) and cenc1 (±1
            // row) live in links that carry their overlapping rows downwards.
            let c1 = c0 + chunk.len() / (w * 32);
            let held = |halo: usize| (!probing).then_some(band_rows + 2 * halo);
            let mut cenc = Link::new(kernels, &mut s.first, h, w, 32, held(2));
            let mut cenc1 = Link::new(kernels, &mut s.second, h, w, 32, held(1));
            for y0 in (c0..c1).step_by(band_rows) {
                let rows = Rows { start: y0, end: (y0 + band_rows).min(c1) };
                cenc.fill(rows.grow(2, h), |todo, out| {
                    let src_rows = todo.grow(1, h);
                    match (out, kernels.links.filter(|_| bf16_signature)) {
                        // The signature's rows are bf16, each in the first half of its fp32 slot.
                        (LinkRows::Staged(o), Some(links)) => {
                            let lrl = &lrl[src_rows.start * w * 3..src_rows.end * w * 3];
                            let body = bytemuck::cast_slice::<f32, u16>(&signature[src_rows.start * w * 32..]);
                            let row0 = todo.start - src_rows.start;
                            let f = links.to_staged_bf16_body;
                            f(lrl, body, w * 64, src_rows.len(), w, layers[0], Epilogue::Relu, o, row0);
                        }
                        (out, None) => {
                            let src = input.pixels(src_rows.start * w..src_rows.end * w);
                            conv_into(kernels, layers[0], src, src_rows, w, out.into(), todo);
                        }
                        (LinkRows::Map(_), Some(_)) => unreachable!("a bf16 signature goes with a staged cenc link"),
                    }
                });
                cenc1.fill(rows.grow(1, h), |todo, out| cenc.feed(kernels, layers[1], todo, w, out.into()));
                let out = &mut chunk[(rows.start - c0) * w * 32..(rows.end - c0) * w * 32];
                if bf16_context {
                    // Fast path: the context stored as bf16, each row in the first half of its slot.
                    let rows_out = LayerOut::Bf16Rows { rows: bytemuck::cast_slice_mut(out), stride: 2 * w * 32 };
                    cenc1.feed(kernels, layers[2], rows, w, rows_out);
                } else {
                    cenc1.feed(kernels, layers[2], rows, w, LayerOut::Map(out));
                }
            }
        });
        self.profile.push(StageTime { name: "context cenc..cenc2", time: start.elapsed(), macs });
        if self.whole_probe() {
            // Recompute the first two layers whole for the probe (tests only).
            let mut a = vec![0.0; h * w * 32];
            let mut b = vec![0.0; h * w * 32];
            k(Concat::pair(lrl, 3, signature, 32), h, w, layers[0], Epilogue::Relu, &mut a, 0);
            k(Concat::single(&a, 32), h, w, layers[1], Epilogue::Relu, &mut b, 0);
            self.probe("cenc", Probe::F32(&a));
            self.probe("cenc1", Probe::F32(&b));
        }
        // The context map is whole in production too.
        self.probe("cenc2", Probe::F32(context));
    }

    /// §6–7: the U-Net. Level 5's first half (reflect pad, u1u1_5, u2_5) is
    /// streamed band by band into the skip map; levels 4…1 go down (two 3×3
    /// layers streamed as a pair, then max-pool) and up ([`UpPath`]: learned
    /// upsampling of the level below, 3×3 on [skip, upsampled], 3×3, streamed
    /// into the level's `up` map); level 5's up path and `out` are streamed in
    /// [`Frame::unet_tail`].
    fn unet(&mut self, ws: &mut Workspace) {
        let (h, w) = (ws.h, ws.w);
        let (ph, pw) = (padded_len(h), padded_len(w));
        let (pad, k) = (self.kernels.reflect_pad, self.kernels.conv3x3);
        let (u1u1, u2) = (self.model.weights("u1u1_5"), self.model.weights("u2_5"));
        let macs = layer_macs(u1u1, ph * pw) + layer_macs(u2, ph * pw);
        let levels = ws.plan.levels;
        let context_links = self.kernels.links.filter(|_| self.context_in_bf16(ws));
        let [lrl, context, skip5, input4] =
            ws.slabs.regions([ws.plan.lrl, ws.plan.context, ws.plan.skip5, levels[3].input]);
        let (lrl, context): (&[f32], &[f32]) = (lrl, context);
        let probing = self.whole_probe();
        let skip5_bf16 = self.skip5_in_bf16();
        let mut padded_probe = Vec::new();
        let start = Instant::now();
        let band_rows = self.band_rows();
        let kernels = self.kernels;
        let row_len = pw * 32;
        self.chunked_pooled(&ws.band_scratch, skip5, row_len, pw, Some(input4), |c0, chunk, mut pooled, s| {
            // Padded input (±2 rows) in a window and u1u1_5 (±1 row) in a link, carried down the chunk.
            let c1 = c0 + chunk.len() / row_len;
            let mut padded = PaddedInput::new(&mut s.first, pw, context_links);
            let mut first = Link::new(kernels, &mut s.second, ph, pw, 32, (!probing).then_some(band_rows + 2));
            for y0 in (c0..c1).step_by(band_rows) {
                let rows = Rows { start: y0, end: (y0 + band_rows).min(c1) };
                padded.hold(rows.grow(2, ph), kernels, lrl, context, h, w);
                first.fill(rows.grow(1, ph), |todo, out| padded.first_layer(kernels, u1u1, todo, ph, pw, out));
                let out = &mut chunk[(rows.start - c0) * row_len..(rows.end - c0) * row_len];
                match kernels.links.filter(|_| skip5_bf16) {
                    // Fast path: skip₅ stored as bf16 (`bf16_in_slot`) and pooled from those
                    // rows while they are in cache (level 4's first layer rounds its input,
                    // and the max of rounded values is the rounding of the max).
                    Some(links) => {
                        let bf16 = bytemuck::cast_slice_mut::<f32, u16>(out);
                        first.feed(kernels, u2, rows, pw, LayerOut::Bf16Rows { rows: bf16, stride: 2 * row_len });
                        if let Some(p) = pooled.as_deref_mut() {
                            debug_assert!(
                                rows.start.is_multiple_of(2) && c0.is_multiple_of(2) && rows.len().is_multiple_of(2)
                            );
                            let at = (rows.start - c0) / 2 * (row_len / 2);
                            let p = &mut p[at..at + rows.len() / 2 * (row_len / 2)];
                            (links.maxpool_bf16)(bytemuck::cast_slice(out), 2 * row_len, rows.len(), pw, 32, p);
                        }
                    }
                    None => {
                        first.feed(kernels, u2, rows, pw, LayerOut::Map(out));
                        pool_band(kernels, out, rows, c0, pw, 32, pooled.as_deref_mut());
                    }
                }
            }
        });
        self.profile.push(StageTime { name: "pad+u1u1_5+u2_5+pool", time: start.elapsed(), macs });
        if probing {
            padded_probe.resize(ph * pw * 35, 0.0);
            pad(Concat::pair(lrl, 3, context, 32), h, w, &mut padded_probe, 0);
            let mut first = vec![0.0; ph * pw * 32];
            k(Concat::single(&padded_probe, 35), ph, pw, u1u1, Epilogue::Relu, &mut first, 0);
            self.probe("unet_in_padded", Probe::F32(&padded_probe));
            self.probe("u1u1_5", Probe::F32(&first));
        }
        self.probe("u2_5", Probe::F32(skip5));
        self.probe(NAMES.pooled[4], Probe::F32(input4));

        let scratch = &ws.band_scratch;
        for level in (1..LEVELS).rev() {
            let l = levels[level - 1];
            let layers = [NAMES.first[level], NAMES.second[level]];
            if level > 1 {
                // The pooled skip map is the input of the level below.
                let [input, skip, next] = ws.slabs.regions([l.input, l.skip, levels[level - 2].input]);
                let src = Concat::single(input, l.input_channels);
                self.conv3x3_pair(scratch, layers, NAMES.down_pair[level], src, l.height, l.width, skip, Some(next));
                self.probe(NAMES.pooled[level - 1], Probe::F32(next));
            } else {
                let [input, skip] = ws.slabs.regions([l.input, l.skip]);
                let src = Concat::single(input, l.input_channels);
                self.conv3x3_pair(scratch, layers, NAMES.down_pair[level], src, l.height, l.width, skip, None);
            }
        }
        for level in 2..LEVELS {
            // A level's output (after its refine layer) is in its `up` region.
            let (lower, l) = (levels[level - 2], levels[level - 1]);
            let coarse = if level == 2 { lower.skip } else { lower.up };
            let [coarse, skip, output] = ws.slabs.regions([coarse, l.skip, l.up]);
            let layers = [NAMES.upsample[level], NAMES.merge[level], NAMES.refine[level]];
            if self.whole_probe() {
                // The three layers whole, one after the other, for the probes.
                let mut up = vec![0.0; l.height * l.width * l.channels];
                self.learned_upsampling(layers[0], coarse, lower.height, lower.width, &mut up);
                let skip_and_up = Concat::pair(skip, l.channels, &up, l.channels);
                self.conv3x3_pair(scratch, [layers[1], layers[2]], "", skip_and_up, l.height, l.width, output, None);
                continue;
            }
            let path = UpPath {
                kernels: self.kernels,
                layers: layers.map(|n| self.model.weights(n)),
                coarse,
                coarse_width: lower.width,
                skip,
                height: l.height,
                width: l.width,
                probing: false,
                skip_bf16: false,
            };
            let [up_layer, merge, refine] = path.layers;
            let (fine, coarse_pixels) = (l.height * l.width, lower.height * lower.width);
            let macs = layer_macs(up_layer, coarse_pixels) + layer_macs(merge, fine) + layer_macs(refine, fine);
            let row_len = l.width * l.channels;
            let start = Instant::now();
            self.chunked(scratch, output, row_len, l.width, |c0, chunk, s| {
                let span = Rows { start: c0, end: c0 + chunk.len() / row_len };
                path.stream(span, CARRIED_BAND_ROWS, s, Some(chunk), |_, _| {});
            });
            self.profile.push(StageTime { name: NAMES.up_chain[level], time: start.elapsed(), macs });
            self.probe(layers[2], Probe::F32(output));
        }
    }

    /// Two 3×3 layers streamed over row bands, as the level-5 chains: the first
    /// on `src` into a window that carries its rows downwards (±1 row), the
    /// second on that window into `out` — and, given `pooled`, each band's 2×2
    /// max-pool into it while the band is in cache — so that the intermediate
    /// map never exists whole and stays in L2. While probing, the two layers
    /// run whole, one after the other (the same arithmetic), so that both
    /// tensors can be probed.
    #[allow(clippy::too_many_arguments)]
    fn conv3x3_pair(
        &mut self,
        scratch: &[Mutex<BandScratch>],
        names: [&'static str; 2],
        profile_name: &'static str,
        src: Concat,
        height: usize,
        width: usize,
        out: &mut [f32],
        pooled: Option<&mut [f32]>,
    ) {
        let [first, second] = names.map(|n| self.model.weights(n));
        let kernels = self.kernels;
        if self.whole_probe() {
            let mut whole = vec![0.0; height * width * first.cout];
            self.conv3x3(names[0], src, height, width, &mut whole);
            self.conv3x3(names[1], Concat::single(&whole, first.cout), height, width, out);
            pool_band(kernels, out, Rows { start: 0, end: height }, 0, width, second.cout, pooled);
            return;
        }
        let macs = layer_macs(first, height * width) + layer_macs(second, height * width);
        let band_rows = self.band_rows();
        let row_len = width * second.cout;
        let start = Instant::now();
        self.chunked_pooled(scratch, out, row_len, width, pooled, |c0, chunk, mut pooled, s| {
            let c1 = c0 + chunk.len() / row_len;
            let mut link = Link::new(kernels, &mut s.second, height, width, first.cout, Some(band_rows + 2));
            for y0 in (c0..c1).step_by(band_rows) {
                let rows = Rows { start: y0, end: (y0 + band_rows).min(c1) };
                link.fill(rows.grow(1, height), |todo, out| {
                    let src_rows = todo.grow(1, height);
                    let src = src.pixels(src_rows.start * width..src_rows.end * width);
                    conv_into(kernels, first, src, src_rows, width, out.into(), todo);
                });
                let dst = &mut chunk[(rows.start - c0) * row_len..(rows.end - c0) * row_len];
                link.feed(kernels, second, rows, width, LayerOut::Map(dst));
                pool_band(kernels, dst, rows, c0, width, second.cout, pooled.as_deref_mut());
            }
        });
        self.profile.push(StageTime { name: profile_name, time: start.elapsed(), macs });
        // The second layer's map (a skip, or a level's output) is whole.
        self.probe(names[1], Probe::F32(out));
    }

    /// 1×1 to 4n channels + depth_to_space, over row bands of the coarse map.
    fn learned_upsampling(&mut self, name: &'static str, coarse: &[f32], height: usize, width: usize, out: &mut [f32]) {
        let weights = self.model.weights(name);
        let k = self.kernels.learned_upsampling;
        let (in_row, out_row) = (width * weights.cin, 4 * width * weights.cout / 4);
        self.timed(name, layer_macs(weights, height * width), || {
            coarse.par_chunks(in_row).zip(out.par_chunks_mut(out_row)).for_each(|(rows_in, rows_out)| {
                k(rows_in, width, weights, Epilogue::Relu, rows_out);
            });
        });
        self.probe(name, Probe::F32(out));
    }

    /// Level 5's second half and the output layer, streamed over the rows that
    /// survive the crop in small bands whose windows carry rows downwards: the
    /// learned upsampling of level 4's output (±2 rows, whole coarse rows), u4_5
    /// on [skip₅, upsampled] (±1 row), u1u5_5, then `out` (`relu(conv1x1 + 2b +
    /// 128)`) on the cropped columns into the half-res disparity.
    fn unet_tail(&mut self, ws: &mut Workspace) {
        let (h, w) = (ws.h, ws.w);
        let (ph, pw) = (padded_len(h), padded_len(w));
        let (pad_top, _) = reflect_pad_amounts(h);
        let (pad_left, _) = reflect_pad_amounts(w);
        let names = ["u1u3_5", "u4_5", "u1u5_5", "out"];
        let [up_layer, merge, refine, out_layer] = names.map(|n| self.model.weights(n));
        let macs = layer_macs(up_layer, ph * pw / 4)
            + layer_macs(merge, ph * pw)
            + layer_macs(refine, ph * pw)
            + layer_macs(out_layer, h * w);
        let k1 = self.kernels.output_layer;
        let l4 = ws.plan.levels[3];
        let [skip5, up4] = ws.slabs.regions([ws.plan.skip5, l4.up]);
        let up = UpPath {
            kernels: self.kernels,
            layers: [up_layer, merge, refine],
            coarse: up4,
            coarse_width: l4.width,
            skip: skip5,
            height: ph,
            width: pw,
            probing: self.whole_probe(),
            skip_bf16: self.skip5_in_bf16(),
        };
        // The half-res disparity of the refined rows inside the crop; `out_rows`
        // starts at padded row `first`.
        let output_layer = |rows: Rows, refined: &[f32], out_rows: &mut [f32], first: usize| {
            for y in rows.start.max(pad_top)..rows.end.min(pad_top + h) {
                let at = ((y - rows.start) * pw + pad_left) * 32;
                let dst = &mut out_rows[(y - first) * w..][..w];
                k1(&refined[at..at + w * 32], w, out_layer, Epilogue::ReluAfterOffset(128.0), dst);
            }
        };
        let start = Instant::now();
        let half = &mut ws.half_disp;
        if self.whole_probe() {
            // One band over the whole padded map, so that every tensor is whole.
            let mut s = BandScratch::new(ph, pw);
            up.stream(Rows { start: 0, end: ph }, usize::MAX / 4, &mut s, None, |rows, refined| {
                output_layer(rows, refined, half, pad_top)
            });
            self.profile.push(StageTime { name: "u1u3_5+u4_5+u1u5_5+out", time: start.elapsed(), macs });
            let m = ph * pw * 32;
            self.probe("u1u3_5", Probe::F32(&s.first[..m]));
            self.probe("u4_5", Probe::F32(&s.second[..m]));
            self.probe("u1u5_5", Probe::F32(&s.third[..m]));
        } else {
            self.chunked(&ws.band_scratch, half, w, pw, |c0, chunk, s| {
                let span = Rows { start: pad_top + c0, end: pad_top + c0 + chunk.len() / w };
                up.stream(span, CARRIED_BAND_ROWS, s, None, |rows, refined| {
                    output_layer(rows, refined, chunk, span.start)
                });
            });
            self.profile.push(StageTime { name: "u1u3_5+u4_5+u1u5_5+out", time: start.elapsed(), macs });
        }
        self.probe("out_half", Probe::F32(&ws.half_disp));
    }

    /// §8: back to full resolution.
    fn full_resolution(&mut self, ws: &mut Workspace, out: &mut [f32]) {
        let k = self.kernels.upsample;
        let (h, w, height, width) = (ws.h, ws.w, ws.height, ws.width);
        let half = &ws.half_disp;
        // Row bands, two a thread: every output pixel is computed alone, so
        // the bands change nothing but who computes them.
        let band_rows = height.div_ceil(2 * rayon::current_num_threads()).max(1);
        self.timed("upsample", 0, || {
            out.par_chunks_mut(band_rows * width)
                .enumerate()
                .for_each(|(i, band)| k(half, h, w, height, width, band, i * band_rows))
        });
    }
}

/// A map row kept as bf16 in the first half of its fp32 slot — the fast path's
/// signature and skip₅, which only bf16 kernels read later. Each row stays in
/// its own slot, so the chunks a thread writes stay its own; rows of such a
/// map are `2 ·` (the fp32 row length) bf16 values apart.
fn bf16_in_slot(slot: &[f32]) -> &[u16] {
    &bytemuck::cast_slice(slot)[..slot.len()]
}

/// [`bf16_in_slot`], writable.
fn bf16_in_slot_mut(slot: &mut [f32]) -> &mut [u16] {
    let len = slot.len();
    &mut bytemuck::cast_slice_mut(slot)[..len]
}

/// The 2×2 max-pool of the rows `rows` of a map (`band`: those rows, `width ×
/// channels` each; `rows.start` even) into `pooled` — the pooled rows of the
/// chunk that starts at map row `c0` (even) — when given.
fn pool_band(
    k: &Kernels,
    band: &[f32],
    rows: Rows,
    c0: usize,
    width: usize,
    channels: usize,
    pooled: Option<&mut [f32]>,
) {
    if let Some(p) = pooled {
        debug_assert!(rows.start.is_multiple_of(2) && c0.is_multiple_of(2) && rows.len().is_multiple_of(2));
        let pooled_row = width / 2 * channels;
        let at = (rows.start - c0) / 2 * pooled_row;
        (k.maxpool)(band, rows.len(), width, channels, &mut p[at..at + rows.len() / 2 * pooled_row]);
    }
}

/// Signature of `fdscs_kernels::amx::stage_row_bf16_f32`: (bf16 map, its
/// channels, fp32 map, its channels, width, staged row).
type StageRowBf16F32 = fn(&[u16], usize, &[f32], usize, usize, &mut [u16]);

/// Signature of `amx::conv3x3_bf16_to_staged_bf16_body`: (head map, bf16 body,
/// body row stride, height, width, weights, epilogue, staged out, first row).
type ToStagedBf16Body = fn(&[f32], &[u16], usize, usize, usize, &ConvWeights, Epilogue, &mut [u16], usize);

/// Signature of the 3×3 kernels.
type Conv3x3Kernel = fn(Concat, usize, usize, &ConvWeights, Epilogue, &mut [f32], usize);

/// A 3×3 layer on a window: `src` holds rows `src_rows` of the input map, which
/// must be `out_rows` grown by one row each side (clipped to the map), and `out`
/// receives rows `out_rows`. The kernel sees the window as the whole map: the
/// window's first/last row is an image border exactly when it is the map's.
fn conv_window(
    k: Conv3x3Kernel,
    w: &ConvWeights,
    src: Concat,
    src_rows: Rows,
    width: usize,
    out: &mut [f32],
    out_rows: Rows,
) {
    debug_assert!(src_rows.start == out_rows.start.saturating_sub(1) && src_rows.end >= out_rows.end);
    k(src, src_rows.len(), width, w, Epilogue::Relu, out, out_rows.start - src_rows.start);
}

/// The U-Net's input `[lrl, context]`, reflect-padded (SPEC §6), in windows a
/// thread carries down its chunk: one fp32 window of 35 channels — or, with
/// the context map stored as bf16 (fast path), `lrl` (fp32) and the context
/// (bf16) padded apart, which u1u1_5's head-layer kernel reads as they are:
/// no fp32 copy of the context and no rounding when u1u1_5 stages its input.
enum PaddedInput<'a> {
    F32(Window<'a>),
    Split { lrl: Window<'a>, context: Window<'a, u16>, links: LinkKernels },
}

impl<'a> PaddedInput<'a> {
    /// Windows in `buf` for padded rows `pw` wide; split when given the fast path's kernels.
    fn new(buf: &'a mut [f32], pw: usize, bf16_context: Option<LinkKernels>) -> PaddedInput<'a> {
        match bf16_context {
            None => PaddedInput::F32(Window::new(buf, pw * 35)),
            Some(links) => {
                // A row takes 3 fp32 and 32 bf16 values: the room of 19 floats.
                let rows = buf.len() / (pw * 19);
                let (lrl, context) = buf.split_at_mut(rows * pw * 3);
                let context = Window::new(&mut bytemuck::cast_slice_mut(context)[..rows * pw * 32], pw * 32);
                PaddedInput::Split { lrl: Window::new(lrl, pw * 3), context, links }
            }
        }
    }

    /// Makes the windows hold padded rows `need`, padding the rows they lack
    /// from the `h × w` maps `lrl` and `context`.
    fn hold(&mut self, need: Rows, k: &Kernels, lrl: &[f32], context: &[f32], h: usize, w: usize) {
        match self {
            PaddedInput::F32(window) => {
                let todo = window.slide(need);
                if todo.len() > 0 {
                    (k.reflect_pad)(Concat::pair(lrl, 3, context, 32), h, w, window.append(todo), todo.start);
                }
            }
            PaddedInput::Split { lrl: lrl_window, context: context_window, links } => {
                let todo = lrl_window.slide(need);
                context_window.slide(need);
                if todo.len() > 0 {
                    (links.pad_lrl)(lrl, 3, w * 3, h, w, lrl_window.append(todo), todo.start);
                    // Each context row is bf16 in its fp32 slot: rows 2·w·32 values apart.
                    let bf16 = bytemuck::cast_slice::<f32, u16>(context);
                    (links.pad_context)(bf16, 32, 2 * w * 32, h, w, context_window.append(todo), todo.start);
                }
            }
        }
    }

    /// u1u1_5 (`weights`) on the held padded rows around `todo` (a band of the
    /// `ph × pw` padded map) into `out`.
    fn first_layer(&self, k: &Kernels, weights: &ConvWeights, todo: Rows, ph: usize, pw: usize, out: LinkRows) {
        let src_rows = todo.grow(1, ph);
        match (self, out) {
            (PaddedInput::F32(window), out) => {
                conv_into(k, weights, Concat::single(window.rows(src_rows), 35), src_rows, pw, out.into(), todo)
            }
            (PaddedInput::Split { lrl, context, links }, LinkRows::Staged(o)) => {
                let (head, body, row0) = (lrl.rows(src_rows), context.rows(src_rows), todo.start - src_rows.start);
                (links.to_staged_bf16_body)(head, body, pw * 32, src_rows.len(), pw, weights, Epilogue::Relu, o, row0)
            }
            (PaddedInput::Split { .. }, LinkRows::Map(_)) => {
                unreachable!("a bf16 context goes with a staged u1u1_5 link")
            }
        }
    }
}

/// A level's up path, streamed over rows with carried windows: the learned
/// upsampling of the output of the level below (whole coarse rows: each gives
/// two fine rows; ±2 rows), `merge` on [skip, upsampled] (±1 row), then
/// `refine`. Only the refined rows leave it, band by band.
struct UpPath<'a> {
    kernels: &'a Kernels,
    /// Learned upsampling, merge, refine.
    layers: [&'a ConvWeights; 3],
    coarse: &'a [f32],
    coarse_width: usize,
    skip: &'a [f32],
    height: usize,
    width: usize,
    /// Probing: fp32 links, so that the merged map can be read whole.
    probing: bool,
    /// `skip` holds each row as bf16 in the first half of its fp32 slot (level
    /// 5 on the fast path, see [`Frame::unet`]); read by the staged path only.
    skip_bf16: bool,
}

impl UpPath<'_> {
    /// Walks rows `span` down in bands of `band_rows`, handing each band's
    /// refined rows to `sink(rows, values)`. The refined rows go to `out` (the
    /// rows of `span` of the level's output map) when given, else to `s.third`.
    /// Windows: `s.first` (upsampled), `s.second` (merged).
    fn stream(
        &self,
        span: Rows,
        band_rows: usize,
        s: &mut BandScratch,
        mut out: Option<&mut [f32]>,
        mut sink: impl FnMut(Rows, &[f32]),
    ) {
        if self.kernels.links.is_some() && !self.probing {
            return self.stream_staged(span, band_rows, s, out, sink);
        }
        assert!(!self.skip_bf16, "a bf16 skip map is read by the staged path");
        let [up_layer, merge, refine] = self.layers;
        let (height, width, n) = (self.height, self.width, merge.cin / 2);
        let coarse_row = self.coarse_width * up_layer.cin;
        let (kernels, kup) = (self.kernels, self.kernels.learned_upsampling);
        let mut upsampled = Window::new(&mut s.first, width * n);
        let held = (!self.probing).then_some(band_rows + 2);
        let mut merged = Link::new(kernels, &mut s.second, height, width, merge.cout, held);
        for y0 in (span.start..span.end).step_by(band_rows) {
            let rows = Rows { start: y0, end: (y0 + band_rows).min(span.end) };
            let r2 = rows.grow(2, height);
            let todo = upsampled.slide(Rows { start: r2.start / 2 * 2, end: r2.end.div_ceil(2) * 2 });
            if todo.len() > 0 {
                let coarse = &self.coarse[todo.start / 2 * coarse_row..todo.end / 2 * coarse_row];
                kup(coarse, self.coarse_width, up_layer, Epilogue::Relu, upsampled.append(todo));
            }
            merged.fill(rows.grow(1, height), |todo, out| {
                let src_rows = todo.grow(1, height);
                let skip = &self.skip[src_rows.start * width * n..src_rows.end * width * n];
                let src = Concat::pair(skip, n, upsampled.rows(src_rows), n);
                conv_into(kernels, merge, src, src_rows, width, out.into(), todo);
            });
            let row_len = width * refine.cout;
            let refined = match out.as_deref_mut() {
                Some(map) => &mut map[(rows.start - span.start) * row_len..(rows.end - span.start) * row_len],
                None => &mut s.third[..rows.len() * row_len],
            };
            merged.feed(kernels, refine, rows, width, LayerOut::Map(refined));
            sink(rows, refined);
        }
    }

    /// [`UpPath::stream`] on the fast path: the merge layer's input rows
    /// `[skip, upsampled]` are staged once each, as they enter a link of their
    /// own (`s.first`) that carries them down the bands — where staging the
    /// fp32 rows inside every merge call staged each row 1.5 times (the halo
    /// rows of 4-row bands) and the upsampled rows went through fp32 maps. Each
    /// coarse row is upsampled once into `s.up_pair`, its two fine rows staged
    /// as they are needed. The same arithmetic: each value rounded to bf16 once,
    /// where the merge kernel would have rounded it.
    fn stream_staged(
        &self,
        span: Rows,
        band_rows: usize,
        s: &mut BandScratch,
        mut out: Option<&mut [f32]>,
        mut sink: impl FnMut(Rows, &[f32]),
    ) {
        let [up_layer, merge, refine] = self.layers;
        let (height, width, n) = (self.height, self.width, merge.cin / 2);
        let coarse_row = self.coarse_width * up_layer.cin;
        let (kernels, kup) = (self.kernels, self.kernels.learned_upsampling);
        let links = kernels.links.expect("the staged up path runs with links");
        let BandScratch { first, second, third, up_pair } = s;
        let up_pair = &mut up_pair[..2 * width * n];
        let mut upsampled_coarse_row = None;
        let mut merge_in = Link::new(kernels, first, height, width, 2 * n, Some(band_rows + 4));
        let mut merged = Link::new(kernels, second, height, width, merge.cout, Some(band_rows + 2));
        for y0 in (span.start..span.end).step_by(band_rows) {
            let rows = Rows { start: y0, end: (y0 + band_rows).min(span.end) };
            merge_in.fill(rows.grow(2, height), |todo, dst| {
                let row_len = match &dst {
                    LinkRows::Staged(_) => amx::staged_row_len(width, 2 * n),
                    LinkRows::Map(_) => width * 2 * n,
                };
                let mut dst = dst;
                for (i, y) in (todo.start..todo.end).enumerate() {
                    if upsampled_coarse_row != Some(y / 2) {
                        let coarse = &self.coarse[y / 2 * coarse_row..(y / 2 + 1) * coarse_row];
                        kup(coarse, self.coarse_width, up_layer, Epilogue::Relu, up_pair);
                        upsampled_coarse_row = Some(y / 2);
                    }
                    let up = &up_pair[(y % 2) * width * n..(y % 2 + 1) * width * n];
                    let skip = &self.skip[y * width * n..(y + 1) * width * n];
                    match &mut dst {
                        LinkRows::Staged(o) => {
                            let o = &mut o[i * row_len..(i + 1) * row_len];
                            if self.skip_bf16 {
                                (links.stage_row_bf16_f32)(bf16_in_slot(skip), n, up, n, width, o);
                            } else {
                                (links.stage_row)(Concat::pair(skip, n, up, n), width, o);
                            }
                        }
                        LinkRows::Map(o) => {
                            // A link too narrow to stage holds fp32 rows: the pairs side by side.
                            let o = &mut o[i * row_len..(i + 1) * row_len];
                            for (x, pixel) in o.chunks_exact_mut(2 * n).enumerate() {
                                if self.skip_bf16 {
                                    for (d, &h) in pixel[..n].iter_mut().zip(&bf16_in_slot(skip)[x * n..(x + 1) * n]) {
                                        *d = fdscs_kernels::amx::bf16_to_f32(h);
                                    }
                                } else {
                                    pixel[..n].copy_from_slice(&skip[x * n..(x + 1) * n]);
                                }
                                pixel[n..].copy_from_slice(&up[x * n..(x + 1) * n]);
                            }
                        }
                    }
                }
            });
            merged.fill(rows.grow(1, height), |todo, dst| merge_in.feed(kernels, merge, todo, width, dst.into()));
            let row_len = width * refine.cout;
            let refined = match out.as_deref_mut() {
                Some(map) => &mut map[(rows.start - span.start) * row_len..(rows.end - span.start) * row_len],
                None => &mut third[..rows.len() * row_len],
            };
            merged.feed(kernels, refine, rows, width, LayerOut::Map(refined));
            sink(rows, refined);
        }
    }
}

/// A 3×3 layer on rows `src_rows` of a map (see [`conv_window`]) into either
/// kind of output: fp32 rows, or the staged rows of a bf16 link.
fn conv_into(k: &Kernels, w: &ConvWeights, src: Concat, src_rows: Rows, width: usize, out: LayerOut, out_rows: Rows) {
    match out {
        LayerOut::Map(o) => conv_window(k.conv3x3, w, src, src_rows, width, o, out_rows),
        LayerOut::Staged(o) => {
            let to_staged = k.links.expect("staged links need the link kernels").to_staged;
            to_staged(src, src_rows.len(), width, w, Epilogue::Relu, o, out_rows.start - src_rows.start);
        }
        LayerOut::Bf16Rows { rows, stride } => {
            let to_bf16_rows = k.links.expect("bf16 rows need the link kernels").to_bf16_rows;
            to_bf16_rows(src, src_rows.len(), width, w, Epilogue::Relu, rows, stride, out_rows.start - src_rows.start);
        }
    }
}

/// The rows a [`Link`] has a producer write: fp32 map rows, or staged bf16
/// rows — the two kinds of [`LayerOut`] a link holds.
enum LinkRows<'a> {
    Map(&'a mut [f32]),
    Staged(&'a mut [u16]),
}

impl<'a> From<LinkRows<'a>> for LayerOut<'a> {
    fn from(rows: LinkRows<'a>) -> LayerOut<'a> {
        match rows {
            LinkRows::Map(o) => LayerOut::Map(o),
            LinkRows::Staged(o) => LayerOut::Staged(o),
        }
    }
}

/// What one 3×3 layer of a chain hands the next, kept while a thread walks
/// down its rows band by band: the rows of the layer's output in a `Window`,
/// as fp32 — or, on the fast path, as bf16 rows in the staged layout the next
/// layer's tiles read (no staging there, half the bytes), with a zero row
/// standing for the row above the map and one for the row below it.
enum Link<'a> {
    F32 { rows: Window<'a>, channels: usize, height: usize },
    Staged { rows: Window<'a, u16>, height: usize },
}

impl<'a> Link<'a> {
    /// A link for a `height × width × channels` map in `buf`, holding up to
    /// `held` rows at once (`None`: probing, fp32 so that the map can be read).
    /// Staged when the kernels have links and `buf` has room for the staged
    /// rows (the two zero rows and a spare row included: staged rows are
    /// padded to 32 pixels and 32 channels, so on narrow maps they can take
    /// more room than fp32 rows).
    fn new(
        k: &Kernels,
        buf: &'a mut [f32],
        height: usize,
        width: usize,
        channels: usize,
        held: Option<usize>,
    ) -> Link<'a> {
        if Link::stages(k, buf.len(), width, channels, held) {
            let row_len = amx::staged_row_len(width, channels);
            Link::Staged { rows: Window::new(bytemuck::cast_slice_mut(buf), row_len), height }
        } else {
            Link::F32 { rows: Window::new(buf, width * channels), channels, height }
        }
    }

    /// Whether [`Link::new`] makes a staged link with a buffer of `buf_len` floats.
    fn stages(k: &Kernels, buf_len: usize, width: usize, channels: usize, held: Option<usize>) -> bool {
        let row_len = amx::staged_row_len(width, channels);
        k.links.is_some() && held.is_some_and(|rows| (rows + 3) * row_len <= 2 * buf_len)
    }

    /// Makes the link hold map rows `need`; `produce(todo, out)` computes the
    /// rows `todo` it lacks into `out`.
    fn fill(&mut self, need: Rows, produce: impl FnOnce(Rows, LinkRows)) {
        match self {
            Link::F32 { rows, .. } => {
                let todo = rows.slide(need);
                if todo.len() > 0 {
                    produce(todo, LinkRows::Map(rows.append(todo)));
                }
            }
            Link::Staged { rows, height } => {
                // Staged row e holds map row e − 1: rows 0 and height + 1 are the zero rows.
                let h = *height;
                let start = if need.start == 0 { 0 } else { need.start + 1 };
                let end = if need.end == h { h + 2 } else { need.end + 1 };
                let todo = rows.slide(Rows { start, end });
                if todo.len() == 0 {
                    return;
                }
                let row_len = rows.row_len();
                let dst = rows.append(todo);
                if todo.start == 0 {
                    dst[..row_len].fill(0);
                }
                if todo.end == h + 2 {
                    let last = dst.len() - row_len;
                    dst[last..].fill(0);
                }
                let map = Rows { start: todo.start.max(1) - 1, end: todo.end.min(h + 1) - 1 };
                if map.len() > 0 {
                    let at = (map.start + 1 - todo.start) * row_len;
                    produce(map, LinkRows::Staged(&mut dst[at..at + map.len() * row_len]));
                }
            }
        }
    }

    /// Runs `w` over the rows around `out_rows` (which the link must hold, grown
    /// by one each side) into `out`.
    fn feed(&self, k: &Kernels, w: &ConvWeights, out_rows: Rows, width: usize, out: LayerOut) {
        match self {
            Link::F32 { rows, channels, height } => {
                let src_rows = out_rows.grow(1, *height);
                conv_into(k, w, Concat::single(rows.rows(src_rows), *channels), src_rows, width, out, out_rows);
            }
            Link::Staged { rows, .. } => {
                // Staged rows out_rows.start ..= out_rows.end + 1 are map rows
                // out_rows.start − 1 ..= out_rows.end; an odd count reads a spare.
                let around = Rows { start: out_rows.start, end: out_rows.end + 2 };
                let staged = rows.rows_and_spare(around, out_rows.len() % 2);
                let from_staged = k.links.expect("staged links need the link kernels").from_staged;
                from_staged(staged, width, w, Epilogue::Relu, out);
            }
        }
    }
}

/// Layer names of the U-Net by role, indexed by level (index 0 unused).
struct UnetNames {
    first: [&'static str; 6],
    second: [&'static str; 6],
    upsample: [&'static str; 6],
    merge: [&'static str; 6],
    refine: [&'static str; 6],
    /// Profile names of the streamed down pairs (first + second, and the max-pool below level 1) ...
    down_pair: [&'static str; 6],
    /// ... and of the streamed up paths (learned upsampling, merge, refine).
    up_chain: [&'static str; 6],
    /// Probe names of the max-pooled maps, by the level they are the input of.
    pooled: [&'static str; 6],
}

const NAMES: UnetNames = UnetNames {
    first: ["", "u1u1_1", "u1u1_2", "u1u1_3", "u1u1_4", "u1u1_5"],
    second: ["", "u2_1", "u2_2", "u2_3", "u2_4", "u2_5"],
    upsample: ["", "", "u1u3_2", "u1u3_3", "u1u3_4", "u1u3_5"],
    merge: ["", "", "u4_2", "u4_3", "u4_4", "u4_5"],
    refine: ["", "", "u1u5_2", "u1u5_3", "u1u5_4", "u1u5_5"],
    down_pair: ["", "u1u1_1+u2_1", "u1u1_2+u2_2+pool", "u1u1_3+u2_3+pool", "u1u1_4+u2_4+pool", ""],
    up_chain: ["", "", "u1u3_2+u4_2+u1u5_2", "u1u3_3+u4_3+u1u5_3", "u1u3_4+u4_4+u1u5_4", ""],
    pooled: ["", "pool_1", "pool_2", "pool_3", "pool_4", ""],
};
