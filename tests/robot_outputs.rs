//! Outputs for a robot that must know which pixels to trust: the left–right
//! check, on the demo's synthetic scene, whose occlusions are known exactly.

mod common;

use common::*;
use fdscs::scene::{demo_layers, occluded_in_right, render};
use fdscs::{Engine, EngineOptions, Image, LrCheck, Outputs, Probing};

// The demo's size: the network is trained on KITTI-like frames.
const WIDTH: usize = 1242;
const HEIGHT: usize = 375;

fn engine() -> Option<Engine> {
    Some(Engine::with_options(model()?, EngineOptions { threads: Some(2), ..Default::default() }).unwrap())
}

fn checked(engine: &mut Engine, left: &[u8], right: &[u8], threshold: f32) -> Vec<f32> {
    let view = |rgb| Image { width: WIDTH, height: HEIGHT, rgb };
    let mut out = vec![0.0; WIDTH * HEIGHT];
    let outputs = Outputs { disparity: &mut out, probe: Probing::Off, lr_check: Some(LrCheck { threshold }) };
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
        let outputs = Outputs { disparity: &mut out, probe: Probing::Off, lr_check: Some(LrCheck { threshold }) };
        let e = engine.run(&view(&scene.left), &view(&scene.right), outputs).unwrap_err();
        assert!(e.to_string().contains("threshold"), "{e}");
    }
}
