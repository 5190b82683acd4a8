//! A steady-state frame allocates nothing. This file holds one test only: the
//! counting allocator is process-wide, so no other test may run beside it.

mod common;

use common::*;
use fdscs::{Engine, EngineOptions, Precision};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// Counts allocations made while `COUNTING` is set, from any thread.
struct CountingAllocator;

static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards every call to the system allocator unchanged; only counts.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System.alloc` with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

#[test]
fn the_second_frame_allocates_nothing() {
    let Some(dir) = golden_case("synth_61x285") else {
        return;
    };
    let Some(model) = model() else { return };
    let (l, r) = pair(&dir);
    // Every fast tier this CPU runs too (the AMX kernels stage rows in per-thread buffers).
    let mut precisions = vec![(Precision::Exact, None)];
    for tier in fdscs::Isa::ALL.into_iter().filter(|&t| t != fdscs::Isa::Fp32 && t.available()) {
        precisions.push((Precision::Fast, Some(tier)));
    }
    for (precision, isa) in precisions {
        let options = EngineOptions { threads: Some(2), precision, isa, ..Default::default() };
        let precision = (precision, isa);
        let mut engine = Engine::with_options(model.clone(), options).unwrap();
        let mut out = vec![0.0; l.width * l.height];
        engine.infer_into(&l.view(), &r.view(), &mut out).unwrap();
        let first = out.clone();
        ALLOCATIONS.store(0, Ordering::SeqCst);
        COUNTING.store(true, Ordering::SeqCst);
        for _ in 0..3 {
            engine.infer_into(&l.view(), &r.view(), &mut out).unwrap();
        }
        COUNTING.store(false, Ordering::SeqCst);
        assert_eq!(ALLOCATIONS.load(Ordering::SeqCst), 0, "{precision:?}: allocations in steady-state frames");
        assert_eq!(first, out, "{precision:?}: the same frame twice gives the same result");
        // With the left-right check: its second pass keeps its buffers too.
        let lr_check = Some(fdscs::LrCheck { threshold: 1.0 });
        let mut frame = |out: &mut [f32]| {
            engine.run(&l.view(), &r.view(), fdscs::Outputs { lr_check, ..fdscs::Outputs::disparity(out) }).unwrap()
        };
        frame(&mut out);
        ALLOCATIONS.store(0, Ordering::SeqCst);
        COUNTING.store(true, Ordering::SeqCst);
        for _ in 0..3 {
            frame(&mut out);
        }
        COUNTING.store(false, Ordering::SeqCst);
        assert_eq!(ALLOCATIONS.load(Ordering::SeqCst), 0, "{precision:?}: allocations in steady-state checked frames");
        // With the confidence map: the census copies and its half-resolution map are kept.
        let mut confidence = vec![0.0; l.width * l.height];
        let mut frame = |out: &mut [f32], c: &mut [f32]| {
            let outputs = fdscs::Outputs { confidence: Some(c), ..fdscs::Outputs::disparity(out) };
            engine.run(&l.view(), &r.view(), outputs).unwrap()
        };
        frame(&mut out, &mut confidence);
        ALLOCATIONS.store(0, Ordering::SeqCst);
        COUNTING.store(true, Ordering::SeqCst);
        for _ in 0..3 {
            frame(&mut out, &mut confidence);
        }
        COUNTING.store(false, Ordering::SeqCst);
        assert_eq!(ALLOCATIONS.load(Ordering::SeqCst), 0, "{precision:?}: allocations in steady-state rated frames");
        assert_eq!(first, out, "{precision:?}: rating a frame leaves its disparity as it was");
    }
}
