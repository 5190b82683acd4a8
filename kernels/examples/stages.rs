//! One-core timings of the kernels around the convolutions, at KITTI size
//! (375×1242, half resolution 188×621), for tuning:
//!
//!   cargo run --release -p fdscs-kernels --example stages
//!
//! Each figure is the best of 15 rounds (on a shared VM a mean mostly
//! measures the neighbours); the inputs are synthetic, the shapes the frame's.
use fdscs_kernels::amx::int8::raw_costs;
use fdscs_kernels::census::{census, census_scratch_len};
use fdscs_kernels::cost::{CostSide, FEATURES, cost_scratch_len, cost_volume};
use fdscs_kernels::pool::{maxpool2x2, maxpool2x2_bf16};
use fdscs_kernels::preprocess::half_res_yuv;
use fdscs_kernels::upsample::upsample_select_crop;
use std::time::Instant;

const HEIGHT: usize = 375;
const WIDTH: usize = 1242;
const H: usize = HEIGHT.div_ceil(2);
const W: usize = WIDTH.div_ceil(2);

/// Microseconds a call of `f`: the best of 15 rounds of `reps` calls.
fn best_us(reps: usize, mut f: impl FnMut()) -> f64 {
    (0..15)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..reps {
                f();
            }
            t.elapsed().as_secs_f64() / reps as f64 * 1e6
        })
        .fold(f64::MAX, f64::min)
}

fn main() {
    let rgb: Vec<u8> = (0..HEIGHT * WIDTH * 3).map(|i| (i * 31 % 251) as u8).collect();
    let (mut lrl, mut yuv) = (vec![0f32; H * W * 3], vec![0f32; H * W * 3]);
    let us = best_us(20, || {
        half_res_yuv(&rgb, HEIGHT, WIDTH, &mut lrl, &mut yuv);
        std::hint::black_box(&yuv);
    });
    println!("half_res_yuv, one image with lrl: {us:.0} us");

    let mut codes = vec![0u32; H * W];
    let mut luma = vec![0f32; census_scratch_len(H, W)];
    let us = best_us(20, || {
        census(&yuv, H, W, &mut codes, &mut luma);
        std::hint::black_box(&codes);
    });
    println!("census, one half-res image: {us:.0} us");

    // One row of the cost volume, in the exact path's 24-pixel and the fast path's 128-pixel tiles.
    let census_row: Vec<u32> = (0..W).map(|i| (i as u32).wrapping_mul(2_654_435_761) & 0x01FF_FFFE).collect();
    let yuv_row: Vec<f32> = (0..W * 3).map(|i| ((i * 37) % 101) as f32 / 250.0).collect();
    let side = CostSide { census: &census_row, yuv: &yuv_row };
    let mut scratch = vec![0u32; cost_scratch_len(W)];
    // Calls `tile(x0, n)` for the tiles of `size` pixels of a row.
    let row_in_tiles = |size: usize, tile: &mut dyn FnMut(usize, usize)| {
        for x0 in (0..W).step_by(size) {
            tile(x0, size.min(W - x0));
        }
    };
    let mut costs = vec![0f32; 24 * FEATURES];
    let us = best_us(1000, || {
        row_in_tiles(24, &mut |x0, n| cost_volume(side, side, W, 0, x0, &mut costs[..n * FEATURES], &mut scratch));
        std::hint::black_box(&costs);
    });
    println!("cost_volume, one row in 24-pixel tiles: {us:.1} us");
    let mut raw = vec![0u8; 128 * FEATURES];
    let us = best_us(2000, || {
        row_in_tiles(128, &mut |x0, n| raw_costs(side, side, W, 0, x0, &mut raw[..n * FEATURES], &mut scratch));
        std::hint::black_box(&raw);
    });
    println!("raw_costs, one row in 128-pixel tiles: {us:.1} us");

    // A 4-row band of a level-5 map (624 × 32), as the head pools it.
    let (rows, pw, channels) = (4, 624, 32);
    let band: Vec<f32> = (0..rows * pw * channels).map(|i| (i % 97) as f32 * 0.1).collect();
    let band_bf16: Vec<u16> = band.iter().map(|v| (v.to_bits() >> 16) as u16).collect();
    let mut pooled = vec![0f32; rows / 2 * pw / 2 * channels];
    let us = best_us(20000, || {
        maxpool2x2(&band, rows, pw, channels, &mut pooled);
        std::hint::black_box(&pooled);
    });
    println!("maxpool2x2, a 4-row level-5 band: {us:.2} us");
    let us = best_us(20000, || {
        maxpool2x2_bf16(&band_bf16, pw * channels, rows, pw, channels, &mut pooled);
        std::hint::black_box(&pooled);
    });
    println!("maxpool2x2_bf16, the same band in bf16: {us:.2} us");

    let half: Vec<f32> = (0..H * W).map(|i| (i % 53) as f32 * 0.5).collect();
    let mut disparity = vec![0f32; HEIGHT * WIDTH];
    let us = best_us(20, || {
        upsample_select_crop(&half, H, W, HEIGHT, WIDTH, &mut disparity, 0);
        std::hint::black_box(&disparity);
    });
    println!("upsample_select_crop, a whole frame: {us:.0} us");
}
