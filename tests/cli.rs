//! The `fdscs` binary: outputs, and a one-line error with a non-zero exit for every bad input.

mod common;

use common::*;
use std::path::Path;
use std::process::Output;

/// Runs `fdscs run` with the test weights; returns the output.
fn run(left: &Path, right: &Path, out: &Path, extra: &[&str]) -> Option<Output> {
    let weights = weights_path()?;
    Some(
        fdscs()
            .arg("run")
            .arg(left)
            .arg(right)
            .arg("-o")
            .arg(out)
            .arg("--weights")
            .arg(weights)
            .args(extra)
            .output()
            .unwrap(),
    )
}

#[test]
fn run_writes_kitti_png_pfm_and_colour_identical_to_the_library() {
    let Some(case) = golden_case("synth_37x261") else {
        return;
    };
    let dir = temp_dir("outputs");
    let (png, pfm, color) = (dir.join("d.png"), dir.join("d.pfm"), dir.join("c.png"));
    let Some(o) = run(
        &case.join("left.png"),
        &case.join("right.png"),
        &png,
        &["--pfm", pfm.to_str().unwrap(), "--color", color.to_str().unwrap()],
    ) else {
        return;
    };
    assert!(o.status.success(), "{}", stderr(&o));
    let (l, r) = pair(&case);
    let mut engine = fdscs::Engine::new(model().unwrap()).unwrap();
    let disp = engine.infer(&l.view(), &r.view()).unwrap();
    let (from_pfm, w, h) = fdscs::io::read_pfm(&pfm).unwrap();
    assert_eq!((w, h), (261, 37));
    assert!(from_pfm.iter().zip(&disp).all(|(a, b)| a.to_bits() == b.to_bits()), "CLI and library differ");
    let kitti = image::open(&png).unwrap().to_luma16();
    assert!(kitti.pixels().zip(&disp).all(|(p, &d)| p.0[0] == fdscs::io::kitti_value(d)));
    let c = image::open(&color).unwrap();
    assert_eq!((c.width(), c.height(), c.color()), (261, 37, image::ColorType::Rgb8));
}

#[test]
fn mismatched_sizes_fail() {
    let (Some(a), Some(b)) = (golden_case("synth_37x261"), golden_case("synth_61x285")) else {
        return;
    };
    let dir = temp_dir("mismatch");
    let Some(o) = run(&a.join("left.png"), &b.join("right.png"), &dir.join("o.png"), &[]) else {
        return;
    };
    assert_fails_with(&o, "left image is 261x37 but right image is 285x61");
}

#[test]
fn images_under_32_px_fail() {
    let dir = temp_dir("small");
    let small = dir.join("small.png");
    image::RgbImage::from_pixel(40, 20, image::Rgb([9, 99, 199])).save(&small).unwrap();
    let Some(o) = run(&small, &small, &dir.join("o.png"), &[]) else {
        return;
    };
    assert_fails_with(&o, "at least 32 px");
}

#[test]
fn unreadable_inputs_fail() {
    let dir = temp_dir("unreadable");
    let text = dir.join("notes.png");
    std::fs::write(&text, "this is text, not a PNG").unwrap();
    let Some(case) = golden_case("min_32x32") else {
        return;
    };
    let good = case.join("left.png");
    let Some(o) = run(&text, &good, &dir.join("o.png"), &[]) else {
        return;
    };
    assert_fails_with(&o, "cannot read image");
    let Some(o) = run(&dir.join("absent.png"), &good, &dir.join("o.png"), &[]) else {
        return;
    };
    assert_fails_with(&o, "absent.png");
    let Some(o) = run(&dir, &good, &dir.join("o.png"), &[]) else {
        return;
    };
    assert_fails_with(&o, "is a directory");
    let truncated = dir.join("truncated.png");
    let bytes = std::fs::read(&good).unwrap();
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    let Some(o) = run(&truncated, &good, &dir.join("o.png"), &[]) else {
        return;
    };
    assert_fails_with(&o, "cannot read image");
}

#[test]
fn unwritable_output_fails_before_any_work() {
    let Some(case) = golden_case("min_32x32") else {
        return;
    };
    let Some(o) = run(&case.join("left.png"), &case.join("right.png"), Path::new("/nonexistent-dir/out.png"), &[])
    else {
        return;
    };
    assert_fails_with(&o, "folder does not exist");
}

#[test]
fn bad_thread_counts_and_options_fail() {
    let Some(case) = golden_case("min_32x32") else {
        return;
    };
    let dir = temp_dir("threads");
    let (l, r) = (case.join("left.png"), case.join("right.png"));
    let Some(o) = run(&l, &r, &dir.join("o.png"), &["--threads", "0"]) else {
        return;
    };
    assert_fails_with(&o, "'0' for '--threads <N>': 0 is not in 1..=1024");
    let Some(o) = run(&l, &r, &dir.join("o.png"), &["--threads", "two"]) else {
        return;
    };
    assert_fails_with(&o, "invalid value 'two' for '--threads <N>'");
    let o = fdscs().args(["run", "a.png"]).output().unwrap();
    assert_fails_with(&o, "needs LEFT and RIGHT");
    let o = fdscs().args(["frobnicate"]).output().unwrap();
    assert_fails_with(&o, "unrecognized subcommand 'frobnicate'");
}

/// Every number the command line takes is range-checked with one `error:` line
/// (`--runs 18446744073709551615` used to abort with "capacity overflow").
#[test]
fn numbers_out_of_range_are_one_line_errors() {
    let cases: &[(&[&str], &str)] = &[
        (&["bench", "--synthetic", "64x48", "--runs", "18446744073709551615"], "not in 1..=100000"),
        (&["bench", "--synthetic", "64x48", "--runs", "0"], "not in 1..=100000"),
        (&["bench", "--synthetic", "64x48", "--threads", "100000"], "not in 1..=1024"),
        (&["bench", "--synthetic", "9x9"], "each 32 to 32768"),
        (&["bench", "--synthetic", "99999x64"], "each 32 to 32768"),
        (&["bench", "--synthetic", "64x48", "--max-pixels", "5"], "not in 1024.."),
        (&["run", "a", "b", "-o", "c", "--focal", "-3", "--baseline", "0.5"], "expects pixels in (0, 1000000]"),
        (&["run", "a", "b", "-o", "c", "--focal", "700", "--baseline", "nan"], "expects metres in (0, 1000]"),
        (&["run", "a", "b", "-o", "c", "--max-depth", "0"], "expects metres in (0, 1000000]"),
        (&["run", "a", "b", "-o", "c", "--precision", "half"], "invalid value 'half' for '--precision"),
        (&["eval", "d", "--backend", "tpu"], "invalid value 'tpu' for '--backend"),
        (&["run", "a", "b", "-o", "c", "--lr-check", "--lr-threshold", "0"], "expects pixels in (0, 10000]"),
        (&["bench", "--synthetic", "64x48", "--lr-check", "--lr-threshold", "-1"], "expects pixels in (0, 10000]"),
        (&["run", "a", "b", "-o", "c", "--lr-threshold", "2"], "not provided: --lr-check"),
        (&["run", "a", "b", "-o", "c", "--max-disparity", "0"], "expects pixels in (0, 100000]"),
    ];
    for (words, needle) in cases {
        let o = fdscs().args(*words).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{words:?}: {}", stderr(&o));
        assert_fails_with(&o, needle);
        assert!(!stderr(&o).contains("panicked"), "{words:?}");
    }
}

#[test]
fn every_command_has_help_and_misspelt_flags_get_a_suggestion() {
    for command in ["run", "eval", "bench", "fetch-weights", "demo", "completions"] {
        let o = fdscs().args([command, "--help"]).output().unwrap();
        let text = String::from_utf8_lossy(&o.stdout);
        assert!(o.status.success() && text.contains("Usage: fdscs"), "{command} --help: {text}");
    }
    let o = fdscs().args(["run", "l.png", "r.png", "-o", "o.png", "--pfn", "o.pfm"]).output().unwrap();
    assert_fails_with(&o, "'--pfn'");
    assert!(stderr(&o).contains("a similar argument exists: '--pfm'"), "{}", stderr(&o));
    let o = fdscs().args(["completions", "bash"]).output().unwrap();
    assert!(o.status.success() && String::from_utf8_lossy(&o.stdout).contains("--skip-existing"));
    // A repeated flag keeps its last value, as before the move to clap.
    let Some(w) = weights_path() else { return };
    let o = fdscs()
        .args(["bench", "--synthetic", "64x48", "--runs", "5", "--runs", "1", "--json", "--weights"])
        .arg(w)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let json = String::from_utf8_lossy(&o.stdout);
    assert!(json.contains("\"runs\":1"), "{json}");
    // Where the figure comes from: the CPU, the architecture, the build's vectors.
    assert!(json.contains(&format!("\"arch\":\"{}\"", std::env::consts::ARCH)), "{json}");
    let build = if cfg!(target_feature = "avx512f") {
        "avx512f"
    } else if cfg!(target_feature = "avx2") {
        "avx2"
    } else if cfg!(target_feature = "neon") {
        "neon"
    } else {
        "baseline"
    };
    assert!(json.contains(&format!("\"build\":\"{build}\"")) && json.contains("\"cpu\":\""), "{json}");
}

#[test]
fn missing_weights_name_fetch_weights_and_the_url() {
    let Some(case) = golden_case("min_32x32") else {
        return;
    };
    let home = temp_dir("noweights");
    let o = fdscs()
        .env_remove("FDSCS_WEIGHTS")
        .env_remove("XDG_DATA_HOME")
        .env("HOME", &home)
        .arg("run")
        .arg(case.join("left.png"))
        .arg(case.join("right.png"))
        .arg("-o")
        .arg(home.join("o.png"))
        .output()
        .unwrap();
    assert_fails_with(&o, "fdscs fetch-weights");
    let err = stderr(&o);
    assert!(err.contains(fdscs::WEIGHTS_URL) && err.contains(fdscs::WEIGHTS_SHA256), "{err}");
}

/// Grayscale, RGBA, palette and 16-bit versions of a golden pair, each run with a notice.
#[test]
fn other_png_formats_are_converted_with_a_notice() {
    let Some(case) = golden_case("narrow_40x101") else {
        return;
    };
    let dir = temp_dir("formats");
    let left = image::open(case.join("left.png")).unwrap().to_rgb8();
    let right = case.join("right.png");
    let (w, h) = left.dimensions();

    let gray = dir.join("gray.png");
    image::DynamicImage::ImageRgb8(left.clone()).to_luma8().save(&gray).unwrap();
    let rgba = dir.join("rgba.png");
    image::DynamicImage::ImageRgb8(left.clone()).to_rgba8().save(&rgba).unwrap();
    let deep = dir.join("deep.png");
    image::DynamicImage::ImageRgb8(left.clone()).to_rgb16().save(&deep).unwrap();
    // Palette PNG: a 256-entry grey palette, written with the png crate directly.
    let palette = dir.join("palette.png");
    {
        let file = std::fs::File::create(&palette).unwrap();
        let mut enc = png::Encoder::new(std::io::BufWriter::new(file), w, h);
        enc.set_color(png::ColorType::Indexed);
        enc.set_palette((0..=255u8).flat_map(|v| [v, v, v]).collect::<Vec<u8>>());
        let mut writer = enc.write_header().unwrap();
        let luma = image::DynamicImage::ImageRgb8(left.clone()).to_luma8();
        writer.write_image_data(luma.as_raw()).unwrap();
    }
    let jpeg = dir.join("left.jpg");
    left.save(&jpeg).unwrap();

    for (file, notice) in [
        (&gray, "grayscale"),
        (&rgba, "alpha channel dropped"),
        (&deep, "16-bit"),
        (&palette, "palette image expanded"),
        (&jpeg, ""),
    ] {
        let out = dir.join("o.png");
        let Some(o) = run(file, &right, &out, &[]) else {
            return;
        };
        assert!(o.status.success(), "{}: {}", file.display(), stderr(&o));
        assert!(stderr(&o).contains(notice), "{}: {}", file.display(), stderr(&o));
        assert!(out.exists());
    }
    // 16-bit scaling keeps the values: a 16-bit copy gives the 8-bit result exactly.
    let out8 = dir.join("o8.png");
    let out16 = dir.join("o16.png");
    run(&case.join("left.png"), &right, &out8, &[]).unwrap();
    run(&deep, &right, &out16, &[]).unwrap();
    assert_eq!(std::fs::read(&out8).unwrap(), std::fs::read(&out16).unwrap());
}

#[test]
fn demo_renders_scores_and_writes_its_images() {
    let Some(weights) = weights_path() else {
        return;
    };
    let dir = temp_dir("demo");
    let o = fdscs().args(["demo", "--offline", "--out"]).arg(&dir).arg("--weights").arg(&weights).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    let epe: f64 = stdout.split("EPE ").nth(1).and_then(|s| s.split(' ').next()).unwrap().parse().unwrap();
    // The scene has exact ground truth; FDSCS gets most of it right.
    assert!(epe < 5.0, "demo EPE {epe}");
    for f in [
        "left.png",
        "right.png",
        "disparity.png",
        "disparity.pfm",
        "disparity_color.png",
        "truth_color.png",
        "error.png",
    ] {
        assert!(dir.join(f).exists(), "{f} missing");
    }
    // Its own folder again: written over. A folder of someone's files: refused, kept.
    let again = |out: &std::path::Path| {
        fdscs().args(["demo", "--offline", "--out"]).arg(out).arg("--weights").arg(&weights).output().unwrap()
    };
    let o = again(&dir);
    assert!(o.status.success(), "{}", stderr(&o));
    let theirs = temp_dir("demo-theirs");
    std::fs::write(theirs.join("left.png"), b"their image").unwrap();
    assert_fails_with(&again(&theirs), "holds files no demo wrote (left.png");
    assert_eq!(std::fs::read(theirs.join("left.png")).unwrap(), b"their image");
    assert_eq!(std::fs::read_dir(&theirs).unwrap().count(), 1);
}

#[test]
fn demo_offline_without_weights_fails_clearly() {
    let home = temp_dir("demo-offline");
    let o = fdscs()
        .env_remove("FDSCS_WEIGHTS")
        .env_remove("XDG_DATA_HOME")
        .env("HOME", &home)
        .args(["demo", "--offline", "--out"])
        .arg(home.join("out"))
        .output()
        .unwrap();
    assert_fails_with(&o, "fetch-weights");
}

#[test]
fn a_reader_that_goes_away_ends_the_output_quietly() {
    // `fdscs bench … | head -1`: stdout closes while the table is being printed.
    let Some(weights) = weights_path() else {
        return;
    };
    let mut child = fdscs()
        .args(["bench", "--synthetic", "64x48", "--runs", "1", "--threads", "1", "--weights"])
        .arg(weights)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Close the read end before the child has loaded its weights, so that its
    // first write to stdout fails with a broken pipe.
    drop(child.stdout.take());
    let o = child.wait_with_output().unwrap();
    let err = stderr(&o);
    assert!(!err.contains("panicked"), "a closed stdout panicked: {err}");
    assert!(o.status.success(), "status {:?}, stderr: {err}", o.status);
}

#[test]
fn a_failing_stdout_is_a_one_line_error() {
    // /dev/full takes every write with ENOSPC (Linux).
    let Ok(full) = std::fs::OpenOptions::new().write(true).open("/dev/full") else {
        skip_because("no /dev/full here: a failing stdout cannot be made");
        return;
    };
    let o = fdscs().arg("--version").stdout(full).output().unwrap();
    assert_fails_with(&o, "cannot write to standard output");
}

#[test]
fn the_lr_check_writes_invalid_pixels_as_0_inf_no_depth_and_no_point() {
    // The demo's scene at its KITTI size, where the check finds the occluded strips.
    let (width, height) = (1242, 375);
    let scene = fdscs::scene::render(width, height, &fdscs::scene::demo_layers(width, height));
    let dir = temp_dir("lr-check");
    let (left, right) = (dir.join("l.png"), dir.join("r.png"));
    fdscs::io::write_rgb_png(&left, &scene.left, width, height).unwrap();
    fdscs::io::write_rgb_png(&right, &scene.right, width, height).unwrap();
    let (png, pfm, depth, ply) = (dir.join("d.png"), dir.join("d.pfm"), dir.join("z.png"), dir.join("p.ply"));
    let extra = [
        "--lr-check",
        "--lr-threshold",
        "1.5",
        "--pfm",
        pfm.to_str().unwrap(),
        "--depth",
        depth.to_str().unwrap(),
        "--ply",
        ply.to_str().unwrap(),
        "--ply-ascii",
        "--focal",
        "700",
        "--baseline",
        "0.5",
        "--max-depth",
        "1000",
    ];
    let Some(o) = run(&left, &right, &png, &extra) else { return };
    assert!(o.status.success(), "{}", stderr(&o));
    let (disp, _, _) = fdscs::io::read_pfm(&pfm).unwrap();
    // The library's checked map, bit for bit.
    let mut engine = fdscs::Engine::new(model().unwrap()).unwrap();
    let mut expected = vec![0.0; width * height];
    let view = |rgb| fdscs::Image { width, height, rgb };
    let check = Some(fdscs::LrCheck { threshold: 1.5 });
    let outputs = fdscs::Outputs { lr_check: check, ..fdscs::Outputs::disparity(&mut expected) };
    engine.run(&view(&scene.left), &view(&scene.right), outputs).unwrap();
    assert!(disp.iter().zip(&expected).all(|(a, b)| a.to_bits() == b.to_bits()), "CLI and library differ");
    let invalid = disp.iter().filter(|d| **d == f32::INFINITY).count();
    assert!(invalid > width * height / 50, "the occluded strips are invalid ({invalid} px)");
    let kitti = image::open(&png).unwrap().to_luma16();
    let z = image::open(&depth).unwrap().to_luma16();
    for ((k, zz), d) in kitti.pixels().zip(z.pixels()).zip(&disp) {
        assert_eq!(k.0[0] == 0, d.is_infinite(), "KITTI 0 exactly where invalid");
        assert_eq!(zz.0[0] == 0, d.is_infinite() || *d <= 0.0, "no depth where invalid");
    }
    let text = std::fs::read_to_string(&ply).unwrap();
    let vertices: usize = text.lines().find_map(|l| l.strip_prefix("element vertex ")).unwrap().trim().parse().unwrap();
    assert_eq!(vertices, disp.iter().filter(|d| d.is_finite() && **d > 0.0).count(), "a point for every valid pixel");
}

#[test]
fn meta_describes_the_map_as_ros_disparity_image_does() {
    let (width, height) = (320, 96);
    let layers = fdscs::scene::demo_layers(width, height);
    let scene = fdscs::scene::render(width, height, &layers);
    let dir = temp_dir("meta");
    let (left, right, png, meta) = (dir.join("l.png"), dir.join("r.png"), dir.join("d.png"), dir.join("m.json"));
    fdscs::io::write_rgb_png(&left, &scene.left, width, height).unwrap();
    fdscs::io::write_rgb_png(&right, &scene.right, width, height).unwrap();
    let extra = ["--meta", meta.to_str().unwrap(), "--focal", "400", "--baseline", "0.12"];
    let Some(o) = run(&left, &right, &png, &extra) else { return };
    assert!(o.status.success(), "{}", stderr(&o));
    let text = std::fs::read_to_string(&meta).unwrap();
    let field = |name: &str| -> String {
        let at = text.find(&format!("\"{name}\":")).unwrap_or_else(|| panic!("{name} in {text}")) + name.len() + 3;
        text[at..].split([',', '}']).next().unwrap().trim_matches('"').to_string()
    };
    assert_eq!((field("width"), field("height")), ("320".into(), "96".into()));
    assert_eq!((field("f"), field("T")), ("400".into(), "0.12".into()));
    assert_eq!(field("delta_d").parse::<f64>().unwrap(), 1.0 / 256.0);
    assert_eq!(field("min_disparity"), "0");
    // The scene's largest disparity is in range, and so is every estimate of the PNG.
    let max: f64 = field("max_disparity").parse().unwrap();
    assert!(layers.iter().all(|l| (l.disparity as f64) < max), "{max}");
    let kitti = image::open(&png).unwrap().to_luma16();
    assert!(kitti.pixels().all(|p| f64::from(p.0[0]) / 256.0 <= max));
    assert_eq!((field("lr_checked"), field("precision"), field("scale")), ("false".into(), "exact".into(), "1".into()));
    assert!(["fp32", "amx"].contains(&field("tier").as_str()), "{text}");
    // A batch names each pair's metadata file itself (tests/robot_cli.rs), and a single run needs one.
    let o = fdscs()
        .args(["run", "--left-dir", "a", "--right-dir", "b", "--out-dir", "c", "--meta", "m.json"])
        .output()
        .unwrap();
    assert_fails_with(&o, "a batch run names each pair's file itself (O/<name>.json)");
    let o = fdscs().args(["run", "l.png", "r.png", "-o", "d.png", "--meta"]).output().unwrap();
    assert_fails_with(&o, "--meta needs OUT.json in a single run");
}

#[test]
fn max_disparity_reaches_a_deep_scene_and_the_png_says_what_it_cannot_hold() {
    let (width, height) = (1242, 375);
    let layers: Vec<_> = fdscs::scene::demo_layers(width, height)
        .into_iter()
        .zip([300, 320, 345, 370, 400])
        .map(|(l, d)| fdscs::scene::Layer { disparity: d, ..l })
        .collect();
    let scene = fdscs::scene::render(width, height, &layers);
    let dir = temp_dir("deep");
    let (left, right) = (dir.join("l.png"), dir.join("r.png"));
    fdscs::io::write_rgb_png(&left, &scene.left, width, height).unwrap();
    fdscs::io::write_rgb_png(&right, &scene.right, width, height).unwrap();
    let (png, pfm, meta) = (dir.join("d.png"), dir.join("d.pfm"), dir.join("m.json"));
    let extra = ["--max-disparity", "400", "--pfm", pfm.to_str().unwrap(), "--meta", meta.to_str().unwrap()];
    let Some(o) = run(&left, &right, &png, &extra) else { return };
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("beyond 255.99 px") && stderr(&o).contains("--pfm"), "{}", stderr(&o));
    let (disp, _, _) = fdscs::io::read_pfm(&pfm).unwrap();
    let deep = disp.iter().filter(|d| **d > 280.0).count();
    assert!(deep > width * height / 2, "most of the scene is found beyond 280 px ({deep} px)");
    let text = std::fs::read_to_string(&meta).unwrap();
    assert!(text.contains("\"scale\":2") && text.contains("\"max_disparity\":512"), "{text}");
    let kitti = image::open(&png).unwrap().to_luma16();
    // Beyond 255.99 px the PNG holds its largest value, 255 · 256.
    assert!(kitti.pixels().all(|p| p.0[0] <= 255 * 256) && kitti.pixels().any(|p| p.0[0] == 255 * 256));
}

#[test]
fn more_threads_than_cores_get_a_note() {
    let Some(weights) = weights_path() else { return };
    let cores = std::thread::available_parallelism().unwrap().get();
    let bench = |threads: usize| {
        let mut c = fdscs();
        c.args(["bench", "--synthetic", "64x48", "--runs", "1", "--threads", &threads.to_string(), "--weights"]);
        c.arg(&weights).output().unwrap()
    };
    let o = bench(cores + 1);
    assert!(o.status.success(), "{}", stderr(&o));
    let want = format!("note: {} threads on {cores} cores: a frame runs slower than with {cores}", cores + 1);
    assert!(stderr(&o).contains(&want), "{}", stderr(&o));
    let o = bench(cores);
    assert!(o.status.success() && !stderr(&o).contains("threads on"), "{}", stderr(&o));
}
