//! The one-pass confidence map (docs/model.md §11): what it ranks, against
//! the baselines the issue names, and that it is the same map whatever runs it.

mod common;

use common::*;
use fdscs::eval::{Counts, DENSITIES, Sparsification};
use fdscs::scene::{demo_layers, render};
use fdscs::{Engine, EngineOptions, Error, Image, KernelSet, LrCheck, Outputs};

fn engine(threads: usize, kernels: KernelSet) -> Option<Engine> {
    let options = EngineOptions { threads: Some(threads), kernels, ..Default::default() };
    Some(Engine::with_options(model()?, options).unwrap())
}

/// The disparity and the confidence of one pair.
fn rated(engine: &mut Engine, left: &Image, right: &Image) -> (Vec<f32>, Vec<f32>) {
    let (mut disp, mut conf) = (vec![0.0; left.width * left.height], vec![0.0; left.width * left.height]);
    engine.run(left, right, Outputs { confidence: Some(&mut conf), ..Outputs::disparity(&mut disp) }).unwrap();
    (disp, conf)
}

/// Counts of the `share` of the pixels with truth that rank highest by `score` (ties: row order).
fn top(estimate: &[f32], truth: &[f32], score: &[f32], share: f64) -> Counts {
    let mut scored: Vec<usize> = (0..truth.len()).filter(|&i| truth[i].is_finite() && truth[i] > 0.0).collect();
    scored.sort_by(|&a, &b| score[b].total_cmp(&score[a]).then(a.cmp(&b)));
    let mut keep = vec![false; truth.len()];
    for &i in &scored[..(scored.len() as f64 * share).round() as usize] {
        keep[i] = true;
    }
    Counts::over(estimate, truth, |i| keep[i])
}

/// Minus the 7×7 max − min of the disparity (clipped at the borders): the baseline.
fn minus_max_min7(d: &[f32], width: usize) -> Vec<f32> {
    let height = d.len() / width;
    let mut out = vec![0.0; d.len()];
    for y in 0..height {
        for x in 0..width {
            let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
            for yy in y.saturating_sub(3)..(y + 4).min(height) {
                for xx in x.saturating_sub(3)..(x + 4).min(width) {
                    lo = lo.min(d[yy * width + xx]);
                    hi = hi.max(d[yy * width + xx]);
                }
            }
            out[y * width + x] = lo - hi;
        }
    }
    out
}

/// The goal on the shared KITTI pairs, pooled: the 90 % most confident
/// pixels have at most 0.35× the overall D1, and the map beats both baselines —
/// the 7×7 max−min filter at the same density, and the left–right check (a
/// second pass) at the density the check keeps on each image.
#[test]
fn on_kitti_the_confident_nine_tenths_have_a_third_of_the_errors_and_beat_both_baselines() {
    let Some(data) = require(shared_dir().join("data")) else { return };
    let Some(mut engine) = engine(2, KernelSet::Simd) else { return };
    let samples: Vec<_> =
        fdscs::eval::discover(&data).unwrap().into_iter().filter(|s| s.name.starts_with("kitti")).collect();
    assert!(samples.len() >= 2, "the shared KITTI pairs");
    let (mut ours, mut max_min) = (Sparsification::default(), Counts::default());
    let (mut lr_kept, mut ours_at_lr, mut all) = (Counts::default(), Counts::default(), Counts::default());
    for sample in &samples {
        let (l, r) = (fdscs::io::load_rgb(&sample.left).unwrap(), fdscs::io::load_rgb(&sample.right).unwrap());
        let truth = fdscs::eval::load_truth(sample).unwrap().all;
        let (disp, conf) = rated(&mut engine, &l.view(), &r.view());
        ours.add(&disp, &truth, &conf);
        max_min.add(&top(&disp, &truth, &minus_max_min7(&disp, l.width), 0.9));
        let mut checked = vec![0.0; disp.len()];
        let outputs = Outputs { lr_check: Some(LrCheck { threshold: 1.0 }), ..Outputs::disparity(&mut checked) };
        engine.run(&l.view(), &r.view(), outputs).unwrap();
        let kept = Counts::over(&checked, &truth, |i| checked[i].is_finite());
        let plain = Counts::over(&disp, &truth, |_| true);
        ours_at_lr.add(&top(&disp, &truth, &conf, kept.pixels as f64 / plain.pixels as f64));
        lr_kept.add(&kept);
        all.add(&plain);
    }
    assert_eq!(DENSITIES[2], 0.9);
    let ratio = |c: &Counts| c.d1() / all.d1();
    let (at90, mm, lr, ours_lr) = (ours.d1_ratio(2), ratio(&max_min), ratio(&lr_kept), ratio(&ours_at_lr));
    eprintln!(
        "D1 kept / D1 all: confidence at 90 % {at90:.3}, 7x7 max-min at 90 % {mm:.3}; at the LR check's density {:.1} %: \
         LR {lr:.3}, confidence {ours_lr:.3}",
        100.0 * lr_kept.pixels as f64 / all.pixels as f64
    );
    assert!(at90 <= 0.35, "the goal: {at90:.3}");
    assert!(at90 < mm, "beats the 7x7 max-min: {at90:.3} vs {mm:.3}");
    assert!(ours_lr < lr, "beats the left-right check at its density: {ours_lr:.3} vs {lr:.3}");
}

/// The demo scene has exact truth: pixels the network got wrong (> 3 px) rank
/// below those it got right (< 0.5 px), pair by pair, most of the time.
#[test]
fn on_the_demo_scene_wrong_pixels_rank_below_right_ones() {
    let Some(mut engine) = engine(2, KernelSet::Simd) else { return };
    let (width, height) = (1242, 375);
    let scene = render(width, height, &demo_layers(width, height));
    let view = |rgb| Image { width, height, rgb };
    let (disp, conf) = rated(&mut engine, &view(&scene.left), &view(&scene.right));
    let (mut wrong, mut right) = (Vec::new(), Vec::new());
    for ((d, t), c) in disp.iter().zip(&scene.truth).zip(&conf) {
        if t.is_finite() {
            let e = (d - t).abs();
            if e > 3.0 {
                wrong.push(*c);
            } else if e < 0.5 {
                right.push(*c);
            }
        }
    }
    assert!(wrong.len() > 1000 && right.len() > 100_000, "{} wrong, {} right", wrong.len(), right.len());
    // The share of (wrong, right) pairs the map orders correctly (ties count half).
    right.sort_by(f32::total_cmp);
    let mut ordered = 0.0;
    for w in &wrong {
        let below = right.partition_point(|r| r < w);
        let equal = right.partition_point(|r| r <= w) - below;
        ordered += (right.len() - below - equal) as f64 + 0.5 * equal as f64;
    }
    let auc = ordered / (wrong.len() as f64 * right.len() as f64);
    eprintln!("{} wrong, {} right pixels; ordered correctly: {:.3}", wrong.len(), right.len(), auc);
    assert!(auc >= 0.9, "wrong pixels rank below right ones: {auc:.3}");
}

/// The same map on one thread or two, with or without the left–right check
/// (which does not change the rating). (The SIMD and reference confidence
/// kernels agree bit for bit on the same input: the kernels' proptest.)
#[test]
fn the_map_does_not_depend_on_kernels_threads_or_the_check() {
    let (width, height) = (203, 97);
    let scene = render(width, height, &demo_layers(width, height));
    let (l, r) = (Image { width, height, rgb: &scene.left }, Image { width, height, rgb: &scene.right });
    let Some(mut simd) = engine(2, KernelSet::Simd) else { return };
    let (disp, conf) = rated(&mut simd, &l, &r);
    assert!(conf.iter().all(|c| *c > 0.0 && *c <= 1.0), "confidence in (0, 1]");
    assert_eq!(disp, simd.infer(&l, &r).unwrap(), "rating leaves the disparity as it is");
    let (_, one_thread) = rated(&mut engine(1, KernelSet::Simd).unwrap(), &l, &r);
    assert!(one_thread.iter().zip(&conf).all(|(a, b)| a.to_bits() == b.to_bits()), "1 thread and 2");
    let (mut checked, mut with_check) = (vec![0.0; width * height], vec![0.0; width * height]);
    let outputs = Outputs {
        lr_check: Some(LrCheck { threshold: 1.0 }),
        confidence: Some(&mut with_check),
        ..Outputs::disparity(&mut checked)
    };
    simd.run(&l, &r, outputs).unwrap();
    assert_eq!(with_check, conf, "the check's second pass leaves the rating as it is");
    assert!(checked.iter().any(|d| d.is_infinite()), "the check ran");
}

#[test]
fn a_deep_scene_is_rated_at_its_scale_and_a_wrong_buffer_is_an_error() {
    let Some(mut engine) = engine(2, KernelSet::Simd) else { return };
    let (width, height) = (320, 160);
    let scene = render(width, height, &demo_layers(width, height));
    let (l, r) = (Image { width, height, rgb: &scene.left }, Image { width, height, rgb: &scene.right });
    let (mut disp, mut conf) = (vec![0.0; width * height], vec![f32::NAN; width * height]);
    let outputs = Outputs { max_disparity: Some(400.0), confidence: Some(&mut conf), ..Outputs::disparity(&mut disp) };
    engine.run(&l, &r, outputs).unwrap();
    assert!(conf.iter().all(|c| *c > 0.0 && *c <= 1.0), "every pixel rated, in (0, 1]");
    let mut short = vec![0.0; width * height - 1];
    let outputs = Outputs { confidence: Some(&mut short), ..Outputs::disparity(&mut disp) };
    let err = engine.run(&l, &r, outputs).unwrap_err();
    assert!(
        matches!(err, Error::BadPixelBuffer { expected, found } if expected == width * height && found == expected - 1)
    );
}
