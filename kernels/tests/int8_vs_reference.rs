//! The int8 tier's enc0 without AMX (`fdscs_kernels::int8`): each ISA's
//! 16-bit pair kernel against the scalar reference, bit for bit, on ragged
//! pixel and output counts; and the reference against the AMX tiles' own
//! reference (`amx::int8::enc0_int8_reference`), so every int8 tier computes
//! the same enc0. A CPU without an ISA skips its kernel, saying so (under
//! `CI=true` a CPU whose CPUID lists it fails instead).

use fdscs_kernels::amx::int8::{Enc0Int8, JOB_PIXELS, enc0_int8_reference};
use fdscs_kernels::cost::FEATURES;
use fdscs_kernels::int8::{Enc0Isa, enc0_pairs_reference, enc0_pairs_with, widen_costs};
use proptest::prelude::*;

mod common;

#[path = "../../tests/common/skips.rs"]
mod skips;

use common::{rng, weights};

/// Raw costs as the cost kernel writes them: counts 0..=24 for the first
/// kind, any byte for |ΔU|, |ΔV| (255 included: the saturated case).
fn raw_costs(r: &mut common::Rng, pixels: usize) -> Vec<u8> {
    (0..pixels.div_ceil(JOB_PIXELS) * JOB_PIXELS * FEATURES)
        .map(|i| {
            if i % FEATURES < 128 {
                r.below(25) as u8
            } else if r.below(8) == 0 {
                255
            } else {
                r.next() as u8
            }
        })
        .collect()
}

fn widened(raw: &[u8]) -> Vec<u16> {
    let mut wide = vec![0u16; raw.len()];
    widen_costs(raw, &mut wide);
    wide
}

const ISAS: [(Enc0Isa, &str); 3] =
    [(Enc0Isa::Avx2, "avx2"), (Enc0Isa::AvxVnni, "avx-vnni"), (Enc0Isa::Avx512Vnni, "avx512-vnni")];

proptest! {
    #![proptest_config(ProptestConfig { cases: 32, failure_persistence: None, ..ProptestConfig::default() })]

    /// Integers are exact: Σ x·(128·hi + lo) is the tiles' 128·Σ x·hi + Σ x·lo.
    #[test]
    fn pair_reference_is_the_tiles_reference(pixels in 1usize..40,
        cout in prop::sample::select(vec![1usize, 8, 16, 17, 33, 192]), seed: u64) {
        let mut r = rng(seed);
        let w = Enc0Int8::new(&weights(&mut r, 1, FEATURES, cout, false));
        let raw = raw_costs(&mut r, pixels);
        let (mut a, mut b) = (vec![f32::NAN; pixels * cout], vec![f32::NAN; pixels * cout]);
        enc0_pairs_reference(&widened(&raw), pixels, &w, &mut a);
        enc0_int8_reference(&raw, pixels, &w, &mut b);
        prop_assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()), "pairs and limbs disagree");
    }

    #[test]
    fn enc0_pairs_is_bit_exact_on_every_isa(pixels in 1usize..40,
        cout in prop::sample::select(vec![1usize, 7, 8, 9, 16, 17, 24, 33, 40, 192]), seed: u64) {
        let mut r = rng(seed);
        let w = Enc0Int8::new(&weights(&mut r, 1, FEATURES, cout, false));
        let costs = widened(&raw_costs(&mut r, pixels));
        let mut expected = vec![f32::NAN; pixels * cout];
        enc0_pairs_reference(&costs, pixels, &w, &mut expected);
        for (isa, name) in ISAS {
            if !isa.available() {
                skips::skip_cpu_feature(name, skips::cpu_has_isa(name), "its enc0 pair kernel cannot run here");
                continue;
            }
            let mut out = vec![f32::NAN; pixels * cout];
            enc0_pairs_with(isa, &costs, pixels, &w, &mut out);
            if let Some(i) = (0..out.len()).find(|&i| out[i].to_bits() != expected[i].to_bits()) {
                prop_assert!(false, "{}: pixel {} output {}: {} vs {}", name, i / cout, i % cout, out[i], expected[i]);
            }
        }
    }
}

mod conv3x3 {
    //! The int8 3×3 groundwork (`fdscs_kernels::int8_conv`): each dot-product
    //! ISA bit for bit against the scalar reference on ragged shapes, and the
    //! quantised layer against the fp32 reference within its quantisation error.
    use super::{common, skips};
    use fdscs_kernels::conv3x3::conv3x3_reference;
    use fdscs_kernels::int8_conv::{Conv3x3Int8, Dot4Isa, conv3x3_u8_reference, conv3x3_u8_with, stage_u8_reference};
    use fdscs_kernels::{Concat, Epilogue};
    use proptest::prelude::*;

    const ISAS: [(Dot4Isa, &str); 3] =
        [(Dot4Isa::Avx2Emulated, "avx2"), (Dot4Isa::AvxVnni, "avx-vnni"), (Dot4Isa::Avx512Vnni, "avx512-vnni")];

    /// A map of `channels` values a pixel in `lo .. hi` (ReLU-like zeros when `lo = 0`).
    fn map(r: &mut common::Rng, pixels: usize, channels: usize, lo: f32, hi: f32) -> Vec<f32> {
        (0..pixels * channels)
            .map(|_| {
                if lo == 0.0 && r.below(3) == 0 {
                    0.0
                } else {
                    lo + (hi - lo) * r.below(1 << 20) as f32 / (1 << 20) as f32
                }
            })
            .collect()
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 24, failure_persistence: None, ..ProptestConfig::default() })]

        #[test]
        fn conv3x3_u8_is_bit_exact_on_every_isa(h in 1usize..5, w in 1usize..30, first in 0usize..5,
            second in prop::sample::select(vec![0usize, 1, 5, 32]),
            cout in prop::sample::select(vec![1usize, 8, 9, 16, 17, 32, 40, 48]), seed: u64) {
            prop_assume!(first + second > 0);
            let mut r = common::rng(seed);
            let weights = common::weights(&mut r, 3, first + second, cout, false);
            let q = Conv3x3Int8::new(&weights, first, [(-0.5, 0.5), (0.0, 4.0)]);
            let (a, b) = (map(&mut r, h * w, first, -0.6, 0.6), map(&mut r, h * w, second, 0.0, 4.5));
            let mut staged = vec![0xA5u8; q.staged_len(h, w)];
            stage_u8_reference(Concat::pair(&a, first, &b, second), h, w, &q, &mut staged);
            let mut expected = vec![f32::NAN; h * w * cout];
            conv3x3_u8_reference(&staged, h, w, &q, Epilogue::Relu, &mut expected);
            for (isa, name) in ISAS {
                if !isa.available() {
                    skips::skip_cpu_feature(name, skips::cpu_has_isa(name), "its int8 3×3 kernel cannot run here");
                    continue;
                }
                let mut out = vec![f32::NAN; h * w * cout];
                conv3x3_u8_with(isa, &staged, h, w, &q, Epilogue::Relu, &mut out);
                if let Some(i) = (0..out.len()).find(|&i| out[i].to_bits() != expected[i].to_bits()) {
                    prop_assert!(false, "{}: pixel {} output {}: {} vs {}", name, i / cout, i % cout, out[i], expected[i]);
                }
            }
        }

        /// The quantisation is right (steps folded into the weights, zero
        /// points and their padding, the per-output scale): the int8 layer
        /// tracks the fp32 layer within a few steps of the output scale.
        #[test]
        fn conv3x3_u8_tracks_the_fp32_layer(h in 1usize..6, w in 1usize..12, cout in 1usize..20, seed: u64) {
            let (first, second) = (3, 32);
            let mut r = common::rng(seed);
            let weights = common::weights(&mut r, 3, first + second, cout, false);
            let q = Conv3x3Int8::new(&weights, first, [(-0.5, 0.5), (0.0, 4.0)]);
            let (a, b) = (map(&mut r, h * w, first, -0.5, 0.5), map(&mut r, h * w, second, 0.0, 4.0));
            let input = Concat::pair(&a, first, &b, second);
            let mut staged = vec![0u8; q.staged_len(h, w)];
            stage_u8_reference(input, h, w, &q, &mut staged);
            let (mut quantised, mut exact) = (vec![0.0f32; h * w * cout], vec![0.0f32; h * w * cout]);
            conv3x3_u8_reference(&staged, h, w, &q, Epilogue::Relu, &mut quantised);
            conv3x3_reference(input, h, w, &weights, Epilogue::Relu, &mut exact, 0);
            let scale = exact.iter().fold(1e-3f32, |m, v| m.max(v.abs()));
            for (i, (&x, &e)) in quantised.iter().zip(&exact).enumerate() {
                prop_assert!((x - e).abs() <= 0.03 * scale, "output {}: {} vs {} (scale {})", i, x, e, scale);
            }
        }
    }
}
