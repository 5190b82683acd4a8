//! `Precision::Fast`, the fastest low-precision tier this CPU has (AMX: enc0
//! on AMX-INT8, the other convolutions on AMX-BF16; AVX512-VNNI, AVX-VNNI,
//! AVX2: the same int8 enc0 on 16-bit pairs, then enc1…enc3 on the pair
//! kernel with each pixel quantised on its own step, the 3×3 layers in fp32
//! Winograd F(4×4, 3×3), fp32 elsewhere;
//! AVX512-BF16: that signature and bf16 Winograd 3×3 layers): accuracy against
//! the fp32 path and the ground truth, determinism, `FDSCS_ISA` and the
//! fallbacks, that the int8 tiers agree bit for bit, and that the AMX tiles
//! agree with their emulation.
//!
//! On a CPU without any tier the accuracy test runs the AMX tier's references
//! (`KernelSet::Reference`: the same quantisation and bf16 rounding, emulated in
//! scalar code), so the arithmetic model is checked on every machine; the tests
//! that need a tier's SIMD kernels say so on stderr and pass (under `CI=true` a
//! CPU whose CPUID lists the tier fails instead).

mod common;

use common::*;
use fdscs::eval::{Counts, Sample, discover, load_truth, score};
use fdscs::{Backend, Engine, EngineOptions, Error, Isa, KernelSet, Model, Precision, Probe};
use std::process::Command;

fn amx() -> bool {
    let ok = fdscs_kernels::amx::available();
    if !ok {
        skip_cpu_feature("AMX", cpu_has_amx(), "the fast path's tiles cannot run (the emulation is tested instead)");
    }
    ok
}

/// The tier `Precision::Fast` picks here with the SIMD kernels, if there is one.
fn simd_tier() -> Option<Isa> {
    let tier = Isa::ALL.into_iter().find(|&t| t != Isa::Fp32 && t.available());
    if tier.is_none() {
        skip_cpu_feature("AVX2", cpu_has_isa("avx2"), "no low-precision tier runs here");
    }
    tier
}

/// The int8 tiers without AMX that this CPU runs (AArch64's among them);
/// each one the CPU lists but that cannot run is a visible skip (a failure
/// under CI).
fn int8_tiers() -> Vec<Isa> {
    [Isa::Avx2, Isa::AvxVnni, Isa::Avx512Vnni, Isa::NeonDot]
        .into_iter()
        .filter(|&t| {
            let ok = t.available();
            if !ok {
                skip_cpu_feature(t.name(), cpu_has_isa(t.name()), "its int8 tier cannot run here");
            }
            ok
        })
        .collect()
}

fn engine(model: &Model, precision: Precision, kernels: KernelSet, threads: usize) -> Engine {
    let options = EngineOptions { precision, kernels, threads: Some(threads), ..Default::default() };
    let engine = Engine::with_options(model.clone(), options).unwrap();
    assert_eq!(engine.precision(), precision, "{:?}", engine.notice());
    engine
}

/// The fast engine: the best tier this CPU runs, else the AMX tier's scalar emulation.
fn fast_engine(model: &Model) -> Engine {
    let kernels = if simd_tier().is_some() { KernelSet::Simd } else { KernelSet::Reference };
    engine(model, Precision::Fast, kernels, 2)
}

fn tier_engine(model: &Model, tier: Isa, kernels: KernelSet) -> Engine {
    let options = EngineOptions { precision: Precision::Fast, kernels, isa: Some(tier), ..Default::default() };
    let engine = Engine::with_options(model.clone(), options).unwrap();
    assert!(engine.notice().is_none(), "{tier:?}: {:?}", engine.notice());
    engine
}

fn infer(engine: &mut Engine, sample: &Sample) -> Vec<f32> {
    let l = fdscs::io::load_rgb(&sample.left).unwrap();
    let r = fdscs::io::load_rgb(&sample.right).unwrap();
    engine.infer(&l.view(), &r.view()).unwrap()
}

/// Percentage of pixels whose disparity moved by more than 3 px.
fn moved_percent(a: &[f32], b: &[f32]) -> f64 {
    let moved = a.iter().zip(b).filter(|(x, y)| (*x - *y).abs() > 3.0).count();
    100.0 * moved as f64 / a.len() as f64
}

/// The fast engines whose accuracy the shared pairs check: the best tier this
/// CPU runs (else the AMX tier's scalar emulation), and `avx512-bf16` where
/// the CPU has it (ranked below `avx512-vnni`, it runs only when asked for).
fn fast_engines(model: &Model) -> Vec<Engine> {
    let mut engines = vec![fast_engine(model)];
    if Isa::Avx512Bf16.available() && simd_tier() != Some(Isa::Avx512Bf16) {
        engines.push(tier_engine(model, Isa::Avx512Bf16, KernelSet::Simd));
    }
    engines
}

/// Issue acceptance on the KITTI pairs: D1 within +0.05 pp of fp32, EPE within
/// +0.03 px, fewer than 0.5 % of pixels moving by more than 3 px; for each
/// of [`fast_engines`].
#[test]
fn fast_path_keeps_kitti_accuracy() {
    let Some(model) = model() else { return };
    let mut exact = Engine::new(model.clone()).unwrap();
    for mut fast in fast_engines(&model) {
        for set in ["kitti2015", "kitti2012"] {
            let Some(dir) = require(shared_dir().join("data").join(set)) else { return };
            for sample in discover(&dir).unwrap() {
                let truth = load_truth(&sample).unwrap();
                let (e, f) = (infer(&mut exact, &sample), infer(&mut fast, &sample));
                let (se, sf) = (score(&e, &truth).all, score(&f, &truth).all);
                let moved = moved_percent(&f, &e);
                let tier = fast.tier();
                eprintln!(
                    "{set}/{}: fp32 EPE {:.3} D1 {:.3} | fast ({tier}) EPE {:.3} D1 {:.3} | moved >3px {moved:.3} %",
                    sample.name,
                    se.epe(),
                    se.d1(),
                    sf.epe(),
                    sf.d1()
                );
                assert!(sf.d1() <= se.d1() + 0.05, "{set} ({tier}): D1 {} vs fp32 {}", sf.d1(), se.d1());
                assert!(sf.epe() <= se.epe() + 0.03, "{set} ({tier}): EPE {} vs fp32 {}", sf.epe(), se.epe());
                assert!(moved < 0.5, "{set} ({tier}): {moved} % of pixels moved by > 3 px");
            }
        }
    }
}

/// Middlebury, every pair in `../shared/data`: D1 within ±0.3 pp of fp32 per
/// pair on the int8 tiers (docs/PERFORMANCE.md publishes each pair), within
/// +0.5 pp per pair and pooled on AMX (its Tsukuba moves −0.32 pp: bf16
/// layers), for each of [`fast_engines`]. Tsukuba, the network's worst case,
/// is the tight one (plain-rounded int8 Hamming weights in enc0 moved it by
/// more than a point; error-diffused ones do not). The emulation is too slow
/// for these sizes, so this needs a tier's SIMD kernels.
#[test]
fn fast_path_keeps_middlebury_accuracy() {
    let Some(model) = model() else { return };
    if simd_tier().is_none() {
        return;
    }
    let mut exact = Engine::new(model.clone()).unwrap();
    for mut fast in fast_engines(&model) {
        let tier = fast.tier();
        let (mut pooled_exact, mut pooled_fast) = (Counts::default(), Counts::default());
        for set in ["middlebury2001", "middlebury2003", "middlebury2014"] {
            let Some(dir) = require(shared_dir().join("data").join(set)) else { return };
            for sample in discover(&dir).unwrap() {
                let truth = load_truth(&sample).unwrap();
                let (e, f) = (infer(&mut exact, &sample), infer(&mut fast, &sample));
                let (se, sf) = (score(&e, &truth).all, score(&f, &truth).all);
                eprintln!("{set}/{}: D1 fp32 {:.3} fast ({tier}) {:.3}", sample.name, se.d1(), sf.d1());
                let within =
                    if tier == Isa::Amx.name() { sf.d1() <= se.d1() + 0.5 } else { (sf.d1() - se.d1()).abs() <= 0.3 };
                assert!(within, "{set}/{} ({tier}): D1 {} vs fp32 {}", sample.name, sf.d1(), se.d1());
                pooled_exact.add(&se);
                pooled_fast.add(&sf);
            }
        }
        let (e, f) = (pooled_exact.d1(), pooled_fast.d1());
        eprintln!("Middlebury pooled: D1 fp32 {e:.3} fast ({tier}) {f:.3}");
        assert!(f <= e + 0.5, "pooled Middlebury D1 {f} vs fp32 {e} ({tier})");
    }
}

#[test]
fn fast_path_is_bitwise_independent_of_threads_and_probing() {
    let Some(model) = model() else { return };
    if simd_tier().is_none() {
        return;
    }
    assert_independent_of_threads_and_probing(&model, None);
}

/// The int8 tiers' 3×3 layers compute 4×4 tiles of outputs (Winograd
/// F(4×4, 3×3)), so their bands and chunks start on tile rows: the output
/// must not change with the thread count (other chunk bounds), nor with
/// probing (whole maps), at sizes whose maps are not whole tiles.
#[test]
fn int8_tiers_are_bitwise_independent_of_threads_and_probing() {
    let Some(model) = model() else { return };
    for tier in int8_tiers() {
        assert_independent_of_threads_and_probing(&model, Some(tier));
    }
}

/// `Precision::Fast` on `isa` (`None`: the best tier here) gives the same
/// bits with 1, 2 and 3 threads and probed (whole maps). min_32x32: maps so
/// narrow that the up paths' staged links fall back to fp32 rows.
fn assert_independent_of_threads_and_probing(model: &Model, isa: Option<Isa>) {
    let bits = |d: &[f32]| d.iter().map(|v| v.to_bits()).collect::<Vec<u32>>();
    let with = |threads: usize| {
        let options = EngineOptions { precision: Precision::Fast, isa, threads: Some(threads), ..Default::default() };
        let e = Engine::with_options(model.clone(), options).unwrap();
        assert_eq!(e.precision(), Precision::Fast, "{:?}", e.notice());
        if let Some(tier) = isa {
            assert_eq!(e.tier(), tier.name());
        }
        e
    };
    for case in ["synth_37x261", "synth_61x285", "min_32x32"] {
        let Some(dir) = golden_case(case) else { continue };
        let (l, r) = pair(&dir);
        let tier = with(1).tier();
        let runs: Vec<Vec<u32>> = [1, 2, 3].map(|t| bits(&with(t).infer(&l.view(), &r.view()).unwrap())).into();
        assert!(runs[0] == runs[1] && runs[1] == runs[2], "{tier}/{case}: thread count changed the fast output");
        let mut probed = vec![0.0; l.width * l.height];
        with(2).infer_probed(&l.view(), &r.view(), &mut probed, &mut |_, _| {}).unwrap();
        assert_eq!(bits(&probed), runs[0], "{tier}/{case}: probing changed the fast output");
    }
}

/// The engine on tiles is closer to the engine on the emulating references
/// than to fp32: they differ only in the tile unit's internal summation order,
/// while fp32 differs by the bf16 and int8 roundings. Compared on the probed
/// maps of the signature, context and U-Net head (measured: 1e-7…1e-6 from the
/// emulation, 1e-2…4e-4 from fp32, mean |Δ|). Deeper in, max-pool choices and
/// ReLU edges make both differences chaotic (u1u5_5: 0.015 vs 0.022), and the
/// final disparity now tracks fp32 too closely for a margin.
#[test]
fn fast_tiles_track_their_emulation_through_the_network() {
    let Some(model) = model() else { return };
    if !amx() {
        return;
    }
    let Some(dir) = golden_case("synth_61x285") else { return };
    let (l, r) = pair(&dir);
    let maps = |precision, kernels| {
        let mut e = engine(&model, precision, kernels, 2);
        let mut seen = std::collections::HashMap::new();
        let mut out = vec![0.0; l.width * l.height];
        e.infer_probed(&l.view(), &r.view(), &mut out, &mut |name, t| {
            if let (true, Probe::F32(v)) = (["enc3", "cenc2", "u2_5", "u1u5_5"].contains(&name), t) {
                seen.insert(name.to_string(), v.to_vec());
            }
        })
        .unwrap();
        seen
    };
    let tiles = maps(Precision::Fast, KernelSet::Simd);
    let emulated = maps(Precision::Fast, KernelSet::Reference);
    let exact = maps(Precision::Exact, KernelSet::Simd);
    for name in ["enc3", "cenc2", "u2_5"] {
        let (t, e, x) = (&tiles[name], &emulated[name], &exact[name]);
        // Means, not medians: most ReLU outputs are zero in all three.
        let mean_abs =
            |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(a, b)| (a - b).abs() as f64).sum::<f64>() / a.len() as f64;
        let (to_emulation, to_fp32) = (mean_abs(t, e), mean_abs(t, x));
        eprintln!("{name}: mean |tiles − emulation| {to_emulation:e}, |tiles − fp32| {to_fp32:e}");
        assert!(to_emulation <= 0.01 * to_fp32, "{name}: {to_emulation} from the emulation, {to_fp32} from fp32");
    }
    assert!(tiles["u1u5_5"] != exact["u1u5_5"], "the fast path ran the fp32 kernels");
}

#[test]
fn fast_on_the_gpu_backend_is_a_typed_error() {
    let Some(model) = model() else { return };
    let options = EngineOptions { precision: Precision::Fast, backend: Backend::Gpu, ..Default::default() };
    match Engine::with_options(model, options) {
        Err(Error::InvalidArgument(m)) => assert!(m.contains("CPU"), "{m}"),
        Err(Error::GpuNotCompiled) if cfg!(not(feature = "wgpu")) => {}
        other => panic!("expected a typed error, got {:?}", other.err()),
    }
}

/// Capped to fp32 (`FDSCS_ISA=fp32`), `--precision fast` runs fp32, says so
/// in one line, and writes exactly the fp32 result.
#[test]
fn fast_capped_to_fp32_is_the_fp32_path() {
    let (Some(dir), Some(weights)) = (golden_case("synth_37x261"), weights_path()) else { return };
    let out = std::env::temp_dir().join(format!("fdscs-fallback-{}", std::process::id()));
    std::fs::create_dir_all(&out).unwrap();
    let run = |precision: &str, file: &str| {
        Command::new(env!("CARGO_BIN_EXE_fdscs"))
            .args(["run"])
            .arg(dir.join("left.png"))
            .arg(dir.join("right.png"))
            .arg("-o")
            .arg(out.join(format!("{file}.png")))
            .arg("--pfm")
            .arg(out.join(format!("{file}.pfm")))
            .arg("--weights")
            .arg(&weights)
            .args(["--precision", precision])
            .env(fdscs::ISA_ENV, "fp32")
            .output()
            .unwrap()
    };
    let fast = run("fast", "fast");
    let exact = run("exact", "exact");
    assert!(fast.status.success() && exact.status.success());
    let notice = String::from_utf8_lossy(&fast.stderr);
    assert_eq!(notice.lines().filter(|l| l.starts_with("note: ") && l.contains("fp32")).count(), 1, "{notice}");
    assert!(!String::from_utf8_lossy(&exact.stderr).contains("fp32"), "no notice when fp32 was asked for");
    let read = |f: &str| std::fs::read(out.join(f)).unwrap();
    assert_eq!(read("fast.pfm"), read("exact.pfm"), "the fallback is the fp32 path");
    let bad = Command::new(env!("CARGO_BIN_EXE_fdscs"))
        .args(["bench", "--synthetic", "64x48", "--precision", "half"])
        .arg("--weights")
        .arg(&weights)
        .output()
        .unwrap();
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("possible values: exact, fast"));
}

/// Tiny and odd sizes (the U-Net's coarsest levels are 1–2 pixels wide, bands
/// are shorter than the fast path's bands): finite output that tracks fp32.
/// Measured medians 0.008–0.05 px on the larger two (bound 0.1); on 32×32, a
/// chaotic case (1024 pixels, borders everywhere, 16×16 at half resolution
/// so that every pixel's disparities run past the image), 0.04–0.17 px on
/// AMX depending on the calibration scene's size (0.10 with the shipped one),
/// 0.14 px on `avx512-bf16` and 0.32 on the int8 tiers with enc1…enc3 on
/// bytes (0.19 with 16-bit pairs): bound 0.4.
#[test]
fn fast_path_tracks_fp32_on_tiny_and_odd_sizes() {
    let Some(model) = model() else { return };
    if simd_tier().is_none() {
        return;
    }
    let mut fast = engine(&model, Precision::Fast, KernelSet::Simd, 2);
    let mut exact = Engine::new(model.clone()).unwrap();
    for case in ["min_32x32", "narrow_40x101", "synth_37x261"] {
        let Some(dir) = golden_case(case) else { continue };
        let (l, r) = pair(&dir);
        let (f, e) = (fast.infer(&l.view(), &r.view()).unwrap(), exact.infer(&l.view(), &r.view()).unwrap());
        assert!(f.iter().all(|v| v.is_finite() && *v >= 0.0), "{case}: non-finite fast output");
        let median = quantile_abs_error(&f, &e, 0.5);
        eprintln!("{case}: median |fast − fp32| {median} px");
        let bound = if case == "min_32x32" { 0.4 } else { 0.1 };
        assert!(median < bound, "{case}: median difference {median} px (bound {bound})");
    }
}

/// Every way the up paths' merge-input links can be laid out: sizes whose
/// padded maps are 16, 32, 48 and 64 pixels wide or tall, where narrow levels'
/// staged rows (padded to 32 pixels) do not fit their band scratch and fall
/// back to fp32 rows — level 5 too, with its bf16 skip map widened. Each runs,
/// and equals the probing run (whole fp32 maps, no staged links) bit for bit.
#[test]
fn fast_path_links_agree_with_probing_at_small_sizes() {
    let Some(model) = model() else { return };
    if simd_tier().is_none() {
        return;
    }
    let bits = |d: &[f32]| d.iter().map(|v| v.to_bits()).collect::<Vec<u32>>();
    for (width, height) in [(32, 32), (33, 33), (79, 40), (40, 79), (97, 33), (128, 64)] {
        let image = |k: u64| -> Vec<u8> {
            (0..width * height * 3).map(|i| ((i as u64 * 2654435761) >> (8 + k)) as u8).collect()
        };
        let (l, r) = (image(0), image(3));
        let (l, r) = (fdscs::Image { width, height, rgb: &l }, fdscs::Image { width, height, rgb: &r });
        let mut e = engine(&model, Precision::Fast, KernelSet::Simd, 2);
        let plain = e.infer(&l, &r).unwrap();
        let mut probed = vec![0.0; width * height];
        e.infer_probed(&l, &r, &mut probed, &mut |_, _| {}).unwrap();
        assert!(plain.iter().all(|v| v.is_finite()), "{width}x{height}: finite");
        assert_eq!(bits(&plain), bits(&probed), "{width}x{height}: staged links vs probing");
    }
}

/// `FDSCS_ISA`: an unknown name is one `error:` line naming the variable; a
/// tier this CPU lacks runs the best one below it with one `note:` saying
/// which; each tier it has runs when asked (`bench --json` names it as
/// "isa"); `FDSCS_NO_AMX=1` keeps the tier off AMX.
#[test]
fn fdscs_isa_caps_the_tier_and_says_which_ran() {
    let Some(weights) = weights_path() else { return };
    let bench = |env: &[(&str, &str)]| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_fdscs"));
        c.args(["bench", "--synthetic", "64x48", "--runs", "1", "--json", "--precision", "fast", "--weights"]);
        c.arg(&weights).env_remove(fdscs::ISA_ENV).env_remove(fdscs_kernels::amx::DISABLE_ENV);
        for (k, v) in env {
            c.env(k, v);
        }
        let out = c.output().unwrap();
        (out.status.success(), String::from_utf8_lossy(&out.stdout).into_owned(), stderr(&out))
    };
    let isa_of = |json: &str| json.split("\"isa\":\"").nth(1).and_then(|r| r.split('"').next()).map(str::to_string);
    let (ok, _, err) = bench(&[(fdscs::ISA_ENV, "avx9")]);
    assert!(!ok && err.lines().filter(|l| l.starts_with("error: ")).count() == 1, "{err}");
    assert!(err.contains("FDSCS_ISA") && err.contains("avx9"), "{err}");
    #[cfg(unix)]
    {
        // A value that is not UTF-8: the same one error line.
        use std::os::unix::ffi::OsStrExt;
        let out = Command::new(env!("CARGO_BIN_EXE_fdscs"))
            .args(["bench", "--synthetic", "64x48", "--runs", "1", "--weights"])
            .arg(&weights)
            .env(fdscs::ISA_ENV, std::ffi::OsStr::from_bytes(b"avx\xff"))
            .output()
            .unwrap();
        let err = stderr(&out);
        assert!(!out.status.success() && err.lines().filter(|l| l.starts_with("error: ")).count() == 1, "{err}");
        assert!(err.contains("FDSCS_ISA"), "{err}");
    }
    let best = Isa::ALL.into_iter().find(|t| t.available()).unwrap();
    let (ok, json, err) = bench(&[]);
    assert!(ok, "{err}");
    assert_eq!(isa_of(&json).as_deref(), Some(best.name()), "{json}");
    assert!(json.contains("\"precision\":\"fast\"") == (best != Isa::Fp32), "{json}");
    for tier in Isa::ALL {
        let (ok, json, err) = bench(&[(fdscs::ISA_ENV, tier.name())]);
        assert!(ok, "{err}");
        let ran = Isa::ALL.into_iter().find(|&t| t <= tier && t.available()).unwrap();
        assert_eq!(isa_of(&json).as_deref(), Some(ran.name()), "FDSCS_ISA={}: {json}", tier.name());
        let notes: Vec<&str> = err.lines().filter(|l| l.starts_with("note: ")).collect();
        if ran != tier || ran == Isa::Fp32 {
            assert!(notes.len() == 1 && notes[0].contains(ran.name()), "FDSCS_ISA={}: {err}", tier.name());
        } else {
            assert!(notes.is_empty(), "FDSCS_ISA={}: {err}", tier.name());
        }
    }
    let (ok, json, err) = bench(&[(fdscs_kernels::amx::DISABLE_ENV, "1")]);
    assert!(ok && isa_of(&json).as_deref() != Some("amx"), "{json} {err}");
    // `run -v` names the tier that ran.
    let Some(dir) = golden_case("synth_37x261") else { return };
    let out = std::env::temp_dir().join(format!("fdscs-tier-{}.png", std::process::id()));
    let run = Command::new(env!("CARGO_BIN_EXE_fdscs"))
        .arg("run")
        .arg(dir.join("left.png"))
        .arg(dir.join("right.png"))
        .arg("-o")
        .arg(&out)
        .args(["-v", "--precision", "fast", "--weights"])
        .arg(&weights)
        .env_remove(fdscs::ISA_ENV)
        .env_remove(fdscs_kernels::amx::DISABLE_ENV)
        .output()
        .unwrap();
    let _ = std::fs::remove_file(&out);
    let err = stderr(&run);
    assert!(run.status.success() && err.contains(&format!("running the {} tier", best.name())), "{err}");
}

/// Integers are exact, so the int8 tiers without AMX give the same bits
/// whichever ISA sums them; their signature (enc3) is their references'
/// (`KernelSet::Reference`, which sums every cost, where the kernels skip the
/// clamped disparities of pixels `x < 127`: most of this image's), and the
/// references' disparity (the direct fp32 convolutions, not Winograd)
/// stays within rounding.
#[test]
fn int8_tiers_agree_bit_for_bit() {
    let Some(model) = model() else { return };
    let tiers = int8_tiers();
    let Some(dir) = golden_case("synth_37x261") else { return };
    let (l, r) = pair(&dir);
    let bits = |d: &[f32]| d.iter().map(|v| v.to_bits()).collect::<Vec<u32>>();
    let run = |tier, kernels| {
        let mut signature = Vec::new();
        let mut out = vec![0.0; l.width * l.height];
        let mut e = tier_engine(&model, tier, kernels);
        e.infer_probed(&l.view(), &r.view(), &mut out, &mut |name, t| {
            if let ("enc3", Probe::F32(v)) = (name, t) {
                signature = v.to_vec();
            }
        })
        .unwrap();
        (e.tier().to_string(), signature, out)
    };
    let (_, reference_signature, reference) = run(Isa::Avx2, KernelSet::Reference);
    let mut first: Option<Vec<u32>> = None;
    for tier in tiers {
        let (name, signature, out) = run(tier, KernelSet::Simd);
        assert_eq!(name, tier.name());
        assert!(
            !signature.is_empty() && bits(&signature) == bits(&reference_signature),
            "{}: the signature differs from its reference's",
            tier.name()
        );
        let median = quantile_abs_error(&out, &reference, 0.5);
        let worst = quantile_abs_error(&out, &reference, 1.0);
        eprintln!("{}: |SIMD − reference| median {median:e}, max {worst:e} px", tier.name());
        assert!(median < 1e-3 && worst < 0.05, "{}: median {median}, max {worst} px from its reference", tier.name());
        match &first {
            None => first = Some(bits(&out)),
            Some(f) => assert!(*f == bits(&out), "{} differs from the first int8 tier", tier.name()),
        }
    }
}

/// The `avx512-bf16` tier runs its own 3×3 layers (its output differs from
/// `avx512-vnni`'s, whose signature it shares) and its references
/// (`KernelSet::Reference`) compute the same bits through the context layers
/// (int8 signature, bf16 F(2, 3) `cenc`…`cenc2`, every kernel bit-exact with
/// its reference); past them the fp32 references of the learned upsampling
/// and `out` sum in another order, an ulp that can flip a bf16 rounding
/// (2⁻⁹ of a value), so the disparity is compared by its median.
#[test]
fn bf16_tier_runs_its_kernels_and_tracks_its_reference() {
    let Some(model) = model() else { return };
    if !Isa::Avx512Bf16.available() {
        skip_cpu_feature("avx512-bf16", cpu_has_isa("avx512-bf16"), "its bf16 Winograd tier cannot run here");
        return;
    }
    let Some(dir) = golden_case("synth_37x261") else { return };
    let (l, r) = pair(&dir);
    let run = |tier, kernels| {
        let mut context = Vec::new();
        let mut out = vec![0.0; l.width * l.height];
        tier_engine(&model, tier, kernels)
            .infer_probed(&l.view(), &r.view(), &mut out, &mut |name, t| {
                if let ("cenc2", Probe::F32(v)) = (name, t) {
                    context = v.to_vec();
                }
            })
            .unwrap();
        (context, out)
    };
    let (simd, reference) = (run(Isa::Avx512Bf16, KernelSet::Simd), run(Isa::Avx512Bf16, KernelSet::Reference));
    let bits = |d: &[f32]| d.iter().map(|v| v.to_bits()).collect::<Vec<u32>>();
    assert!(!simd.0.is_empty() && bits(&simd.0) == bits(&reference.0), "cenc2: SIMD and reference differ");
    let median = quantile_abs_error(&simd.1, &reference.1, 0.5);
    eprintln!("avx512-bf16: |SIMD − reference| median {median:e} px");
    assert!(median < 1e-3, "median {median} px from its reference");
    let int8 = run(Isa::Avx512Vnni, KernelSet::Simd);
    assert!(bits(&int8.0) != bits(&simd.0), "the bf16 tier ran the fp32 3×3 kernels");
}

/// The memory budget: a KITTI frame peaks at no more than 64 MB of
/// RSS in the command, on the fast path and the exact one (measured 61.2–61.7
/// and 51.0 MB on Zen 4, PERFORMANCE.md session 20; `VmHWM`: a Linux figure,
/// so a Linux test).
#[cfg(target_os = "linux")]
#[test]
fn a_kitti_frame_stays_within_the_memory_budget() {
    let Some(weights) = weights_path() else { return };
    let Some(dir) = require(shared_dir().join("data/kitti2015/000000")) else { return };
    for precision in ["fast", "exact"] {
        let out = fdscs()
            .arg("bench")
            .arg(dir.join("left.png"))
            .arg(dir.join("right.png"))
            .args(["--runs", "1", "--threads", "2", "--json", "--precision", precision, "--weights"])
            .arg(&weights)
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", stderr(&out));
        let json = String::from_utf8_lossy(&out.stdout);
        let rss: f64 = json
            .split("\"peak_rss_mb\":")
            .nth(1)
            .and_then(|r| r.split([',', '}']).next())
            .and_then(|v| v.parse().ok())
            .expect("bench --json reports peak_rss_mb");
        assert!(rss > 1.0 && rss <= 64.0, "{precision}: peak RSS {rss} MB, the budget is 64 MB");
    }
}
