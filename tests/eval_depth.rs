//! Evaluation (metrics, dataset layouts, the eval command), batch runs, and
//! depth / point clouds.

mod common;

use common::*;
use fdscs::depth::{Camera, depth_map, point_cloud, write_ply};
use fdscs::eval::{Counts, Truth, discover, score};
use std::path::{Path, PathBuf};
use std::process::Command;

const NAN: f32 = f32::NAN;

#[test]
fn counts_match_hand_computed_values() {
    // errors on pixels with truth: 0.5, 2.5, 4 (4 % of 100: not D1), 4 (200 %: D1), 6 (over 5 px)
    let truth = [10.0, 10.0, 100.0, 2.0, NAN, 50.0, 0.0];
    let estimate = [10.5, 12.5, 104.0, 6.0, 7.0, 56.0, 3.0];
    let c = Counts::over(&estimate, &truth, |_| true);
    assert_eq!(c.pixels, 5);
    assert!((c.epe() - 17.0 / 5.0).abs() < 1e-12);
    assert_eq!(c.over, [4, 3, 1, 1]); // > 2, 3, 4, 5 px
    assert!((c.out(3) - 60.0).abs() < 1e-12);
    assert_eq!(c.d1, 2); // the 4 px on 2 (200 %) and the 6 px on 50 (12 %)
    // Non-occluded and foreground masks select pixels; the 5 % rule uses the truth.
    let t = Truth {
        width: 7,
        height: 1,
        all: truth.to_vec(),
        noc: Some(vec![true, true, true, false, true, false, true]),
        foreground: Some(vec![false, false, true, true, false, false, false]),
    };
    let s = score(&estimate, &t);
    assert_eq!(s.noc.unwrap().pixels, 3);
    assert_eq!(s.noc.unwrap().d1, 0);
    assert_eq!((s.fg.unwrap().pixels, s.fg.unwrap().d1), (2, 1));
    assert_eq!((s.bg.unwrap().pixels, s.bg.unwrap().d1), (3, 1));
}

fn write_kitti_truth(path: &Path, values: &[f32], w: usize, h: usize) {
    fdscs::io::write_kitti_png(path, values, w, h).unwrap();
}

#[test]
fn the_four_layouts_are_discovered() {
    let root = temp_dir("layouts");
    let img = image::RgbImage::from_pixel(40, 40, image::Rgb([1, 2, 3]));
    let truth = vec![5.0f32; 1600];
    // KITTI 2015
    let k15 = root.join("k15");
    for d in ["image_2", "image_3", "disp_occ_0", "disp_noc_0", "obj_map"] {
        std::fs::create_dir_all(k15.join(d)).unwrap();
    }
    img.save(k15.join("image_2/000001_10.png")).unwrap();
    img.save(k15.join("image_3/000001_10.png")).unwrap();
    write_kitti_truth(&k15.join("disp_occ_0/000001_10.png"), &truth, 40, 40);
    write_kitti_truth(&k15.join("disp_noc_0/000001_10.png"), &truth, 40, 40);
    image::GrayImage::new(40, 40).save(k15.join("obj_map/000001_10.png")).unwrap();
    let s = discover(&k15).unwrap();
    assert_eq!(s.len(), 1);
    assert_eq!(s[0].name, "000001_10");
    assert!(s[0].noc.is_some() && s[0].obj_map.is_some());
    // KITTI 2012
    let k12 = root.join("k12");
    for d in ["colored_0", "colored_1", "disp_occ"] {
        std::fs::create_dir_all(k12.join(d)).unwrap();
    }
    img.save(k12.join("colored_0/000002_10.png")).unwrap();
    img.save(k12.join("colored_1/000002_10.png")).unwrap();
    write_kitti_truth(&k12.join("disp_occ/000002_10.png"), &truth, 40, 40);
    let s = discover(&k12).unwrap();
    assert_eq!((s.len(), s[0].noc.is_none()), (1, true));
    // Middlebury: scene folders
    let mb = root.join("mb/Piano");
    std::fs::create_dir_all(&mb).unwrap();
    img.save(mb.join("im0.png")).unwrap();
    img.save(mb.join("im1.png")).unwrap();
    fdscs::io::write_pfm(&mb.join("disp0GT.pfm"), &truth, 40, 40).unwrap();
    let s = discover(&root.join("mb")).unwrap();
    assert_eq!((s.len(), s[0].name.as_str()), (1, "Piano"));
    let t = fdscs::eval::load_truth(&s[0]).unwrap();
    assert_eq!((t.width, t.height, t.all[0]), (40, 40, 5.0));
    // Simple layout, nested
    let simple = root.join("simple/set/scene");
    std::fs::create_dir_all(&simple).unwrap();
    img.save(simple.join("left.png")).unwrap();
    img.save(simple.join("right.png")).unwrap();
    write_kitti_truth(&simple.join("disp.png"), &truth, 40, 40);
    let s = discover(&root.join("simple")).unwrap();
    assert_eq!((s.len(), s[0].name.as_str()), (1, "set/scene"));
}

#[test]
fn eval_scores_the_kitti_pair_like_the_authors_model_and_writes_reports() {
    let Some(data) = require(shared_dir().join("data")) else { return };
    let Some(weights) = weights_path() else { return };
    // Only the KITTI 2015 pair, in the simple layout.
    let root = temp_dir("kitti");
    let scene = root.join("kitti2015");
    std::fs::create_dir_all(&scene).unwrap();
    for f in ["left.png", "right.png", "disp.png", "noc.png"] {
        std::fs::copy(data.join("kitti2015/000000").join(f), scene.join(f)).unwrap();
    }
    let (json, csv, errors) = (root.join("r.json"), root.join("r.csv"), root.join("errors"));
    let o = Command::new(env!("CARGO_BIN_EXE_fdscs"))
        .arg("eval")
        .arg(&root)
        .arg("--json")
        .arg(&json)
        .arg("--csv")
        .arg(&csv)
        .arg("--errors")
        .arg(&errors)
        .arg("--weights")
        .arg(&weights)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&json).unwrap();
    let field = |key: &str| -> f64 {
        let at = text.find(&format!("\"{key}\":")).unwrap() + key.len() + 3;
        text[at..].split([',', '}']).next().unwrap().parse().unwrap()
    };
    assert!((field("epe") - 0.575).abs() <= 0.01, "{text}");
    assert!((field("out_all_3") - 1.11).abs() <= 0.01, "{text}");
    assert!((field("d1_all") - 1.10).abs() <= 0.01, "{text}");
    assert!((field("d1_noc") - 0.995).abs() <= 0.01, "{text}");
    let csv = std::fs::read_to_string(&csv).unwrap();
    assert!(csv.starts_with("name,pixels,epe,") && csv.lines().count() == 3, "{csv}");
    assert!(errors.join("kitti2015_errors.png").exists() && errors.join("kitti2015_disp_color.png").exists());
}

#[test]
fn eval_of_a_folder_without_samples_fails_clearly() {
    let root = temp_dir("empty");
    let o = Command::new(env!("CARGO_BIN_EXE_fdscs")).arg("eval").arg(&root).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("no stereo pairs with ground truth"), "{err}");
}

#[test]
fn eval_prints_no_score_over_no_pixels() {
    let Some(case) = golden_case("min_32x32") else { return };
    let Some(w) = weights_path() else { return };
    let root = temp_dir("no-pixels");
    let scene = |name: &str, truth: &[f32], side: usize| {
        let dir = root.join(name);
        std::fs::create_dir_all(&dir).unwrap();
        for f in ["left.png", "right.png"] {
            std::fs::copy(case.join(f), dir.join(f)).unwrap();
        }
        write_kitti_truth(&dir.join("disp.png"), truth, side, side);
    };
    let eval = || {
        let json = root.join("scores.json");
        let mut c = Command::new(env!("CARGO_BIN_EXE_fdscs"));
        c.arg("eval").arg(&root).arg("--weights").arg(&w).arg("--json").arg(&json);
        let o = c.output().unwrap();
        (o, json)
    };
    // Every sample skipped (its truth the wrong size): an error, no table, no file.
    scene("a", &[5.0; 100], 10);
    let (o, json) = eval();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("error: no sample could be evaluated (1 skipped)"), "{err}");
    assert!(o.stdout.is_empty() && !json.exists(), "{}", String::from_utf8_lossy(&o.stdout));
    // Truth with no valid pixel (written as KITTI's 0, "unknown"): likewise, not a perfect score.
    scene("a", &[NAN; 1024], 32);
    let (o, json) = eval();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("has no valid pixel"), "{err}");
    assert!(o.stdout.is_empty() && !json.exists());
    // Beside a sample with truth, the empty one's scores are blanks and nulls, not zeros.
    scene("b", &[5.0; 1024], 32);
    let (o, json) = eval();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let table = String::from_utf8_lossy(&o.stdout);
    let row_a = table.lines().find(|l| l.starts_with("a ")).unwrap();
    assert!(row_a.split_whitespace().skip(2).take(8).all(|c| c == "-"), "{row_a}");
    let text = std::fs::read_to_string(json).unwrap();
    assert!(text.contains(r#"{"name":"a","pixels":0,"epe":null,"#) && text.contains(r#""d1_all":null"#), "{text}");
    assert!(text.contains(r#"{"name":"b","pixels":1024,"epe":"#), "{text}");
}

/// Empty folders `L`, `R` and `O` of a batch run, in a fresh temp folder.
fn batch_dirs(tag: &str) -> (PathBuf, PathBuf, PathBuf) {
    let root = temp_dir(tag);
    let (l, r, o) = (root.join("L"), root.join("R"), root.join("O"));
    for d in [&l, &r, &o] {
        std::fs::create_dir_all(d).unwrap();
    }
    (l, r, o)
}

#[test]
fn a_batch_never_gives_two_pairs_one_output() {
    let (Some(a), Some(b)) = (golden_case("min_32x32"), golden_case("narrow_40x101")) else { return };
    let Some(weights) = weights_path() else { return };
    let (l, r, o) = batch_dirs("batch-names");
    // a.jpg and a.png share `a.*`; a_color.png's `a_color.png` is a.jpg's
    // colour map; a.bin (first by name, no image, on both sides) and a.gif
    // (no right image) claim nothing.
    for (name, case) in [("a.jpg", &b), ("a.png", &a), ("a_color.png", &a)] {
        for (side, dir) in [("left", &l), ("right", &r)] {
            image::open(case.join(format!("{side}.png"))).unwrap().to_rgb8().save(dir.join(name)).unwrap();
        }
    }
    for dir in [&l, &r] {
        std::fs::write(dir.join("a.bin"), "not an image").unwrap();
    }
    std::fs::copy(a.join("left.png"), l.join("a.gif")).unwrap();
    let batch = |extra: &[&str]| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_fdscs"));
        c.args(["run", "--left-dir"]).arg(&l).arg("--right-dir").arg(&r).arg("--out-dir").arg(&o);
        c.arg("--weights").arg(&weights).args(extra).output().unwrap()
    };
    for extra in [&[][..], &["--skip-existing"]] {
        let out = batch(extra);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success()
                && err.contains("4 skipped")
                && err.contains("a.bin: ")
                && err.contains("a.gif: no right image"),
            "{err}"
        );
        assert!(err.contains("a.png: its output") && err.contains("is a.jpg's too; rename one"), "{err}");
        assert!(err.contains("a_color.png: its output"), "{err}");
        // What O holds is a.jpg's pair alone (narrow_40x101: 101 × 40 pixels).
        let (_, w, h) = fdscs::io::read_pfm(&o.join("a.pfm")).unwrap();
        assert_eq!((w, h), (101, 40));
        assert_eq!(image::image_dimensions(o.join("a_color.png")).unwrap(), (101, 40));
    }
}

#[test]
fn a_single_run_s_files_are_refused_in_a_batch_and_batch_flags_in_a_single_run() {
    let Some(a) = golden_case("min_32x32") else { return };
    let Some(weights) = weights_path() else { return };
    let (l, r, o) = batch_dirs("batch-flags");
    let root = o.parent().unwrap().to_path_buf();
    for (d, side) in [(&l, "left"), (&r, "right")] {
        std::fs::copy(a.join(format!("{side}.png")), d.join("a.png")).unwrap();
    }
    let run = |args: &[&str]| {
        let mut c = fdscs();
        c.arg("run").args(args).arg("--weights").arg(&weights);
        c.output().unwrap()
    };
    let dirs = |extra: &[&str]| {
        let mut v: Vec<String> = ["--left-dir", l.to_str().unwrap(), "--right-dir", r.to_str().unwrap()]
            .iter()
            .map(|s| s.to_string())
            .collect();
        v.extend(["--out-dir".to_string(), o.to_str().unwrap().to_string()]);
        v.extend(extra.iter().map(|s| s.to_string()));
        v
    };
    for (extra, needle) in [
        (&["-o", "x.png"][..], "-o is for a single run"),
        (
            &["--depth", "d.png", "--focal", "700", "--baseline", "0.5", "--ply-ascii"],
            "--depth, --ply-ascii are for a single run",
        ),
        (&["--pfm", "x.pfm", "--color", "c.png"], "--pfm, --color are for a single run"),
    ] {
        let args = dirs(extra);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        assert_fails_with(&run(&args), needle);
    }
    assert_eq!(std::fs::read_dir(&o).unwrap().count(), 0, "nothing written");
    let (left, right) = (a.join("left.png"), a.join("right.png"));
    let out = root.join("o.png");
    let args = [left.to_str().unwrap(), right.to_str().unwrap(), "-o", out.to_str().unwrap(), "--skip-existing"];
    assert_fails_with(&run(&args), "--skip-existing is for batch runs");
    assert!(!out.exists());
}

#[test]
fn batch_run_matches_by_name_and_reports_skipped_pairs() {
    let (Some(a), Some(b)) = (golden_case("min_32x32"), golden_case("narrow_40x101")) else { return };
    let Some(weights) = weights_path() else { return };
    let (l, r, o) = batch_dirs("batch");
    for (name, case) in [("a.png", &a), ("b.png", &b)] {
        std::fs::copy(case.join("left.png"), l.join(name)).unwrap();
        std::fs::copy(case.join("right.png"), r.join(name)).unwrap();
    }
    std::fs::copy(a.join("left.png"), l.join("c.png")).unwrap(); // no right image
    std::fs::write(l.join("d.png"), "not an image").unwrap();
    std::fs::copy(a.join("right.png"), r.join("d.png")).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_fdscs"))
        .args(["run", "--left-dir"])
        .arg(&l)
        .arg("--right-dir")
        .arg(&r)
        .arg("--out-dir")
        .arg(&o)
        .arg("--weights")
        .arg(&weights)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "skipped pairs make the exit status non-zero");
    assert!(err.contains("2 pairs written") && err.contains("2 skipped"), "{err}");
    assert!(err.contains("c.png: no right image") && err.contains("d.png"), "{err}");
    for f in ["a.png", "a.pfm", "a_color.png", "b.png", "b.pfm", "b_color.png"] {
        assert!(o.join(f).exists(), "{f}");
    }
    // The batch output equals a single run of the same pair.
    let (disp, _, _) = fdscs::io::read_pfm(&o.join("b.pfm")).unwrap();
    let (lb, rb) = pair(&b);
    let single = fdscs::Engine::new(model().unwrap()).unwrap().infer(&lb.view(), &rb.view()).unwrap();
    assert_eq!(disp, single);
}

#[test]
fn depth_and_points_match_hand_computed_values() {
    let camera = Camera { focal: 700.0, baseline: 0.5, cx: 1.0, cy: 0.5 };
    // 2×2 image: d = 35 px → Z = 700·0.5/35 = 10 m; d = 0 → invalid; d = 3.5 → 100 m (beyond a 80 m cut)
    let disp = [35.0, 0.0, 3.5, 70.0];
    let depth = depth_map(&disp, &camera);
    assert_eq!(depth, vec![10.0, 0.0, 100.0, 5.0]);
    let rgb = [10, 20, 30, 0, 0, 0, 1, 2, 3, 200, 100, 50];
    let points = point_cloud(&disp, &rgb, 2, &camera, 80.0);
    assert_eq!(points.len(), 2);
    // pixel (0,0): X = (0 − 1)·10/700, Y = (0 − 0.5)·10/700
    assert!((points[0].x - (-10.0 / 700.0)).abs() < 1e-7 && (points[0].y - (-5.0 / 700.0)).abs() < 1e-7);
    assert_eq!((points[0].z, points[0].rgb), (10.0, [10, 20, 30]));
    // pixel (1,1): X = 0, Y = 0.5·5/700, Z = 5
    assert_eq!((points[1].x, points[1].z, points[1].rgb), (0.0, 5.0, [200, 100, 50]));

    let dir = temp_dir("ply");
    for ascii in [true, false] {
        let path = dir.join(format!("p{ascii}.ply"));
        write_ply(&path, &points, ascii).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let end = bytes.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
        let header = std::str::from_utf8(&bytes[..end]).unwrap();
        assert!(header.contains("element vertex 2"));
        let parsed: Vec<(f32, f32, f32, [u8; 3])> = if ascii {
            std::str::from_utf8(&bytes[end..])
                .unwrap()
                .lines()
                .map(|l| {
                    let v: Vec<&str> = l.split(' ').collect();
                    (
                        v[0].parse().unwrap(),
                        v[1].parse().unwrap(),
                        v[2].parse().unwrap(),
                        [v[3].parse().unwrap(), v[4].parse().unwrap(), v[5].parse().unwrap()],
                    )
                })
                .collect()
        } else {
            bytes[end..]
                .chunks_exact(15)
                .map(|c| {
                    let f = |i: usize| f32::from_le_bytes(c[i..i + 4].try_into().unwrap());
                    (f(0), f(4), f(8), [c[12], c[13], c[14]])
                })
                .collect()
        };
        let expected: Vec<_> = points.iter().map(|p| (p.x, p.y, p.z, p.rgb)).collect();
        assert_eq!(parsed, expected, "ascii = {ascii}");
    }
}

#[test]
fn kitti_calibration_gives_focal_and_baseline() {
    let Some(dir) = require(shared_dir().join("data/kitti2015/000000")) else { return };
    let c = Camera::from_kitti_calib(&dir.join("calib_cam_to_cam.txt")).unwrap();
    assert!((c.focal - 721.5377).abs() < 1e-9);
    assert!((c.baseline - (44.85728 + 339.5242) / 721.5377).abs() < 1e-9, "{}", c.baseline);
    assert!((c.cx - 609.5593).abs() < 1e-9 && (c.cy - 172.854).abs() < 1e-9);
}

#[test]
fn run_writes_depth_and_a_point_cloud() {
    let Some(dir) = require(shared_dir().join("data/kitti2015/000000")) else { return };
    let Some(weights) = weights_path() else { return };
    let out = temp_dir("depth");
    // `fdscs run` on the pair into `out/d.png` with the depth to `out/depth.png`, plus `extra`.
    let run = |extra: &[std::ffi::OsString]| {
        Command::new(env!("CARGO_BIN_EXE_fdscs"))
            .arg("run")
            .arg(dir.join("left.png"))
            .arg(dir.join("right.png"))
            .arg("-o")
            .arg(out.join("d.png"))
            .arg("--depth")
            .arg(out.join("depth.png"))
            .arg("--weights")
            .arg(&weights)
            .args(extra)
            .output()
            .unwrap()
    };
    let o = run(&[
        "--pfm".into(),
        out.join("d.pfm").into(),
        "--ply".into(),
        out.join("cloud.ply").into(),
        "--calib".into(),
        dir.join("calib_cam_to_cam.txt").into(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (disp, w, _) = fdscs::io::read_pfm(&out.join("d.pfm")).unwrap();
    let camera = Camera::from_kitti_calib(&dir.join("calib_cam_to_cam.txt")).unwrap();
    let depth = image::open(out.join("depth.png")).unwrap().to_luma16();
    let i = 300 * w + 600; // a road pixel
    let expected_mm = (camera.focal * camera.baseline / disp[i] as f64 * 1000.0).round() as u16;
    assert_eq!(depth.as_raw()[i], expected_mm);
    let ply = std::fs::read(out.join("cloud.ply")).unwrap();
    assert!(ply.starts_with(b"ply\nformat binary_little_endian 1.0\n"));
    // Missing camera parameters are a clear error.
    let o = run(&["--focal".into(), "700".into()]);
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("give either --calib FILE or both --focal PX and --baseline M")
    );
}

#[test]
fn sparsification_keeps_the_most_confident_pixels_and_the_oracle_the_best() {
    use fdscs::eval::{CheckedScores, DENSITIES, Sparsification};
    // 20 pixels with truth 10 px; pixel i is off by i px (so 16 of them, errors 4…19, are D1 errors).
    let truth = vec![10.0f32; 21];
    let mut estimate: Vec<f32> = (0..20).map(|i| 10.0 + i as f32).collect();
    estimate.push(0.0);
    let mut truth_with_gap = truth.clone();
    truth_with_gap[20] = f32::NAN; // no truth: never scored
    // A confidence that ranks the errors exactly backwards, then the right one.
    let backwards: Vec<f32> = (0..21).map(|i| i as f32).collect();
    let mut s = Sparsification::default();
    s.add(&estimate, &truth_with_gap, &backwards);
    assert_eq!(s.by_confidence[0].pixels, 20);
    assert_eq!(s.by_confidence[0].d1, 16);
    // At 50 %: the backwards map keeps pixels 10…19 (all bad), the oracle pixels 0…9.
    let half = DENSITIES.iter().position(|d| *d == 0.5).unwrap();
    assert_eq!(s.by_confidence[half].pixels, 10);
    assert_eq!(s.by_confidence[half].d1, 10);
    assert_eq!(s.oracle[half].d1, 6, "errors 4…9 px exceed 3 px and 5 % of 10");
    let (area, oracle) = s.d1_areas();
    assert!(oracle < area);
    // A perfect ranking is the oracle.
    let perfect: Vec<f32> = (0..21).map(|i| -(i as f32)).collect();
    let mut p = Sparsification::default();
    p.add(&estimate, &truth_with_gap, &perfect);
    assert_eq!(p.by_confidence, p.oracle);
    // The check's scores: kept = finite estimates with truth.
    let mut checked = estimate.clone();
    checked[19] = f32::INFINITY;
    checked[18] = f32::INFINITY;
    let c = CheckedScores::of(&checked, &estimate, &truth_with_gap);
    assert_eq!((c.kept.pixels, c.plain.pixels, c.kept.d1), (18, 20, 14));
    assert!((c.density() - 0.9).abs() < 1e-12);
}
