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
//! Every buffer lives in a [`Workspace`] sized once per image size and reused, so a
//! steady-state frame allocates nothing. Work is split across threads by row
//! bands only; each output value is computed by the same instructions whatever the
//! split, so results are bitwise identical for any thread count.

use crate::buffers::{BufferPlan, Slabs};
use crate::error::{Error, Result};
use crate::model::Model;
use fdscs_kernels::cost::{CostSide, FEATURES, cost_scratch_len};
use fdscs_kernels::pad::{padded_len, reflect_pad_amounts};
use fdscs_kernels::{
    Concat, ConvWeights, Epilogue, census, conv1x1, conv3x3, cost, pad, pool, preprocess, shuffle, upsample,
};
use rayon::prelude::*;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// Smallest side the network accepts (SPEC §0).
pub const MIN_SIDE: usize = 32;
/// Default pixel limit: a 4-megapixel frame keeps the workspace under about 1 GB.
pub const DEFAULT_MAX_PIXELS: usize = 4_000_000;
/// Pixels of a row the fused cost/signature stage processes at once: a multiple of
/// every micro-kernel tile width (6, 8, 12, 16), small enough to stay in L2.
const SIGNATURE_TILE: usize = 48;
/// The U-Net's depth.
const LEVELS: usize = 5;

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

/// An intermediate tensor handed to a probe (for tests and debugging).
#[derive(Clone, Copy, Debug)]
pub enum Probe<'a> {
    F32(&'a [f32]),
    U32(&'a [u32]),
}

/// Signature of the cost-volume kernels (left, right, width, row, first column, out, scratch).
type CostKernel = fn(CostSide, CostSide, usize, usize, usize, &mut [f32], &mut [u32]);

/// The kernels of one [`KernelSet`], as function pointers (one table a backend).
struct Kernels {
    half_res_yuv: fn(&[u8], usize, usize, &mut [f32], &mut [f32]),
    census: fn(&[f32], usize, usize, &mut [u32], &mut [f32]),
    cost: CostKernel,
    conv1x1: fn(&[f32], usize, &ConvWeights, Epilogue, &mut [f32]),
    conv3x3: fn(Concat, usize, usize, &ConvWeights, Epilogue, &mut [f32], usize),
    maxpool: fn(&[f32], usize, usize, usize, &mut [f32]),
    learned_upsampling: fn(&[f32], usize, &ConvWeights, Epilogue, &mut [f32]),
    reflect_pad: fn(Concat, usize, usize, &mut [f32]),
    upsample: fn(&[f32], usize, usize, usize, usize, &mut [f32]),
}

fn census_reference(yuv: &[f32], h: usize, w: usize, codes: &mut [u32], _scratch: &mut [f32]) {
    census::census_reference(yuv, h, w, codes)
}

impl Kernels {
    fn of(set: KernelSet) -> Kernels {
        match set {
            KernelSet::Simd => Kernels {
                half_res_yuv: preprocess::half_res_yuv,
                census: census::census,
                cost: cost::cost_volume,
                conv1x1: conv1x1::conv1x1,
                conv3x3: conv3x3::conv3x3,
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
                conv3x3: conv3x3::conv3x3_reference,
                maxpool: pool::maxpool2x2_reference,
                learned_upsampling: shuffle::conv1x1_depth_to_space_reference,
                reflect_pad: pad::reflect_pad16_reference,
                upsample: upsample::upsample_select_crop_reference,
            },
        }
    }
}

/// Options fixed when an engine is built.
#[derive(Clone, Copy, Debug)]
pub struct EngineOptions {
    /// Worker threads; `None` = one per available core.
    pub threads: Option<usize>,
    pub kernels: KernelSet,
    /// Largest `width × height` accepted; larger input is an error, not an out-of-memory abort.
    pub max_pixels: usize,
}

impl Default for EngineOptions {
    fn default() -> Self {
        EngineOptions {
            threads: None,
            kernels: KernelSet::Simd,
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
    pool: rayon::ThreadPool,
    threads: usize,
    max_pixels: usize,
    workspace: Option<Workspace>,
    profile: Vec<StageTime>,
}

/// Per-thread scratch of the fused cost → signature stage.
struct SignatureScratch {
    costs: Vec<f32>,
    enc0: Vec<f32>,
    enc1: Vec<f32>,
    enc2: Vec<f32>,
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
}

impl Workspace {
    fn new(height: usize, width: usize, threads: usize) -> Workspace {
        let (h, w) = (height.div_ceil(2), width.div_ceil(2));
        let (plan, slabs) = BufferPlan::new(h, w, padded_len(h), padded_len(w));
        let scratch = || SignatureScratch {
            costs: vec![0.0; SIGNATURE_TILE * FEATURES],
            enc0: vec![0.0; SIGNATURE_TILE * 192],
            enc1: vec![0.0; SIGNATURE_TILE * 96],
            enc2: vec![0.0; SIGNATURE_TILE * 48],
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
        }
    }
}

/// Checks a pair against SPEC §0 and the engine's limits.
pub fn validate_pair(left: &Image, right: &Image, max_pixels: usize) -> Result<()> {
    for img in [left, right] {
        let expected = img
            .width
            .checked_mul(img.height)
            .and_then(|p| p.checked_mul(3))
            .unwrap_or(usize::MAX);
        if img.rgb.len() != expected {
            return Err(Error::BadPixelBuffer {
                expected,
                found: img.rgb.len(),
            });
        }
    }
    if (left.width, left.height) != (right.width, right.height) {
        return Err(Error::SizeMismatch {
            left: (left.width, left.height),
            right: (right.width, right.height),
        });
    }
    if left.width < MIN_SIDE || left.height < MIN_SIDE {
        return Err(Error::ImageTooSmall {
            width: left.width,
            height: left.height,
            min: MIN_SIDE,
        });
    }
    if left.width.saturating_mul(left.height) > max_pixels {
        return Err(Error::ImageTooLarge {
            width: left.width,
            height: left.height,
            limit: max_pixels,
        });
    }
    Ok(())
}

impl Engine {
    /// An engine with default options (SIMD kernels, one thread per core).
    pub fn new(model: Model) -> Result<Engine> {
        Engine::with_options(model, EngineOptions::default())
    }

    pub fn with_options(model: Model, options: EngineOptions) -> Result<Engine> {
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
            return Err(Error::InvalidArgument(format!(
                "pixel limit {} is below one 32×32 frame",
                options.max_pixels
            )));
        }
        let mut model = model;
        if options.kernels == KernelSet::Simd {
            // The SIMD kernels read only the packed layout: keep one copy of the weights.
            model.drop_reference_layout();
        }
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("fdscs-{i}"))
            .build()
            .map_err(|e| Error::InvalidArgument(format!("cannot start {threads} threads: {e}")))?;
        Ok(Engine {
            model,
            kernels: Kernels::of(options.kernels),
            pool,
            threads,
            max_pixels: options.max_pixels,
            workspace: None,
            profile: Vec::with_capacity(64),
        })
    }

    pub fn threads(&self) -> usize {
        self.threads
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
        self.infer_probed(left, right, out, &mut |_, _| {})
    }

    /// As [`Engine::infer_into`], handing each materialised intermediate tensor
    /// to `probe` under its golden-file name.
    pub fn infer_probed(
        &mut self,
        left: &Image,
        right: &Image,
        out: &mut [f32],
        probe: &mut (dyn FnMut(&str, Probe) + Send),
    ) -> Result<()> {
        validate_pair(left, right, self.max_pixels)?;
        if out.len() != left.width * left.height {
            return Err(Error::BadPixelBuffer {
                expected: left.width * left.height,
                found: out.len(),
            });
        }
        let reuse = self
            .workspace
            .as_ref()
            .is_some_and(|ws| (ws.height, ws.width) == (left.height, left.width));
        if !reuse {
            self.workspace = None; // free the old size's buffers before allocating the new
            self.workspace = Some(Workspace::new(left.height, left.width, self.threads));
        }
        let mut ws = self.workspace.take().expect("workspace");
        self.profile.clear();
        let Engine {
            pool,
            model,
            kernels,
            profile,
            ..
        } = self;
        let mut run = Frame {
            model,
            kernels,
            profile,
            probe,
        };
        pool.install(|| run.frame(&mut ws, left, right, out));
        self.workspace = Some(ws);
        Ok(())
    }
}

/// One frame's run: the stages in order, borrowing the engine's parts.
struct Frame<'a> {
    model: &'a Model,
    kernels: &'a Kernels,
    profile: &'a mut Vec<StageTime>,
    probe: &'a mut (dyn FnMut(&str, Probe) + Send),
}

/// Multiply-accumulates of a convolution layer over `pixels` output pixels.
fn layer_macs(weights: &ConvWeights, pixels: usize) -> u64 {
    (weights.kh * weights.kw * weights.cin * weights.cout * pixels) as u64
}

impl Frame<'_> {
    fn frame(&mut self, ws: &mut Workspace, left: &Image, right: &Image, out: &mut [f32]) {
        self.half_resolution(ws, left, right);
        self.census(ws);
        self.signature(ws);
        self.context(ws);
        self.unet(ws);
        self.output(ws);
        self.full_resolution(ws, out);
    }

    fn timed<T>(&mut self, name: &'static str, macs: u64, f: impl FnOnce() -> T) -> T {
        let start = Instant::now();
        let result = f();
        self.profile.push(StageTime {
            name,
            time: start.elapsed(),
            macs,
        });
        result
    }

    /// §1–2: half resolution, lrl and YUV of both images.
    fn half_resolution(&mut self, ws: &mut Workspace, left: &Image, right: &Image) {
        let k = self.kernels.half_res_yuv;
        let (height, width) = (ws.height, ws.width);
        let [yuv_l, yuv_r, lrl] = ws.slabs.regions([ws.plan.yuv_l, ws.plan.yuv_r, ws.plan.lrl]);
        self.timed("half_res_yuv", 0, || {
            rayon::join(
                || k(left.rgb, height, width, lrl, yuv_l),
                || k(right.rgb, height, width, &mut [], yuv_r),
            )
        });
        (self.probe)("lrl", Probe::F32(lrl));
        (self.probe)("yuv_l", Probe::F32(yuv_l));
        (self.probe)("yuv_r", Probe::F32(yuv_r));
    }

    /// §3: census codes of Y.
    fn census(&mut self, ws: &mut Workspace) {
        let k = self.kernels.census;
        let (h, w) = (ws.h, ws.w);
        let p = &ws.plan;
        let [yl, yr, cl, cr, luma_l, luma_r] = ws
            .slabs
            .regions([p.yuv_l, p.yuv_r, p.census_l, p.census_r, p.luma_l, p.luma_r]);
        let (cl, cr) = (
            bytemuck::cast_slice_mut::<f32, u32>(cl),
            bytemuck::cast_slice_mut::<f32, u32>(cr),
        );
        self.timed("census", 0, || {
            rayon::join(|| k(yl, h, w, cl, luma_l), || k(yr, h, w, cr, luma_r))
        });
        (self.probe)("census_l", Probe::U32(cl));
        (self.probe)("census_r", Probe::U32(cr));
    }

    /// §4–5: cost volume and the four 1×1 signature layers, fused per tile of a row.
    fn signature(&mut self, ws: &mut Workspace) {
        let (h, w) = (ws.h, ws.w);
        let enc = ["enc0", "enc1", "enc2", "enc3"].map(|n| self.model.layer(n));
        let macs = enc.iter().map(|l| layer_macs(l, h * w)).sum();
        let (cost, conv) = (self.kernels.cost, self.kernels.conv1x1);
        let p = &ws.plan;
        let [yl, yr, cl, cr, signature] = ws
            .slabs
            .regions([p.yuv_l, p.yuv_r, p.census_l, p.census_r, p.signature]);
        let (cl, cr) = (
            bytemuck::cast_slice::<f32, u32>(cl),
            bytemuck::cast_slice::<f32, u32>(cr),
        );
        let left = CostSide { census: cl, yuv: yl };
        let right = CostSide { census: cr, yuv: yr };
        let scratch = &ws.signature_scratch;
        self.timed("cost+enc0..enc3", macs, || {
            signature.par_chunks_mut(w * 32).enumerate().for_each(|(y, row)| {
                let slot = rayon::current_thread_index().unwrap_or(0) % scratch.len();
                let mut guard = scratch[slot].lock().unwrap_or_else(|e| e.into_inner());
                let s = &mut *guard;
                for x0 in (0..w).step_by(SIGNATURE_TILE) {
                    let n = SIGNATURE_TILE.min(w - x0);
                    cost(left, right, w, y, x0, &mut s.costs[..n * FEATURES], &mut s.cost_words);
                    conv(
                        &s.costs[..n * FEATURES],
                        n,
                        enc[0],
                        Epilogue::Relu,
                        &mut s.enc0[..n * 192],
                    );
                    conv(&s.enc0[..n * 192], n, enc[1], Epilogue::Relu, &mut s.enc1[..n * 96]);
                    conv(&s.enc1[..n * 96], n, enc[2], Epilogue::Relu, &mut s.enc2[..n * 48]);
                    conv(
                        &s.enc2[..n * 48],
                        n,
                        enc[3],
                        Epilogue::Relu,
                        &mut row[x0 * 32..(x0 + n) * 32],
                    );
                }
            });
        });
        (self.probe)("enc3", Probe::F32(signature));
    }

    /// A 3×3 layer over row bands in parallel.
    fn conv3x3(&mut self, name: &'static str, src: Concat, height: usize, width: usize, out: &mut [f32]) {
        let weights = self.model.layer(name);
        let k = self.kernels.conv3x3;
        let row_len = width * weights.cout;
        // Bands of at least ~0.5 MMAC keep rayon's overhead small on tiny levels.
        let band_rows = (500_000 / (row_len * 9 * weights.cin).max(1)).clamp(1, height.max(1));
        self.timed(name, layer_macs(weights, height * width), || {
            out.par_chunks_mut(band_rows * row_len)
                .enumerate()
                .for_each(|(band, rows)| {
                    k(src, height, width, weights, Epilogue::Relu, rows, band * band_rows);
                });
        });
        (self.probe)(name, Probe::F32(out));
    }

    /// §5: the three context layers; cenc reads [lrl, signature] without a copy.
    fn context(&mut self, ws: &mut Workspace) {
        let (h, w) = (ws.h, ws.w);
        let [c0, c1, c2] = ws.plan.context;
        let [lrl, signature, out] = ws.slabs.regions([ws.plan.lrl, ws.plan.signature, c0]);
        self.conv3x3("cenc", Concat::pair(lrl, 3, signature, 32), h, w, out);
        let [input, out] = ws.slabs.regions([c0, c1]);
        self.conv3x3("cenc1", Concat::single(input, 32), h, w, out);
        let [input, out] = ws.slabs.regions([c1, c2]);
        self.conv3x3("cenc2", Concat::single(input, 32), h, w, out);
    }

    /// §6–7: reflect-pad [lrl, context] into level 5's input, then the U-Net:
    /// down through levels 5…1 (two 3×3 layers, max-pool), up through 2…5
    /// (learned upsampling of the level below, 3×3 on [skip, upsampled], 3×3).
    fn unet(&mut self, ws: &mut Workspace) {
        let (h, w) = (ws.h, ws.w);
        let pad = self.kernels.reflect_pad;
        let levels = ws.plan.levels;
        let [lrl, context, padded] = ws
            .slabs
            .regions([ws.plan.lrl, ws.plan.context[2], levels[LEVELS - 1].input]);
        self.timed("reflect_pad", 0, || {
            pad(Concat::pair(lrl, 3, context, 32), h, w, padded)
        });
        (self.probe)("unet_in_padded", Probe::F32(padded));

        for level in (1..=LEVELS).rev() {
            let l = levels[level - 1];
            let [input, first] = ws.slabs.regions([l.input, l.first]);
            self.conv3x3(
                NAMES.first[level],
                Concat::single(input, l.input_channels),
                l.height,
                l.width,
                first,
            );
            let [first, skip] = ws.slabs.regions([l.first, l.skip]);
            self.conv3x3(
                NAMES.second[level],
                Concat::single(first, l.channels),
                l.height,
                l.width,
                skip,
            );
            if level > 1 {
                let maxpool = self.kernels.maxpool;
                let [skip, next] = ws.slabs.regions([l.skip, levels[level - 2].input]);
                self.timed("maxpool", 0, || maxpool(skip, l.height, l.width, l.channels, next));
            }
        }

        for level in 2..=LEVELS {
            let (lower, l) = (levels[level - 2], levels[level - 1]);
            let coarse = if level == 2 { lower.skip } else { lower.up };
            let [coarse, up] = ws.slabs.regions([coarse, l.up]);
            self.learned_upsampling(NAMES.upsample[level], coarse, lower.height, lower.width, up);
            let [skip, up, first] = ws.slabs.regions([l.skip, l.up, l.first]);
            let skip_and_up = Concat::pair(skip, l.channels, up, l.channels);
            self.conv3x3(NAMES.merge[level], skip_and_up, l.height, l.width, first);
            let [first, up] = ws.slabs.regions([l.first, l.up]);
            self.conv3x3(
                NAMES.refine[level],
                Concat::single(first, l.channels),
                l.height,
                l.width,
                up,
            );
        }
    }

    /// 1×1 to 4n channels + depth_to_space, over row bands of the coarse map.
    fn learned_upsampling(&mut self, name: &'static str, coarse: &[f32], height: usize, width: usize, out: &mut [f32]) {
        let weights = self.model.layer(name);
        let k = self.kernels.learned_upsampling;
        let (in_row, out_row) = (width * weights.cin, 4 * width * weights.cout / 4);
        self.timed(name, layer_macs(weights, height * width), || {
            coarse
                .par_chunks(in_row)
                .zip(out.par_chunks_mut(out_row))
                .for_each(|(rows_in, rows_out)| {
                    k(rows_in, width, weights, Epilogue::Relu, rows_out);
                });
        });
        (self.probe)(name, Probe::F32(out));
    }

    /// Crop the U-Net output to h×w and apply `out`: `relu(conv1x1 + 2b + 128)`.
    fn output(&mut self, ws: &mut Workspace) {
        let (h, w) = (ws.h, ws.w);
        let top = ws.plan.levels[LEVELS - 1];
        let [unet_out] = ws.slabs.regions([top.up]);
        let unet_out: &[f32] = unet_out;
        let (pad_top, _) = reflect_pad_amounts(h);
        let (pad_left, _) = reflect_pad_amounts(w);
        let (pw, n) = (top.width, top.channels);
        let cropped_row = |y: usize| {
            let start = ((pad_top + y) * pw + pad_left) * n;
            &unet_out[start..start + w * n]
        };
        let weights = self.model.layer("out");
        let k = self.kernels.conv1x1;
        let half = &mut ws.half_disp;
        self.timed("out", layer_macs(weights, h * w), || {
            half.par_chunks_mut(w)
                .enumerate()
                .for_each(|(y, row)| k(cropped_row(y), w, weights, Epilogue::ReluAfterOffset(128.0), row));
        });
        (self.probe)("out_half", Probe::F32(&ws.half_disp));
    }

    /// §8: back to full resolution.
    fn full_resolution(&mut self, ws: &mut Workspace, out: &mut [f32]) {
        let k = self.kernels.upsample;
        let (h, w, height, width) = (ws.h, ws.w, ws.height, ws.width);
        let half = &ws.half_disp;
        self.timed("upsample", 0, || k(half, h, w, height, width, out));
    }
}

/// Layer names of the U-Net by role, indexed by level (index 0 unused).
struct UnetNames {
    first: [&'static str; 6],
    second: [&'static str; 6],
    upsample: [&'static str; 6],
    merge: [&'static str; 6],
    refine: [&'static str; 6],
}

const NAMES: UnetNames = UnetNames {
    first: ["", "u1u1_1", "u1u1_2", "u1u1_3", "u1u1_4", "u1u1_5"],
    second: ["", "u2_1", "u2_2", "u2_3", "u2_4", "u2_5"],
    upsample: ["", "", "u1u3_2", "u1u3_3", "u1u3_4", "u1u3_5"],
    merge: ["", "", "u4_2", "u4_3", "u4_4", "u4_5"],
    refine: ["", "", "u1u5_2", "u1u5_3", "u1u5_4", "u1u5_5"],
};
