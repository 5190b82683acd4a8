//! Per-layer and full-frame benchmarks at KITTI size (375×1242 input, 188×621 half
//! resolution, U-Net on 192×624), on one thread, with `Throughput` in MACs, so
//! criterion's "elements/s" reads as MAC/s (for the Winograd 3×3 layers: the
//! direct convolution's MACs, so that `layer/…` and `layer_direct/…` compare as
//! rates).
//!
//! Each layer runs the way the frame runs it, with the kernels of the engine's
//! table: enc0…enc3 on the signature stage's 24-pixel tiles, whose input is a
//! tile in L1 (in the frame it comes fresh from the cost kernel or the layer
//! before), enc0 with the clamped-disparity path for x < 127; the 3×3 layers in
//! the 4-row bands of the engine's chains; `stage/cost_volume` the cost kernel
//! tile by tile. So `stage/cost_volume` plus `layer/enc0`…`layer/enc3` is the
//! frame's `cost+enc0..enc3` row of `fdscs bench --threads 1`, and the other
//! layers add up to its other rows (docs/PERFORMANCE.md, "Per-layer benches").
//! The frame groups run the engine (1 and 2 threads) on a real KITTI pair.
//!
//!   cargo bench --bench layers                 # everything
//!   cargo bench --bench layers -- enc0         # one layer
//!   cargo bench --bench layers -- fast         # the AMX kernels and fast frames (needs AMX)
//!   cargo bench --bench layers -- bf16_layer   # the avx512-bf16 tier's 3×3 layers (needs AVX512-BF16)

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use fdscs::{Engine, EngineOptions, KernelSet, LAYERS, Model, Precision};
use fdscs_kernels::amx;
use fdscs_kernels::cost::{CostSide, FEATURES, cost_scratch_len, cost_volume};
use fdscs_kernels::table::Kernels;
use fdscs_kernels::{AlignedBuf, Concat, ConvWeights, Epilogue, clamped, conv3x3, shuffle, winograd_bf16, winograd2d};
use std::hint::black_box;
use std::path::PathBuf;

fn shared() -> PathBuf {
    std::env::var_os("FDSCS_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared")))
}

fn model() -> Model {
    let path =
        std::env::var_os("FDSCS_WEIGHTS").map(PathBuf::from).unwrap_or_else(|| shared().join("weights/bn600k.npz"));
    Model::load(&path).expect("weights (set FDSCS_WEIGHTS or FDSCS_SHARED)")
}

/// Deterministic activations in [0, 1).
fn activations(n: usize) -> AlignedBuf<f32> {
    // On a cache line, as the engine's buffers are.
    let mut values = AlignedBuf::zeroed(n);
    for (i, v) in values.iter_mut().enumerate() {
        *v = ((i as u32).wrapping_mul(2_654_435_761) >> 8) as f32 / (1u32 << 24) as f32;
    }
    values
}

/// (height, width) a layer runs at for a 375×1242 frame (docs/model.md §10).
fn layer_size(name: &str) -> (usize, usize) {
    let level = |n: &str| n.rsplit('_').next().and_then(|l| l.parse::<u32>().ok());
    match level(name) {
        Some(l) if name.starts_with("u1u3") => (192 >> (6 - l), 624 >> (6 - l)),
        Some(l) => (192 >> (5 - l), 624 >> (5 - l)),
        None => (188, 621),
    }
}

/// A 3×3 kernel over a whole map in 4-row bands, as the engine's streamed
/// chains call it (a band's halo rows come from the map itself here).
fn in_bands(kernel: Conv3x3, input: &[f32], cin: usize, h: usize, wd: usize, w: &ConvWeights, out: &mut [f32]) {
    let row_len = wd * w.cout;
    // The engine's concatenations: [lrl, features] (3 + 32) and [skip, upsampled] (halves).
    let first = match cin {
        35 => 3,
        _ if is_merge(w) => cin / 2,
        _ => cin,
    };
    let (a, b) = input.split_at(h * wd * first);
    for (band, rows) in out.chunks_mut(4 * row_len).enumerate() {
        kernel(Concat::pair(a, first, b, cin - first), h, wd, w, Epilogue::Relu, rows, 4 * band);
    }
}

/// Whether a 3×3 layer is a U-Net merge (`u4_*`: twice its outputs in, a concatenation).
fn is_merge(w: &ConvWeights) -> bool {
    w.cin == 2 * w.cout
}

type Conv3x3 = fn(Concat, usize, usize, &ConvWeights, Epilogue, &mut [f32], usize);

/// A signature layer (enc0…enc3) over an `h × wd` map as the fused stage runs
/// it: tile by tile of the table's signature tile, the tile's input in L1, and
/// for enc0 the clamped-disparity path on pixels x < 127 (the row's suffix sums
/// once a row, then only the in-row disparities).
fn signature_layer(k: &Kernels, w: &ConvWeights, h: usize, wd: usize) {
    let tile = k.tuning.signature_tile;
    let (mut input, mut out) = (activations(tile * w.cin), vec![0.0f32; tile * w.cout]);
    let (census, yuv) = (vec![0x5555_5554u32; h * wd], activations(h * wd * 3));
    let side = CostSide { census: &census, yuv: &yuv };
    let mut sums = vec![0.0f32; clamped::CLAMPED_PIXELS * 192];
    let (suffix_sums, clamped_tile) = k.signature.clamped_enc0.expect("the exact table's clamped enc0");
    for y in 0..h {
        for x0 in (0..wd).step_by(tile) {
            let n = tile.min(wd - x0);
            if w.cin == FEATURES && x0 < clamped::CLAMPED_PIXELS {
                if x0 == 0 {
                    suffix_sums(side, side, wd, y, w, &mut sums);
                }
                clamped_tile(&mut input[..n * FEATURES], x0, &sums, w, &mut out[..n * w.cout]);
            } else {
                (k.signature.conv1x1)(&input[..n * w.cin], n, w, Epilogue::Relu, &mut out[..n * w.cout]);
            }
        }
    }
    black_box(&out);
}

/// Every layer as the exact path runs it (3×3: Winograd F(4, 3) where the layer
/// has a Winograd form), and the 3×3 layers on the direct kernel as
/// `layer_direct/…` for comparison.
fn layers(c: &mut Criterion) {
    let model = model();
    let kernels = Kernels::of(KernelSet::Simd, Precision::Exact);
    let mut group = c.benchmark_group("layer");
    group.sample_size(10);
    for spec in LAYERS.iter() {
        let mut w = model.layer(spec.name).unwrap().clone();
        w.pack_winograd();
        w.drop_reference_layout();
        let (h, wd) = layer_size(spec.name);
        let macs = (spec.kernel * spec.kernel * spec.cin * spec.cout * h * wd) as u64;
        group.throughput(Throughput::Elements(macs));
        let input = activations(h * wd * spec.cin);
        let mut out = vec![0.0f32; h * wd * spec.cout];
        if spec.name.starts_with("enc") {
            group.bench_function(spec.name, |b| b.iter(|| signature_layer(&kernels, &w, h, wd)));
            continue;
        }
        group.bench_function(spec.name, |b| {
            b.iter(|| match (spec.kernel, spec.name.starts_with("u1u3")) {
                (3, _) => in_bands(kernels.conv3x3, &input, spec.cin, h, wd, &w, &mut out),
                (_, true) => shuffle::conv1x1_depth_to_space(&input, wd, &w, Epilogue::Relu, &mut out),
                _ => (kernels.output_layer)(&input, h * wd, &w, Epilogue::Relu, &mut out),
            });
            black_box(&out);
        });
    }
    group.finish();
    let mut group = c.benchmark_group("layer_direct");
    group.sample_size(10);
    for spec in LAYERS.iter().filter(|l| l.kernel == 3) {
        let w = model.layer(spec.name).unwrap();
        let (h, wd) = layer_size(spec.name);
        group.throughput(Throughput::Elements((9 * spec.cin * spec.cout * h * wd) as u64));
        let input = activations(h * wd * spec.cin);
        let mut out = vec![0.0f32; h * wd * spec.cout];
        group.bench_function(spec.name, |b| {
            b.iter(|| in_bands(conv3x3::conv3x3, &input, spec.cin, h, wd, w, &mut out));
            black_box(&out);
        });
    }
    group.finish();
}

/// Every 3×3 layer on `kernel`, its weights packed by `pack`, in the same
/// 4-row bands as `layer/…`, as the group `name`.
fn form_layers(c: &mut Criterion, name: &str, pack: fn(&mut ConvWeights), kernel: Conv3x3) {
    let model = model();
    let mut group = c.benchmark_group(name);
    group.sample_size(10);
    for spec in LAYERS.iter().filter(|l| l.kernel == 3) {
        let mut w = model.layer(spec.name).unwrap().clone();
        pack(&mut w);
        let (h, wd) = layer_size(spec.name);
        group.throughput(Throughput::Elements((9 * spec.cin * spec.cout * h * wd) as u64));
        let input = activations(h * wd * spec.cin);
        let mut out = vec![0.0f32; h * wd * spec.cout];
        group.bench_function(spec.name, |b| {
            b.iter(|| in_bands(kernel, &input, spec.cin, h, wd, &w, &mut out));
            black_box(&out);
        });
    }
    group.finish();
}

/// The int8 tiers' 3×3 layers (fp32 Winograd F(4×4, 3×3), every level),
/// one row of tiles a call.
fn wino2d_layers(c: &mut Criterion) {
    let pack = |w: &mut ConvWeights| {
        w.pack_winograd_2d();
        w.drop_reference_layout();
    };
    form_layers(c, "wino2d_layer", pack, winograd2d::conv3x3_winograd_2d);
}

/// The `avx512-bf16` tier's 3×3 layers (bf16 Winograd F(2, 3)); weights
/// rounded to nearest: the tier balances `U₁` on calibration means, which
/// does not change the time. Skipped, saying so, without AVX512-BF16.
fn bf16_layers(c: &mut Criterion) {
    if !winograd_bf16::available() {
        eprintln!("SKIPPED bf16_layer/*: no AVX512-BF16 on this CPU");
        return;
    }
    form_layers(c, "bf16_layer", |w| w.pack_winograd_bf16(None), winograd_bf16::conv3x3_winograd_bf16);
}

/// The fast path's kernels, layer by layer as `layers` (one thread, whole map):
/// enc0 on int8 over raw costs, the others on bf16. Skipped without AMX.
fn fast_layers(c: &mut Criterion) {
    if !amx::available() {
        eprintln!("SKIPPED fast_layer benches: no AMX here");
        return;
    }
    let model = model();
    let mut group = c.benchmark_group("fast_layer");
    group.sample_size(10);
    for spec in LAYERS.iter().filter(|s| s.name != "out") {
        let mut w = model.layer(spec.name).unwrap().clone();
        w.pack_tiles();
        let (h, wd) = layer_size(spec.name);
        let macs = (spec.kernel * spec.kernel * spec.cin * spec.cout * h * wd) as u64;
        group.throughput(Throughput::Elements(macs));
        let mut out = vec![0.0f32; h * wd * spec.cout];
        // The signature layers run on 128-pixel tiles on the fast path (their
        // input never exists whole): time them so, the map's pixels tile by tile.
        const TILE: usize = 128;
        let tiles = (h * wd).div_ceil(TILE);
        if spec.name == "enc0" {
            let quantised = amx::int8::Enc0Int8::new(&w);
            let mut raw = AlignedBuf::<u8>::zeroed(TILE * FEATURES);
            for (r, v) in raw.iter_mut().zip(activations(TILE * FEATURES).iter()) {
                *r = (v * 24.0) as u8;
            }
            group.bench_function(spec.name, |b| {
                b.iter(|| {
                    for t in 0..tiles {
                        amx::int8::enc0_int8(&raw, TILE, &quantised, &mut out[t % 64 * TILE * 192..][..TILE * 192]);
                    }
                });
                black_box(&out);
            });
            continue;
        }
        if spec.name.starts_with("enc") {
            let input = activations(TILE * spec.cin);
            group.bench_function(spec.name, |b| {
                b.iter(|| {
                    for t in 0..tiles {
                        let dst = &mut out[t % 64 * TILE * spec.cout..][..TILE * spec.cout];
                        amx::conv::conv1x1_bf16(&input, TILE, &w, Epilogue::Relu, dst);
                    }
                });
                black_box(&out);
            });
            continue;
        }
        let input = activations(h * wd * spec.cin);
        group.bench_function(spec.name, |b| {
            b.iter(|| match (spec.kernel, spec.name.starts_with("u1u3")) {
                (3, _) => {
                    amx::conv::conv3x3_bf16(Concat::single(&input, spec.cin), h, wd, &w, Epilogue::Relu, &mut out, 0)
                }
                (_, true) => amx::conv::conv1x1_depth_to_space_bf16(&input, wd, &w, Epilogue::Relu, &mut out),
                _ => amx::conv::conv1x1_bf16(&input, h * wd, &w, Epilogue::Relu, &mut out),
            });
            black_box(&out);
        });
    }
    group.finish();
}

/// enc0 of the int8 tier without AMX (`fdscs_kernels::int8`), each ISA this
/// CPU has, on the exact path's 24-pixel signature tiles over the whole map
/// (compare with `layer/enc0`); the costs widened to u16 in the tile, as the
/// frame does; and `enc0_split`, the `avx512-bf16` tier's (`int8_split`).
fn int8_layers(c: &mut Criterion) {
    use fdscs_kernels::int8::{Enc0Isa, widen_costs};
    use fdscs_kernels::int8_split::{enc0_split, enc0_split_avx_vnni, enc0_split_avx2, enc0_split_ymm_evex};
    use fdscs_kernels::signature::Enc0SplitKernel;
    let w = model().layer("enc0").unwrap().clone();
    let (h, wd) = layer_size("enc0");
    let mut group = c.benchmark_group("int8_layer");
    group.sample_size(10);
    group.throughput(Throughput::Elements((FEATURES * 192 * h * wd) as u64));
    const TILE: usize = 24;
    let mut raw = AlignedBuf::<u8>::zeroed(TILE * FEATURES);
    for (r, v) in raw.iter_mut().zip(activations(TILE * FEATURES).iter()) {
        *r = (v * 24.0) as u8;
    }
    let mut wide = vec![0u16; TILE * FEATURES];
    let mut out = vec![0.0f32; TILE * 192];
    // enc0 of the int8 tiers (every cost a byte) on each ISA's kernel, and the
    // `avx512-bf16` tier's form (15-bit Hamming weights) on the zmm kernel;
    // the tile widens what each form's kernel reads as pairs, as the engine's does.
    let (bytes, split) = (amx::int8::Enc0Int8::new_bytes(&w), amx::int8::Enc0Int8::new_split(&w));
    let widened = amx::int8::Enc0Int8::new_bytes_widened(&w);
    let kernels: [(&str, bool, Enc0SplitKernel, _); 5] = [
        ("enc0_avx2", Enc0Isa::Avx2.available(), enc0_split_avx2, &widened),
        ("enc0_avx-vnni", Enc0Isa::AvxVnni.available(), enc0_split_avx_vnni, &bytes),
        ("enc0_avx512-vnni", fdscs_kernels::int8_split::available(), enc0_split, &bytes),
        ("enc0_ymm-evex", Enc0Isa::Avx512Vnni.available(), enc0_split_ymm_evex, &bytes),
        ("enc0_split", fdscs_kernels::int8_split::available(), enc0_split, &split),
    ];
    for (name, available, kernel, form) in kernels {
        if !available {
            eprintln!("SKIPPED int8_layer/{name}: not on this CPU");
            continue;
        }
        let form = form.split.as_ref().expect("the split form");
        group.bench_function(name, |b| {
            b.iter(|| {
                for _ in 0..h {
                    for x0 in (0..wd).step_by(TILE) {
                        let n = TILE.min(wd - x0);
                        let range = form.form.widened();
                        for (r, o) in raw.chunks_exact(FEATURES).zip(wide.chunks_exact_mut(FEATURES)).take(n) {
                            widen_costs(&r[range.clone()], &mut o[range.clone()]);
                        }
                        kernel(&raw, &wide, n, form, None, &mut out[..n * 192]);
                    }
                }
                black_box(&out);
            })
        });
    }
    int8_tail_layers(&mut group);
    int8_conv3x3_layers(&mut group);
    group.finish();
}

/// enc1…enc3 of the int8 tier (`int8::bytes_1x1_*`): each input pixel
/// quantised to bytes on its own step, then the byte kernel, on 24-pixel tiles over
/// the whole map as the frame runs them (compare with the sum of
/// `layer/enc1`, `layer/enc2` and `layer/enc3`).
fn int8_tail_layers(group: &mut criterion::BenchmarkGroup<criterion::measurement::WallTime>) {
    use fdscs_kernels::int8::{Bytes1x1, Enc0Isa, bytes_1x1_with, quantise_pixels};
    let model = model();
    let layers = ["enc1", "enc2", "enc3"].map(|n| Bytes1x1::new(model.layer(n).unwrap()));
    let (h, wd) = layer_size("enc1");
    const TILE: usize = 24;
    let input = activations(TILE * 192);
    let (mut x, mut steps) = (vec![0u8; TILE * 192], vec![0.0f32; TILE]);
    let mut maps = [vec![0.0f32; TILE * 96], vec![0.0f32; TILE * 48], vec![0.0f32; TILE * 32]];
    group.throughput(Throughput::Elements(((192 * 96 + 96 * 48 + 48 * 32) * h * wd) as u64));
    for (isa, name) in [(Enc0Isa::Avx2, "avx2"), (Enc0Isa::AvxVnni, "avx-vnni"), (Enc0Isa::Avx512Vnni, "avx512-vnni")] {
        if !isa.available() {
            eprintln!("SKIPPED int8_layer/enc1_3_{name}: not on this CPU");
            continue;
        }
        group.bench_function(format!("enc1_3_{name}"), |b| {
            b.iter(|| {
                for _ in 0..h {
                    for x0 in (0..wd).step_by(TILE) {
                        let n = TILE.min(wd - x0);
                        let mut src: &[f32] = &input;
                        for (w, dst) in layers.iter().zip(maps.iter_mut()) {
                            quantise_pixels(&src[..n * w.cin], n, w.cin, &mut x[..n * w.cin], &mut steps[..n]);
                            bytes_1x1_with(isa, &x[..n * w.cin], n, w, &steps[..n], &mut dst[..n * w.cout]);
                            src = dst;
                        }
                    }
                }
                black_box(&maps);
            })
        });
    }
}

/// The int8 3×3 groundwork (`fdscs_kernels::int8_conv`) on two layers, in
/// 4-row bands of one staged u8 band (the kernel alone, without the staging;
/// compare with `layer/<name>`).
fn int8_conv3x3_layers(group: &mut criterion::BenchmarkGroup<criterion::measurement::WallTime>) {
    use fdscs_kernels::int8_conv::{Conv3x3Int8, Dot4Isa, conv3x3_u8_with, stage_u8_reference};
    let model = model();
    for name in ["cenc1", "u4_5"] {
        let w = model.layer(name).unwrap();
        let (h, wd) = layer_size(name);
        let q = Conv3x3Int8::new(w, w.cin, [(0.0, 1.0), (0.0, 1.0)]);
        let input = activations(4 * wd * w.cin);
        let mut out = vec![0.0f32; h * wd * w.cout];
        let mut staged = vec![0u8; q.staged_len(4, wd)];
        stage_u8_reference(Concat::single(&input[..4 * wd * w.cin], w.cin), 4, wd, &q, &mut staged);
        group.throughput(Throughput::Elements((9 * w.cin * w.cout * h * wd) as u64));
        for (isa, tag) in [(Dot4Isa::AvxVnni, "avx-vnni"), (Dot4Isa::Avx512Vnni, "avx512-vnni")] {
            if !isa.available() {
                eprintln!("SKIPPED int8_layer/{name}_{tag}: not on this CPU");
                continue;
            }
            group.bench_function(format!("{name}_{tag}"), |b| {
                b.iter(|| {
                    for rows in out.chunks_mut(4 * wd * w.cout) {
                        let n = rows.len() / (wd * w.cout);
                        conv3x3_u8_with(isa, &staged[..q.staged_len(n, wd)], n, wd, &q, Epilogue::Relu, rows);
                    }
                    black_box(&out);
                })
            });
        }
    }
}

/// The cost volume of one KITTI-size half-res frame, tile by tile as the engine runs it.
fn cost(c: &mut Criterion) {
    let (h, w) = (188, 621);
    let census_l: Vec<u32> = activations(h * w).iter().map(|v| (v * 3.3e7) as u32 & 0x01FF_FFFE).collect();
    let census_r: Vec<u32> = census_l.iter().map(|v| v.rotate_left(3) & 0x01FF_FFFE).collect();
    let (yuv_l, yuv_r) = (activations(h * w * 3), activations(h * w * 3 + 1)[1..].to_vec());
    let (left, right) = (CostSide { census: &census_l, yuv: &yuv_l }, CostSide { census: &census_r, yuv: &yuv_r });
    let tile_px = Kernels::of(KernelSet::Simd, Precision::Exact).tuning.signature_tile;
    let mut tile = vec![0.0; tile_px * FEATURES];
    let mut scratch = vec![0u32; cost_scratch_len(w)];
    let mut group = c.benchmark_group("stage");
    group.sample_size(10);
    group.throughput(Throughput::Elements((h * w * 128) as u64));
    group.bench_function("cost_volume", |b| {
        b.iter(|| {
            for y in 0..h {
                for x0 in (0..w).step_by(tile_px) {
                    let n = tile_px.min(w - x0);
                    cost_volume(left, right, w, y, x0, &mut tile[..n * FEATURES], &mut scratch);
                }
            }
            black_box(&tile);
        })
    });
    // The fast path's u8 costs, in its 128-pixel tiles.
    let mut raw = AlignedBuf::<u8>::zeroed(128 * FEATURES);
    group.bench_function("raw_costs_u8", |b| {
        b.iter(|| {
            for y in 0..h {
                for x0 in (0..w).step_by(128) {
                    let n = 128.min(w - x0);
                    amx::int8::raw_costs(left, right, w, y, x0, &mut raw[..n * FEATURES], &mut scratch);
                }
            }
            black_box(&raw);
        })
    });
    group.finish();
}

fn frame(c: &mut Criterion) {
    let dir = shared().join("data/kitti2015/000000");
    let (l, r) =
        (fdscs::io::load_rgb(&dir.join("left.png")).unwrap(), fdscs::io::load_rgb(&dir.join("right.png")).unwrap());
    let mut group = c.benchmark_group("frame");
    group.sample_size(10);
    group.throughput(Throughput::Elements(fdscs::layers::frame_macs(l.height, l.width)));
    let precisions: &[(Precision, &str)] = if amx::available() {
        &[(Precision::Exact, ""), (Precision::Fast, "_fast")]
    } else {
        &[(Precision::Exact, "")]
    };
    for &(precision, tag) in precisions {
        for threads in [1, 2] {
            let options = EngineOptions { threads: Some(threads), precision, ..Default::default() };
            let mut engine = Engine::with_options(model(), options).unwrap();
            let mut out = vec![0.0; l.width * l.height];
            group.bench_function(format!("kitti_375x1242_{threads}threads{tag}"), |b| {
                b.iter(|| engine.infer_into(&l.view(), &r.view(), &mut out).unwrap());
            });
        }
    }
    group.finish();
}

/// The full frame on the wgpu backend (`cargo bench --features wgpu --bench layers -- gpu`).
/// On a machine without a GPU this runs on Mesa's lavapipe: CPU-emulated figures.
#[cfg(feature = "wgpu")]
fn gpu_frame(c: &mut Criterion) {
    let dir = shared().join("data/kitti2015/000000");
    let (l, r) =
        (fdscs::io::load_rgb(&dir.join("left.png")).unwrap(), fdscs::io::load_rgb(&dir.join("right.png")).unwrap());
    let opts = EngineOptions { backend: fdscs::Backend::Gpu, ..Default::default() };
    let mut engine = match Engine::with_options(model(), opts) {
        Ok(e) => e,
        Err(e) => {
            eprintln!("SKIPPED gpu frame bench: {e}");
            return;
        }
    };
    eprintln!("GPU adapter: {}", engine.gpu_adapter().unwrap_or("?"));
    let mut out = vec![0.0; l.width * l.height];
    let mut group = c.benchmark_group("gpu");
    group.sample_size(10);
    group.measurement_time(std::time::Duration::from_secs(30));
    group.throughput(Throughput::Elements(fdscs::layers::frame_macs(l.height, l.width)));
    group.bench_function("kitti_375x1242_frame", |b| {
        b.iter(|| engine.infer_into(&l.view(), &r.view(), &mut out).unwrap())
    });
    group.finish();
}

#[cfg(not(feature = "wgpu"))]
fn gpu_frame(_: &mut Criterion) {}

criterion_group!(benches, layers, wino2d_layers, bf16_layers, fast_layers, int8_layers, cost, frame, gpu_frame);
criterion_main!(benches);
