//! The GPU backend (cargo feature `wgpu`): the same network as `network.rs`,
//! stage for stage, as WGSL compute shaders (`kernels/wgsl/`), on any adapter
//! wgpu finds — Vulkan, Metal, DX12, or Mesa's software lavapipe.
//!
//! Pipelines are built once per engine; buffers, parameter blocks and bind
//! groups once per image size; a frame is one command encoder: upload the two
//! images, every dispatch in order, copy the disparity to a staging buffer. The
//! cost volume runs in bands of rows so that no binding exceeds the default
//! 128 MiB storage limit, and dispatches are laid out in 2-D to stay within
//! 65,535 workgroups a dimension.

use crate::error::{Error, Result};
use crate::layers::{LAYERS, NAMES, unet_channels};
use crate::model::Model;
use fdscs_kernels::pad::{padded_len, reflect_pad_amounts};
use wgpu::util::DeviceExt;

/// The shaders, one pipeline each.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Shader {
    Preprocess,
    Census,
    Cost,
    Conv1x1,
    Conv3x3,
    Maxpool,
    Shuffle,
    Pad,
    Crop,
    Upsample,
}

const SHADERS: [(Shader, &str, &str); 10] = [
    (Shader::Preprocess, "preprocess", include_str!("../kernels/wgsl/preprocess.wgsl")),
    (Shader::Census, "census", include_str!("../kernels/wgsl/census.wgsl")),
    (Shader::Cost, "cost", include_str!("../kernels/wgsl/cost.wgsl")),
    (Shader::Conv1x1, "conv1x1", include_str!("../kernels/wgsl/conv1x1.wgsl")),
    (Shader::Conv3x3, "conv3x3", include_str!("../kernels/wgsl/conv3x3.wgsl")),
    (Shader::Maxpool, "maxpool", include_str!("../kernels/wgsl/maxpool.wgsl")),
    (Shader::Shuffle, "shuffle", include_str!("../kernels/wgsl/shuffle.wgsl")),
    (Shader::Pad, "pad", include_str!("../kernels/wgsl/pad.wgsl")),
    (Shader::Crop, "crop", include_str!("../kernels/wgsl/crop.wgsl")),
    (Shader::Upsample, "upsample", include_str!("../kernels/wgsl/upsample.wgsl")),
];
const COMMON: &str = include_str!("../kernels/wgsl/common.wgsl");
const WORKGROUP: u32 = 64;
const MAX_GROUPS: u32 = 65_535;

fn gpu_err(what: &str, e: impl std::fmt::Display) -> Error {
    Error::GpuUnavailable(format!("{what}: {e}"))
}

/// A device, its queue and one compute pipeline per shader.
pub struct Gpu {
    device: wgpu::Device,
    queue: wgpu::Queue,
    pipelines: Vec<wgpu::ComputePipeline>,
    adapter: String,
    max_binding: u64,
}

/// Workgroups (x, y) and the row stride of the invocation index for `total` invocations.
fn layout(total: u32) -> (u32, u32, u32) {
    let groups = total.div_ceil(WORKGROUP).max(1);
    let x = groups.min(MAX_GROUPS);
    (x, groups.div_ceil(x), x * WORKGROUP)
}

impl Gpu {
    /// The first Vulkan, Metal or DX12 adapter wgpu finds (`WGPU_BACKEND`
    /// overrides the list), with its own limits requested explicitly so large
    /// frames can bind more than the 128 MiB default. Not GL: on Mesa's GL
    /// software driver the YUV shader rounded an ulp away from the CPU's,
    /// which flips census bits and moved Motorcycle's half-resolution map by
    /// up to 2.8 px, where lavapipe (Vulkan) matches within 0.009 px.
    pub fn new() -> Result<Gpu> {
        let mut descriptor = wgpu::InstanceDescriptor::new_without_display_handle();
        descriptor.backends = wgpu::Backends::PRIMARY;
        let instance = wgpu::Instance::new(descriptor.with_env());
        let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions::default()))
            .map_err(|e| gpu_err("no GPU adapter", e))?;
        let limits = adapter.limits();
        let descriptor =
            wgpu::DeviceDescriptor { label: Some("fdscs"), required_limits: limits.clone(), ..Default::default() };
        let (device, queue) =
            pollster::block_on(adapter.request_device(&descriptor)).map_err(|e| gpu_err("cannot open the GPU", e))?;
        let pipelines = SHADERS
            .iter()
            .map(|(_, name, source)| {
                let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
                    label: Some(name),
                    source: wgpu::ShaderSource::Wgsl(format!("{COMMON}\n{source}").into()),
                });
                device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                    label: Some(name),
                    layout: None,
                    module: &module,
                    entry_point: Some("main"),
                    compilation_options: Default::default(),
                    cache: None,
                })
            })
            .collect();
        let info = adapter.get_info();
        Ok(Gpu {
            device,
            queue,
            pipelines,
            adapter: format!("{} ({:?})", info.name, info.backend),
            max_binding: limits.max_storage_buffer_binding_size as u64,
        })
    }

    /// The adapter's name and backend, e.g. `llvmpipe (LLVM 15.0.6, 256 bits) (Vulkan)`.
    pub fn adapter_name(&self) -> &str {
        &self.adapter
    }

    fn pipeline(&self, shader: Shader) -> &wgpu::ComputePipeline {
        let i = SHADERS.iter().position(|(s, _, _)| *s == shader).expect("shader");
        &self.pipelines[i]
    }

    fn storage(&self, label: &str, bytes: u64) -> Result<wgpu::Buffer> {
        let size = bytes.max(16).next_multiple_of(4);
        if size > self.max_binding {
            return Err(gpu_err(
                label,
                format!("{size} bytes exceed the adapter's {} byte binding limit", self.max_binding),
            ));
        }
        Ok(self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size,
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        }))
    }

    fn storage_init(&self, label: &str, bytes: &[u8]) -> wgpu::Buffer {
        let mut padded = bytes.to_vec();
        padded.resize(bytes.len().max(16).next_multiple_of(4), 0);
        self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(label),
            contents: &padded,
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::COPY_SRC,
        })
    }

    /// A dispatch of `shader` over `total` invocations; `params` gets the stride
    /// and total appended where the shader's parameter block expects them.
    fn dispatch(&self, shader: Shader, params: Params, buffers: &[&wgpu::Buffer]) -> Dispatch {
        let (x, y, stride) = layout(params.total);
        let words = params.words(stride);
        let uniform = self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("params"),
            contents: bytemuck::cast_slice(&words),
            usage: wgpu::BufferUsages::UNIFORM,
        });
        let mut entries = vec![wgpu::BindGroupEntry { binding: 0, resource: uniform.as_entire_binding() }];
        for (i, b) in buffers.iter().enumerate() {
            entries.push(wgpu::BindGroupEntry { binding: i as u32 + 1, resource: b.as_entire_binding() });
        }
        let bind_group = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: None,
            layout: &self.pipeline(shader).get_bind_group_layout(0),
            entries: &entries,
        });
        Dispatch { shader, bind_group, groups: (x, y), _uniform: uniform }
    }

    fn encode(&self, encoder: &mut wgpu::CommandEncoder, dispatches: &[Dispatch]) {
        let mut pass =
            encoder.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some("fdscs"), timestamp_writes: None });
        for d in dispatches {
            pass.set_pipeline(self.pipeline(d.shader));
            pass.set_bind_group(0, &d.bind_group, &[]);
            pass.dispatch_workgroups(d.groups.0, d.groups.1, 1);
        }
    }

    fn read(
        &self,
        encoder: wgpu::CommandEncoder,
        source: &wgpu::Buffer,
        staging: &wgpu::Buffer,
        bytes: u64,
    ) -> Result<Vec<u8>> {
        let mut encoder = encoder;
        encoder.copy_buffer_to_buffer(source, 0, staging, 0, bytes);
        self.queue.submit([encoder.finish()]);
        let (tx, rx) = std::sync::mpsc::channel();
        staging.slice(..bytes).map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        self.device.poll(wgpu::PollType::wait_indefinitely()).map_err(|e| gpu_err("GPU wait", e))?;
        rx.recv().map_err(|e| gpu_err("GPU readback", e))?.map_err(|e| gpu_err("GPU readback", e))?;
        let data = staging.slice(..bytes).get_mapped_range().map_err(|e| gpu_err("GPU readback", e))?.to_vec();
        staging.unmap();
        Ok(data)
    }

    fn staging(&self, bytes: u64) -> wgpu::Buffer {
        self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("staging"),
            size: bytes.max(16).next_multiple_of(4),
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        })
    }

    /// Runs one shader once on fresh buffers and returns its output as u32 words
    /// (bit-cast f32 outputs). For per-shader tests against the CPU references.
    /// `params` are the shader's parameter words before `stride` and `total`.
    pub fn run_once(
        &self,
        shader: Shader,
        params: &[u32],
        total: u32,
        inputs: &[&[u8]],
        output_words: usize,
    ) -> Result<Vec<u32>> {
        let input_buffers: Vec<wgpu::Buffer> = inputs.iter().map(|b| self.storage_init("input", b)).collect();
        let output = self.storage("output", output_words as u64 * 4)?;
        let mut buffers: Vec<&wgpu::Buffer> = input_buffers.iter().collect();
        buffers.push(&output);
        let d = self.dispatch(shader, Params::new(params, total), &buffers);
        let mut encoder = self.device.create_command_encoder(&Default::default());
        self.encode(&mut encoder, std::slice::from_ref(&d));
        let staging = self.staging(output_words as u64 * 4);
        let bytes = self.read(encoder, &output, &staging, output_words as u64 * 4)?;
        Ok(bytemuck::cast_slice(&bytes).to_vec())
    }
}

/// A shader's parameter block: its own words, then `stride` and `total` at the
/// place the shader declares them, zero-padded to 16-byte uniform size.
/// Every shader declares its own fields first, then `stride` and `total`.
pub struct Params {
    head: Vec<u32>,
    total: u32,
}

impl Params {
    pub fn new(head: &[u32], total: u32) -> Params {
        Params { head: head.to_vec(), total }
    }

    fn words(&self, stride: u32) -> Vec<u32> {
        let mut w = self.head.clone();
        w.push(stride);
        w.push(self.total);
        while !w.len().is_multiple_of(4) {
            w.push(0);
        }
        w
    }
}

/// One recorded dispatch.
struct Dispatch {
    shader: Shader,
    bind_group: wgpu::BindGroup,
    groups: (u32, u32),
    _uniform: wgpu::Buffer,
}

/// Weights of one layer on the GPU: HWIO and 2·bias.
struct LayerBuffers {
    weights: wgpu::Buffer,
    bias2: wgpu::Buffer,
    cin: u32,
    cout: u32,
}

/// Everything for one image size.
struct Plan {
    height: usize,
    width: usize,
    half: usize,
    rgb_l: wgpu::Buffer,
    rgb_r: wgpu::Buffer,
    disparity: wgpu::Buffer,
    staging: wgpu::Buffer,
    dispatches: Vec<Dispatch>,
    _buffers: Vec<wgpu::Buffer>,
}

/// The network on the GPU.
pub struct GpuEngine {
    gpu: Gpu,
    layers: Vec<LayerBuffers>,
    plan: Option<Plan>,
}

fn f32_bytes(v: &[f32]) -> &[u8] {
    bytemuck::cast_slice(v)
}

/// RGB bytes packed four to a u32 (the shader reads bytes out of words).
fn packed_rgb(rgb: &[u8]) -> Vec<u8> {
    let mut v = rgb.to_vec();
    v.resize(rgb.len().next_multiple_of(4).max(16), 0);
    v
}

impl GpuEngine {
    /// Uploads the model's weights (HWIO, as the references read them).
    pub fn new(model: &Model) -> Result<GpuEngine> {
        let gpu = Gpu::new()?;
        let layers = LAYERS
            .iter()
            .map(|spec| {
                let w = model.weights(spec.name);
                LayerBuffers {
                    weights: gpu.storage_init(spec.name, f32_bytes(&w.hwio)),
                    bias2: gpu.storage_init(spec.name, f32_bytes(&w.bias2)),
                    cin: w.cin as u32,
                    cout: w.cout as u32,
                }
            })
            .collect();
        Ok(GpuEngine { gpu, layers, plan: None })
    }

    pub fn adapter_name(&self) -> &str {
        self.gpu.adapter_name()
    }

    /// The half-resolution disparity of the last frame (`out_half`), read back
    /// from the device (allocates; for tests and debugging).
    pub fn read_half_res(&self) -> Result<Vec<f32>> {
        let plan = self.plan.as_ref().ok_or_else(|| gpu_err("read_half_res", "no frame has run"))?;
        let floats = plan.height.div_ceil(2) * plan.width.div_ceil(2);
        let staging = self.gpu.staging(floats as u64 * 4);
        let encoder = self.gpu.device.create_command_encoder(&Default::default());
        let bytes = self.gpu.read(encoder, &plan._buffers[plan.half], &staging, floats as u64 * 4)?;
        Ok(bytemuck::cast_slice(&bytes).to_vec())
    }

    /// The shared device, for running single shaders ([`Gpu::run_once`]).
    pub fn gpu(&self) -> &Gpu {
        &self.gpu
    }

    fn layer(&self, name: &str) -> &LayerBuffers {
        &self.layers[LAYERS.iter().position(|l| l.name == name).expect("layer")]
    }

    /// Builds buffers and the dispatch list for `height × width` frames.
    fn plan(&self, height: usize, width: usize) -> Result<Plan> {
        let g = &self.gpu;
        let (h, w) = (height.div_ceil(2), width.div_ceil(2));
        let (ph, pw) = (padded_len(h), padded_len(w));
        let hw = (h * w) as u64;
        let to_unit: Vec<f32> = (0..256).map(|v| v as f32 * (1.0 / 255.0)).collect();
        let mut keep: Vec<wgpu::Buffer> = vec![g.storage_init("to_unit", f32_bytes(&to_unit))];
        let lut = 0;
        let mut new = |label: &str, floats: u64| -> Result<usize> {
            keep.push(g.storage(label, floats * 4)?);
            Ok(keep.len() - 1)
        };
        let rgb_l = g.storage("left", packed_rgb_len(height * width) as u64)?;
        let rgb_r = g.storage("right", packed_rgb_len(height * width) as u64)?;
        let yuv_l = new("yuv_l", 3 * hw)?;
        let yuv_r = new("yuv_r", 3 * hw)?;
        let lrl = new("lrl", 3 * hw)?;
        let census_l = new("census_l", hw)?;
        let census_r = new("census_r", hw)?;
        // Cost-volume bands: as many rows as fit one 128 MiB binding.
        let band_rows = ((128u64 << 20) / (w as u64 * 384 * 4)).clamp(1, h as u64) as usize;
        let band_px = (band_rows * w) as u64;
        let cv = new("cv", band_px * 384)?;
        let e0 = new("enc0", band_px * 192)?;
        let e1 = new("enc1", band_px * 96)?;
        let e2 = new("enc2", band_px * 48)?;
        let signature = new("signature", hw * 32)?;
        let ctx_a = new("context_a", hw * 32)?;
        let ctx_b = new("context_b", hw * 32)?;
        let dummy = new("empty", 4)?;
        struct Lv {
            h: u32,
            w: u32,
            n: u32,
            input: usize,
            cin: u32,
            first: usize,
            skip: usize,
            up: usize,
        }
        let mut levels = Vec::new();
        for level in 1..=5usize {
            let scale = 1 << (5 - level);
            let (lh, lw) = (ph / scale, pw / scale);
            let px = (lh * lw) as u64;
            let n = unet_channels(level) as u64;
            let cin = if level == 5 { 35 } else { unet_channels(level + 1) as u64 };
            levels.push(Lv {
                h: lh as u32,
                w: lw as u32,
                n: n as u32,
                input: new("input", px * cin)?,
                cin: cin as u32,
                first: new("first", px * n)?,
                skip: new("skip", px * n)?,
                up: new("up", px * n)?,
            });
        }
        let cropped = new("cropped", hw * 32)?;
        let half = new("half", hw)?;
        let disparity = g.storage("disparity", (height * width * 4) as u64)?;
        let staging = g.staging((height * width * 4) as u64);
        let b = |i: usize| &keep[i];
        let (hu, wu) = (h as u32, w as u32);
        let mut d = Vec::new();
        let (hh, ww) = (height as u32, width as u32);
        d.push(g.dispatch(Shader::Preprocess, Params::new(&[hh, ww, hu, wu, 0], hu * wu), &[&rgb_l, b(lut), b(yuv_l)]));
        d.push(g.dispatch(Shader::Preprocess, Params::new(&[hh, ww, hu, wu, 1], hu * wu), &[&rgb_l, b(lut), b(lrl)]));
        d.push(g.dispatch(Shader::Preprocess, Params::new(&[hh, ww, hu, wu, 0], hu * wu), &[&rgb_r, b(lut), b(yuv_r)]));
        d.push(g.dispatch(Shader::Census, Params::new(&[hu, wu], hu * wu), &[b(yuv_l), b(census_l)]));
        d.push(g.dispatch(Shader::Census, Params::new(&[hu, wu], hu * wu), &[b(yuv_r), b(census_r)]));
        let conv1 = |input: usize,
                     in_off: u32,
                     out: usize,
                     out_off: u32,
                     pixels: u32,
                     layer: &LayerBuffers,
                     epilogue: u32,
                     offset: f32| {
            let params = [pixels, layer.cin, layer.cout, in_off, out_off, epilogue, offset.to_bits()];
            g.dispatch(
                Shader::Conv1x1,
                Params::new(&params, pixels * layer.cout),
                &[b(input), &layer.weights, &layer.bias2, b(out)],
            )
        };
        for row0 in (0..h).step_by(band_rows) {
            let rows = band_rows.min(h - row0) as u32;
            let px = rows * wu;
            d.push(g.dispatch(
                Shader::Cost,
                Params::new(&[hu, wu, row0 as u32], px * 128),
                &[b(census_l), b(census_r), b(yuv_l), b(yuv_r), b(cv)],
            ));
            d.push(conv1(cv, 0, e0, 0, px, self.layer("enc0"), 0, 0.0));
            d.push(conv1(e0, 0, e1, 0, px, self.layer("enc1"), 0, 0.0));
            d.push(conv1(e1, 0, e2, 0, px, self.layer("enc2"), 0, 0.0));
            d.push(conv1(e2, 0, signature, row0 as u32 * wu * 32, px, self.layer("enc3"), 0, 0.0));
        }
        let conv3 =
            |a: usize, ca: u32, bb: Option<(usize, u32)>, out: usize, lh: u32, lw: u32, layer: &LayerBuffers| {
                let (bi, cb) = bb.unwrap_or((dummy, 0));
                let params = [lh, lw, ca, cb, layer.cout];
                g.dispatch(
                    Shader::Conv3x3,
                    Params::new(&params, lh * lw * layer.cout),
                    &[b(a), b(bi), &layer.weights, &layer.bias2, b(out)],
                )
            };
        d.push(conv3(lrl, 3, Some((signature, 32)), ctx_a, hu, wu, self.layer("cenc")));
        d.push(conv3(ctx_a, 32, None, ctx_b, hu, wu, self.layer("cenc1")));
        d.push(conv3(ctx_b, 32, None, ctx_a, hu, wu, self.layer("cenc2")));
        let (top, _) = reflect_pad_amounts(h);
        let (left, _) = reflect_pad_amounts(w);
        let l5 = &levels[4];
        let pad = [hu, wu, ph as u32, pw as u32, top as u32, left as u32, 3, 32];
        d.push(g.dispatch(Shader::Pad, Params::new(&pad, (ph * pw * 35) as u32), &[b(lrl), b(ctx_a), b(l5.input)]));
        for level in (1..=5).rev() {
            let l = &levels[level - 1];
            d.push(conv3(l.input, l.cin, None, l.first, l.h, l.w, self.layer(NAMES.first[level])));
            d.push(conv3(l.first, l.n, None, l.skip, l.h, l.w, self.layer(NAMES.second[level])));
            if level > 1 {
                let next = &levels[level - 2];
                let params = [l.h, l.w, l.n];
                d.push(g.dispatch(
                    Shader::Maxpool,
                    Params::new(&params, (l.h / 2) * (l.w / 2) * l.n),
                    &[b(l.skip), b(next.input)],
                ));
            }
        }
        for level in 2..=5 {
            let (lower, l) = (&levels[level - 2], &levels[level - 1]);
            let coarse = if level == 2 { lower.skip } else { lower.up };
            let up_layer = self.layer(NAMES.upsample[level]);
            let params = [lower.h, lower.w, up_layer.cin, l.n];
            d.push(g.dispatch(
                Shader::Shuffle,
                Params::new(&params, l.h * l.w * l.n),
                &[b(coarse), &up_layer.weights, &up_layer.bias2, b(l.up)],
            ));
            d.push(conv3(l.skip, l.n, Some((l.up, l.n)), l.first, l.h, l.w, self.layer(NAMES.merge[level])));
            d.push(conv3(l.first, l.n, None, l.up, l.h, l.w, self.layer(NAMES.refine[level])));
        }
        let crop = [hu, wu, pw as u32, top as u32, left as u32, 32];
        d.push(g.dispatch(Shader::Crop, Params::new(&crop, hu * wu * 32), &[b(l5.up), b(cropped)]));
        d.push(conv1(cropped, 0, half, 0, hu * wu, self.layer("out"), 2, 128.0));
        let up = [hu, wu, hh, ww];
        d.push(g.dispatch(Shader::Upsample, Params::new(&up, hh * ww), &[b(half), &disparity]));
        Ok(Plan { height, width, half, rgb_l, rgb_r, disparity, staging, dispatches: d, _buffers: keep })
    }

    /// Disparity of a validated pair into `out` (`height × width`).
    pub fn infer_into(&mut self, left: &crate::Image, right: &crate::Image, out: &mut [f32]) -> Result<()> {
        if self.plan.as_ref().is_none_or(|p| (p.height, p.width) != (left.height, left.width)) {
            self.plan = None;
            self.plan = Some(self.plan(left.height, left.width)?);
        }
        let plan = self.plan.as_ref().expect("plan");
        let g = &self.gpu;
        g.queue.write_buffer(&plan.rgb_l, 0, &packed_rgb(left.rgb));
        g.queue.write_buffer(&plan.rgb_r, 0, &packed_rgb(right.rgb));
        let mut encoder = g.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("frame") });
        g.encode(&mut encoder, &plan.dispatches);
        let bytes = g.read(encoder, &plan.disparity, &plan.staging, (out.len() * 4) as u64)?;
        out.copy_from_slice(bytemuck::cast_slice(&bytes));
        Ok(())
    }
}

fn packed_rgb_len(pixels: usize) -> usize {
    (pixels * 3).next_multiple_of(4).max(16)
}

impl crate::backend::Executor for GpuEngine {
    fn run(
        &mut self,
        _model: &Model,
        left: &crate::Image,
        right: &crate::Image,
        outputs: crate::frame::Outputs,
        profile: &mut Vec<crate::frame::StageTime>,
    ) -> Result<()> {
        if outputs.confidence.is_some() {
            return Err(Error::NotOnGpu { output: "the confidence map" });
        }
        if !matches!(outputs.probe, crate::frame::Probing::Off) {
            return Err(Error::InvalidArgument("probes run on the CPU backend only".into()));
        }
        let start = std::time::Instant::now();
        self.infer_into(left, right, outputs.disparity)?;
        let macs = crate::layers::frame_macs(left.height, left.width);
        profile.push(crate::frame::StageTime { name: "gpu frame", time: start.elapsed(), macs });
        Ok(())
    }

    fn gpu_adapter(&self) -> Option<&str> {
        Some(self.adapter_name())
    }

    fn tier(&self) -> &'static str {
        "gpu"
    }
}
