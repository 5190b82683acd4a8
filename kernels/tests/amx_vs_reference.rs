//! The AMX fast-path kernels against their bf16-emulating references, on
//! random ragged shapes (channels and widths around the 32-channel K step and
//! the 16-pixel tile). Outputs start as NaN. Multiples of 0.25 are exact in bf16
//! and keep every sum exact, so those compare bit for bit; random floats compare
//! within a dot-product bound, tight enough that a kernel which truncated to
//! bf16 instead of rounding to nearest even would fail.
//!
//! Without AMX (CPUID or the kernel's permission) there is nothing to run:
//! each test says so on stderr and passes; the engine then never selects these kernels.

use fdscs_kernels::amx::conv::{
    LayerOut, conv1x1_bf16, conv1x1_bf16_reference, conv1x1_bf16_staged, conv1x1_bf16_staged_reference,
    conv1x1_depth_to_space_bf16, conv1x1_depth_to_space_bf16_reference, conv3x3_bf16, conv3x3_bf16_reference,
    conv3x3_bf16_staged, conv3x3_bf16_staged_reference, conv3x3_bf16_to_bf16_rows, conv3x3_bf16_to_bf16_rows_reference,
    conv3x3_bf16_to_staged, conv3x3_bf16_to_staged_bf16_body, conv3x3_bf16_to_staged_bf16_body_reference,
    conv3x3_bf16_to_staged_reference, staged_flat_len, staged_row_len,
};
use fdscs_kernels::amx::int8::{
    Enc0Int8, JOB_PIXELS, enc0_int8, enc0_int8_reference, enc0_int8_staged, enc0_int8_staged_reference, raw_costs,
    raw_costs_reference,
};
use fdscs_kernels::amx::{
    bf16_to_f32, f32_to_bf16, round_to_bf16, round_to_bf16_reference, stage_row, stage_row_bf16_f32,
    stage_row_bf16_f32_reference, stage_row_reference,
};
use fdscs_kernels::conv1x1::conv1x1_reference;
use fdscs_kernels::cost::{CostSide, FEATURES, cost_scratch_len, cost_volume_reference};
use fdscs_kernels::{Concat, ConvWeights, Epilogue};
use proptest::prelude::*;

mod common;

type StagedConv = fn(&[u16], usize, &ConvWeights, Epilogue, LayerOut);
type ToBf16Rows = fn(Concat, usize, usize, &ConvWeights, Epilogue, &mut [u16], usize, usize);

use common::{EDGE_SIZES, Rng, assert_close, epilogue, floats, quarters, rng, weights};

/// Random weights with their AMX tiles packed.
fn tiled(rng: &mut Rng, k: usize, cin: usize, cout: usize, exact: bool) -> ConvWeights {
    let mut w = weights(rng, k, cin, cout, exact);
    w.pack_tiles();
    w
}

#[path = "../../tests/common/skips.rs"]
mod skips;

fn amx() -> bool {
    let ok = fdscs_kernels::amx::available();
    if !ok {
        skips::skip_cpu_feature("AMX", skips::cpu_has_amx(), "the fast-path kernels cannot run here");
    }
    ok
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 32, failure_persistence: None, ..ProptestConfig::default() })]

    /// Balanced rounding (pure arithmetic, runs without AMX): every weight
    /// becomes a bf16 value within one bf16 step of itself, and each tap's
    /// mean shift `Σ_ci (bf16(w) − w)·mean[ci]` stays within the largest single
    /// step `ulp(w)·|mean|` of its channels — where round-to-nearest drifts.
    #[test]
    fn balanced_bf16_rounding_cancels_each_taps_mean_shift(
        k in prop::sample::select(vec![1usize, 3]), cin in 1usize..70,
        cout in prop::sample::select(vec![1usize, 16, 17, 32]), seed: u64) {
        let mut r = rng(seed);
        let original = weights(&mut r, k, cin, cout, false);
        // ReLU-like means: non-negative, some channels dead.
        let means: Vec<f64> = (0..cin).map(|_| if r.below(5) == 0 { 0.0 } else { r.below(1000) as f64 / 250.0 }).collect();
        let mut w = original.clone();
        w.round_to_bf16_balanced(&means);
        let step = |v: f32| f64::from(v.abs()) * 2f64.powi(-7);
        for co in 0..cout {
            for t in 0..k * k {
                let (mut shift, mut bound) = (0.0f64, 0.0f64);
                for (ci, &m) in means.iter().enumerate() {
                    let at = (t * cin + ci) * cout + co;
                    let (before, after) = (original.hwio[at], w.hwio[at]);
                    prop_assert_eq!(bf16_to_f32(f32_to_bf16(after)), after, "a bf16 value");
                    prop_assert!(f64::from((after - before).abs()) <= step(before), "within one step");
                    shift += (f64::from(after) - f64::from(before)) * m;
                    bound = bound.max(step(before) * m);
                }
                prop_assert!(shift.abs() <= bound * 1.0001 + 1e-12, "tap {} of output {}: shift {} > {}", t, co, shift, bound);
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, failure_persistence: None, ..ProptestConfig::default() })]

    /// Staging one row from two maps (pure conversion, runs without AMX): bit
    /// for bit the reference's layout and rounding, every element written
    /// (the output starts as bf16 NaNs), on channel splits around the K step.
    /// Rounding a run to bf16: bit for bit the scalar rule, on lengths around
    /// the 32- and 16-value vector steps, ties and subnormals included.
    #[test]
    fn round_to_bf16_is_bit_exact(len in 0usize..100, seed: u64) {
        let mut r = rng(seed);
        let mut x = floats(&mut r, len);
        for (i, v) in x.iter_mut().enumerate() {
            match i % 7 {
                0 => *v = 1.0 + 2f32.powi(-8) * (i % 3) as f32, // ties and near-ties
                1 => *v = f32::from_bits(0x0000_1234 + i as u32), // subnormal
                _ => {}
            }
        }
        let (mut got, mut want) = (vec![0x7fc0u16; len], vec![0x7fc0u16; len]);
        round_to_bf16(&x, &mut got);
        round_to_bf16_reference(&x, &mut want);
        prop_assert_eq!(got, want);
    }

    /// The same with the first map already bf16 (copied, not re-rounded).
    #[test]
    fn stage_row_bf16_f32_is_bit_exact(width in prop::sample::select(EDGE_SIZES.to_vec()),
                                       first in prop::sample::select(vec![0usize, 1, 16, 31, 32, 48]),
                                       second in prop::sample::select(vec![0usize, 1, 16, 31, 32, 33]), seed: u64) {
        prop_assume!(first + second > 0);
        let mut r = rng(seed);
        let a: Vec<u16> = floats(&mut r, width * first).into_iter().map(f32_to_bf16).collect();
        let b = floats(&mut r, width * second);
        let len = staged_row_len(width, first + second);
        let (mut got, mut want) = (vec![0x7fc0u16; len], vec![0x7fc0u16; len]);
        stage_row_bf16_f32(&a, first, &b, second, width, &mut got);
        stage_row_bf16_f32_reference(&a, first, &b, second, width, &mut want);
        prop_assert_eq!(got, want);
    }

    #[test]
    fn stage_row_is_bit_exact(width in prop::sample::select(EDGE_SIZES.to_vec()),
                              first in prop::sample::select(vec![1usize, 3, 16, 31, 32, 33, 48]),
                              second in prop::sample::select(vec![0usize, 1, 16, 31, 32, 33, 48]), seed: u64) {
        let mut r = rng(seed);
        let (a, b) = (floats(&mut r, width * first), floats(&mut r, width * second));
        let src = Concat::pair(&a, first, &b, second);
        let len = staged_row_len(width, first + second);
        let (mut got, mut want) = (vec![0x7fc0u16; len], vec![0x7fc0u16; len]);
        stage_row(src, width, &mut got);
        stage_row_reference(src, width, &mut want);
        prop_assert_eq!(got, want);
    }

    #[test]
    fn conv1x1_bf16_matches(pixels in prop::sample::select(EDGE_SIZES.to_vec()),
                            cin in prop::sample::select(vec![1usize, 2, 16, 31, 32, 33, 48, 64, 96, 192, 384]),
                            cout in prop::sample::select(vec![1usize, 16, 17, 32, 33, 48, 96, 192]),
                            exact: bool, epi: u8, seed: u64) {
        if !amx() { return Ok(()); }
        let mut r = rng(seed);
        let w = tiled(&mut r, 1, cin, cout, exact);
        let x = if exact { quarters(&mut r, pixels * cin) } else { floats(&mut r, pixels * cin) };
        let (mut a, mut b) = (vec![f32::NAN; pixels * cout], vec![f32::NAN; pixels * cout]);
        conv1x1_bf16(&x, pixels, &w, epilogue(epi), &mut a);
        conv1x1_bf16_reference(&x, pixels, &w, epilogue(epi), &mut b);
        assert_close(&a, &b, exact, cin);
    }

    #[test]
    fn conv3x3_bf16_matches(height in 1usize..10, width in prop::sample::select(EDGE_SIZES.to_vec()),
                            ca in prop::sample::select(vec![1usize, 2, 3, 16, 32, 35]),
                            cb in prop::sample::select(vec![0usize, 1, 16, 32]),
                            cout in prop::sample::select(vec![1usize, 16, 17, 32, 48, 80]),
                            exact: bool, epi: u8, seed: u64, band in 0usize..3) {
        if !amx() { return Ok(()); }
        let mut r = rng(seed);
        let w = tiled(&mut r, 3, ca + cb, cout, exact);
        let draw = |r: &mut Rng, n| if exact { quarters(r, n) } else { floats(r, n) };
        let (first, second) = (draw(&mut r, height * width * ca), draw(&mut r, height * width * cb));
        let src = Concat::pair(&first, ca, &second, cb);
        let row0 = band.min(height - 1);
        let rows = height - row0;
        let (mut a, mut b) = (vec![f32::NAN; rows * width * cout], vec![f32::NAN; rows * width * cout]);
        conv3x3_bf16(src, height, width, &w, epilogue(epi), &mut a, row0);
        conv3x3_bf16_reference(src, height, width, &w, epilogue(epi), &mut b, row0);
        assert_close(&a, &b, exact, 9 * (ca + cb));
    }

    /// A head layer whose body is already bf16, read with a row stride (gaps
    /// hold NaNs): bit for bit the staging kernel on the widened fp32 map, and
    /// within the dot bound of the reference.
    #[test]
    fn bf16_body_head_layer_matches(height in 1usize..8, width in prop::sample::select(EDGE_SIZES.to_vec()),
                                    head in 1usize..4, cout in prop::sample::select(vec![16usize, 17, 32, 48]),
                                    exact: bool, epi: u8, seed: u64, band in 0usize..3) {
        if !amx() { return Ok(()); }
        let mut r = rng(seed);
        let w = tiled(&mut r, 3, 32 + head, cout, exact);
        let draw = |r: &mut Rng, n| if exact { quarters(r, n) } else { floats(r, n) };
        let heads = draw(&mut r, height * width * head);
        let stride = 2 * width * 32;
        let mut body = vec![0x7fc0u16; height * stride];
        let values = draw(&mut r, height * width * 32);
        for y in 0..height {
            for (d, &v) in body[y * stride..y * stride + width * 32].iter_mut().zip(&values[y * width * 32..]) {
                *d = f32_to_bf16(v);
            }
        }
        let widened: Vec<f32> = (0..height).flat_map(|y| body[y * stride..y * stride + width * 32].iter().map(|&h| bf16_to_f32(h))).collect();
        let row0 = band.min(height - 1);
        let rows = height - row0;
        let len = rows * staged_row_len(width, cout);
        let (mut got, mut want, mut staging) = (vec![1u16; len], vec![2u16; len], vec![3u16; len]);
        conv3x3_bf16_to_staged_bf16_body(&heads, &body, stride, height, width, &w, epilogue(epi), &mut got, row0);
        conv3x3_bf16_to_staged_bf16_body_reference(&heads, &body, stride, height, width, &w, epilogue(epi), &mut want, row0);
        let src = Concat::pair(&heads, head, &widened, 32);
        conv3x3_bf16_to_staged(src, height, width, &w, epilogue(epi), &mut staging, row0);
        prop_assert!(got == staging, "a bf16 body = staging its widened map");
        let unstage = |v: &[u16]| v.iter().map(|&h| bf16_to_f32(h)).collect::<Vec<f32>>();
        for (i, (&a, &b)) in unstage(&got).iter().zip(&unstage(&want)).enumerate() {
            let tol = if exact { 0.0 } else { 1e-6 * (9 * (32 + head)) as f32 * (1.0 + b.abs()) + b.abs() / 128.0 };
            prop_assert!((a - b).abs() <= tol, "staged output {}: {} vs {}", i, a, b);
        }
    }

    /// A chain's bf16 link: a layer storing its rows staged, and the next layer
    /// reading them. Each entry matches its reference, and the pair equals the
    /// staging kernel bit for bit: rounding at the producer's store is
    /// rounding at the consumer's staging.
    #[test]
    fn staged_links_match(height in 1usize..10, width in prop::sample::select(EDGE_SIZES.to_vec()),
                          cin in prop::sample::select(vec![1usize, 16, 32, 48, 64]),
                          cout in prop::sample::select(vec![16usize, 17, 32, 40, 48, 64, 80]),
                          exact: bool, epi: u8, seed: u64, band in 0usize..3) {
        if !amx() { return Ok(()); }
        let mut r = rng(seed);
        let (first, second) = (tiled(&mut r, 3, cin, cout, exact), tiled(&mut r, 3, cout, 32, exact));
        let x = if exact { quarters(&mut r, height * width * cin) } else { floats(&mut r, height * width * cin) };
        let src = Concat::single(&x, cin);
        // The producer: every row of the map, staged, between a zero row above and
        // below (as a chain's window holds them at the map's borders) and a spare row.
        let row_len = staged_row_len(width, cout);
        let mut link = vec![0x7FC0u16; (height + 3) * row_len];
        let mut link_ref = vec![0x7FC0u16; height * row_len];
        link[..row_len].fill(0);
        link[(height + 1) * row_len..(height + 2) * row_len].fill(0);
        conv3x3_bf16_to_staged(src, height, width, &first, epilogue(epi), &mut link[row_len..(height + 1) * row_len], 0);
        conv3x3_bf16_to_staged_reference(src, height, width, &first, epilogue(epi), &mut link_ref, 0);
        let padded = cout.div_ceil(32) * 32;
        let columns = row_len / padded;
        let unstage = |staged: &[u16]| -> Vec<f32> {
            (0..height * width * cout)
                .map(|i| {
                    let (p, c) = (i / cout, i % cout);
                    bf16_to_f32(staged[((p / width) * columns + p % width + 1) * padded + c])
                })
                .collect()
        };
        let (ours, theirs) = (unstage(&link[row_len..(height + 1) * row_len]), unstage(&link_ref));
        // Rounded to bf16: within the dot bound plus one bf16 step of the value.
        for (i, (&a, &b)) in ours.iter().zip(&theirs).enumerate() {
            let tol = if exact { 0.0 } else { 1e-6 * (9 * cin) as f32 * (1.0 + b.abs()) + b.abs() / 128.0 };
            prop_assert!((a - b).abs() <= tol, "staged output {}: {} vs {}", i, a, b);
        }
        // Border columns and zero rows are zero; the stores are the staging kernel's, rounded.
        let mut fp32 = vec![f32::NAN; height * width * cout];
        conv3x3_bf16(src, height, width, &first, epilogue(epi), &mut fp32, 0);
        prop_assert!(ours.iter().zip(&fp32).all(|(&a, &b)| a.to_bits() == bf16_to_f32(f32_to_bf16(b)).to_bits()));
        // The same layer into bf16 map rows `stride` apart, from a band's first row:
        // bit for bit the fp32 kernel's rows rounded, the gaps untouched, and the
        // reference's rows within the dot bound plus one bf16 step.
        let (first_row, stride) = (band.min(height - 1), width * cout + 3);
        let bands: Vec<Vec<u16>> = [conv3x3_bf16_to_bf16_rows as ToBf16Rows, conv3x3_bf16_to_bf16_rows_reference]
            .into_iter()
            .map(|kernel| {
                let mut rows_out = vec![0x7FC1u16; (height - first_row) * stride];
                kernel(src, height, width, &first, epilogue(epi), &mut rows_out, stride, first_row);
                rows_out
            })
            .collect();
        let rounded = fp32[first_row * width * cout..].chunks_exact(width * cout).map(|r| r.iter().map(|&v| f32_to_bf16(v)));
        for ((got, theirs), want) in bands[0].chunks_exact(stride).zip(bands[1].chunks_exact(stride)).zip(rounded) {
            prop_assert!(got[..width * cout].iter().copied().eq(want), "the fp32 kernel's rows, rounded");
            prop_assert!(got[width * cout..].iter().chain(&theirs[width * cout..]).all(|&g| g == 0x7FC1), "gaps untouched");
            for (&g, &t) in got[..width * cout].iter().zip(&theirs[..width * cout]) {
                let (g, t) = (bf16_to_f32(g), bf16_to_f32(t));
                let tol = if exact { 0.0 } else { 1e-6 * (9 * cin) as f32 * (1.0 + t.abs()) + t.abs() / 128.0 };
                prop_assert!((g - t).abs() <= tol, "bf16 rows vs their reference: {} vs {}", g, t);
            }
        }
        for row in link[..(height + 2) * row_len].chunks_exact(row_len) {
            prop_assert!(row[..padded].iter().chain(&row[(width + 1) * padded..]).all(|&v| v == 0), "zero borders");
            let padding = row[padded..(width + 1) * padded].chunks_exact(padded).flat_map(|px| &px[cout..]);
            prop_assert!(padding.into_iter().all(|&v| v == 0), "zero padding channels");
        }
        // The consumer, over rows row0.. of the map, from the staged link.
        let row0 = band.min(height - 1);
        let rows = height - row0;
        let staged = &link[row0 * row_len..];
        let (mut a, mut b) = (vec![f32::NAN; rows * width * 32], vec![f32::NAN; rows * width * 32]);
        conv3x3_bf16_staged(staged, width, &second, epilogue(epi), LayerOut::Map(&mut a));
        conv3x3_bf16_staged_reference(staged, width, &second, epilogue(epi), LayerOut::Map(&mut b));
        assert_close(&a, &b, exact, 9 * cout);
        // bf16 rows `stride` apart: the fp32 outputs rounded, the gaps untouched (canaries).
        let stride = width * 32 + 5;
        for (kernel, fp32) in [(conv3x3_bf16_staged as StagedConv, &a), (conv3x3_bf16_staged_reference, &b)] {
            let mut rows_out = vec![0x7FC1u16; rows * stride];
            kernel(staged, width, &second, epilogue(epi), LayerOut::Bf16Rows { rows: &mut rows_out, stride });
            for (row, (got, want)) in rows_out.chunks_exact(stride).zip(fp32.chunks_exact(width * 32)).enumerate() {
                prop_assert!(got[..width * 32].iter().zip(want).all(|(&g, &v)| g == f32_to_bf16(v)), "bf16 row {}", row);
                prop_assert!(got[width * 32..].iter().all(|&g| g == 0x7FC1), "gap of bf16 row {} untouched", row);
            }
        }
        // ... equal bit for bit to staging the fp32 map, and staged out as the producer is.
        let mut c = vec![f32::NAN; rows * width * 32];
        conv3x3_bf16(Concat::single(&fp32, cout), height, width, &second, epilogue(epi), &mut c, row0);
        prop_assert!(a.iter().zip(&c).all(|(x, y)| x.to_bits() == y.to_bits()), "staged input = staging the map");
        let mut staged_out = vec![1u16; rows * staged_row_len(width, 32)];
        conv3x3_bf16_staged(staged, width, &second, epilogue(epi), LayerOut::Staged(&mut staged_out));
        let mut expected = vec![2u16; rows * staged_row_len(width, 32)];
        conv3x3_bf16_to_staged(Concat::single(&fp32, cout), height, width, &second, epilogue(epi), &mut expected, row0);
        prop_assert!(staged_out == expected, "staged in, staged out = the producer on the fp32 map");
    }

    /// The signature chain's bf16 links: enc0 on int8 and the 1×1 layers
    /// storing straight into the next layer's staged input.
    #[test]
    fn staged_1x1_links_match(pixels in 1usize..70, cin in prop::sample::select(vec![16usize, 32, 48, 96, 192]),
                              cout in prop::sample::select(vec![16usize, 17, 32, 33, 48, 96]),
                              exact: bool, epi: u8, seed: u64) {
        if !amx() { return Ok(()); }
        let mut r = rng(seed);
        let w = tiled(&mut r, 1, cin, cout, exact);
        let x = if exact { quarters(&mut r, pixels * cin) } else { floats(&mut r, pixels * cin) };
        let padded = cin.div_ceil(32) * 32;
        // The input as the previous layer would have stored it (NaN past the pixels: dropped).
        let mut staged = vec![0x7FC0u16; staged_flat_len(pixels, cin)];
        for p in 0..pixels {
            for c in 0..padded {
                staged[p * padded + c] = if c < cin { f32_to_bf16(x[p * cin + c]) } else { 0 };
            }
        }
        let (mut a, mut b) = (vec![f32::NAN; pixels * cout], vec![f32::NAN; pixels * cout]);
        conv1x1_bf16_staged(&staged, pixels, &w, epilogue(epi), LayerOut::Map(&mut a));
        conv1x1_bf16_staged_reference(&staged, pixels, &w, epilogue(epi), LayerOut::Map(&mut b));
        assert_close(&a, &b, exact, cin);
        // Bit for bit the staging kernel's, and a staged output is its rounding.
        let mut c = vec![f32::NAN; pixels * cout];
        conv1x1_bf16(&x, pixels, &w, epilogue(epi), &mut c);
        prop_assert!(a.iter().zip(&c).all(|(p, q)| p.to_bits() == q.to_bits()), "staged input = staging");
        let mut out = vec![0x7FC0u16; staged_flat_len(pixels, cout)];
        conv1x1_bf16_staged(&staged, pixels, &w, epilogue(epi), LayerOut::Staged(&mut out));
        let op = cout.div_ceil(32) * 32;
        for (i, &v) in out.iter().enumerate() {
            let (p, ch) = (i / op, i % op);
            let want = if p < pixels && ch < cout { f32_to_bf16(c[p * cout + ch]) } else { 0 };
            prop_assert_eq!(v, want, "staged output element {}", i);
        }
        // One row of bf16 pixels: the fp32 outputs rounded.
        for (kernel, fp32) in [(conv1x1_bf16_staged as StagedConv, &c), (conv1x1_bf16_staged_reference, &b)] {
            let mut row = vec![0x7FC1u16; pixels * cout];
            let stride = row.len();
            kernel(&staged, pixels, &w, epilogue(epi), LayerOut::Bf16Rows { rows: &mut row, stride });
            prop_assert!(row.iter().zip(fp32.iter()).all(|(&g, &v)| g == f32_to_bf16(v)), "bf16 pixels");
        }
        let mut out_ref = vec![1u16; staged_flat_len(pixels, cout)];
        conv1x1_bf16_staged_reference(&staged, pixels, &w, epilogue(epi), LayerOut::Staged(&mut out_ref));
        for (i, (&p, &q)) in out.iter().zip(&out_ref).enumerate() {
            let (p, q) = (bf16_to_f32(p), bf16_to_f32(q));
            let tol = if exact { 0.0 } else { 1e-6 * cin as f32 * (1.0 + q.abs()) + q.abs() / 128.0 };
            prop_assert!((p - q).abs() <= tol, "staged output {}: {} vs {}", i, p, q);
        }
    }

    #[test]
    fn enc0_int8_staged_is_bit_exact(pixels in 1usize..70, cout in prop::sample::select(vec![16usize, 17, 33, 40, 48, 192]),
                                     seed: u64) {
        if !amx() { return Ok(()); }
        let mut r = rng(seed);
        let w = Enc0Int8::new(&tiled(&mut r, 1, FEATURES, cout, false));
        let raw: Vec<u8> = (0..pixels.div_ceil(JOB_PIXELS) * JOB_PIXELS * FEATURES).map(|_| r.next() as u8).collect();
        let (mut a, mut b) = (vec![0x7FC0u16; staged_flat_len(pixels, cout)], vec![1u16; staged_flat_len(pixels, cout)]);
        enc0_int8_staged(&raw, pixels, &w, &mut a);
        enc0_int8_staged_reference(&raw, pixels, &w, &mut b);
        prop_assert!(a == b, "staged enc0 differs from its reference");
    }

    #[test]
    fn learned_upsampling_bf16_matches(rows in 1usize..4, width in prop::sample::select(EDGE_SIZES.to_vec()),
                                       cin in prop::sample::select(vec![1usize, 17, 32, 48, 64, 96]),
                                       n in prop::sample::select(vec![1usize, 5, 16, 20, 32, 48, 80]),
                                       exact: bool, seed: u64) {
        if !amx() { return Ok(()); }
        let mut r = rng(seed);
        let w = tiled(&mut r, 1, cin, 4 * n, exact);
        let x = if exact { quarters(&mut r, rows * width * cin) } else { floats(&mut r, rows * width * cin) };
        let len = rows * width * 4 * n;
        let (mut a, mut b) = (vec![f32::NAN; len], vec![f32::NAN; len]);
        conv1x1_depth_to_space_bf16(&x, width, &w, Epilogue::Relu, &mut a);
        conv1x1_depth_to_space_bf16_reference(&x, width, &w, Epilogue::Relu, &mut b);
        assert_close(&a, &b, exact, cin);
    }

    #[test]
    fn raw_costs_are_bit_exact(width in prop::sample::select(vec![1usize, 9, 16, 51, 127, 128, 129, 143, 200]),
                               x0_frac in 0.0f64..1.0, n in 1usize..40, seed: u64) {
        let mut r = rng(seed);
        // U and V past the quantisation's top steps (0.5, 0.82), so that saturation happens too.
        let sides = random_sides(&mut r, 2, width, [0.7, 1.0]);
        let (left, right) = (sides.side(0), sides.side(1));
        let x0 = ((width as f64 * x0_frac) as usize).min(width - 1);
        let n = n.min(width - x0);
        let (mut a, mut b) = (vec![0xA5u8; n * FEATURES], vec![0x5Au8; n * FEATURES]);
        let mut scratch = vec![0u32; cost_scratch_len(width)];
        raw_costs(left, right, width, 1, x0, &mut a, &mut scratch);
        raw_costs_reference(left, right, width, 1, x0, &mut b, &mut scratch);
        if let Some(i) = (0..a.len()).find(|&i| a[i] != b[i]) {
            prop_assert!(false, "pixel {} feature {}: {} vs {}", i / FEATURES, i % FEATURES, a[i], b[i]);
        }
    }

    #[test]
    fn enc0_int8_is_bit_exact(pixels in 1usize..70, cout in prop::sample::select(vec![16usize, 17, 32, 33, 48, 192]), seed: u64) {
        if !amx() { return Ok(()); }
        let mut r = rng(seed);
        let w = Enc0Int8::new(&tiled(&mut r, 1, FEATURES, cout, false));
        let raw: Vec<u8> = (0..pixels.div_ceil(JOB_PIXELS) * JOB_PIXELS * FEATURES).map(|_| r.next() as u8).collect();
        let (mut a, mut b) = (vec![f32::NAN; pixels * cout], vec![f32::NAN; pixels * cout]);
        enc0_int8(&raw, pixels, &w, &mut a);
        enc0_int8_reference(&raw, pixels, &w, &mut b);
        assert_close(&a, &b, true, FEATURES);
    }

    /// The folding and quantisation are right: int8 enc0 on raw costs tracks
    /// fp32 enc0 on model.md's normalised costs within the quantisation error.
    #[test]
    fn enc0_int8_tracks_the_fp32_layer(width in 130usize..200, seed: u64) {
        let mut r = rng(seed);
        let sides = random_sides(&mut r, 2, width, [0.45, 0.75]);
        let (left, right) = (sides.side(0), sides.side(1));
        let n = JOB_PIXELS;
        let x0 = width - n;
        let fp32 = tiled(&mut r, 1, FEATURES, 32, false);
        let w = Enc0Int8::new(&fp32);
        let mut scratch = vec![0u32; cost_scratch_len(width)];
        let mut raw = vec![0u8; n * FEATURES];
        raw_costs_reference(left, right, width, 1, x0, &mut raw, &mut scratch);
        let mut costs = vec![0.0f32; n * FEATURES];
        cost_volume_reference(left, right, width, 1, x0, &mut costs, &mut scratch);
        let (mut quantised, mut exact) = (vec![0.0f32; n * 32], vec![0.0f32; n * 32]);
        enc0_int8_reference(&raw, n, &w, &mut quantised);
        conv1x1_reference(&costs, n, &fp32, Epilogue::Relu, &mut exact);
        let scale = exact.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        for (i, (&q, &e)) in quantised.iter().zip(&exact).enumerate() {
            prop_assert!((q - e).abs() <= 0.02 * scale, "output {}: {} vs {} (scale {})", i, q, e, scale);
        }
    }
}

/// Census codes (24 set bits at most, as model.md's 5×5 census) and YUV rows of a
/// left and a right image.
struct Sides {
    census: [Vec<u32>; 2],
    yuv: [Vec<f32>; 2],
}

impl Sides {
    fn side(&self, i: usize) -> CostSide<'_> {
        CostSide { census: &self.census[i], yuv: &self.yuv[i] }
    }
}

/// Random census codes, and Y in 0..1, U and V in `0..uv_range`.
fn random_sides(r: &mut Rng, height: usize, width: usize, uv_range: [f32; 2]) -> Sides {
    let mut census = || (0..height * width).map(|_| r.u32() & 0x01FF_FFFE).collect::<Vec<u32>>();
    let census = [census(), census()];
    let mut yuv = || {
        (0..height * width * 3)
            .map(|i| {
                let unit = (r.next() >> 40) as f32 / (1u64 << 24) as f32;
                unit * [1.0, uv_range[0], uv_range[1]][i % 3]
            })
            .collect::<Vec<f32>>()
    };
    let yuv = [yuv(), yuv()];
    Sides { census, yuv }
}
