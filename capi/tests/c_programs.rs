//! The C library from C: `examples/c/stereo.c` built with the README's command
//! gives `fdscs run`'s PFM byte for byte on every shared pair; `api.c` checks
//! the interface's contract; both run clean under AddressSanitizer and
//! LeakSanitizer (valgrind 3.19 cannot decode the AVX-512 the native build uses);
//! the README's C lines, pasted into `readme.c`, give `fdscs run`'s disparity.
//!
//! Needs `target/release/libfdscs.so` and the `fdscs` binary beside this test:
//! `cargo test --release --workspace` builds both.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

#[path = "../../tests/common/skips.rs"]
mod skips;
use skips::{in_ci, skip_missing};

fn shared_dir() -> PathBuf {
    std::env::var_os("FDSCS_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared"))
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// `target/release`: where cargo put this test's own crate (libfdscs.so) and the CLI.
fn out_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    exe.parent().and_then(Path::parent).unwrap().to_path_buf()
}

/// The weights, or a visible skip (a failure under CI).
fn weights() -> Option<PathBuf> {
    let path =
        std::env::var_os("FDSCS_WEIGHTS").map(PathBuf::from).unwrap_or_else(|| shared_dir().join("weights/bn600k.npz"));
    if path.exists() {
        return Some(path);
    }
    skip_missing(&path.display().to_string());
    None
}

fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("fdscs-capi-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The system libraries a program linked with libfdscs.a needs besides libc
/// (what `cargo rustc --print native-static-libs` lists for it).
const STATIC_LIBS: [&str; 6] = ["-lgcc_s", "-lutil", "-lrt", "-lpthread", "-lm", "-ldl"];

/// Compiles a C program against include/ and target/release/libfdscs.so
/// (or libfdscs.a when `extra` names it).
fn compile(source: &Path, exe: &Path, extra: &[&str]) {
    let lib = out_dir();
    assert!(
        lib.join("libfdscs.so").exists() && lib.join("libfdscs.a").exists(),
        "{} lacks libfdscs.so / libfdscs.a: build with `cargo build --release --workspace`",
        lib.display()
    );
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    let o = Command::new(&cc)
        .args(["-O2", "-Wall", "-Werror"])
        .args(extra)
        .arg(source)
        .arg("-I")
        .arg(repo().join("include"))
        .arg("-L")
        .arg(&lib)
        .args(["-lfdscs", "-o"])
        .arg(exe)
        .output()
        .unwrap_or_else(|e| panic!("cannot run the C compiler `{cc}`: {e}"));
    assert!(o.status.success(), "{} does not compile:\n{}", source.display(), String::from_utf8_lossy(&o.stderr));
}

/// Runs a compiled C program with the library on its search path.
fn run_c(exe: &Path, args: &[&Path], env: &[(&str, &str)]) -> Output {
    let mut c = Command::new(exe);
    c.args(args).env("LD_LIBRARY_PATH", out_dir());
    for (k, v) in env {
        c.env(k, v);
    }
    c.output().unwrap()
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// Writes a binary PPM of `png`, cropped to `crop` (w, h) from the top left when given.
fn ppm_of(png: &Path, out: &Path, crop: Option<(u32, u32)>) {
    let mut img = image::open(png).unwrap_or_else(|e| panic!("{}: {e}", png.display())).to_rgb8();
    if let Some((w, h)) = crop {
        img = image::imageops::crop_imm(&img, 0, 0, w, h).to_image();
    }
    let mut bytes = format!("P6\n{} {}\n255\n", img.width(), img.height()).into_bytes();
    bytes.extend_from_slice(img.as_raw());
    std::fs::write(out, bytes).unwrap();
}

/// The shared pairs as PPM (left, right), written under `dir`.
fn shared_pairs(dir: &Path, crop: Option<(u32, u32)>) -> Vec<(String, PathBuf, PathBuf, PathBuf, PathBuf)> {
    let data = shared_dir().join("data");
    let mut pairs = Vec::new();
    for set in ["kitti2015", "kitti2012", "middlebury2001", "middlebury2003", "middlebury2014"] {
        let Ok(entries) = std::fs::read_dir(data.join(set)) else {
            skip_missing(&data.join(set).display().to_string());
            continue;
        };
        let mut ids: Vec<PathBuf> =
            entries.map(|e| e.unwrap().path()).filter(|p| p.join("left.png").exists()).collect();
        ids.sort();
        for case in ids {
            let name = format!("{set}-{}", case.file_name().unwrap().to_string_lossy());
            let (l, r) = (dir.join(format!("{name}-l.ppm")), dir.join(format!("{name}-r.ppm")));
            ppm_of(&case.join("left.png"), &l, crop);
            ppm_of(&case.join("right.png"), &r, crop);
            pairs.push((name, case.join("left.png"), case.join("right.png"), l, r));
        }
    }
    pairs
}

#[test]
fn example_gives_the_cli_pfm_byte_for_byte_on_every_shared_pair() {
    let Some(weights) = weights() else { return };
    let dir = temp_dir("example");
    let exe = dir.join("stereo");
    compile(&repo().join("examples/c/stereo.c"), &exe, &[]);
    let pairs = shared_pairs(&dir, None);
    assert!(!pairs.is_empty() || !in_ci(), "no shared pairs");
    let w = weights.to_str().unwrap();
    for (i, (name, lpng, rpng, lppm, rppm)) in pairs.iter().enumerate() {
        // Every pair exact; the first also on the fast path (whichever tier this CPU has).
        let precisions: &[&str] = if i == 0 { &["exact", "fast"] } else { &["exact"] };
        for precision in precisions {
            let (ours, theirs) =
                (dir.join(format!("{name}-{precision}-c.pfm")), dir.join(format!("{name}-{precision}.pfm")));
            let o = run_c(
                &exe,
                &[lppm, rppm, &ours, "--threads".as_ref(), "2".as_ref(), "--precision".as_ref(), precision.as_ref()],
                &[("FDSCS_WEIGHTS", w)],
            );
            assert!(o.status.success(), "{name} {precision}: stereo failed: {}", text(&o.stderr));
            let cli = Command::new(out_dir().join("fdscs"))
                .arg("run")
                .args([lpng, rpng])
                .arg("-o")
                .arg(dir.join(format!("{name}.png")))
                .arg("--pfm")
                .arg(&theirs)
                .args(["--weights", w, "--threads", "2", "--precision", precision])
                .output()
                .expect("the fdscs binary beside this test (cargo test --workspace builds it)");
            assert!(cli.status.success(), "{name}: fdscs run failed: {}", text(&cli.stderr));
            let (a, b) = (std::fs::read(&ours).unwrap(), std::fs::read(&theirs).unwrap());
            assert!(
                a.len() > 100 && a == b,
                "{name} {precision}: the C example's PFM differs from `fdscs run --pfm`'s"
            );
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn example_links_statically_too() {
    let Some(weights) = weights() else { return };
    let dir = temp_dir("static");
    let kitti = shared_dir().join("data/middlebury2001/tsukuba");
    if !kitti.exists() {
        skip_missing(&kitti.display().to_string());
        return;
    }
    let (l, r) = (dir.join("l.ppm"), dir.join("r.ppm"));
    ppm_of(&kitti.join("left.png"), &l, None);
    ppm_of(&kitti.join("right.png"), &r, None);
    let (dynamic, fixed) = (dir.join("stereo"), dir.join("stereo_static"));
    compile(&repo().join("examples/c/stereo.c"), &dynamic, &[]);
    let archive = out_dir().join("libfdscs.a");
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    let o = Command::new(&cc)
        .args(["-O2", "-Wall", "-Werror"])
        .arg(repo().join("examples/c/stereo.c"))
        .arg("-I")
        .arg(repo().join("include"))
        .arg(&archive)
        .args(STATIC_LIBS)
        .arg("-o")
        .arg(&fixed)
        .output()
        .unwrap();
    assert!(o.status.success(), "static link failed:\n{}", text(&o.stderr));
    let w = weights.to_str().unwrap();
    let (a, b) = (dir.join("a.pfm"), dir.join("b.pfm"));
    // No LD_LIBRARY_PATH for the static one: it must not need libfdscs.so.
    let o =
        Command::new(&fixed).args([&l, &r, &b]).env("FDSCS_WEIGHTS", w).env_remove("LD_LIBRARY_PATH").output().unwrap();
    assert!(o.status.success(), "static stereo failed: {}", text(&o.stderr));
    let o = run_c(&dynamic, &[&l, &r, &a], &[("FDSCS_WEIGHTS", w)]);
    assert!(o.status.success(), "stereo failed: {}", text(&o.stderr));
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap(), "static and dynamic builds differ");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn example_fails_with_the_library_message() {
    let Some(weights) = weights() else { return };
    let dir = temp_dir("errors");
    let exe = dir.join("stereo");
    compile(&repo().join("examples/c/stereo.c"), &exe, &[]);
    let kitti = shared_dir().join("data/kitti2015/000000");
    if !kitti.exists() {
        skip_missing(&kitti.display().to_string());
        return;
    }
    let (l, r, small) = (dir.join("l.ppm"), dir.join("r.ppm"), dir.join("small.ppm"));
    ppm_of(&kitti.join("left.png"), &l, Some((200, 100)));
    ppm_of(&kitti.join("right.png"), &r, Some((200, 100)));
    ppm_of(&kitti.join("right.png"), &small, Some((199, 100)));
    let out = dir.join("o.pfm");
    let one_error = |o: &Output, needle: &str| {
        let err = text(&o.stderr);
        assert!(!o.status.success(), "expected a failure, stderr: {err}");
        assert!(err.starts_with("error: ") && err.trim_end().lines().count() == 1, "one error line: {err:?}");
        assert!(err.contains(needle), "{err:?} lacks {needle:?}");
        assert!(!out.exists(), "a failed run wrote its output");
    };
    // No weights anywhere: the library's own message, naming where it looked.
    let nowhere = dir.join("nowhere");
    let o = run_c(
        &exe,
        &[&l, &r, &out],
        &[("FDSCS_WEIGHTS", ""), ("XDG_DATA_HOME", nowhere.to_str().unwrap()), ("HOME", nowhere.to_str().unwrap())],
    );
    one_error(&o, "weights file bn600k.npz not found");
    let w = weights.to_str().unwrap();
    let o = run_c(&exe, &[&l, &dir.join("absent.ppm"), &out], &[("FDSCS_WEIGHTS", w)]);
    one_error(&o, "absent.ppm");
    std::fs::write(dir.join("bad.ppm"), b"P5\n2 2\n255\n\0\0\0\0").unwrap();
    let o = run_c(&exe, &[&l, &dir.join("bad.ppm"), &out], &[("FDSCS_WEIGHTS", w)]);
    one_error(&o, "not a binary 8-bit PPM");
    let o = run_c(&exe, &[&l, &small, &out], &[("FDSCS_WEIGHTS", w)]);
    one_error(&o, "a rectified pair has one size");
    let o = run_c(&exe, &[&l, &r, &out, "--threads".as_ref(), "0".as_ref()], &[("FDSCS_WEIGHTS", w)]);
    one_error(&o, "--threads");
    let _ = std::fs::remove_dir_all(&dir);
}

/// api.c's checks, on a crop of the KITTI pair (its own "N passed, M failed").
fn api_checks(sanitize: bool) {
    let Some(weights) = weights() else { return };
    let dir = temp_dir(if sanitize { "api-asan" } else { "api" });
    let kitti = shared_dir().join("data/kitti2015/000000");
    if !kitti.exists() {
        skip_missing(&kitti.display().to_string());
        return;
    }
    let (l, r) = (dir.join("l.ppm"), dir.join("r.ppm"));
    ppm_of(&kitti.join("left.png"), &l, Some((160, 96)));
    ppm_of(&kitti.join("right.png"), &r, Some((160, 96)));
    let exe = dir.join("api");
    let mut flags = vec!["-pthread"];
    if sanitize {
        flags.extend(["-g", "-fsanitize=address", "-fno-omit-frame-pointer"]);
    }
    compile(&Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/api.c"), &exe, &flags);
    let o = run_c(
        &exe,
        &[&l, &r],
        &[("FDSCS_WEIGHTS", weights.to_str().unwrap()), ("ASAN_OPTIONS", "detect_leaks=1:halt_on_error=1")],
    );
    let (out, err) = (text(&o.stdout), text(&o.stderr));
    print!("{out}");
    assert!(o.status.success(), "api checks failed:\n{out}\n{err}");
    let last = out.trim_end().lines().last().unwrap_or("");
    assert!(last.ends_with(" failed") && last.contains(" passed, 0 failed"), "api.c summary: {last:?}");
    assert!(!err.contains("Sanitizer"), "sanitizer report:\n{err}");
    if sanitize {
        // The example too: a full run, every buffer freed.
        let stereo = dir.join("stereo");
        compile(&repo().join("examples/c/stereo.c"), &stereo, &flags);
        let o = run_c(
            &stereo,
            &[&l, &r, &dir.join("o.pfm"), "--runs".as_ref(), "2".as_ref()],
            &[("FDSCS_WEIGHTS", weights.to_str().unwrap()), ("ASAN_OPTIONS", "detect_leaks=1:halt_on_error=1")],
        );
        let err = text(&o.stderr);
        assert!(o.status.success() && !err.contains("Sanitizer"), "stereo under ASan/LSan:\n{err}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn api_contract_holds_from_c() {
    api_checks(false);
}

#[test]
fn api_and_example_are_clean_under_address_and_leak_sanitizers() {
    api_checks(true);
}

/// The README's ```c block, the one a reader copies.
fn readme_c_block() -> String {
    let readme = std::fs::read_to_string(repo().join("README.md")).unwrap();
    let start = readme.find("```c\n").expect("README.md has a ```c block") + 5;
    let len = readme[start..].find("```").expect("the ```c block ends");
    readme[start..start + len].to_string()
}

/// A PFM's floats (little endian, rows bottom to top) in rows top to bottom.
fn pfm_top_down(bytes: &[u8]) -> (usize, usize, Vec<f32>) {
    let mut lines = bytes.splitn(4, |&b| b == b'\n');
    let (magic, size, scale) = (lines.next().unwrap(), lines.next().unwrap(), lines.next().unwrap());
    assert_eq!(magic, b"Pf", "a grey PFM");
    assert!(text(scale).trim().starts_with('-'), "little endian");
    let dims: Vec<usize> = text(size).split_whitespace().map(|n| n.parse().unwrap()).collect();
    let (w, h) = (dims[0], dims[1]);
    let data = lines.next().unwrap();
    let rows: Vec<f32> = data.chunks_exact(4).map(|b| f32::from_le_bytes(b.try_into().unwrap())).collect();
    assert_eq!(rows.len(), w * h);
    (w, h, rows.chunks_exact(w).rev().flatten().copied().collect())
}

#[test]
fn readme_c_lines_give_the_cli_disparity() {
    let Some(weights) = weights() else { return };
    let kitti = shared_dir().join("data/kitti2015/000000");
    if !kitti.exists() {
        skip_missing(&kitti.display().to_string());
        return;
    }
    let dir = temp_dir("readme");
    let harness = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/readme.c")).unwrap();
    assert!(harness.contains("    /* README */\n"));
    let source = dir.join("readme.c");
    std::fs::write(&source, harness.replace("    /* README */\n", &readme_c_block())).unwrap();
    let exe = dir.join("readme");
    compile(&source, &exe, &[]);
    let (l, r, raw, pfm) = (dir.join("l.ppm"), dir.join("r.ppm"), dir.join("d.f32"), dir.join("d.pfm"));
    ppm_of(&kitti.join("left.png"), &l, None);
    ppm_of(&kitti.join("right.png"), &r, None);
    let w = weights.to_str().unwrap();
    let o = run_c(&exe, &[&l, &r, &raw], &[("FDSCS_WEIGHTS", w)]);
    assert!(o.status.success(), "the README's C lines failed ({}): {}", o.status, text(&o.stderr));
    let cli = Command::new(out_dir().join("fdscs"))
        .arg("run")
        .args([kitti.join("left.png"), kitti.join("right.png")])
        .arg("-o")
        .arg(dir.join("d.png"))
        .arg("--pfm")
        .arg(&pfm)
        .args(["--weights", w])
        .output()
        .expect("the fdscs binary beside this test (cargo test --workspace builds it)");
    assert!(cli.status.success(), "fdscs run failed: {}", text(&cli.stderr));
    let (width, height, expected) = pfm_top_down(&std::fs::read(&pfm).unwrap());
    let ours: Vec<f32> =
        std::fs::read(&raw).unwrap().chunks_exact(4).map(|b| f32::from_ne_bytes(b.try_into().unwrap())).collect();
    assert_eq!((width, height), (1242, 375));
    assert!(
        ours.len() == expected.len() && ours.iter().zip(&expected).all(|(a, b)| a.to_bits() == b.to_bits()),
        "the README's C lines give another disparity than `fdscs run --pfm`"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
