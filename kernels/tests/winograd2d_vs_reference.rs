//! The F(4×4, 3×3) kernel against its scalar reference (bit for bit) and
//! against the direct 3×3 reference (to rounding), on random ragged shapes
//! and on the row bands the engine hands out (starting at multiples of 4).

use fdscs_kernels::Concat;
use fdscs_kernels::conv3x3::conv3x3_reference;
use fdscs_kernels::winograd::fits;
use fdscs_kernels::winograd2d::{ROW_ALIGN, conv3x3_winograd_2d, conv3x3_winograd_2d_reference};
use proptest::prelude::*;

mod common;

use common::{EDGE_SIZES, Rng, assert_close, epilogue, floats, quarters, rng, weights};

fn same_bits(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    // Widths past 64 pixels cross the widest tile column (16 tiles), so later
    // columns and the ragged last one run; channels past 48 cross chunks, and
    // the pair's split falls inside a 16-lane run; 80 outputs take two
    // panels on AVX-512, 144 two groups of panels on every build.
    fn winograd_2d_matches(height in 1usize..14,
                           width in prop::sample::select([&EDGE_SIZES[..], &[47, 63, 64, 65, 101, 130]].concat()),
                           ca in 1usize..40, cb in prop::sample::select(vec![0usize, 1, 3, 16, 17, 32, 64]),
                           cout in prop::sample::select(vec![1usize, 15, 16, 17, 32, 48, 64, 80, 144]),
                           exact: bool, epi: u8, seed: u64, band in 0usize..3, band_tiles in 1usize..3) {
        let mut r = rng(seed);
        let mut w = weights(&mut r, 3, ca + cb, cout, exact);
        w.pack_winograd_2d();
        prop_assert!(w.has_winograd_2d(), "every 3×3 layer has the form");
        let draw = |r: &mut Rng, n| if exact { quarters(r, n) } else { floats(r, n) };
        let (first, second) = (draw(&mut r, height * width * ca), draw(&mut r, height * width * cb));
        let src = Concat::pair(&first, ca, &second, cb);
        let row_len = width * cout;
        // A band as the engine hands one out: from a multiple of 4, to one or to the last row.
        let row0 = (band * ROW_ALIGN).min((height - 1) / ROW_ALIGN * ROW_ALIGN);
        let end = (row0 + band_tiles * ROW_ALIGN).min(height);
        let rows = end - row0;
        let (mut a, mut b) = (vec![f32::NAN; rows * row_len], vec![f32::NAN; rows * row_len]);
        conv3x3_winograd_2d(src, height, width, &w, epilogue(epi), &mut a, row0);
        conv3x3_winograd_2d_reference(src, height, width, &w, epilogue(epi), &mut b, row0);
        prop_assert!(same_bits(&a, &b), "the kernel repeats its reference bit for bit");
        // Against the direct sum: the transforms (×5, ×8, 1/6 …) on both axes
        // round about four times as much as the direct kernel.
        let mut direct = vec![f32::NAN; rows * row_len];
        conv3x3_reference(src, height, width, &w, epilogue(epi), &mut direct, row0);
        assert_close(&a, &direct, false, 4 * 9 * (ca + cb));
        // The same rows whichever band they come in (thread-count independence).
        let mut whole = vec![f32::NAN; height * row_len];
        conv3x3_winograd_2d(src, height, width, &w, epilogue(epi), &mut whole, 0);
        prop_assert!(same_bits(&whole[row0 * row_len..end * row_len], &a));
    }
}

/// The int8 tiers compute every 3×3 layer in tiles of rows, U-Net levels
/// 1–2 too (which the exact path runs on the direct kernel); 1×1 layers and
/// the exact tier go row by row.
#[test]
fn row_tiles_for_the_3x3_layers_of_the_int8_tiers() {
    use fdscs_kernels::table::{KernelSet, Kernels, isa::Isa};
    let mut r = rng(7);
    let level5 = weights(&mut r, 3, 32, 32, true);
    let level1 = weights(&mut r, 3, 96, 96, true);
    let upsampling = weights(&mut r, 1, 96, 320, true);
    assert!(fits(&level5) && !fits(&level1), "the exact path: level 5 in Winograd F(4, 3), level 1 direct");
    for set in [KernelSet::Simd, KernelSet::Reference] {
        let int8 = Kernels::of_tier(set, Isa::Avx2);
        assert_eq!(int8.row_align(&[&level5]), ROW_ALIGN);
        assert_eq!(int8.row_align(&[&level1, &level1]), ROW_ALIGN);
        assert_eq!(int8.row_align(&[&upsampling]), 1);
        assert_eq!(Kernels::of_tier(set, Isa::Fp32).row_align(&[&level5]), 1);
    }
}
