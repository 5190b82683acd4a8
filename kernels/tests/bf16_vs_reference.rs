//! The `avx512-bf16` tier's 3×3 kernel (`fdscs_kernels::winograd_bf16`): bit
//! for bit against its scalar reference on ragged shapes and bands, and the
//! reference against the fp32 layer within the bf16 rounding bound. A CPU
//! without AVX512-BF16 skips the SIMD half, saying so (under `CI=true` a CPU
//! whose CPUID lists it fails instead); the reference half runs everywhere.

use fdscs_kernels::conv3x3::conv3x3_reference;
use fdscs_kernels::winograd::conv3x3_winograd;
use fdscs_kernels::winograd_bf16::{available, conv3x3_winograd_bf16, conv3x3_winograd_bf16_reference, fits};
use fdscs_kernels::{Concat, Epilogue};
use proptest::prelude::*;

mod common;
#[path = "../../tests/common/skips.rs"]
mod skips;

use common::{EDGE_SIZES, epilogue, floats, rng, weights};

/// Whether the SIMD kernel can run here; skips (saying so) where it cannot.
fn simd_runs() -> bool {
    if !available() {
        skips::skip_cpu_feature(
            "avx512-bf16",
            skips::cpu_has_isa("avx512-bf16"),
            "its bf16 3×3 kernel cannot run here",
        );
    }
    available()
}

/// A non-negative map with ReLU-like zeros, or a signed one.
fn map(r: &mut common::Rng, n: usize, signed: bool) -> Vec<f32> {
    let v = floats(r, n);
    if signed { v } else { v.into_iter().map(|x| x.max(0.0) * 3.0).collect() }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, failure_persistence: None, ..ProptestConfig::default() })]

    /// Widths past 12, 16 and 24 pixels cross the tiles of 6, 8 and 12 pairs.
    #[test]
    fn conv3x3_winograd_bf16_is_bit_exact(height in 1usize..9,
            width in prop::sample::select([&EDGE_SIZES[..], &[11, 12, 13, 23, 24, 25, 47, 49]].concat()),
            ca in 1usize..40, cb in prop::sample::select(vec![0usize, 1, 3, 16, 17, 32, 64]),
            cout in prop::sample::select(vec![1usize, 15, 16, 17, 32, 48, 64, 80]),
            epi: u8, seed: u64, band in 0usize..4, balanced: bool) {
        let mut r = rng(seed);
        let mut w = weights(&mut r, 3, ca + cb, cout, false);
        let means: Vec<f64> = (0..ca + cb).map(|i| (i % 5) as f64 * 0.3).collect();
        w.pack_winograd_bf16(balanced.then_some(&means[..]));
        prop_assert_eq!(w.has_winograd_bf16(), fits(&w));
        let (first, second) = (map(&mut r, height * width * ca, true), map(&mut r, height * width * cb, false));
        let src = Concat::pair(&first, ca, &second, cb);
        let row0 = band.min(height - 1);
        let row_len = width * cout;
        let mut expected = vec![f32::NAN; (height - row0) * row_len];
        conv3x3_winograd_bf16_reference(src, height, width, &w, epilogue(epi), &mut expected, row0);
        if !simd_runs() {
            return Ok(());
        }
        let mut out = vec![f32::NAN; (height - row0) * row_len];
        conv3x3_winograd_bf16(src, height, width, &w, epilogue(epi), &mut out, row0);
        if let Some(i) = (0..out.len()).find(|&i| out[i].to_bits() != expected[i].to_bits()) {
            prop_assert!(false, "pixel {} output {}: {} vs {}", i / cout, i % cout, out[i], expected[i]);
        }
        // The same bits whatever band the rows come in (thread-count independence).
        let mut whole = vec![f32::NAN; height * row_len];
        conv3x3_winograd_bf16(src, height, width, &w, epilogue(epi), &mut whole, 0);
        prop_assert!(whole[row0 * row_len..].iter().zip(&out).all(|(x, y)| x.to_bits() == y.to_bits()));
    }

    /// The transforms and the packing are right: the bf16 layer stays within
    /// the bf16 rounding bound of the fp32 layer. Each row of taps and channel
    /// adds at most `2⁻⁴ · max |d| · Σ_tx |g|` over its four inputs (eight
    /// roundings of 2⁻⁹, on values up to twice an input and a weight); a wrong
    /// transform or a misplaced weight is off by the order of the sum itself.
    #[test]
    fn conv3x3_winograd_bf16_tracks_the_fp32_layer(height in 1usize..6, width in 1usize..30,
            ca in 1usize..20, cb in prop::sample::select(vec![0usize, 5, 32]),
            cout in prop::sample::select(vec![1usize, 17, 32, 48]), seed: u64) {
        let mut r = rng(seed);
        let cin = ca + cb;
        let mut w = weights(&mut r, 3, cin, cout, false);
        w.pack_winograd_bf16(None);
        prop_assert!(w.has_winograd_bf16());
        let (first, second) = (map(&mut r, height * width * ca, true), map(&mut r, height * width * cb, false));
        let src = Concat::pair(&first, ca, &second, cb);
        let n = height * width * cout;
        let (mut bf16, mut exact) = (vec![0.0f32; n], vec![0.0f32; n]);
        conv3x3_winograd_bf16_reference(src, height, width, &w, Epilogue::Linear, &mut bf16, 0);
        conv3x3_reference(src, height, width, &w, Epilogue::Linear, &mut exact, 0);
        for y in 0..height {
            for x in 0..width {
                let q = x / 2;
                for co in 0..cout {
                    let mut bound = 1e-6f32;
                    for sy in y.saturating_sub(1)..(y + 2).min(height) {
                        let ty = sy + 1 - y;
                        for ci in 0..cin {
                            let d = (0..4)
                                .filter_map(|j| (2 * q + j).checked_sub(1).filter(|&x| x < width))
                                .map(|x| src.at(sy * width + x, ci).abs())
                                .fold(0.0f32, f32::max);
                            let g: f32 = (0..3).map(|tx| w.hwio[((ty * 3 + tx) * cin + ci) * cout + co].abs()).sum();
                            bound += d * g / 16.0;
                        }
                    }
                    let i = (y * width + x) * cout + co;
                    prop_assert!((bf16[i] - exact[i]).abs() <= bound, "output {}: {} vs {} (bound {})", i, bf16[i], exact[i], bound);
                }
            }
        }
    }
}

/// A layer without a bf16 form (one whose ring would not fit) runs the exact
/// path's kernel, bit for bit; and only 3×3 layers get a form.
#[test]
fn layers_without_a_bf16_form_run_the_fp32_kernel() {
    let mut r = rng(7);
    let (cin, cout, h, wd) = (200, 16, 3, 9);
    let mut w = weights(&mut r, 3, cin, cout, false);
    w.pack_winograd_bf16(None);
    assert!(!fits(&w) && !w.has_winograd_bf16(), "200 channels do not fit the ring");
    w.pack_winograd();
    let x = floats(&mut r, h * wd * cin);
    let (mut a, mut b) = (vec![f32::NAN; h * wd * cout], vec![f32::NAN; h * wd * cout]);
    conv3x3_winograd(Concat::single(&x, cin), h, wd, &w, Epilogue::Relu, &mut b, 0);
    if simd_runs() {
        conv3x3_winograd_bf16(Concat::single(&x, cin), h, wd, &w, Epilogue::Relu, &mut a, 0);
        assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()));
    }
    let mut one = weights(&mut r, 1, 32, 32, false);
    one.pack_winograd_bf16(None);
    assert!(!one.has_winograd_bf16(), "a 1×1 layer has no Winograd form");
}
