//! Results do not depend on the thread count (rayon splits rows; each value is
//! computed by the same instructions), nor on how many frames an engine has run.

mod common;

use common::*;
use fdscs::{Engine, EngineOptions};

#[test]
fn results_are_bitwise_identical_for_1_2_and_3_threads() {
    let Some(model) = model() else { return };
    for case in ["synth_37x261", "motorcycle"] {
        let Some(dir) = golden_case(case) else { continue };
        let (l, r) = pair(&dir);
        let mut results = Vec::new();
        for threads in [1, 2, 3] {
            let mut engine =
                Engine::with_options(model.clone(), EngineOptions { threads: Some(threads), ..Default::default() })
                    .unwrap();
            let disp = engine.infer(&l.view(), &r.view()).unwrap();
            results.push(disp.iter().map(|v| v.to_bits()).collect::<Vec<u32>>());
        }
        assert!(results[0] == results[1] && results[1] == results[2], "{case}: thread count changed the output");
    }
}

#[test]
fn probing_does_not_change_the_result() {
    // Probing runs the streamed chains as one whole-map band; plain inference
    // streams bands of rows. Both must give the same bits.
    let Some(model) = model() else { return };
    for case in ["synth_61x285", "motorcycle"] {
        let Some(dir) = golden_case(case) else { continue };
        let (l, r) = pair(&dir);
        let mut engine = Engine::new(model.clone()).unwrap();
        let plain = engine.infer(&l.view(), &r.view()).unwrap();
        let mut probed = vec![0.0; plain.len()];
        let mut names = 0;
        engine.infer_probed(&l.view(), &r.view(), &mut probed, &mut |_, _| names += 1).unwrap();
        assert!(names >= 30, "{case}: only {names} tensors probed");
        assert!(
            plain.iter().zip(&probed).all(|(a, b)| a.to_bits() == b.to_bits()),
            "{case}: probing changed the output"
        );
    }
}

#[cfg(not(feature = "wgpu"))]
#[test]
fn asking_for_the_gpu_without_the_feature_is_a_typed_error() {
    let Some(model) = model() else { return };
    let opts = EngineOptions { backend: fdscs::Backend::Gpu, ..Default::default() };
    let e = Engine::with_options(model, opts).err().expect("no GPU without the feature");
    assert!(matches!(e, fdscs::Error::GpuNotCompiled), "{e}");
    assert!(e.to_string().contains("--features wgpu"));
}

#[test]
fn the_profile_counts_the_macs_of_the_layer_table() {
    // The stage table's MAC counts (what `fdscs bench` divides by) add up to
    // `layers::frame_macs` at odd sizes too, and a KITTI frame is 25.56 GMAC.
    let Some(model) = model() else { return };
    let mut engine = Engine::with_options(model, EngineOptions { threads: Some(2), ..Default::default() }).unwrap();
    for (width, height) in [(97, 45), (160, 64), (61, 285)] {
        let scene = fdscs::scene::render(width, height, &fdscs::scene::demo_layers(width, height));
        let view = |rgb| fdscs::Image { width, height, rgb };
        engine.infer(&view(&scene.left), &view(&scene.right)).unwrap();
        let counted: u64 = engine.last_profile().iter().map(|s| s.macs).sum();
        assert_eq!(counted, fdscs::layers::frame_macs(height, width), "{width}×{height}");
    }
    assert_eq!(fdscs::layers::frame_macs(375, 1242) / 10_000_000, 2556);
}
