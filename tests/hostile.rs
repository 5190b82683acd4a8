//! Hostile input: fuzzing the weights reader and the image front end with random
//! and mutated bytes, random shapes across the public API, and the pixel limit.
//! Every call must return `Ok` or a typed `Err` — never panic, hang or allocate
//! beyond the input's real size.
//!
//! Cases per target: 64 by default (fast enough for every CI run); set
//! `FDSCS_FUZZ_CASES=100000` for the long runs recorded in docs/reliability.md.

mod common;

use common::*;
use fdscs::weights::{parse_npy, read_npz};
use fdscs::{Engine, EngineOptions, Error, Image, Model, Precision};
use proptest::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

fn cases() -> u32 {
    std::env::var("FDSCS_FUZZ_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(64)
}

fn config() -> ProptestConfig {
    ProptestConfig { cases: cases(), failure_persistence: None, ..ProptestConfig::default() }
}

fn weights_bytes() -> Option<&'static [u8]> {
    static BYTES: OnceLock<Option<Vec<u8>>> = OnceLock::new();
    BYTES.get_or_init(|| weights_path().map(|p| std::fs::read(p).unwrap())).as_deref()
}

fn small_png() -> Option<&'static [u8]> {
    static BYTES: OnceLock<Option<Vec<u8>>> = OnceLock::new();
    BYTES.get_or_init(|| golden_case("min_32x32").map(|d| std::fs::read(d.join("left.png")).unwrap())).as_deref()
}

/// A 16-bit KITTI-style ground-truth PNG (40×12) and a small JPEG, made once.
fn small_kitti_png() -> Option<&'static [u8]> {
    static PNG: OnceLock<Vec<u8>> = OnceLock::new();
    Some(PNG.get_or_init(|| {
        let img = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_fn(40, 12, |x, y| {
            image::Luma([(x * 997 + y * 131) as u16])
        });
        let mut out = std::io::Cursor::new(Vec::new());
        img.write_to(&mut out, image::ImageFormat::Png).unwrap();
        out.into_inner()
    }))
}

fn small_jpeg() -> Option<&'static [u8]> {
    static JPEG: OnceLock<Vec<u8>> = OnceLock::new();
    Some(JPEG.get_or_init(|| {
        let img = image::RgbImage::from_fn(48, 40, |x, y| image::Rgb([(x * 5) as u8, (y * 6) as u8, (x ^ y) as u8]));
        let mut out = std::io::Cursor::new(Vec::new());
        img.write_to(&mut out, image::ImageFormat::Jpeg).unwrap();
        out.into_inner()
    }))
}

fn temp_file(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("fdscs-hostile-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(format!("{tag}-{:?}", std::thread::current().id()).replace(['(', ')'], ""))
}

/// Flips, overwrites or deletes bytes at random places.
fn mutate(bytes: &[u8], edits: &[(usize, u8, u8)]) -> Vec<u8> {
    let mut out = bytes.to_vec();
    for &(pos, kind, value) in edits {
        if out.is_empty() {
            break;
        }
        let at = pos % out.len();
        match kind % 4 {
            0 => out[at] ^= 1 << (value % 8),
            1 => out[at] = value,
            2 => {
                out.remove(at);
            }
            _ => out.truncate(at),
        }
    }
    out
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn random_bytes_never_panic_the_weights_reader(bytes in prop::collection::vec(any::<u8>(), 0..4096)) {
        let _ = read_npz(&bytes);
        let _ = parse_npy("w", &bytes);
    }

    #[test]
    fn mutated_weights_are_an_error_or_a_valid_model(edits in prop::collection::vec((any::<usize>(), any::<u8>(), any::<u8>()), 1..8)) {
        let Some(real) = weights_bytes() else { return Ok(()) };
        let bytes = mutate(real, &edits);
        if let Ok(model) = Model::from_npz_bytes(&bytes) {
            prop_assert_eq!(model.parameter_count(), 946_289);
        }
    }

    #[test]
    fn mutated_npy_headers_never_panic(edits in prop::collection::vec((0usize..128, any::<u8>(), any::<u8>()), 1..6)) {
        let mut npy = b"\x93NUMPY\x01\x00\x76\x00{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }".to_vec();
        npy.resize(10 + 0x76, b' ');
        npy[10 + 0x75] = b'\n';
        npy.extend((0..6).flat_map(|i| (i as f32).to_le_bytes()));
        prop_assert!(parse_npy("w", &npy).is_ok());
        let _ = parse_npy("w", &mutate(&npy, &edits));
    }

    #[test]
    fn random_and_mutated_pfms_are_an_error_or_a_map(bytes in prop::collection::vec(any::<u8>(), 0..256),
                                                     edits in prop::collection::vec((any::<usize>(), any::<u8>(), any::<u8>()), 1..6),
                                                     w in 0usize..9, h in 0usize..9, big_endian in any::<bool>()) {
        let _ = fdscs::io::parse_pfm(&bytes);
        let mut valid = format!("Pf\n{w} {h}\n{}\n", if big_endian { "1.0" } else { "-1.0" }).into_bytes();
        valid.extend((0..w * h).flat_map(|i| (i as f32).to_le_bytes()));
        let (d, pw, ph) = fdscs::io::parse_pfm(&valid).unwrap();
        prop_assert_eq!((d.len(), pw, ph), (w * h, w, h));
        if let Ok((d, pw, ph)) = fdscs::io::parse_pfm(&mutate(&valid, &edits)) {
            prop_assert_eq!(d.len(), pw * ph);
        }
    }

    #[test]
    fn random_and_mutated_calibrations_are_an_error_or_a_camera(text in "[ -~\n]{0,300}",
                                                                edits in prop::collection::vec((any::<usize>(), any::<u8>(), any::<u8>()), 1..6)) {
        let _ = fdscs::depth::Camera::parse_kitti_calib(&text);
        let row = |k: &str, t: f64| format!("{k}: 721.5 0 609.6 {t} 0 721.5 172.9 0 0 0 1 0\n");
        let valid = format!("calib_time: x\n{}{}", row("P_rect_02", 44.9), row("P_rect_03", -339.5));
        let c = fdscs::depth::Camera::parse_kitti_calib(&valid).unwrap();
        prop_assert!((c.baseline - 0.5328).abs() < 1e-3);
        let mutated = String::from_utf8_lossy(&mutate(valid.as_bytes(), &edits)).into_owned();
        if let Ok(c) = fdscs::depth::Camera::parse_kitti_calib(&mutated) {
            prop_assert!(c.focal > 0.0 && c.baseline > 0.0 && c.focal.is_finite() && c.baseline.is_finite());
        }
    }

    #[test]
    fn mutated_kitti_pngs_and_jpegs_are_an_error_or_an_image(edits in prop::collection::vec((any::<usize>(), any::<u8>(), any::<u8>()), 1..6)) {
        let (Some(png16), Some(jpeg)) = (small_kitti_png(), small_jpeg()) else { return Ok(()) };
        if let Ok((d, w, h)) = fdscs::io::parse_kitti_png(&mutate(png16, &edits)) {
            prop_assert_eq!(d.len(), w * h);
        }
        if let Ok(img) = fdscs::io::rgb_from_bytes(&mutate(jpeg, &edits), 1 << 20, Path::new("fuzz.jpg")) {
            prop_assert_eq!(img.rgb.len(), img.width * img.height * 3);
        }
    }

    #[test]
    fn mutated_images_are_an_error_or_an_image(edits in prop::collection::vec((any::<usize>(), any::<u8>(), any::<u8>()), 1..6)) {
        let Some(png) = small_png() else { return Ok(()) };
        let path = temp_file("img.png");
        std::fs::write(&path, mutate(png, &edits)).unwrap();
        if let Ok(img) = fdscs::io::load_rgb(&path) {
            prop_assert_eq!(img.rgb.len(), img.width * img.height * 3);
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: cases().min(200), failure_persistence: None, ..ProptestConfig::default() })]

    /// Random sizes (tiny, odd, mismatched), buffer lengths, limits, thread
    /// counts and precisions through the public API: `Ok` with an H×W map, or a
    /// typed error.
    #[test]
    fn the_public_api_never_panics(lw in 0usize..80, lh in 0usize..80, rw in 0usize..80, rh in 0usize..80,
                                   same in prop::bool::weighted(0.8), short in prop::sample::select(vec![0usize, 0, 0, 1, 2]),
                                   limit in 0usize..8000, threads in 0usize..4, fast: bool, seed: u64) {
        let (rw, rh) = if same { (lw, lh) } else { (rw, rh) };
        static MODEL: OnceLock<Option<Model>> = OnceLock::new();
        let Some(model) = MODEL.get_or_init(model).clone() else { return Ok(()) };
        let precision = if fast { Precision::Fast } else { Precision::Exact };
        let opts = EngineOptions { threads: Some(threads), max_pixels: limit, precision, ..Default::default() };
        let mut engine = match Engine::with_options(model, opts) {
            Ok(e) => e,
            Err(e) => {
                prop_assert!(matches!(e, Error::InvalidArgument(_)));
                return Ok(());
            }
        };
        let pixels = |w: usize, h: usize, k: u64| -> Vec<u8> {
            (0..(w * h * 3).saturating_sub(short)).map(|i| ((i as u64).wrapping_mul(2654435761) ^ seed ^ k) as u8).collect()
        };
        let (l, r) = (pixels(lw, lh, 1), pixels(rw, rh, 2));
        let result = engine.infer(&Image { width: lw, height: lh, rgb: &l }, &Image { width: rw, height: rh, rgb: &r });
        match result {
            Ok(d) => {
                prop_assert!(short == 0 && (lw, lh) == (rw, rh) && lw >= 32 && lh >= 32 && lw * lh <= limit);
                prop_assert_eq!(d.len(), lw * lh);
                prop_assert!(d.iter().all(|v| v.is_finite() && *v >= 0.0));
            }
            Err(e) => prop_assert!(matches!(e, Error::BadPixelBuffer { .. } | Error::SizeMismatch { .. }
                | Error::ImageTooSmall { .. } | Error::ImageTooLarge { .. }), "{e}"),
        }
    }
}

#[test]
fn truncations_of_the_real_weights_are_errors() {
    let Some(real) = weights_bytes() else { return };
    for k in 0..64 {
        let cut = real.len() * k / 64 + k; // spread over the file, different offsets within entries
        let e = Model::from_npz_bytes(&real[..cut.min(real.len() - 1)]).unwrap_err();
        assert!(matches!(e, Error::CorruptArchive { .. }), "cut at {cut}: {e}");
    }
    let empty = temp_file("empty.npz");
    std::fs::write(&empty, b"").unwrap();
    let e = Model::load(&empty).unwrap_err();
    assert!(e.to_string().contains("too short to be a zip"), "{e}");
}

#[test]
fn over_the_pixel_limit_is_a_typed_error_from_the_header() {
    let Some(dir) = golden_case("synth_61x285") else { return };
    // Library: the engine refuses before allocating a workspace.
    let Some(model) = model() else { return };
    let mut engine = Engine::with_options(model, EngineOptions { max_pixels: 10_000, ..Default::default() }).unwrap();
    let (l, r) = pair(&dir);
    let e = engine.infer(&l.view(), &r.view()).unwrap_err();
    assert!(matches!(e, Error::ImageTooLarge { width: 285, height: 61, limit: 10_000 }), "{e}");
    // Image front end: refused from the PNG header.
    let e = fdscs::io::load_rgb_limited(&dir.join("left.png"), 10_000).unwrap_err();
    assert!(matches!(e.root(), Error::ImageTooLarge { .. }), "{e}");
    assert!(e.to_string().starts_with(&format!("{}: ", dir.join("left.png").display())), "names the file: {e}");
    // CLI.
    let out = temp_file("limit.png");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_fdscs"))
        .arg("run")
        .arg(dir.join("left.png"))
        .arg(dir.join("right.png"))
        .arg("-o")
        .arg(&out)
        .args(["--max-pixels", "10000", "--weights"])
        .arg(weights_path().unwrap())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("over the limit of 10000"), "{err}");
}

#[test]
fn a_png_header_claiming_a_huge_image_is_refused_without_decoding() {
    let Some(png) = small_png() else { return };
    // Rewrite IHDR to 30000 × 30000 (CRC no longer matches: either error is fine,
    // but no 2.7 GB allocation may happen first).
    let mut bytes = png.to_vec();
    bytes[16..20].copy_from_slice(&30000u32.to_be_bytes());
    bytes[20..24].copy_from_slice(&30000u32.to_be_bytes());
    let path = temp_file("huge.png");
    std::fs::write(&path, &bytes).unwrap();
    let e = fdscs::io::load_rgb(&path).unwrap_err();
    assert!(matches!(e.root(), Error::ImageTooLarge { .. } | Error::ImageDecode { .. }), "{e}");
}

/// The replay corpus (`tests/common/corpus.rs`): edge cases and every input
/// that ever broke a parser, replayed on every run. `valid*` inputs must parse;
/// the others must be an error, never a panic. A crash found by the proptest
/// targets or `cargo fuzz` (docs/reliability.md) goes there. Each input is also
/// written to `target/fuzz-seeds/<parser>/` as cargo fuzz's seeds.
#[test]
fn the_corpus_replays_through_every_parser() {
    let seeds_dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/fuzz-seeds");
    let corpus = common::corpus::corpus();
    for parser in ["pfm", "calib", "kitti_png", "image"] {
        assert!(corpus.iter().any(|s| s.parser == parser), "empty corpus for {parser}");
    }
    for seed in &corpus {
        let (bytes, valid) = (&seed.bytes, seed.name.starts_with("valid"));
        let ok = match seed.parser {
            "pfm" => fdscs::io::parse_pfm(bytes).map(|(d, w, h)| assert_eq!(d.len(), w * h)).is_ok(),
            "calib" => {
                let text = String::from_utf8_lossy(bytes);
                fdscs::depth::Camera::parse_kitti_calib(&text).map(|c| assert!(c.baseline > 0.0)).is_ok()
            }
            "kitti_png" => fdscs::io::parse_kitti_png(bytes).map(|(d, w, h)| assert_eq!(d.len(), w * h)).is_ok(),
            _ => fdscs::io::rgb_from_bytes(bytes, 1 << 20, Path::new(seed.name))
                .map(|i| assert_eq!(i.rgb.len(), i.width * i.height * 3))
                .is_ok(),
        };
        assert_eq!(ok, valid, "{}/{}: parsed {ok}, expected {valid}", seed.parser, seed.name);
        let dir = seeds_dir.join(seed.parser);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join(seed.name), bytes).unwrap();
    }
    assert!(corpus.len() >= 20, "{} corpus inputs", corpus.len());
}
