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
        cout in prop::sample::select(vec![1usize, 7, 8, 9, 16, 17, 24, 33, 192]), seed: u64) {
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
