//! Soak: many frames through one engine, flat memory, identical output every frame.
//! Ignored by default (minutes); run with
//!   cargo test --release --test soak -- --ignored --nocapture
//! and `FDSCS_SOAK_FRAMES=N` (default 1000). Results: docs/reliability.md.

mod common;

use common::*;

fn resident_kb() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find(|l| l.starts_with("VmRSS:"))
        .and_then(|l| l.split_whitespace().nth(1)?.parse().ok())
        .unwrap_or(0)
}

#[test]
#[ignore = "takes minutes; run by hand (see the file header)"]
fn a_thousand_frames_keep_memory_flat_and_output_identical() {
    let frames: usize = std::env::var("FDSCS_SOAK_FRAMES").ok().and_then(|v| v.parse().ok()).unwrap_or(1000);
    let Some(dir) = golden_case("motorcycle") else { return };
    let Some(model) = model() else { return };
    let (l, r) = pair(&dir);
    let mut engine = fdscs::Engine::new(model).unwrap();
    let mut out = vec![0.0; l.width * l.height];
    engine.infer_into(&l.view(), &r.view(), &mut out).unwrap();
    let reference: Vec<u32> = out.iter().map(|v| v.to_bits()).collect();
    let warm_up = 10.min(frames);
    let mut baseline = 0;
    let start = std::time::Instant::now();
    for frame in 0..frames {
        engine.infer_into(&l.view(), &r.view(), &mut out).unwrap();
        assert!(out.iter().zip(&reference).all(|(a, b)| a.to_bits() == *b), "frame {frame} differs");
        if frame + 1 == warm_up {
            baseline = resident_kb();
        }
    }
    let end = resident_kb();
    eprintln!(
        "{frames} frames of {}x{} in {:.1} s; RSS after warm-up {baseline} kB, at the end {end} kB",
        l.width,
        l.height,
        start.elapsed().as_secs_f64()
    );
    assert!(end <= baseline + 1024, "resident memory grew by {} kB", end.saturating_sub(baseline));
}
