//! Every SIMD kernel against its scalar reference on random, ragged shapes.
//!
//! Shapes straddle the vector width (16 lanes) and the tile sizes (8 pixels,
//! 32 output channels). Outputs start as NaN, so an element a kernel forgets to
//! write fails the comparison. Multiples of 0.25 make every float sum exact,
//! so those cases compare bit for bit; random floats compare within a bound
//! that grows with the dot-product length.

use fdscs_kernels::amx::conv::LayerOut;
use fdscs_kernels::census::{census, census_reference, census_scratch_len};
use fdscs_kernels::clamped::{
    CLAMPED_PIXELS, clamped_suffix_sums, clamped_suffix_sums_reference, enc0_clamped_tile, enc0_clamped_tile_reference,
};
use fdscs_kernels::confidence::{confidence_half, confidence_half_reference};
use fdscs_kernels::conv1x1::{conv1x1, conv1x1_prefix_onto, conv1x1_prefix_onto_reference, conv1x1_reference};
use fdscs_kernels::conv3x3::{conv3x3, conv3x3_reference};
use fdscs_kernels::cost::{CostSide, FEATURES, cost_scratch_len, cost_volume, cost_volume_reference};
use fdscs_kernels::pad::{
    padded_len, reflect_pad16, reflect_pad16_map, reflect_pad16_map_reference, reflect_pad16_reference,
};
use fdscs_kernels::pool::{maxpool2x2, maxpool2x2_bf16, maxpool2x2_bf16_reference, maxpool2x2_reference};
use fdscs_kernels::preprocess::{half_res_yuv, half_res_yuv_reference};
use fdscs_kernels::shuffle::{conv1x1_depth_to_space, conv1x1_depth_to_space_reference};
use fdscs_kernels::signature::{SignatureScratch, SignatureTile, SignatureWeights};
use fdscs_kernels::table::{KernelSet, Kernels, Precision};
use fdscs_kernels::upsample::{upsample_select_crop, upsample_select_crop_reference};
use fdscs_kernels::winograd::{conv3x3_winograd, fits};
use fdscs_kernels::{Concat, Epilogue};
use proptest::prelude::*;

mod common;

use common::{EDGE_SIZES, Rng, assert_close, bytes, epilogue, floats, quarters, rng, weights};

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn conv1x1_matches(pixels in prop::sample::select(EDGE_SIZES.to_vec()),
                       cin in prop::sample::select(vec![1usize, 2, 7, 16, 17, 33, 48, 64, 127, 128, 129, 191, 200, 384]),
                       cout in prop::sample::select(vec![1usize, 7, 16, 17, 31, 32, 33, 48, 64, 80]),
                       exact: bool, epi: u8, seed: u64) {
        let mut r = rng(seed);
        let w = weights(&mut r, 1, cin, cout, exact);
        let x = if exact { quarters(&mut r, pixels * cin) } else { floats(&mut r, pixels * cin) };
        let (mut a, mut b) = (vec![f32::NAN; pixels * cout], vec![f32::NAN; pixels * cout]);
        conv1x1(&x, pixels, &w, epilogue(epi), &mut a);
        conv1x1_reference(&x, pixels, &w, epilogue(epi), &mut b);
        assert_close(&a, &b, exact, cin);
    }

    #[test]
    fn conv3x3_matches(height in 1usize..12, width in prop::sample::select(EDGE_SIZES.to_vec()),
                       ca in 1usize..20, cb in prop::sample::select(vec![0usize, 1, 3, 16, 17]),
                       cout in prop::sample::select(vec![1usize, 15, 16, 17, 32, 48, 64, 80]),
                       exact: bool, epi: u8, seed: u64, band in 0usize..3) {
        let mut r = rng(seed);
        let w = weights(&mut r, 3, ca + cb, cout, exact);
        let draw = |r: &mut Rng, n| if exact { quarters(r, n) } else { floats(r, n) };
        let (first, second) = (draw(&mut r, height * width * ca), draw(&mut r, height * width * cb));
        let src = Concat::pair(&first, ca, &second, cb);
        // A band of rows starting at row0, as a threaded driver would hand out.
        let row0 = band.min(height - 1);
        let rows = height - row0;
        let (mut a, mut b) = (vec![f32::NAN; rows * width * cout], vec![f32::NAN; rows * width * cout]);
        conv3x3(src, height, width, &w, epilogue(epi), &mut a, row0);
        conv3x3_reference(src, height, width, &w, epilogue(epi), &mut b, row0);
        assert_close(&a, &b, exact, 9 * (ca + cb));
    }

    #[test]
    // Widths past 48 and 64 pixels cross the tiles of 12 and 16 quads (32 and
    // 16 outputs), so the later tile columns and their inner quads run too.
    fn conv3x3_winograd_matches(height in 1usize..12,
                                width in prop::sample::select([&EDGE_SIZES[..], &[47, 48, 49, 63, 64, 65, 101, 130]].concat()),
                                ca in 1usize..40, cb in prop::sample::select(vec![0usize, 1, 3, 16, 17, 32, 64]),
                                cout in prop::sample::select(vec![1usize, 15, 16, 17, 32, 48, 64, 80]),
                                exact: bool, epi: u8, seed: u64, band in 0usize..3) {
        let mut r = rng(seed);
        let mut w = weights(&mut r, 3, ca + cb, cout, exact);
        w.pack_winograd();
        let draw = |r: &mut Rng, n| if exact { quarters(r, n) } else { floats(r, n) };
        let (first, second) = (draw(&mut r, height * width * ca), draw(&mut r, height * width * cb));
        let src = Concat::pair(&first, ca, &second, cb);
        let row0 = band.min(height - 1);
        let rows = height - row0;
        let row_len = width * cout;
        let (mut a, mut b) = (vec![f32::NAN; rows * row_len], vec![f32::NAN; rows * row_len]);
        conv3x3_winograd(src, height, width, &w, epilogue(epi), &mut a, row0);
        conv3x3_reference(src, height, width, &w, epilogue(epi), &mut b, row0);
        // Winograd's transforms (×5, ×8, 1/6 …) round differently from the
        // direct sum even on multiples of 0.25: a tolerance in both cases,
        // twice the direct kernel's (3,000 cases pass at once it).
        assert_close(&a, &b, false, 2 * 9 * (ca + cb));
        // Bit for bit the same rows whatever band they come in (thread-count independence).
        let mut whole = vec![f32::NAN; height * row_len];
        conv3x3_winograd(src, height, width, &w, epilogue(epi), &mut whole, 0);
        prop_assert!(whole[row0 * row_len..].iter().zip(&a).all(|(x, y)| x.to_bits() == y.to_bits()));
        // Layers too wide for the ring run the direct kernel, bit for bit.
        prop_assert_eq!(w.has_winograd(), fits(&w));
        if !fits(&w) {
            let mut direct = vec![f32::NAN; rows * row_len];
            conv3x3(src, height, width, &w, epilogue(epi), &mut direct, row0);
            prop_assert!(direct.iter().zip(&a).all(|(x, y)| x.to_bits() == y.to_bits()));
        }
    }

    #[test]
    fn learned_upsampling_matches(rows in 1usize..4, width in prop::sample::select(EDGE_SIZES.to_vec()),
                                  cin in 1usize..40, n in prop::sample::select(vec![1usize, 5, 16, 20, 32, 48]),
                                  exact: bool, seed: u64) {
        let mut r = rng(seed);
        let w = weights(&mut r, 1, cin, 4 * n, exact);
        let x = if exact { quarters(&mut r, rows * width * cin) } else { floats(&mut r, rows * width * cin) };
        let len = rows * width * 4 * n;
        let (mut a, mut b) = (vec![f32::NAN; len], vec![f32::NAN; len]);
        conv1x1_depth_to_space(&x, width, &w, Epilogue::Relu, &mut a);
        conv1x1_depth_to_space_reference(&x, width, &w, Epilogue::Relu, &mut b);
        assert_close(&a, &b, exact, cin);
    }

    #[test]
    fn maxpool_matches(height in 1usize..10, width in prop::sample::select(EDGE_SIZES.to_vec()),
                       channels in prop::sample::select(EDGE_SIZES.to_vec()), seed: u64) {
        let mut r = rng(seed);
        let x = floats(&mut r, height * width * channels);
        let len = (height / 2) * (width / 2) * channels;
        let (mut a, mut b) = (vec![f32::NAN; len], vec![f32::NAN; len]);
        maxpool2x2(&x, height, width, channels, &mut a);
        maxpool2x2_reference(&x, height, width, channels, &mut b);
        assert_close(&a, &b, true, 1);
    }

    #[test]
    fn maxpool_bf16_matches(height in 1usize..10, width in prop::sample::select(EDGE_SIZES.to_vec()),
                            channels in prop::sample::select(EDGE_SIZES.to_vec()), gap in 0usize..20, seed: u64) {
        let mut r = rng(seed);
        // Rows `gap` values apart of random bf16 bit patterns (NaN, ±0 and infinities included).
        let stride = width * channels + gap;
        let x: Vec<u16> = (0..height * stride).map(|_| r.u32() as u16).collect();
        let len = (height / 2) * (width / 2) * channels;
        let (mut a, mut b) = (vec![f32::NAN; len], vec![f32::NAN; len]);
        maxpool2x2_bf16(&x, stride, height, width, channels, &mut a);
        maxpool2x2_bf16_reference(&x, stride, height, width, channels, &mut b);
        prop_assert!(a.iter().zip(&b).all(|(p, q)| p.to_bits() == q.to_bits()), "bit for bit");
        // Rounding commutes with the max: pooling the widened map gives the same bits.
        let widened: Vec<f32> = (0..height)
            .flat_map(|y| x[y * stride..y * stride + width * channels].iter().map(|&h| f32::from_bits(u32::from(h) << 16)))
            .collect();
        let mut c = vec![f32::NAN; len];
        maxpool2x2(&widened, height, width, channels, &mut c);
        prop_assert!(a.iter().zip(&c).all(|(p, q)| p.to_bits() == q.to_bits()), "as pooling the widened map");
    }

    #[test]
    fn reflect_pad_matches(height in 9usize..40, width in 9usize..40, ca in 1usize..5, cb in prop_oneof![0usize..18, Just(32usize)],
                           first_row in 0usize..48, band_rows in 1usize..48, seed: u64) {
        let mut r = rng(seed);
        let (first, second) = (floats(&mut r, height * width * ca), floats(&mut r, height * width * cb));
        let src = Concat::pair(&first, ca, &second, cb);
        // A band of padded rows, as the engine pads them.
        let row0 = first_row % padded_len(height);
        let rows = (padded_len(height) - row0).min(band_rows);
        let len = rows * padded_len(width) * (ca + cb);
        let (mut a, mut b) = (vec![f32::NAN; len], vec![f32::NAN; len]);
        reflect_pad16(src, height, width, &mut a, row0);
        reflect_pad16_reference(src, height, width, &mut b, row0);
        assert_close(&a, &b, true, 1);
    }

    #[test]
    fn reflect_pad_map_matches(height in 9usize..40, width in 9usize..40,
                               channels in prop_oneof![1usize..5, Just(32usize)], slack in 0usize..40,
                               first_row in 0usize..48, band_rows in 1usize..48, seed: u64) {
        let mut r = rng(seed);
        // Rows `stride` apart (the fast path's bf16 rows sit in fp32 slots).
        let stride = width * channels + slack;
        let src: Vec<u16> = (0..(height - 1) * stride + width * channels).map(|_| (r.u32() & 0x7fff) as u16).collect();
        let row0 = first_row % padded_len(height);
        let rows = (padded_len(height) - row0).min(band_rows);
        let len = rows * padded_len(width) * channels;
        // u16::MAX never occurs in `src`: a canary for elements left unwritten.
        let (mut a, mut b) = (vec![u16::MAX; len], vec![u16::MAX; len]);
        reflect_pad16_map(&src, channels, stride, height, width, &mut a, row0);
        reflect_pad16_map_reference(&src, channels, stride, height, width, &mut b, row0);
        prop_assert!(!b.contains(&u16::MAX));
        prop_assert_eq!(&a, &b);
        // The same on fp32 (as `lrl` is padded), NaN canaries.
        let src: Vec<f32> = src.iter().map(|&v| f32::from(v)).collect();
        let (mut a, mut b) = (vec![f32::NAN; len], vec![f32::NAN; len]);
        reflect_pad16_map(&src, channels, stride, height, width, &mut a, row0);
        reflect_pad16_map_reference(&src, channels, stride, height, width, &mut b, row0);
        assert_close(&a, &b, true, 1);
    }

    #[test]
    fn preprocess_is_bit_exact(height in 1usize..12, width in 1usize..100, seed: u64) {
        // Widths past several 16-pixel vector steps (32 source columns each), odd and even.
        let mut r = rng(seed);
        let rgb = bytes(&mut r, height * width * 3);
        let len = height.div_ceil(2) * width.div_ceil(2) * 3;
        let (mut la, mut ya, mut lb, mut yb) = (vec![f32::NAN; len], vec![f32::NAN; len], vec![f32::NAN; len], vec![f32::NAN; len]);
        half_res_yuv(&rgb, height, width, &mut la, &mut ya);
        half_res_yuv_reference(&rgb, height, width, &mut lb, &mut yb);
        assert_close(&la, &lb, true, 1);
        assert_close(&ya, &yb, true, 1);
        // Without lrl (the right image), YUV alone.
        let mut yc = vec![f32::NAN; len];
        half_res_yuv(&rgb, height, width, &mut [], &mut yc);
        assert_close(&yc, &yb, true, 1);
    }

    #[test]
    fn census_is_bit_exact(height in 1usize..12, width in prop::sample::select(vec![1usize, 2, 5, 16, 19, 20, 21, 36, 37, 50]),
                           quantised: bool, seed: u64) {
        let mut r = rng(seed);
        // Quantised luma makes ties (centre == neighbour) common, which the rule must get right.
        let yuv: Vec<f32> = if quantised { quarters(&mut r, height * width * 3) } else { floats(&mut r, height * width * 3) };
        let (mut a, mut b) = (vec![u32::MAX; height * width], vec![u32::MAX; height * width]);
        let mut scratch = vec![0.0; census_scratch_len(height, width)];
        census(&yuv, height, width, &mut a, &mut scratch);
        census_reference(&yuv, height, width, &mut b);
        prop_assert_eq!(a, b);
    }

    #[test]
    fn cost_volume_is_bit_exact(width in prop::sample::select(vec![1usize, 9, 16, 51, 127, 128, 129, 143, 200]),
                                x0_frac in 0.0f64..1.0, n in 1usize..40, seed: u64) {
        let mut r = rng(seed);
        let height = 2;
        let codes = |r: &mut Rng| (0..height * width).map(|_| r.u32() & 0x01FF_FFFE).collect::<Vec<u32>>();
        let (cl, cr) = (codes(&mut r), codes(&mut r));
        let (yl, yr) = (floats(&mut r, height * width * 3), floats(&mut r, height * width * 3));
        let x0 = ((width as f64 * x0_frac) as usize).min(width - 1);
        let n = n.min(width - x0);
        let (left, right) = (CostSide { census: &cl, yuv: &yl }, CostSide { census: &cr, yuv: &yr });
        let (mut a, mut b) = (vec![f32::NAN; n * FEATURES], vec![f32::NAN; n * FEATURES]);
        let mut scratch = vec![0u32; cost_scratch_len(width)];
        cost_volume(left, right, width, 1, x0, &mut a, &mut scratch);
        cost_volume_reference(left, right, width, 1, x0, &mut b, &mut scratch);
        assert_close(&a, &b, true, 1);
    }

    #[test]
    fn conv1x1_prefix_onto_is_bit_exact(pixels in prop::sample::select(EDGE_SIZES.to_vec()),
                                        cin in prop::sample::select(vec![1usize, 16, 64, 65, 130, 384]),
                                        cout in prop::sample::select(vec![16usize, 32, 48, 64, 192]),
                                        prefix_frac in 0.0f64..1.0, epi: u8, seed: u64) {
        let mut r = rng(seed);
        let w = weights(&mut r, 1, cin, cout, false);
        let channels = ((cin as f64 * prefix_frac) as usize).clamp(1, cin);
        let x = floats(&mut r, pixels * cin);
        let start = floats(&mut r, pixels * cout);
        let (mut a, mut b) = (start.clone(), start);
        conv1x1_prefix_onto(&x, pixels, &w, channels, epilogue(epi), &mut a);
        conv1x1_prefix_onto_reference(&x, pixels, &w, channels, epilogue(epi), &mut b);
        // The same fused multiply-adds in the same order, from the same start.
        assert_close(&a, &b, true, 1);
    }

    #[test]
    fn clamped_suffix_sums_are_bit_exact(width in prop::sample::select(vec![1usize, 9, 100, 127, 128, 200]),
                                         cout in prop::sample::select(vec![16usize, 17, 48, 192]), seed: u64) {
        let mut r = rng(seed);
        let rows = Rows2::random(&mut r, width);
        let (left, right) = rows.sides();
        let w = weights(&mut r, 1, FEATURES, cout, false);
        let (mut a, mut b) = (vec![f32::NAN; CLAMPED_PIXELS * cout], vec![f32::NAN; CLAMPED_PIXELS * cout]);
        clamped_suffix_sums(left, right, width, 1, &w, &mut a);
        clamped_suffix_sums_reference(left, right, width, 1, &w, &mut b);
        assert_close(&a, &b, true, 1);
    }

    /// The exact path's enc0 for pixels x < 127 — the row's clamped sums, the
    /// tile's clamped costs zeroed, enc0 on the in-row disparities only — is
    /// enc0 on the whole cost volume, to rounding.
    #[test]
    fn enc0_from_clamped_sums_is_enc0(width in prop::sample::select(vec![5usize, 40, 127, 150, 300]),
                                      x0_frac in 0.0f64..1.0, n in 1usize..30, seed: u64) {
        let mut r = rng(seed);
        let rows = Rows2::random(&mut r, width);
        let (left, right) = rows.sides();
        let x0 = ((width.min(CLAMPED_PIXELS) as f64 * x0_frac) as usize).min(width - 1);
        let n = n.min(width - x0);
        let cout = 32;
        let w = weights(&mut r, 1, FEATURES, cout, false);
        let mut scratch = vec![0u32; cost_scratch_len(width)];
        let mut costs = vec![0.0f32; n * FEATURES];
        cost_volume(left, right, width, 1, x0, &mut costs, &mut scratch);
        let mut whole = vec![0.0f32; n * cout];
        conv1x1_reference(&costs, n, &w, Epilogue::Relu, &mut whole);
        let mut sums = vec![0.0f32; CLAMPED_PIXELS * cout];
        clamped_suffix_sums(left, right, width, 1, &w, &mut sums);
        let (mut split, mut oracle) = (vec![f32::NAN; n * cout], vec![f32::NAN; n * cout]);
        let mut oracle_costs = costs.clone();
        enc0_clamped_tile(&mut costs, x0, &sums, &w, &mut split);
        // The tile kernel bit for bit against its reference (same fused multiply-adds).
        enc0_clamped_tile_reference(&mut oracle_costs, x0, &sums, &w, &mut oracle);
        assert_close(&split, &oracle, true, 1);
        let scale = whole.iter().fold(1.0f32, |m, v| m.max(v.abs()));
        for (i, (&s, &d)) in split.iter().zip(&whole).enumerate() {
            prop_assert!((s - d).abs() <= 1e-6 * FEATURES as f32 * scale, "output {}: {} vs {}", i, s, d);
        }
    }

    /// The fused signature tile (cost volume → enc0…enc3) of the SIMD table
    /// over a whole row, tile by tile as the engine walks it, against the
    /// reference table's: the same tile function on each table's kernels.
    #[test]
    fn signature_tiles_of_the_simd_table_match_the_reference_table(
        width in prop::sample::select(vec![1usize, 5, 40, 127, 150, 300]), seed: u64) {
        let mut r = rng(seed);
        let rows = Rows2::random(&mut r, width);
        let (left, right) = rows.sides();
        // Weights scaled by 1/√cin, as trained ones are, so that activations stay
        // near 1 through the four layers and one bound holds for their rounding.
        let layers = [(FEATURES, 192), (192, 96), (96, 48), (48, 32)].map(|(cin, cout)| {
            let w: Vec<f32> = floats(&mut r, cin * cout).iter().map(|v| v / (cin as f32).sqrt()).collect();
            fdscs_kernels::ConvWeights::new(1, 1, cin, cout, &w, &floats(&mut r, cout))
        });
        let sw = SignatureWeights { enc: [&layers[0], &layers[1], &layers[2], &layers[3]], enc0_int8: None, enc1_3_int8: None };
        let row = |set: KernelSet| {
            let table = Kernels::of(set, Precision::Exact);
            let (k, tile) = (table.signature, table.tuning.signature_tile);
            let mut scratch = SignatureScratch::new(tile, width);
            let mut out = vec![f32::NAN; width * 32];
            for x0 in (0..width).step_by(tile) {
                let n = tile.min(width - x0);
                let at = SignatureTile { left, right, width, y: 1, x0, n };
                (k.tile)(&k, at, &sw, &mut scratch, LayerOut::Map(&mut out[x0 * 32..(x0 + n) * 32]));
            }
            out
        };
        assert_close(&row(KernelSet::Simd), &row(KernelSet::Reference), false, FEATURES);
    }

    #[test]
    fn final_upsampling_matches(height in 1usize..20, width in 1usize..80, seed: u64, band in 0usize..3) {
        let mut r = rng(seed);
        let (h, w) = (height.div_ceil(2), width.div_ceil(2));
        // Disparities on a coarse grid so that |N − B| = 1 exactly happens too.
        let half: Vec<f32> = (0..h * w).map(|_| r.below(8) as f32 * 0.5).collect();
        // A band of rows from row0, as the threaded driver hands out.
        let row0 = band.min(height - 1);
        let len = (height - row0) * width;
        let (mut a, mut b) = (vec![f32::NAN; len], vec![f32::NAN; len]);
        upsample_select_crop(&half, h, w, height, width, &mut a, row0);
        upsample_select_crop_reference(&half, h, w, height, width, &mut b, row0);
        assert_close(&a, &b, true, 1);
    }

    #[test]
    fn confidence_is_bit_exact(h in 1usize..12, w in prop::sample::select(vec![1usize, 2, 4, 5, 9, 12, 13, 20, 37, 130, 300]),
                               seed: u64, row0 in 0usize..12, flat: bool) {
        let mut r = rng(seed);
        let row0 = row0.min(h - 1);
        // Disparities beyond the cost volume's 127 and the row's width, plateaus (`flat`) and steps.
        let half: Vec<f32> = (0..h * w).map(|i| if flat { (i / 7 % 3) as f32 * 40.0 } else { (r.next() >> 40) as f32 / (1u64 << 24) as f32 * 300.0 }).collect();
        let codes = |r: &mut Rng| (0..h * w).map(|_| r.u32() & 0x01FF_FFFE).collect::<Vec<u32>>();
        let (cl, cr) = (codes(&mut r), codes(&mut r));
        let len = (h - row0) * w;
        let (mut a, mut b) = (vec![f32::NAN; len], vec![f32::NAN; len]);
        confidence_half(&half, &cl, &cr, h, w, &mut a, row0);
        confidence_half_reference(&half, &cl, &cr, h, w, &mut b, row0);
        prop_assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()), "SIMD and reference differ");
        prop_assert!(b.iter().all(|c| *c > 0.0 && *c <= 1.0), "confidence in (0, 1]");
    }
}

/// Census codes (24 bits at most) and YUV of two rows of a left and a right image.
struct Rows2 {
    census: [Vec<u32>; 2],
    yuv: [Vec<f32>; 2],
}

impl Rows2 {
    fn random(r: &mut Rng, width: usize) -> Rows2 {
        let codes = |r: &mut Rng| (0..2 * width).map(|_| r.u32() & 0x01FF_FFFE).collect::<Vec<u32>>();
        let census = [codes(r), codes(r)];
        let yuv = [floats(r, 2 * width * 3), floats(r, 2 * width * 3)];
        Rows2 { census, yuv }
    }

    fn sides(&self) -> (CostSide<'_>, CostSide<'_>) {
        (
            CostSide { census: &self.census[0], yuv: &self.yuv[0] },
            CostSide { census: &self.census[1], yuv: &self.yuv[1] },
        )
    }
}
