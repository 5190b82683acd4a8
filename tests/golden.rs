//! The engine against the authors' model, stage by stage (`../shared/golden/`).
//!
//! Tolerances:
//! - preprocessing (lrl, YUV), census codes and the cost volume: bit for bit;
//! - network tensors: max |Δ| relative to the tensor's largest value. The engine
//!   sums dot products in another order than TF/Eigen (and fuses multiply-adds), so
//!   each layer adds ~1e-7 relative error that later layers amplify; measured
//!   worst cases are ~1e-6 through the encoders and context layers and 1.9e-5 at
//!   `u1u5_5` (whose weights span 0.3 to 29.6) with the direct 3×3 kernel, 5.4e-5
//!   with the exact path's Winograd F(4, 3) one (its transforms round a little
//!   more: `docs/kernels.md`). The bounds are 1e-5 through the context layers and
//!   2e-4 in the U-Net, leaving headroom for other SIMD widths;
//! - half-res disparity `out_half`: max |Δ| ≤ 0.01 px, the figure README publishes
//!   ([`PUBLISHED_HALF_RES_PX`]; 0.0098 px is the largest seen, on synth_375x1242,
//!   with both AVX-512 and AVX2 builds);
//! - final `disp`: 99.9th percentile |Δ| ≤ 0.002 px, and every pixel within 0.02 px
//!   except where model.md §8's nearest/bilinear choice flipped (those move by ~1 px):
//!   at most 0.001 % of pixels, at least one allowed.

mod common;

/// README: "matching the authors' trained model to within 0.01 px at half resolution".
const PUBLISHED_HALF_RES_PX: f32 = 0.01;

use common::*;
use fdscs::{Engine, EngineOptions, KernelSet, Probe};
use fdscs_kernels::Epilogue;
use fdscs_kernels::conv1x1::{conv1x1, conv1x1_reference};
use fdscs_kernels::cost::{CostSide, FEATURES, cost_scratch_len, cost_volume, cost_volume_reference};
use fdscs_kernels::upsample::{upsample_bilinear_reference, upsample_nearest_reference};
use std::collections::HashMap;
use std::path::Path;

const DETAILED: [&str; 4] = ["synth_37x261", "synth_61x285", "narrow_40x101", "min_32x32"];
const ALL: [&str; 7] =
    ["synth_37x261", "synth_61x285", "narrow_40x101", "min_32x32", "motorcycle", "synth_375x1242", "kitti2015_000000"];

enum Captured {
    F32(Vec<f32>),
    U32(Vec<u32>),
}

/// Runs the engine on a case, capturing every probed tensor.
fn run_case(dir: &Path, kernels: KernelSet) -> (Vec<f32>, HashMap<String, Captured>) {
    let model = model().expect("weights");
    let (l, r) = pair(dir);
    let mut engine = Engine::with_options(model, EngineOptions { kernels, ..EngineOptions::default() }).unwrap();
    let mut out = vec![0.0; l.width * l.height];
    let mut seen = HashMap::new();
    engine
        .infer_probed(&l.view(), &r.view(), &mut out, &mut |name, t| {
            let v = match t {
                Probe::F32(s) => Captured::F32(s.to_vec()),
                Probe::U32(s) => Captured::U32(s.to_vec()),
            };
            seen.insert(name.to_string(), v);
        })
        .unwrap();
    (out, seen)
}

fn f32_of<'a>(seen: &'a HashMap<String, Captured>, name: &str) -> &'a [f32] {
    match seen.get(name) {
        Some(Captured::F32(v)) => v,
        _ => panic!("stage {name} not probed"),
    }
}

#[test]
fn preprocessing_and_census_are_bit_exact() {
    for case in DETAILED {
        let Some(dir) = golden_case(case) else { continue };
        let (_, seen) = run_case(&dir, KernelSet::Simd);
        for name in ["lrl", "yuv_l", "yuv_r"] {
            let golden = golden_f32(&dir, name);
            let ours = f32_of(&seen, name);
            let diff = ours.iter().zip(&golden).filter(|(a, b)| a.to_bits() != b.to_bits()).count();
            assert_eq!(diff, 0, "{case}/{name}: {diff} values differ");
        }
        for name in ["census_l", "census_r"] {
            let golden = read_npy(&dir.join(format!("{name}.npy"))).u32();
            let Some(Captured::U32(ours)) = seen.get(name) else { panic!("{name} not probed") };
            assert_eq!(ours, &golden, "{case}/{name}");
        }
    }
}

/// The cost volume from the golden census/YUV, by the SIMD kernel and the reference.
fn cost_volume_of(dir: &Path, simd: bool) -> Vec<f32> {
    let yl = golden_f32(dir, "yuv_l");
    let yr = golden_f32(dir, "yuv_r");
    let cl = read_npy(&dir.join("census_l.npy"));
    let (h, w) = (cl.shape[0], cl.shape[1]);
    let (cl, cr) = (cl.u32(), read_npy(&dir.join("census_r.npy")).u32());
    let (left, right) = (CostSide { census: &cl, yuv: &yl }, CostSide { census: &cr, yuv: &yr });
    let mut cv = vec![f32::NAN; h * w * FEATURES];
    let mut scratch = vec![0u32; cost_scratch_len(w)];
    for (y, row) in cv.chunks_exact_mut(w * FEATURES).enumerate() {
        // Ragged tiles on purpose: the result must not depend on the tiling.
        for (i, tile) in row.chunks_mut(13 * FEATURES).enumerate() {
            if simd {
                cost_volume(left, right, w, y, i * 13, tile, &mut scratch);
            } else {
                cost_volume_reference(left, right, w, y, i * 13, tile, &mut scratch);
            }
        }
    }
    cv
}

#[test]
fn cost_volume_is_bit_exact() {
    for case in DETAILED {
        let Some(dir) = golden_case(case) else { continue };
        let golden = golden_f32(&dir, "cv");
        for simd in [true, false] {
            let ours = cost_volume_of(&dir, simd);
            let diff = ours.iter().zip(&golden).filter(|(a, b)| a.to_bits() != b.to_bits()).count();
            assert_eq!(diff, 0, "{case}: {diff} cost values differ (simd = {simd})");
        }
    }
}

#[test]
fn signature_layers_match() {
    let Some(model) = model() else { return };
    for case in DETAILED {
        let Some(dir) = golden_case(case) else { continue };
        let mut input = golden_f32(&dir, "cv");
        let pixels = input.len() / FEATURES;
        for name in ["enc0", "enc1", "enc2", "enc3"] {
            let layer = model.layer(name).unwrap();
            let golden = golden_f32(&dir, name);
            let (mut simd, mut reference) = (vec![0.0; pixels * layer.cout], vec![0.0; pixels * layer.cout]);
            conv1x1(&input, pixels, layer, Epilogue::Relu, &mut simd);
            conv1x1_reference(&input, pixels, layer, Epilogue::Relu, &mut reference);
            for (label, ours) in [("simd", &simd), ("reference", &reference)] {
                let err = relative_max_error(ours, &golden);
                assert!(err <= 1e-5, "{case}/{name} ({label}): relative error {err:e}");
            }
            // Each layer starts from the golden input, so errors do not compound here.
            input = golden;
        }
    }
}

/// Tolerance of a probed network tensor (see the module doc).
fn tolerance(name: &str) -> f32 {
    if name.starts_with("enc") || name.starts_with("cenc") { 1e-5 } else { 2e-4 }
}

#[test]
fn network_tensors_match() {
    for case in DETAILED {
        let Some(dir) = golden_case(case) else { continue };
        let (_, seen) = run_case(&dir, KernelSet::Simd);
        let mut names: Vec<String> =
            vec!["enc3".into(), "cenc".into(), "cenc1".into(), "cenc2".into(), "unet_in_padded".into()];
        for level in (1..=5).rev() {
            names.push(format!("u1u1_{level}"));
            names.push(format!("u2_{level}"));
        }
        for level in 2..=5 {
            names.push(format!("u4_{level}"));
            names.push(format!("u1u5_{level}"));
        }
        for name in &names {
            let golden = golden_f32(&dir, name);
            let err = relative_max_error(f32_of(&seen, name), &golden);
            eprintln!("{case}/{name}: relative max error {err:.2e}");
            assert!(err <= tolerance(name), "{case}/{name}: relative error {err:e}");
        }
        // The learned upsampling is probed after depth_to_space; the golden file is before it.
        for level in 2..=5 {
            let golden = read_npy(&dir.join(format!("u1u3_{level}.npy")));
            let (h, w, c4) = (golden.shape[0], golden.shape[1], golden.shape[2]);
            let g = golden.f32();
            let n = c4 / 4;
            let mut shuffled = vec![0.0; g.len()];
            for y in 0..h {
                for x in 0..w {
                    for co in 0..c4 {
                        let (q, c) = (co / n, co % n);
                        shuffled[((2 * y + q / 2) * 2 * w + 2 * x + q % 2) * n + c] = g[(y * w + x) * c4 + co];
                    }
                }
            }
            let err = relative_max_error(f32_of(&seen, &format!("u1u3_{level}")), &shuffled);
            assert!(err <= 2e-4, "{case}/u1u3_{level}: relative error {err:e}");
        }
        let err = max_abs_error(f32_of(&seen, "out_half"), &golden_f32(&dir, "out_half"));
        assert!(err <= PUBLISHED_HALF_RES_PX, "{case}/out_half: max |Δ| {err} px");
    }
}

#[test]
fn final_upsampling_matches_golden() {
    for case in DETAILED {
        let Some(dir) = golden_case(case) else { continue };
        let half = read_npy(&dir.join("out_half.npy"));
        let (h, w) = (half.shape[0], half.shape[1]);
        let half = half.f32();
        let mut up = vec![0.0; 4 * h * w];
        upsample_nearest_reference(&half, h, w, &mut up);
        assert_eq!(up, golden_f32(&dir, "up_nearest"), "{case}: nearest");
        upsample_bilinear_reference(&half, h, w, &mut up);
        assert_eq!(up, golden_f32(&dir, "up_bilinear"), "{case}: bilinear");
        let disp = read_npy(&dir.join("disp.npy"));
        let (height, width) = (disp.shape[0], disp.shape[1]);
        let mut ours = vec![0.0; height * width];
        fdscs_kernels::upsample::upsample_select_crop(&half, h, w, height, width, &mut ours, 0);
        assert_eq!(ours, disp.f32(), "{case}: selected and cropped from the golden half-res map");
    }
}

/// Checks a final disparity map against the tolerance of the module doc.
fn assert_disparity_close(case: &str, ours: &[f32], golden: &[f32]) {
    let p999 = quantile_abs_error(ours, golden, 0.999);
    assert!(p999 <= 0.002, "{case}: p99.9 |Δ| = {p999} px");
    let off: Vec<f32> = ours.iter().zip(golden).map(|(a, b)| (a - b).abs()).filter(|&d| d > 0.02).collect();
    let allowed = ((ours.len() as f64 * 1e-5).floor() as usize).max(1);
    assert!(off.len() <= allowed, "{case}: {} pixels off by > 0.02 px (allowed {allowed})", off.len());
    for d in off {
        assert!((0.5..1.5).contains(&d), "{case}: a pixel is off by {d} px, not a nearest/bilinear flip");
    }
}

#[test]
fn disparity_matches_on_every_case() {
    for case in ALL {
        let Some(dir) = golden_case(case) else { continue };
        let (disp, seen) = run_case(&dir, KernelSet::Simd);
        let err = max_abs_error(f32_of(&seen, "out_half"), &golden_f32(&dir, "out_half"));
        assert!(err <= PUBLISHED_HALF_RES_PX, "{case}: out_half max |Δ| {err} px");
        let golden = golden_f32(&dir, "disp");
        eprintln!(
            "{case}: out_half max |Δ| {err:.5} px, disp p99.9 |Δ| {:.6} px",
            quantile_abs_error(&disp, &golden, 0.999)
        );
        assert_disparity_close(case, &disp, &golden);
    }
}

#[test]
fn reference_kernels_match_on_small_cases() {
    for case in ["min_32x32", "narrow_40x101", "synth_37x261"] {
        let Some(dir) = golden_case(case) else { continue };
        let (disp, seen) = run_case(&dir, KernelSet::Reference);
        let err = max_abs_error(f32_of(&seen, "out_half"), &golden_f32(&dir, "out_half"));
        assert!(err <= PUBLISHED_HALF_RES_PX, "{case}: reference out_half max |Δ| {err} px");
        assert_disparity_close(case, &disp, &golden_f32(&dir, "disp"));
    }
}

/// The production path's own tensors: every map it holds whole (`infer_probed_streamed`
/// runs the bands and carried rows of `infer_into`) equals the whole-map probed run's
/// bit for bit — so the golden comparisons above, made on the probed run, hold for the
/// streamed stages too — and its output equals `infer_into`'s. Names that exist only
/// as bands in production (cenc, cenc1, u1u1_*, u4_*, u1u3_*) are absent from it.
#[test]
fn streamed_stages_equal_the_probed_ones_bit_for_bit() {
    for case in ALL {
        let Some(dir) = golden_case(case) else { continue };
        let (probed_out, probed) = run_case(&dir, KernelSet::Simd);
        let model = model().expect("weights");
        let (l, r) = pair(&dir);
        let mut engine =
            Engine::with_options(model, EngineOptions { threads: Some(2), ..EngineOptions::default() }).unwrap();
        let mut out = vec![0.0; l.width * l.height];
        let mut names = Vec::new();
        let mut mismatched = Vec::new();
        engine
            .infer_probed_streamed(&l.view(), &r.view(), &mut out, &mut |name, t| {
                let same = match (t, probed.get(name)) {
                    (Probe::F32(s), Some(Captured::F32(v))) => {
                        s.iter().map(|x| x.to_bits()).eq(v.iter().map(|x| x.to_bits()))
                    }
                    (Probe::U32(s), Some(Captured::U32(v))) => s == &v[..],
                    _ => false,
                };
                if !same {
                    mismatched.push(name.to_string());
                }
                names.push(name.to_string());
            })
            .unwrap();
        assert!(mismatched.is_empty(), "{case}: streamed stages differ from the probed ones: {mismatched:?}");
        for must in ["lrl", "census_l", "enc3", "cenc2", "u2_5", "u2_1", "u1u5_2", "u1u5_4", "out_half"] {
            assert!(names.iter().any(|n| n == must), "{case}: {must} not probed on the streamed path ({names:?})");
        }
        for band_only in ["cenc", "cenc1", "u1u1_5", "u4_5", "u1u3_5"] {
            assert!(!names.iter().any(|n| n == band_only), "{case}: {band_only} should exist only in bands");
        }
        let mut plain = vec![0.0; out.len()];
        engine.infer_into(&l.view(), &r.view(), &mut plain).unwrap();
        assert!(out.iter().map(|x| x.to_bits()).eq(plain.iter().map(|x| x.to_bits())), "{case}: output");
        assert!(out.iter().map(|x| x.to_bits()).eq(probed_out.iter().map(|x| x.to_bits())), "{case}: probed output");
    }
}
