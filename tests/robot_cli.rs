//! The robot outputs on the command line: `--confidence` (run, batch, bench),
//! batch `--meta`, and `eval --confidence --lr-check --plots`.

mod common;

use common::*;
use std::path::Path;

/// The demo scene at `width × height` as `dir/left.png`, `dir/right.png` and its truth as `dir/disp.png`.
fn scene_files(dir: &Path, width: usize, height: usize) -> fdscs::scene::Scene {
    let scene = fdscs::scene::render(width, height, &fdscs::scene::demo_layers(width, height));
    std::fs::create_dir_all(dir).unwrap();
    fdscs::io::write_rgb_png(&dir.join("left.png"), &scene.left, width, height).unwrap();
    fdscs::io::write_rgb_png(&dir.join("right.png"), &scene.right, width, height).unwrap();
    fdscs::io::write_kitti_png(&dir.join("disp.png"), &scene.truth, width, height).unwrap();
    scene
}

fn library_confidence(scene: &fdscs::scene::Scene) -> Vec<f32> {
    let mut engine = fdscs::Engine::new(model().unwrap()).unwrap();
    let (w, h) = (scene.width, scene.height);
    let view = |rgb| fdscs::Image { width: w, height: h, rgb };
    let (mut disp, mut conf) = (vec![0.0; w * h], vec![0.0; w * h]);
    let outputs = fdscs::Outputs { confidence: Some(&mut conf), ..fdscs::Outputs::disparity(&mut disp) };
    engine.run(&view(&scene.left), &view(&scene.right), outputs).unwrap();
    conf
}

#[test]
fn run_writes_the_confidence_png_the_library_computes() {
    let Some(weights) = weights_path() else { return };
    let dir = temp_dir("run");
    let scene = scene_files(&dir, 300, 120);
    let (png, conf) = (dir.join("d.png"), dir.join("c.png"));
    let o = fdscs()
        .args(["run", "--weights", weights.to_str().unwrap()])
        .arg(dir.join("left.png"))
        .arg(dir.join("right.png"))
        .arg("-o")
        .arg(&png)
        .arg("--confidence")
        .arg(&conf)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let written = image::open(&conf).unwrap().to_luma16();
    assert_eq!(written.dimensions(), (300, 120));
    let expected = library_confidence(&scene);
    for (p, c) in written.pixels().zip(&expected) {
        assert_eq!(p.0[0], (c * 65535.0).round() as u16, "65535 × confidence");
    }
    // Alone, the flag is for batch runs.
    let o = fdscs()
        .args(["run", "l.png", "r.png", "-o", "d.png", "--confidence"])
        .arg("--weights")
        .arg(&weights)
        .output()
        .unwrap();
    assert_fails_with(&o, "--confidence needs OUT.png in a single run");
}

#[test]
fn a_batch_writes_each_pairs_metadata_and_confidence() {
    let Some(weights) = weights_path() else { return };
    let root = temp_dir("batch");
    let (l, r, o) = (root.join("L"), root.join("R"), root.join("O"));
    std::fs::create_dir_all(&o).unwrap();
    let scene = scene_files(&root.join("scene"), 200, 64);
    for d in [&l, &r] {
        std::fs::create_dir_all(d).unwrap();
    }
    std::fs::copy(root.join("scene/left.png"), l.join("a.png")).unwrap();
    std::fs::copy(root.join("scene/right.png"), r.join("a.png")).unwrap();
    let batch = |extra: &[&str]| {
        fdscs()
            .args(["run", "--weights", weights.to_str().unwrap(), "--left-dir"])
            .arg(&l)
            .arg("--right-dir")
            .arg(&r)
            .arg("--out-dir")
            .arg(&o)
            .args(extra)
            .output()
            .unwrap()
    };
    let out = batch(&["--meta", "--confidence", "--focal", "500", "--baseline", "0.2"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let meta = std::fs::read_to_string(o.join("a.json")).unwrap();
    assert!(meta.contains("\"width\":200") && meta.contains("\"f\":500") && meta.contains("\"T\":0.2"), "{meta}");
    let conf = image::open(o.join("a_confidence.png")).unwrap().to_luma16();
    let expected = library_confidence(&scene);
    assert!(conf.pixels().zip(&expected).all(|(p, c)| p.0[0] == (c * 65535.0).round() as u16));
    // --skip-existing counts the new files as outputs: removing one redoes the pair.
    std::fs::remove_file(o.join("a_confidence.png")).unwrap();
    let again = batch(&["--meta", "--confidence", "--skip-existing"]);
    assert!(again.status.success() && stderr(&again).contains("1 pairs written"), "{}", stderr(&again));
    assert!(o.join("a_confidence.png").exists());
    // In a batch the flags take no file name.
    assert_fails_with(&batch(&["--meta", "m.json"]), "a batch run names each pair's file itself");
}

#[test]
fn eval_rates_the_confidence_and_the_lr_check_and_draws_them() {
    let Some(weights) = weights_path() else { return };
    let root = temp_dir("eval");
    for name in ["one", "two"] {
        scene_files(&root.join("data").join(name), 320, 128);
    }
    let (plots, json) = (root.join("plots"), root.join("scores.json"));
    let o = fdscs()
        .args(["eval", "--weights", weights.to_str().unwrap()])
        .arg(root.join("data"))
        .args(["--confidence", "--lr-check", "--lr-threshold", "2", "--plots"])
        .arg(&plots)
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let table = String::from_utf8_lossy(&o.stdout);
    assert!(table.contains("area under the D1 curve") && table.contains("left-right check: keeps"), "{table}");
    let text = std::fs::read_to_string(&json).unwrap();
    let number = |key: &str| -> f64 {
        let at = text.find(&format!("\"{key}\":")).unwrap_or_else(|| panic!("{key} in {text}")) + key.len() + 3;
        text[at..].split([',', '}', ']']).next().unwrap().parse().unwrap()
    };
    // The curve starts at every pixel (the overall D1), and the oracle never does worse.
    let (d1_all, first_point) = (number("d1_all"), number("d1"));
    assert!((d1_all - first_point).abs() < 1e-9, "{d1_all} vs {first_point}");
    assert!(number("oracle_d1_area") <= number("d1_area"));
    let lr = &text[text.find("\"lr_check\":{\"density\":").expect("the check's object") + 23..];
    let density: f64 = lr.split([',', '}']).next().unwrap().parse().unwrap();
    assert!(density > 0.0 && density < 1.0, "the check keeps part of the pixels: {density}");
    for f in ["sparsification.png", "one_confidence.png", "two_confidence.png"] {
        let img = image::open(plots.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
        assert!(img.width() >= 320, "{f}");
    }
    // --plots needs --confidence.
    let o = fdscs().args(["eval", "x", "--plots", "p"]).output().unwrap();
    assert!(!o.status.success() && stderr(&o).contains("--confidence"), "{}", stderr(&o));
}

#[test]
fn bench_times_the_confidence_map_as_its_own_stage() {
    let Some(weights) = weights_path() else { return };
    let o = fdscs()
        .args(["bench", "--synthetic", "160x64", "--runs", "1", "--json", "--confidence", "--weights"])
        .arg(&weights)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("\"name\":\"confidence\""));
}
