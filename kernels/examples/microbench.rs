//! Throughput of the 1×1 and 3×3 SIMD kernels on one core, for tuning.
//!
//!   cargo run --release -p fdscs-kernels --example microbench -- CIN1 PIXELS CIN3 COUT3 ROWS [amx]
//!
//! With `amx` as sixth argument it times the bf16 AMX kernels instead, and
//! enc0 on int8 tiles (128-pixel tiles, as the fast path runs it); with
//! `winograd`, the 3×3 layer on the Winograd F(4, 3) kernel (GMAC/s of the
//! direct convolution's multiply-adds, so the two compare as rates); with
//! `winograd-bf16`, on the bf16 F(2, 3) kernel of the `avx512-bf16` tier;
//! with `winograd-2d`, on the int8 tiers' F(4×4, 3×3) kernel. A seventh
//! argument FIRST makes the 3×3 input a pair of maps, FIRST channels and the
//! rest, as the engine's `[lrl, features]` (3) and merge layers (half) are.
//! 1×1: CIN1 → 192 channels on PIXELS pixels (enc0: 384 48, in cache).
//! 3×3: CIN3 → COUT3 on a ROWS × 624 map (4 rows: in cache; 192: a whole level-5 map);
//! its GMAC/s count the taps inside the map (before session 7 they counted nine
//! taps a pixel, overstating a 4-row map by 20 %).
use fdscs_kernels::{
    AlignedBuf, Concat, ConvWeights, Epilogue, amx, conv1x1, conv3x3, winograd, winograd_bf16, winograd2d,
};
use std::time::Instant;

type Conv1x1 = fn(&[f32], usize, &ConvWeights, Epilogue, &mut [f32]);

fn arg(i: usize, default: usize) -> usize {
    std::env::args().nth(i).map_or(default, |a| a.parse().expect("whole numbers"))
}

fn main() {
    let fast = std::env::args().nth(6).as_deref() == Some("amx");
    assert!(!fast || amx::available(), "no AMX here");
    let (k1, k3): (Conv1x1, _) = if fast {
        (
            amx::conv::conv1x1_bf16,
            amx::conv::conv3x3_bf16 as fn(Concat, usize, usize, &ConvWeights, Epilogue, &mut [f32], usize),
        )
    } else if std::env::args().nth(6).as_deref() == Some("winograd") {
        (conv1x1::conv1x1, winograd::conv3x3_winograd)
    } else if std::env::args().nth(6).as_deref() == Some("winograd-2d") {
        (conv1x1::conv1x1, winograd2d::conv3x3_winograd_2d)
    } else if std::env::args().nth(6).as_deref() == Some("winograd-bf16") {
        assert!(winograd_bf16::available(), "no AVX512-BF16 here");
        (conv1x1::conv1x1, winograd_bf16::conv3x3_winograd_bf16)
    } else {
        (conv1x1::conv1x1, conv3x3::conv3x3)
    };
    let (cin, cout, pixels) = (arg(1, 384), 192, arg(2, 48));
    let mut w = ConvWeights::new(1, 1, cin, cout, &vec![0.01; cin * cout], &vec![0.0; cout]);
    w.pack_tiles();
    let x = vec![0.5f32; pixels * cin];
    let mut out = vec![0.0f32; pixels * cout];
    let reps = 20000;
    let t = Instant::now();
    for _ in 0..reps {
        k1(&x, pixels, &w, Epilogue::Relu, &mut out);
        std::hint::black_box(&out);
    }
    let s = t.elapsed().as_secs_f64();
    println!("conv1x1 {cin}->{cout} x{pixels} px: {:.1} GMAC/s", (reps * pixels * cin * cout) as f64 / s / 1e9);
    if fast {
        enc0_int8();
        signature_chain();
    }

    let (cin, cout, h, wd) = (arg(3, 32), arg(4, 32), arg(5, 4), 624);
    let first = arg(7, cin).min(cin);
    let mut w = ConvWeights::new(3, 3, cin, cout, &vec![0.01; 9 * cin * cout], &vec![0.0; cout]);
    w.pack_tiles();
    w.pack_winograd_bf16(None);
    w.pack_winograd();
    w.pack_winograd_2d();
    // On cache lines, as the engine's windows are (a Vec sits wherever malloc puts it).
    let mut x = AlignedBuf::<f32>::zeroed(h * wd * cin);
    x.fill(0.5);
    let src = Concat::pair(&x[..h * wd * first], first, &x[h * wd * first..], cin - first);
    let mut out = AlignedBuf::<f32>::zeroed(h * wd * cout);
    let reps = (1200 / h).max(1);
    // The fastest of 9 rounds: on a shared VM the slower ones measure the neighbours.
    let s = (0..9)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..reps {
                k3(src, h, wd, &w, Epilogue::Relu, &mut out, 0);
                std::hint::black_box(&out);
            }
            t.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min);
    // The taps inside the map only: its first and last rows (and columns) have
    // one row (column) of taps fewer, which a few-row map would otherwise overstate.
    let tap_rows = if h == 1 { 1 } else { 3 * h - 2 };
    let tap_columns = if wd == 1 { 1 } else { 3 * wd - 2 };
    let macs = tap_rows * tap_columns * cin * cout;
    println!("conv3x3 {cin}->{cout} {h}x{wd}: {:.1} GMAC/s", (reps * macs) as f64 / s / 1e9);
}

/// enc0 (384 → 192, whatever CIN1 is) on int8 tiles over 128 raw-cost pixels
/// into enc1's staged input: the median of 15 rounds, per 32-pixel job.
fn enc0_int8() {
    const TILE: usize = 128;
    let w = ConvWeights::new(1, 1, 384, 192, &vec![0.01; 384 * 192], &vec![0.0; 192]);
    let quantised = amx::int8::Enc0Int8::new(&w);
    let mut raw = fdscs_kernels::AlignedBuf::<u8>::zeroed(TILE * 384);
    for (i, r) in raw.iter_mut().enumerate() {
        *r = (i * 7 % 25) as u8;
    }
    // Into enc1's staged input, as the fast path runs it.
    let mut out = vec![0u16; amx::conv::staged_flat_len(TILE, w.cout)];
    let per_call = median_ns(|| {
        amx::int8::enc0_int8_staged(&raw, TILE, &quantised, &mut out);
        std::hint::black_box(&out);
    });
    let job = per_call / (TILE / amx::int8::JOB_PIXELS) as f64;
    let ops = (amx::int8::JOB_PIXELS * 384 * w.cout) as f64;
    println!("enc0 int8 384->{}: {:.0} ns a 32-pixel job (median of 15 rounds), {:.0} GOP/s", w.cout, job, ops / job);
}

/// enc1 → enc2 → enc3 on staged bf16 links over 128 pixels, as the fast
/// path's signature stage runs them: the median of 15 rounds.
fn signature_chain() {
    use amx::conv::{LayerOut, conv1x1_bf16_staged, staged_flat_len};
    const TILE: usize = 128;
    let layer = |cin: usize, cout: usize| {
        let mut w = ConvWeights::new(1, 1, cin, cout, &vec![0.01; cin * cout], &vec![0.0; cout]);
        w.pack_tiles();
        w
    };
    let (e1, e2, e3) = (layer(192, 96), layer(96, 48), layer(48, 32));
    let input = vec![0x3f00u16; staged_flat_len(TILE, 192)];
    let (mut s1, mut s2) = (vec![0u16; staged_flat_len(TILE, 96)], vec![0u16; staged_flat_len(TILE, 48)]);
    let mut out = vec![0.0f32; TILE * 32];
    let ns = median_ns(|| {
        conv1x1_bf16_staged(&input, TILE, &e1, Epilogue::Relu, LayerOut::Staged(&mut s1));
        conv1x1_bf16_staged(&s1, TILE, &e2, Epilogue::Relu, LayerOut::Staged(&mut s2));
        conv1x1_bf16_staged(&s2, TILE, &e3, Epilogue::Relu, LayerOut::Map(&mut out));
        std::hint::black_box(&out);
    });
    let macs = (TILE * (192 * 96 + 96 * 48 + 48 * 32)) as f64;
    println!("enc1..enc3 bf16 on {TILE} px: {ns:.0} ns (median of 15 rounds), {:.0} GMAC/s", macs / ns);
}

/// Nanoseconds a call of `f`: the median of 15 rounds of 2000 calls (on a
/// shared VM a single long timing mostly measures the neighbours).
fn median_ns(mut f: impl FnMut()) -> f64 {
    const REPS: usize = 2000;
    let mut rounds: Vec<f64> = (0..15)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..REPS {
                f();
            }
            t.elapsed().as_secs_f64() / REPS as f64 * 1e9
        })
        .collect();
    rounds.sort_by(f64::total_cmp);
    rounds[7]
}
