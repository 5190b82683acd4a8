//! The wgpu backend: each shader against its CPU reference kernel on fixed
//! edge shapes and (proptest) random ragged ones, and the whole pipeline against
//! the golden files within the figure README publishes. Needs
//! `--features wgpu`. Without an adapter the tests fail under CI (which installs
//! Mesa's lavapipe) and skip with a visible message elsewhere.
#![cfg(feature = "wgpu")]

mod common;

use common::*;
use fdscs::gpu::{Gpu, GpuEngine, Shader};
use fdscs_kernels::cost::{CostSide, FEATURES, cost_scratch_len, cost_volume_reference};
use fdscs_kernels::pad::{padded_len, reflect_pad_amounts, reflect_pad16_reference};
use fdscs_kernels::{Concat, ConvWeights, Epilogue, census, conv1x1, conv3x3, pool, preprocess, shuffle, upsample};
use std::sync::OnceLock;

fn gpu() -> Option<&'static Gpu> {
    static GPU: OnceLock<Option<Gpu>> = OnceLock::new();
    GPU.get_or_init(|| match Gpu::new() {
        Ok(g) => {
            eprintln!("GPU adapter: {}", g.adapter_name());
            Some(g)
        }
        Err(e) if in_ci() => panic!("no GPU adapter under CI (is mesa-vulkan-drivers installed?): {e}"),
        Err(e) => {
            skip_because(&format!("no GPU adapter: {e}"));
            None
        }
    })
    .as_ref()
}

struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn floats(&mut self, n: usize) -> Vec<f32> {
        (0..n).map(|_| (self.next() >> 40) as f32 / (1u64 << 23) as f32 - 1.0).collect()
    }
    fn quarters(&mut self, n: usize) -> Vec<f32> {
        (0..n).map(|_| ((self.next() % 9) as i32 - 4) as f32 * 0.25).collect()
    }
}

fn bytes(v: &[f32]) -> &[u8] {
    bytemuck::cast_slice(v)
}

fn floats(words: Vec<u32>) -> Vec<f32> {
    words.into_iter().map(f32::from_bits).collect()
}

fn assert_close(gpu: &[f32], cpu: &[f32], tol: f32, what: &str) {
    assert_eq!(gpu.len(), cpu.len(), "{what}: length");
    for (i, (a, b)) in gpu.iter().zip(cpu).enumerate() {
        assert!((a - b).abs() <= tol * (1.0 + b.abs()), "{what}: element {i}: gpu {a} vs cpu {b}");
    }
}

fn draw(r: &mut Rng, n: usize, exact: bool) -> Vec<f32> {
    if exact { r.quarters(n) } else { r.floats(n) }
}

/// The 3×3 shader on the concatenation [a, b] (`ca` + `cb` → `cout` channels) against the reference.
fn check_conv3x3(
    g: &Gpu,
    r: &mut Rng,
    (h, w, ca, cb, cout): (usize, usize, usize, usize, usize),
    exact: bool,
    tol: f32,
    epi: Epilogue,
) {
    let wts = ConvWeights::new(3, 3, ca + cb, cout, &draw(r, 9 * (ca + cb) * cout, exact), &draw(r, cout, exact));
    let (a, b) = (draw(r, h * w * ca, exact), draw(r, h * w * cb, exact));
    let mut cpu = vec![0.0; h * w * cout];
    conv3x3::conv3x3_reference(Concat::pair(&a, ca, &b, cb), h, w, &wts, epi, &mut cpu, 0);
    let b_or_dummy = if cb == 0 { vec![0.0f32; 4] } else { b.clone() };
    let params = [h as u32, w as u32, ca as u32, cb as u32, cout as u32];
    let inputs: [&[u8]; 4] = [bytes(&a), bytes(&b_or_dummy), bytes(&wts.hwio), bytes(&wts.bias2)];
    let out = floats(g.run_once(Shader::Conv3x3, &params, (h * w * cout) as u32, &inputs, h * w * cout).unwrap());
    assert_close(&out, &cpu, tol, &format!("conv3x3 {h}x{w} {ca}+{cb}->{cout}"));
}

/// The 1×1 shader on `x` (`pixels` × `cin` → `cout`) with one epilogue (its shader code and kind).
fn check_conv1x1(
    g: &Gpu,
    r: &mut Rng,
    x: &[f32],
    (pixels, cin, cout): (usize, usize, usize),
    exact: bool,
    tol: f32,
    (code, epi): (u32, Epilogue),
) {
    let wts = ConvWeights::new(1, 1, cin, cout, &draw(r, cin * cout, exact), &draw(r, cout, exact));
    let mut cpu = vec![0.0; pixels * cout];
    conv1x1::conv1x1_reference(x, pixels, &wts, epi, &mut cpu);
    let params = [pixels as u32, cin as u32, cout as u32, 0, 0, code, 128f32.to_bits()];
    let inputs: [&[u8]; 3] = [bytes(x), bytes(&wts.hwio), bytes(&wts.bias2)];
    let out = floats(g.run_once(Shader::Conv1x1, &params, (pixels * cout) as u32, &inputs, pixels * cout).unwrap());
    assert_close(&out, &cpu, tol, &format!("conv1x1 {pixels}px {cin}->{cout}"));
}

/// The final upsampling shader to `height × width` from a random half-resolution map, bit for bit.
fn check_upsample(g: &Gpu, r: &mut Rng, height: usize, width: usize) {
    let (h, w) = (height.div_ceil(2), width.div_ceil(2));
    let half: Vec<f32> = (0..h * w).map(|_| (r.next() % 8) as f32 * 0.5).collect();
    let mut cpu = vec![0.0; height * width];
    upsample::upsample_select_crop_reference(&half, h, w, height, width, &mut cpu, 0);
    let params = [h, w, height, width].map(|v| v as u32);
    let out = floats(g.run_once(Shader::Upsample, &params, cpu.len() as u32, &[bytes(&half)], cpu.len()).unwrap());
    assert_eq!(out, cpu, "final upsampling {height}x{width}");
}

const SHAPES: [(usize, usize); 5] = [(1, 1), (2, 7), (9, 16), (13, 17), (19, 33)];

#[test]
fn preprocess_census_and_cost_match_the_references() {
    let Some(g) = gpu() else { return };
    let mut r = Rng(1);
    for (height, width) in [(1usize, 1usize), (3, 5), (32, 32), (37, 61)] {
        let rgb: Vec<u8> = (0..height * width * 3).map(|_| r.next() as u8).collect();
        let (h, w) = (height.div_ceil(2), width.div_ceil(2));
        let (mut lrl, mut yuv) = (vec![0.0; h * w * 3], vec![0.0; h * w * 3]);
        preprocess::half_res_yuv_reference(&rgb, height, width, &mut lrl, &mut yuv);
        let mut packed = rgb.clone();
        packed.resize(rgb.len().next_multiple_of(4), 0);
        let dims = [height as u32, width as u32, h as u32, w as u32];
        let lut: Vec<f32> = (0..256).map(|v| v as f32 * (1.0 / 255.0)).collect();
        let gpu_yuv = floats(
            g.run_once(
                Shader::Preprocess,
                &[dims[0], dims[1], dims[2], dims[3], 0],
                (h * w) as u32,
                &[&packed, bytes(&lut)],
                h * w * 3,
            )
            .unwrap(),
        );
        let gpu_lrl = floats(
            g.run_once(
                Shader::Preprocess,
                &[dims[0], dims[1], dims[2], dims[3], 1],
                (h * w) as u32,
                &[&packed, bytes(&lut)],
                h * w * 3,
            )
            .unwrap(),
        );
        // Bit for bit: census codes depend on exact luma ties.
        assert_close(&gpu_yuv, &yuv, 0.0, "yuv");
        assert_close(&gpu_lrl, &lrl, 0.0, "lrl");
        // Census from the CPU's YUV: exact.
        let mut codes = vec![0u32; h * w];
        census::census_reference(&yuv, h, w, &mut codes);
        let gpu_codes =
            g.run_once(Shader::Census, &[h as u32, w as u32], (h * w) as u32, &[bytes(&yuv)], h * w).unwrap();
        assert_eq!(gpu_codes, codes, "census {h}x{w}");
        // Cost volume of a band of rows, against the reference on the same inputs.
        let yuv_r: Vec<f32> = yuv.iter().map(|v| v * 0.9 + 0.01).collect();
        let mut codes_r = vec![0u32; h * w];
        census::census_reference(&yuv_r, h, w, &mut codes_r);
        let row0 = h / 2;
        let rows = h - row0;
        let mut cv = vec![0.0; rows * w * FEATURES];
        let mut scratch = vec![0u32; cost_scratch_len(w)];
        let (left, right) = (CostSide { census: &codes, yuv: &yuv }, CostSide { census: &codes_r, yuv: &yuv_r });
        for (i, row) in cv.chunks_exact_mut(w * FEATURES).enumerate() {
            cost_volume_reference(left, right, w, row0 + i, 0, row, &mut scratch);
        }
        let inputs: [&[u8]; 4] =
            [bytemuck::cast_slice(&codes), bytemuck::cast_slice(&codes_r), bytes(&yuv), bytes(&yuv_r)];
        let gpu_cv = floats(
            g.run_once(Shader::Cost, &[h as u32, w as u32, row0 as u32], (rows * w * 128) as u32, &inputs, cv.len())
                .unwrap(),
        );
        assert_close(&gpu_cv, &cv, 1e-6, "cost volume");
    }
}

#[test]
fn convolutions_match_the_references() {
    let Some(g) = gpu() else { return };
    let mut r = Rng(2);
    for (i, &(h, w)) in SHAPES.iter().enumerate() {
        let (ca, cb, cout) = ([1, 3, 16, 17, 32][i], [0, 5, 0, 16, 32][i], [1, 16, 17, 32, 48][i]);
        let exact = i % 2 == 0;
        let draw = |r: &mut Rng, n: usize| if exact { r.quarters(n) } else { r.floats(n) };
        let tol = if exact { 0.0 } else { 1e-5 };
        check_conv3x3(g, &mut r, (h, w, ca, cb, cout), exact, tol, Epilogue::Relu);
        let cin = ca + cb;
        let x = draw(&mut r, h * w * cin);
        for (code, epi) in [(0u32, Epilogue::Relu), (1, Epilogue::Linear), (2, Epilogue::ReluAfterOffset(128.0))] {
            check_conv1x1(g, &mut r, &x, (h * w, cin, cout), exact, tol, (code, epi));
        }
        // learned upsampling to n = cout channels
        let n = cout;
        let wts = ConvWeights::new(1, 1, cin, 4 * n, &draw(&mut r, cin * 4 * n), &draw(&mut r, 4 * n));
        let mut cpu = vec![0.0; 4 * h * w * n];
        shuffle::conv1x1_depth_to_space_reference(&x, w, &wts, Epilogue::Relu, &mut cpu);
        let inputs: [&[u8]; 3] = [bytes(&x), bytes(&wts.hwio), bytes(&wts.bias2)];
        let params = [h as u32, w as u32, cin as u32, n as u32];
        let out = floats(g.run_once(Shader::Shuffle, &params, (4 * h * w * n) as u32, &inputs, cpu.len()).unwrap());
        assert_close(&out, &cpu, if exact { 0.0 } else { 1e-5 }, "learned upsampling");
    }
}

#[test]
fn layout_shaders_match_the_references() {
    let Some(g) = gpu() else { return };
    let mut r = Rng(3);
    for &(h, w) in &[(2usize, 2usize), (8, 17), (10, 32)] {
        let c = 17;
        let x = r.floats(h * w * c);
        let mut cpu = vec![0.0; (h / 2) * (w / 2) * c];
        pool::maxpool2x2_reference(&x, h, w, c, &mut cpu);
        let out = floats(
            g.run_once(Shader::Maxpool, &[h as u32, w as u32, c as u32], cpu.len() as u32, &[bytes(&x)], cpu.len())
                .unwrap(),
        );
        assert_eq!(out, cpu, "maxpool");
    }
    for &(h, w) in &[(9usize, 9usize), (19, 31), (16, 40)] {
        let (ca, cb) = (3, 32);
        let (a, b) = (r.floats(h * w * ca), r.floats(h * w * cb));
        let (ph, pw) = (padded_len(h), padded_len(w));
        let mut cpu = vec![0.0; ph * pw * (ca + cb)];
        reflect_pad16_reference(Concat::pair(&a, ca, &b, cb), h, w, &mut cpu, 0);
        let (top, left) = (reflect_pad_amounts(h).0, reflect_pad_amounts(w).0);
        let params = [h, w, ph, pw, top, left, ca, cb].map(|v| v as u32);
        let padded =
            floats(g.run_once(Shader::Pad, &params, cpu.len() as u32, &[bytes(&a), bytes(&b)], cpu.len()).unwrap());
        assert_eq!(padded, cpu, "reflect pad");
        // Crop back: the inner h×w of the padded map's first 32 channels laid out alone.
        let inner: Vec<f32> = (0..ph * pw).flat_map(|p| cpu[p * 35 + 3..p * 35 + 35].to_vec()).collect();
        let params = [h, w, pw, top, left, 32].map(|v| v as u32);
        let cropped =
            floats(g.run_once(Shader::Crop, &params, (h * w * 32) as u32, &[bytes(&inner)], h * w * 32).unwrap());
        assert_eq!(cropped, b, "crop undoes the padding");
    }
    for &(height, width) in &[(1usize, 1usize), (3, 4), (17, 30)] {
        check_upsample(g, &mut r, height, width);
    }
}

/// README: the GPU backend "matches the golden files within 0.0086 px at half
/// resolution" (largest seen: 0.00854 px, synth_375x1242 on lavapipe).
const PUBLISHED_GPU_HALF_RES_PX: f32 = 0.0086;

/// GPU tolerances: half-res max |Δ| ≤ [`PUBLISHED_GPU_HALF_RES_PX`]; final p99.9 ≤ 0.005 px and at most
/// 0.001 % of pixels (at least one) off by more than 0.05 px (nearest/bilinear flips).
fn assert_gpu_close(case: &str, disp: &[f32], golden: &[f32]) {
    let p999 = quantile_abs_error(disp, golden, 0.999);
    assert!(p999 <= 0.005, "{case}: p99.9 |Δ| {p999}");
    let off = disp.iter().zip(golden).filter(|(a, b)| (*a - *b).abs() > 0.05).count();
    let allowed = ((disp.len() as f64 * 1e-5) as usize).max(1);
    assert!(off <= allowed, "{case}: {off} pixels off by > 0.05 px (allowed {allowed})");
}

#[test]
fn the_gpu_pipeline_matches_the_golden_files() {
    let Some(_) = gpu() else { return };
    let Some(model) = model() else { return };
    let mut engine = GpuEngine::new(&model).unwrap();
    for case in [
        "synth_37x261",
        "synth_61x285",
        "narrow_40x101",
        "min_32x32",
        "motorcycle",
        "synth_375x1242",
        "kitti2015_000000",
    ] {
        let Some(dir) = golden_case(case) else { return };
        let (l, r) = pair(&dir);
        let mut disp = vec![0.0; l.width * l.height];
        engine.infer_into(&l.view(), &r.view(), &mut disp).unwrap();
        let half = engine.read_half_res().unwrap();
        let err = max_abs_error(&half, &golden_f32(&dir, "out_half"));
        eprintln!("{case}: GPU out_half max |Δ| {err:.5} px");
        assert!(err <= PUBLISHED_GPU_HALF_RES_PX, "{case}: out_half max |Δ| {err}");
        assert_gpu_close(case, &disp, &golden_f32(&dir, "disp"));
    }
}

#[test]
fn gpu_backend_through_the_engine_and_cli_reproduces_the_cpu_on_a_real_pair() {
    // Tsukuba (384×288), not a KITTI frame: the golden test already runs two
    // KITTI-size frames, and on lavapipe each costs minutes of a 2-core CI run.
    let Some(_) = gpu() else { return };
    let Some(dir) = require(shared_dir().join("data/middlebury2001/tsukuba")) else { return };
    let Some(model) = model() else { return };
    let (l, r) = pair(&dir);
    let cpu = fdscs::Engine::new(model.clone()).unwrap().infer(&l.view(), &r.view()).unwrap();
    let opts = fdscs::EngineOptions { backend: fdscs::Backend::Gpu, ..Default::default() };
    let mut engine = fdscs::Engine::with_options(model, opts).unwrap();
    assert!(engine.gpu_adapter().is_some());
    let gpu = engine.infer(&l.view(), &r.view()).unwrap();
    assert_gpu_close("tsukuba gpu vs cpu", &gpu, &cpu);
    // Its profile counts the frame's multiply-accumulates at this size.
    assert_eq!(engine.last_profile().iter().map(|s| s.macs).sum::<u64>(), fdscs::layers::frame_macs(l.height, l.width));
    // The left-right check runs on the GPU backend too (its two passes there).
    let mut checked = vec![0.0; gpu.len()];
    let outputs =
        fdscs::Outputs { lr_check: Some(fdscs::LrCheck { threshold: 1.0 }), ..fdscs::Outputs::disparity(&mut checked) };
    engine.run(&l.view(), &r.view(), outputs).unwrap();
    let invalid = checked.iter().filter(|d| d.is_infinite()).count();
    assert!(invalid > 0 && invalid < gpu.len() / 2, "{invalid} of {} pixels invalid", gpu.len());
    assert!(checked.iter().zip(&gpu).all(|(c, g)| c.is_infinite() || c.to_bits() == g.to_bits()));
    // Probes are the CPU pipeline's: a typed error here, not a silent skip.
    let mut out = vec![0.0; gpu.len()];
    let e = engine.infer_probed(&l.view(), &r.view(), &mut out, &mut |_, _| {}).unwrap_err();
    assert!(e.to_string().contains("CPU backend only"), "{e}");
    // So is the confidence map, for now: a typed error, not a silent skip.
    let mut confidence = vec![0.0; gpu.len()];
    let outputs = fdscs::Outputs { confidence: Some(&mut confidence), ..fdscs::Outputs::disparity(&mut out) };
    let e = engine.run(&l.view(), &r.view(), outputs).unwrap_err();
    assert!(matches!(e, fdscs::Error::NotOnGpu { .. }) && e.to_string().contains("not on the GPU backend yet"), "{e}");
    // The CLI with --backend gpu writes the same map.
    let out = std::env::temp_dir().join(format!("fdscs-gpu-{}.pfm", std::process::id()));
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_fdscs"))
        .arg("run")
        .arg(dir.join("left.png"))
        .arg(dir.join("right.png"))
        .arg("-o")
        .arg(out.with_extension("png"))
        .arg("--pfm")
        .arg(&out)
        .args(["--backend", "gpu", "--weights"])
        .arg(weights_path().unwrap())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (cli, _, _) = fdscs::io::read_pfm(&out).unwrap();
    assert_eq!(cli, gpu, "CLI and library GPU runs agree");
}

fn gpu_cases() -> u32 {
    std::env::var("FDSCS_GPU_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(48)
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig {
        cases: gpu_cases(),
        failure_persistence: None,
        ..proptest::prelude::ProptestConfig::default()
    })]

    /// Every compute shader against its CPU reference on random ragged shapes and
    /// channel counts (`FDSCS_GPU_CASES`, default 48); exact
    /// quarter-valued data must match bit for bit, random floats within 1e-5.
    #[test]
    fn shaders_match_the_references_on_random_shapes(
        h in 1usize..20, w in 1usize..36, ca in 1usize..33, cb in 0usize..33, cout in 1usize..49,
        exact in proptest::prelude::any::<bool>(), seed in proptest::prelude::any::<u64>(),
    ) {
        let Some(g) = gpu() else { return Ok(()) };
        let mut r = Rng(seed);
        let draw = |r: &mut Rng, n: usize| if exact { r.quarters(n) } else { r.floats(n) };
        let tol = if exact { 0.0 } else { 1e-5 };
        check_conv3x3(g, &mut r, (h, w, ca, cb, cout), exact, tol, Epilogue::Relu);
        let cin = ca + cb;
        let x = draw(&mut r, h * w * cin);
        let epilogue = [(0u32, Epilogue::Relu), (1, Epilogue::Linear), (2, Epilogue::ReluAfterOffset(128.0))]
            [(seed % 3) as usize];
        check_conv1x1(g, &mut r, &x, (h * w, cin, cout), exact, tol, epilogue);
        // Max-pooling of a 2h × 2w map of `ca` channels, and the census of an h × w YUV map.
        let x = r.floats(4 * h * w * ca);
        let mut cpu = vec![0.0; h * w * ca];
        pool::maxpool2x2_reference(&x, 2 * h, 2 * w, ca, &mut cpu);
        let params = [2 * h as u32, 2 * w as u32, ca as u32];
        let out = floats(g.run_once(Shader::Maxpool, &params, cpu.len() as u32, &[bytes(&x)], cpu.len()).unwrap());
        assert_eq!(out, cpu, "maxpool {}x{} c{}", 2 * h, 2 * w, ca);
        let yuv = r.floats(h * w * 3);
        let mut codes = vec![0u32; h * w];
        census::census_reference(&yuv, h, w, &mut codes);
        let gpu_codes = g.run_once(Shader::Census, &[h as u32, w as u32], (h * w) as u32, &[bytes(&yuv)], h * w).unwrap();
        assert_eq!(gpu_codes, codes, "census {h}x{w}");
        // The final upsampling to a full-resolution size whose half is h × w.
        check_upsample(g, &mut r, 2 * h - (seed as usize >> 8) % 2, 2 * w - (seed as usize >> 9) % 2);
    }
}

/// With no Vulkan driver (`VK_ICD_FILENAMES` pointing nowhere) the backend
/// takes no GL adapter in its place — Mesa's GL driver rounds the YUV shader
/// differently (src/gpu.rs) — and says so in one `error:` line, writing nothing.
#[cfg(target_os = "linux")]
#[test]
fn without_vulkan_the_gpu_backend_is_one_error_line_not_a_gl_adapter() {
    let Some(dir) = require(shared_dir().join("data/middlebury2001/tsukuba")) else { return };
    let Some(weights) = weights_path() else { return };
    let out = std::env::temp_dir().join(format!("fdscs-nogpu-{}.png", std::process::id()));
    let o = fdscs()
        .arg("run")
        .arg(dir.join("left.png"))
        .arg(dir.join("right.png"))
        .arg("-o")
        .arg(&out)
        .args(["--backend", "gpu", "--weights"])
        .arg(weights)
        .env("VK_ICD_FILENAMES", "/nonexistent/fdscs-no-icd.json")
        .env_remove("WGPU_BACKEND")
        .output()
        .unwrap();
    assert_fails_with(&o, "GPU backend: no GPU adapter");
    assert!(!out.exists(), "wrote {}", out.display());
}
