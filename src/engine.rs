//! The public engine: options, backend choice, and the calls that run a frame.

use crate::backend::{CpuBackend, Executor};
use crate::calibration::{InputMeans, MeansCollector};
use crate::error::{Error, Result};
use crate::frame::{DEFAULT_MAX_PIXELS, Image, MIN_SIDE, ProbeFn, StageTime, mirror_into, validate_pair};
use crate::frame::{Outputs, Probing};
use crate::model::Model;
use crate::scale;
use fdscs_kernels::table::isa::{self, Isa};
use fdscs_kernels::table::{KernelSet, Kernels, Precision};
use std::time::Instant;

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
    /// Caps the tier `Precision::Fast` picks (`None`: `FDSCS_ISA`, else the
    /// fastest this CPU has). With `KernelSet::Reference` it names the tier
    /// whose references run (`None`: the AMX tier's emulation).
    pub isa: Option<Isa>,
}

impl Default for EngineOptions {
    fn default() -> Self {
        EngineOptions {
            backend: Backend::Cpu,
            threads: None,
            kernels: KernelSet::Simd,
            precision: Precision::Exact,
            max_pixels: DEFAULT_MAX_PIXELS,
            isa: None,
        }
    }
}

/// A loaded model plus the buffers and threads to run it. Reuse one engine for
/// many frames: buffers are kept for the last image size.
pub struct Engine {
    model: Model,
    /// Where frames run: the CPU pipeline or the GPU backend.
    backend: Box<dyn Executor>,
    precision: Precision,
    notice: Option<String>,
    threads: usize,
    max_pixels: usize,
    profile: Vec<StageTime>,
    /// The left–right check's second pass, kept for the last image size.
    lr: LrBuffers,
    /// The downscaled pair and map of a deep scene (`Outputs::max_disparity`).
    scaled: ScaledBuffers,
}

#[derive(Default)]
struct ScaledBuffers {
    left: Vec<u8>,
    right: Vec<u8>,
    disparity: Vec<f32>,
    confidence: Vec<f32>,
}

/// The mirrored, swapped pair, the right view's disparity and that pass's profile.
#[derive(Default)]
struct LrBuffers {
    left: Vec<u8>,
    right: Vec<u8>,
    disparity: Vec<f32>,
    profile: Vec<StageTime>,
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
    fn for_calibration(model: Model, threads: usize) -> Result<Engine> {
        let options = EngineOptions { threads: Some(threads), ..EngineOptions::default() };
        Engine::build(model, options, true)
    }

    /// The fast path's calibration (`calibration.rs`): the exact network on the
    /// calibration scene, every probed tensor's channel means collected; gives
    /// the model back.
    fn measure_input_means(model: Model, threads: usize) -> Result<(InputMeans, Model)> {
        use crate::calibration::{HEIGHT, WIDTH};
        let mut engine = Engine::for_calibration(model, threads)?;
        let (left, right) = crate::calibration::scene_pair();
        let view = |rgb| Image { width: WIDTH, height: HEIGHT, rgb };
        let mut collector = MeansCollector::default();
        let mut out = vec![0.0; WIDTH * HEIGHT];
        engine.infer_probed(&view(&left), &view(&right), &mut out, &mut |name, t| collector.record(name, t))?;
        Ok((collector.finish(), engine.into_model()))
    }

    /// The engine's model (with both layouts when built by [`Engine::for_calibration`]).
    fn into_model(self) -> Model {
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
        let gpu: Option<Box<dyn Executor>> = match options.backend {
            Backend::Gpu => Some(Box::new(crate::gpu::GpuEngine::new(&model)?)),
            Backend::Cpu => None,
        };
        #[cfg(not(feature = "wgpu"))]
        let gpu: Option<Box<dyn Executor>> = match options.backend {
            Backend::Gpu => return Err(Error::GpuNotCompiled),
            Backend::Cpu => None,
        };
        // FDSCS_ISA is checked whatever the precision: a typo is an error, not ignored.
        let env_cap = isa::cap_from_env().map_err(Error::InvalidArgument)?;
        let (precision, tier, notice) = match (options.precision, options.backend) {
            (Precision::Fast, Backend::Gpu) => {
                return Err(Error::InvalidArgument("the fast precision runs on the CPU backend only".into()));
            }
            (Precision::Fast, Backend::Cpu) => {
                let cap = options.isa.or(env_cap);
                let (tier, notice) = match options.kernels {
                    KernelSet::Simd => isa::choose(cap, Isa::available),
                    // References run anywhere: the tier asked for, else the AMX emulation.
                    KernelSet::Reference => (cap.unwrap_or(Isa::Amx), None),
                };
                let precision = if tier == Isa::Fp32 { Precision::Exact } else { Precision::Fast };
                (precision, tier, notice)
            }
            (p, _) => (p, Isa::Fp32, None),
        };
        let mut kernels = Kernels::of_tier(options.kernels, tier);
        if calibrating {
            kernels.signature.clamped_enc0 = None;
        }
        let mut model = model;
        if let Some(calibrate) = kernels.calibrate {
            // The means do not depend on the thread count; a few threads suffice
            // for the small calibration frame.
            let (means, calibrated) = Engine::measure_input_means(model, threads.min(4))?;
            model = calibrated;
            model.calibrate(&means, calibrate);
        }
        if !calibrating {
            // Each layer in the layouts this entry's kernels read, the others freed.
            model.prepare(&kernels);
        }
        let backend = match gpu {
            Some(gpu) => gpu,
            None => Box::new(CpuBackend::new(kernels, threads)?),
        };
        Ok(Engine {
            model,
            backend,
            precision,
            notice,
            threads,
            max_pixels: options.max_pixels,
            profile: Vec::with_capacity(64),
            lr: LrBuffers { profile: Vec::with_capacity(64), ..LrBuffers::default() },
            scaled: ScaledBuffers::default(),
        })
    }

    pub fn threads(&self) -> usize {
        self.threads
    }

    /// The precision this engine runs (`Exact` when `Fast` was asked for on a
    /// CPU without a low-precision tier, or with `FDSCS_ISA=fp32`).
    pub fn precision(&self) -> Precision {
        self.precision
    }

    /// The kernel tier that runs: "fp32", "neon-dotprod", "avx2", "avx-vnni", "avx512-vnni",
    /// "avx512-bf16", "amx" ([`Isa::name`]), a reference entry's name, or "gpu".
    pub fn tier(&self) -> &'static str {
        self.backend.tier()
    }

    /// What a `width × height` map from this engine means (ROS
    /// `DisparityImage` fields; no camera), `lr_checked` when it ran with the
    /// left–right check, `scale` the downscaling factor of a deep scene
    /// (`scale::factor_for(max_disparity)`, 1 without).
    pub fn disparity_info(
        &self,
        width: usize,
        height: usize,
        lr_checked: bool,
        scale: usize,
    ) -> crate::info::DisparityInfo {
        crate::info::DisparityInfo {
            width,
            height,
            focal_px: None,
            baseline_m: None,
            min_disparity: 0.0,
            max_disparity: scale::NETWORK_MAX_DISPARITY * scale as f32,
            delta_d_png: 1.0 / 256.0,
            valid_window: [0, 0, width, height],
            lr_checked,
            precision: self.precision.name(),
            tier: self.backend.tier(),
            scale: scale as f64,
        }
    }

    /// Why the engine runs differently from what its options asked, if it does.
    pub fn notice(&self) -> Option<&str> {
        self.notice.as_deref()
    }

    /// The GPU adapter this engine runs on, if it runs on one.
    pub fn gpu_adapter(&self) -> Option<&str> {
        self.backend.gpu_adapter()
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
        self.run(left, right, Outputs::disparity(out))
    }

    /// As [`Engine::infer_into`], handing every intermediate tensor to `probe`
    /// under its golden-file name. To make each tensor whole, the streamed chains
    /// run as one band with whole-map windows (allocated for the call): the same
    /// kernels and the same arithmetic, so the result equals `infer_into`'s bit for bit.
    pub fn infer_probed(&mut self, left: &Image, right: &Image, out: &mut [f32], probe: &mut ProbeFn) -> Result<()> {
        self.run(left, right, Outputs { probe: Probing::WholeMaps(probe), ..Outputs::disparity(out) })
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
        self.run(left, right, Outputs { probe: Probing::Streamed(probe), ..Outputs::disparity(out) })
    }

    /// Fills the outputs a caller asks for from one pair: the one call every
    /// `infer*` goes through. With [`Outputs::lr_check`], a second pass on the
    /// mirrored, swapped pair (same backend, same buffers; its time is one
    /// profile row).
    pub fn run(&mut self, left: &Image, right: &Image, outputs: Outputs) -> Result<()> {
        validate_pair(left, right, self.max_pixels)?;
        let pixels = left.width * left.height;
        if outputs.disparity.len() != pixels {
            return Err(Error::BadPixelBuffer { expected: pixels, found: outputs.disparity.len() });
        }
        if let Some(check) = &outputs.lr_check {
            check.validate()?;
        }
        if let Some(c) = &outputs.confidence
            && c.len() != pixels
        {
            return Err(Error::BadPixelBuffer { expected: pixels, found: c.len() });
        }
        let k = outputs.max_disparity.map(scale::factor_for).transpose()?.unwrap_or(1);
        self.profile.clear();
        if k == 1 {
            return self.frame(left, right, outputs);
        }
        // Deeper than the network's range: the pair downscaled by k, the map upscaled back.
        let (w, h) = scale::scaled_size(left.width, left.height, k)?;
        let mut s = std::mem::take(&mut self.scaled);
        scale::downscale_into(left, k, &mut s.left);
        scale::downscale_into(right, k, &mut s.right);
        s.disparity.resize(w * h, 0.0);
        let (l, r) = (Image { width: w, height: h, rgb: &s.left }, Image { width: w, height: h, rgb: &s.right });
        let Outputs { disparity, probe, lr_check, confidence, .. } = outputs;
        if confidence.is_some() {
            s.confidence.resize(w * h, 0.0);
        }
        let small_confidence = confidence.is_some().then_some(&mut s.confidence[..]);
        let small = Outputs { probe, lr_check, confidence: small_confidence, ..Outputs::disparity(&mut s.disparity) };
        let result = self.frame(&l, &r, small);
        if result.is_ok() {
            scale::upscale_into(&s.disparity, w, h, k, k as f32, disparity, left.width, left.height);
            if let Some(c) = confidence {
                scale::upscale_into(&s.confidence, w, h, k, 1.0, c, left.width, left.height);
            }
        }
        self.scaled = s;
        result
    }

    /// One frame at the network's scale: the pair, then the left–right check's second pass.
    fn frame(&mut self, left: &Image, right: &Image, outputs: Outputs) -> Result<()> {
        let pixels = left.width * left.height;
        let Engine { backend, model, profile, lr, .. } = self;
        let Outputs { disparity, probe, lr_check, confidence, .. } = outputs;
        let first = Outputs { probe, confidence, ..Outputs::disparity(&mut *disparity) };
        backend.run(model, left, right, first, profile)?;
        if let Some(check) = lr_check {
            let start = Instant::now();
            mirror_into(right, &mut lr.left);
            mirror_into(left, &mut lr.right);
            lr.disparity.resize(pixels, 0.0);
            let (l, r) = (Image { rgb: &lr.left, ..*left }, Image { rgb: &lr.right, ..*right });
            lr.profile.clear();
            backend.run(model, &l, &r, Outputs::disparity(&mut lr.disparity), &mut lr.profile)?;
            check.apply(disparity, &lr.disparity, left.width);
            let macs = crate::layers::frame_macs(left.height, left.width);
            profile.push(StageTime { name: "lr-check: right view + compare", time: start.elapsed(), macs });
        }
        Ok(())
    }
}
