//! On the real KITTI 2015 pair in `../shared/data`, the engine scores what the
//! authors' model scores: EPE 0.575 px, 1.11 % of valid pixels off by > 3 px, D1 1.10 %.

mod common;

use common::*;
use fdscs::eval::Metrics;
use fdscs::io::read_kitti_png;

#[test]
fn kitti2015_000000_scores_like_the_authors_model() {
    let Some(dir) = require(shared_dir().join("data/kitti2015/000000")) else {
        return;
    };
    let Some(model) = model() else { return };
    let (l, r) = pair(&dir);
    let mut engine = fdscs::Engine::new(model).unwrap();
    let disp = engine.infer(&l.view(), &r.view()).unwrap();
    let (truth, w, h) = read_kitti_png(&dir.join("disp.png")).unwrap();
    assert_eq!((w, h), (l.width, l.height));
    let m = Metrics::compute(&disp, &truth);
    eprintln!("kitti2015/000000: {m:?}");
    assert!((m.epe - 0.575).abs() <= 0.01, "EPE {}", m.epe);
    assert!((m.bad3 - 1.11).abs() <= 0.01, "bad-3px {}", m.bad3);
    assert!((m.d1 - 1.10).abs() <= 0.01, "D1 {}", m.d1);
}

#[test]
fn metrics_match_hand_computed_values() {
    let nan = f32::NAN;
    let truth = [10.0, 100.0, 2.0, nan, 50.0];
    let estimate = [10.5, 104.0, 6.0, 7.0, 52.0];
    // errors on scored pixels: 0.5, 4 (>3 but 4 % of 100 → not D1), 4 (>3 and 200 % → D1), 2
    let m = Metrics::compute(&estimate, &truth);
    assert_eq!(m.pixels, 4);
    assert!((m.epe - 10.5 / 4.0).abs() < 1e-12);
    assert!((m.bad3 - 50.0).abs() < 1e-12);
    assert!((m.d1 - 25.0).abs() < 1e-12);
}
