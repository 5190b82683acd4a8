//! Outputs for a robot that must know which pixels to trust: the left–right
//! check, on the demo's synthetic scene, whose occlusions are known exactly.

mod common;

use common::*;
use fdscs::scene::{demo_layers, epe_and_bad, occluded_in_right, render};
use fdscs::{Engine, EngineOptions, Image, LrCheck, Outputs};

// The demo's size: the network is trained on KITTI-like frames.
const WIDTH: usize = 1242;
const HEIGHT: usize = 375;

fn engine() -> Option<Engine> {
    Some(Engine::with_options(model()?, EngineOptions { threads: Some(2), ..Default::default() }).unwrap())
}

fn checked(engine: &mut Engine, left: &[u8], right: &[u8], threshold: f32) -> Vec<f32> {
    let view = |rgb| Image { width: WIDTH, height: HEIGHT, rgb };
    let mut out = vec![0.0; WIDTH * HEIGHT];
    let outputs = Outputs { lr_check: Some(LrCheck { threshold }), ..Outputs::disparity(&mut out) };
    engine.run(&view(left), &view(right), outputs).unwrap();
    out
}

#[test]
fn the_lr_check_marks_the_occluded_strips_and_keeps_the_visible_surfaces() {
    let Some(mut engine) = engine() else { return };
    let layers = demo_layers(WIDTH, HEIGHT);
    let scene = render(WIDTH, HEIGHT, &layers);
    let occluded = occluded_in_right(WIDTH, HEIGHT, &layers);
    let out = checked(&mut engine, &scene.left, &scene.right, 1.0);
    let (mut occ, mut occ_invalid, mut vis, mut vis_valid) = (0, 0, 0, 0);
    for (i, &d) in out.iter().enumerate() {
        if occluded[i] {
            occ += 1;
            occ_invalid += usize::from(d.is_infinite());
        } else {
            vis += 1;
            vis_valid += usize::from(d.is_finite());
        }
    }
    let (occ_share, vis_share) = (occ_invalid as f64 / occ as f64, vis_valid as f64 / vis as f64);
    eprintln!(
        "occluded {occ} px, {:.1} % invalid; visible {vis} px, {:.1} % valid",
        100.0 * occ_share,
        100.0 * vis_share
    );
    assert!(occ > 20_000, "the scene has occluded strips ({occ} px)");
    assert!(occ_share >= 0.88, "occluded pixels marked invalid: {:.1} %", 100.0 * occ_share);
    assert!(vis_share >= 0.90, "visible pixels kept: {:.1} %", 100.0 * vis_share);
    // Invalid pixels are +inf; valid ones are the plain output's values, bit for bit.
    let plain = engine
        .infer(
            &Image { width: WIDTH, height: HEIGHT, rgb: &scene.left },
            &Image { width: WIDTH, height: HEIGHT, rgb: &scene.right },
        )
        .unwrap();
    for (c, p) in out.iter().zip(&plain) {
        assert!(*c == f32::INFINITY || c.to_bits() == p.to_bits());
    }
}

#[test]
fn a_looser_threshold_keeps_more_pixels_and_a_huge_one_keeps_all_matched_pixels() {
    let Some(mut engine) = engine() else { return };
    let scene = render(WIDTH, HEIGHT, &demo_layers(WIDTH, HEIGHT));
    let mut invalid = |t| checked(&mut engine, &scene.left, &scene.right, t).iter().filter(|d| d.is_infinite()).count();
    let (tight, loose, huge) = (invalid(0.5), invalid(3.0), invalid(1e6));
    assert!(tight > loose && loose > huge, "{tight} > {loose} > {huge}");
    // With any threshold, only pixels whose match falls outside the right image stay invalid.
    assert!(huge < WIDTH * HEIGHT / 20, "{huge}");
}

#[test]
fn a_bad_threshold_is_an_error() {
    let Some(mut engine) = engine() else { return };
    let scene = render(WIDTH, HEIGHT, &demo_layers(WIDTH, HEIGHT));
    let view = |rgb| Image { width: WIDTH, height: HEIGHT, rgb };
    for threshold in [0.0, -1.0, f32::NAN] {
        let mut out = vec![0.0; WIDTH * HEIGHT];
        let outputs = Outputs { lr_check: Some(LrCheck { threshold }), ..Outputs::disparity(&mut out) };
        let e = engine.run(&view(&scene.left), &view(&scene.right), outputs).unwrap_err();
        assert!(e.to_string().contains("threshold"), "{e}");
    }
}

/// The demo's layout beyond the network's 256 px: the wall at 300 px, the
/// boxes at 320 to 400 (`shrink` divides every disparity).
fn deep_layers(width: usize, height: usize, shrink: usize) -> Vec<fdscs::scene::Layer> {
    let disparities = [300, 320, 345, 370, 400];
    demo_layers(width, height)
        .into_iter()
        .zip(disparities)
        .map(|(l, d)| fdscs::scene::Layer { disparity: d / shrink, ..l })
        .collect()
}

#[test]
fn max_disparity_beyond_256_gives_the_errors_of_the_scene_at_half_size() {
    let Some(mut engine) = engine() else { return };
    let (w, h) = (WIDTH, HEIGHT);
    let full = render(w, h, &deep_layers(w, h, 1));
    let half = render(w / 2, h / 2, &deep_layers(w / 2, h / 2, 2));
    let view = |rgb, width, height| Image { width, height, rgb };
    let at_half = engine.infer(&view(&half.left, w / 2, h / 2), &view(&half.right, w / 2, h / 2)).unwrap();
    let plain = engine.infer(&view(&full.left, w, h), &view(&full.right, w, h)).unwrap();
    let mut deep = vec![0.0; w * h];
    let outputs = Outputs { max_disparity: Some(400.0), ..Outputs::disparity(&mut deep) };
    engine.run(&view(&full.left, w, h), &view(&full.right, w, h), outputs).unwrap();
    // Errors at full size are twice those at half size for the same matches.
    let (epe_half, bad_half) = epe_and_bad(&at_half, &half.truth, w / 2, 3.0);
    let (epe_deep, bad_deep) = epe_and_bad(&deep, &full.truth, w, 6.0);
    let (epe_plain, _) = epe_and_bad(&plain, &full.truth, w, 6.0);
    eprintln!(
        "half {epe_half:.2} px ({bad_half:.1} %), --max-disparity {epe_deep:.2} px ({bad_deep:.1} %), plain {epe_plain:.2} px"
    );
    assert!(epe_deep <= 1.5 * 2.0 * epe_half, "EPE {epe_deep} against 2 × {epe_half}");
    // The half-size render is not the box-filtered full one (its texture is
    // drawn at half size), so the shares differ more than the mean: within 20 points.
    assert!(bad_deep <= bad_half + 20.0, "bad share {bad_deep} % against {bad_half} %");
    assert!(epe_plain > 3.0 * epe_deep, "without it the network cannot reach these disparities ({epe_plain})");
    // Within range, nothing changes.
    let mut same = vec![0.0; w * h];
    let outputs = Outputs { max_disparity: Some(256.0), ..Outputs::disparity(&mut same) };
    engine.run(&view(&full.left, w, h), &view(&full.right, w, h), outputs).unwrap();
    assert!(same.iter().zip(&plain).all(|(a, b)| a.to_bits() == b.to_bits()));
    // A factor that leaves under 32 px a side is an error.
    let mut out = vec![0.0; w * h];
    let outputs = Outputs { max_disparity: Some(5000.0), ..Outputs::disparity(&mut out) };
    let e = engine.run(&view(&full.left, w, h), &view(&full.right, w, h), outputs).unwrap_err();
    assert!(e.to_string().contains("under 32 px"), "{e}");
}
