//! The int8 tiers' kernels without AMX, each ISA bit for bit against its
//! scalar reference on ragged shapes: enc0 on bytes and split by cost kind
//! (`fdscs_kernels::int8_split`), enc1…enc3 on bytes
//! (`fdscs_kernels::int8`), the int8 3×3 groundwork (`int8_conv`). A CPU
//! without an ISA skips its kernel, saying so (under `CI=true` a CPU whose
//! CPUID lists it fails instead).

use fdscs_kernels::amx::int8::JOB_PIXELS;
use fdscs_kernels::cost::FEATURES;
use fdscs_kernels::int8::Enc0Isa;

mod common;

#[path = "../../tests/common/skips.rs"]
mod skips;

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

const ISAS: [(Enc0Isa, &str); 4] = [
    (Enc0Isa::Avx2, "avx2"),
    (Enc0Isa::AvxVnni, "avx-vnni"),
    (Enc0Isa::Avx512Vnni, "avx512-vnni"),
    (Enc0Isa::NeonDot, "neon-dotprod"),
];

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
        /// tracks the fp32 layer within the bound its roundings allow, and
        /// each piece holds its own — every weight `σ·q` within `σ/2` of
        /// `W·s`, every staged input `s·(u − z)` within `s/2` of `x` (the
        /// border the zero point), every output `relu(b' + σ·Σ q·(u − z))` of
        /// those integers to float rounding. Together: `|out_q − out| ≤
        /// Σ σ/2·(|x|/s + 1/2) + |W|·s/2` over the taps inside the map. (A
        /// bound of 3 % of the largest output failed on 49 of 20,000 draws:
        /// tiny maps whose outputs ReLU nearly zeroes.)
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
            let (cin, cin4) = (first + second, q.cin4);
            let part = |ci: usize| usize::from(ci >= first);
            for t in 0..9 {
                for ci in 0..cin {
                    for o in 0..cout {
                        let real = f64::from(weights.hwio[(t * cin + ci) * cout + o]) * f64::from(q.step[part(ci)]);
                        let got = f64::from(q.scale[o]) * f64::from(q.q[(t * cin4 + ci) * cout + o]);
                        // σ is stored in f32: its rounding times |q| ≤ 127 on top of the half step.
                        prop_assert!((got - real).abs() <= f64::from(q.scale[o]) * (0.5 + 1e-4), "weight {} {} {}", t, ci, o);
                    }
                }
            }
            let staged_at = |y: usize, x: usize, ci: usize| staged[(y * (w + 2) + x) * cin4 + ci];
            let value = |p: usize, ci: usize| if ci < first { a[p * first + ci] } else { b[p * second + ci - first] };
            for y in 0..h + 2 {
                for x in 0..w + 2 {
                    for ci in 0..cin {
                        let (s, z) = (f64::from(q.step[part(ci)]), i32::from(q.zero[part(ci)]));
                        let u = i32::from(staged_at(y, x, ci));
                        let inside = (1..=h).contains(&y) && (1..=w).contains(&x);
                        if !inside {
                            prop_assert_eq!(u, z, "the border holds the zero point");
                            continue;
                        }
                        let v = f64::from(value((y - 1) * w + x - 1, ci));
                        // x / s is rounded in f32 first.
                        prop_assert!((s * f64::from(u - z) - v).abs() <= s * (0.5 + 1e-4), "input {} {} {}", y, x, ci);
                    }
                }
            }
            for (i, &got) in quantised.iter().enumerate() {
                let (p, o) = (i / cout, i % cout);
                let (y, x) = (p / w, p % w);
                let mut acc = 0i64;
                for t in 0..9 {
                    for ci in 0..cin {
                        let u = i64::from(staged_at(y + t / 3, x + t % 3, ci)) - i64::from(q.zero[part(ci)]);
                        acc += u * i64::from(q.q[(t * cin4 + ci) * cout + o]);
                    }
                }
                let want = (f64::from(q.bias[o]) + f64::from(q.scale[o]) * acc as f64).max(0.0);
                prop_assert!((f64::from(got) - want).abs() <= 1e-5 * (want.abs() + 1.0), "output {}: {} vs {}", i, got, want);
                let (mut bound, mut magnitude) = (0.0f64, f64::from(weights.bias2[o].abs()));
                for t in 0..9 {
                    let (sy, sx) = ((y + t / 3).wrapping_sub(1), (x + t % 3).wrapping_sub(1));
                    if sy >= h || sx >= w {
                        continue;
                    }
                    for ci in 0..cin {
                        let v = f64::from(value(sy * w + sx, ci).abs());
                        let wt = f64::from(weights.hwio[(t * cin + ci) * cout + o].abs());
                        let s = f64::from(q.step[part(ci)]);
                        bound += f64::from(q.scale[o]) / 2.0 * (v / s + 0.5) + wt * s / 2.0;
                        magnitude += wt * v;
                    }
                }
                let error = f64::from((got - exact[i]).abs());
                prop_assert!(error <= bound * (1.0 + 1e-3) + 1e-5 * magnitude + 1e-6, "output {}: {} vs {} (bound {})", i, got, exact[i], bound);
            }
        }
    }
}

mod enc1_3 {
    //! enc1…enc3 of the int8 tier (`fdscs_kernels::int8::bytes_1x1_*`): the
    //! per-pixel quantiser against round-to-nearest-even, each ISA's byte
    //! kernel bit for bit against the scalar reference on ragged shapes (and
    //! at the largest sums the layer allows), and the quantised layer against
    //! the fp32 reference within its quantisation error.
    use super::{ISAS, common, skips};
    use fdscs_kernels::conv1x1::conv1x1_reference;
    use fdscs_kernels::int8::{
        ACT_LEVELS, Bytes1x1, MAX_CIN, bytes_1x1_reference, bytes_1x1_with, quantise_pixels, quantise_pixels_reference,
    };
    use fdscs_kernels::{ConvWeights, Epilogue};
    use proptest::prelude::*;

    /// ReLU-like pixels: a quarter zeros, the rest of widely varying size, and
    /// now and then an all-zero pixel.
    fn pixels(r: &mut common::Rng, n: usize, channels: usize) -> Vec<f32> {
        let mut x: Vec<f32> = (0..n * channels)
            .map(|_| if r.below(4) == 0 { 0.0 } else { (r.next() >> 40) as f32 / (1u64 << 20) as f32 })
            .collect();
        if n > 1 && r.below(3) == 0 {
            x[..channels].fill(0.0);
        }
        x
    }

    fn check_isas(x: &[u8], n: usize, w: &Bytes1x1, steps: &[f32]) -> Result<(), TestCaseError> {
        let mut expected = vec![f32::NAN; n * w.cout];
        bytes_1x1_reference(x, n, w, steps, &mut expected);
        for (isa, name) in ISAS {
            if !isa.available() {
                skips::skip_cpu_feature(name, skips::cpu_has_isa(name), "its 1×1 byte kernel cannot run here");
                continue;
            }
            let mut out = vec![f32::NAN; n * w.cout];
            bytes_1x1_with(isa, x, n, w, steps, &mut out);
            if let Some(i) = (0..out.len()).find(|&i| out[i].to_bits() != expected[i].to_bits()) {
                prop_assert!(
                    false,
                    "{}: pixel {} output {}: {} vs {}",
                    name,
                    i / w.cout,
                    i % w.cout,
                    out[i],
                    expected[i]
                );
            }
        }
        Ok(())
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 32, failure_persistence: None, ..ProptestConfig::default() })]

        #[test]
        fn quantise_pixels_rounds_each_pixel_to_nearest_even(n in 1usize..20, channels in 1usize..200, seed: u64) {
            let mut r = common::rng(seed);
            let x = pixels(&mut r, n, channels);
            let (mut q, mut steps) = (vec![u8::MAX; n * channels], vec![f32::NAN; n]);
            quantise_pixels(&x, n, channels, &mut q, &mut steps);
            for p in 0..n {
                let row = &x[p * channels..(p + 1) * channels];
                let max = row.iter().copied().fold(0.0f32, f32::max);
                prop_assert_eq!(steps[p].to_bits(), (if max > 0.0 { max / ACT_LEVELS } else { 0.0 }).to_bits());
                let inv = if max > 0.0 { ACT_LEVELS / max } else { 0.0 };
                for (c, &v) in row.iter().enumerate() {
                    let want = (v * inv).round_ties_even().min(ACT_LEVELS) as u8;
                    prop_assert_eq!(q[p * channels + c], want, "pixel {} channel {}", p, c);
                    prop_assert!((f32::from(want) * steps[p] - v).abs() <= 0.5001 * steps[p]);
                }
                if max > 0.0 {
                    prop_assert!(row.iter().zip(&q[p * channels..]).any(|(&v, &k)| v == max && k == 255));
                }
            }
        }

        #[test]
        fn quantise_pixels_is_bit_exact_against_its_reference(n in 1usize..20,
            channels in prop::sample::select(vec![1usize, 3, 15, 16, 17, 32, 47, 48, 96, 192, 199]), seed: u64) {
            // Hostile values too: negatives, -0, subnormals, huge, inf and NaN in some pixels.
            let mut r = common::rng(seed);
            let mut x = pixels(&mut r, n, channels);
            let odd = [-1.5f32, -0.0, 1e-40, 3e38, f32::INFINITY, f32::NAN];
            for v in x.iter_mut() {
                if r.below(16) == 0 {
                    *v = odd[r.below(odd.len() as u64) as usize];
                }
            }
            let (mut got, mut got_steps) = (vec![u8::MAX; n * channels], vec![f32::NAN; n]);
            let (mut want, mut want_steps) = (vec![0u8; n * channels], vec![0.0f32; n]);
            quantise_pixels(&x, n, channels, &mut got, &mut got_steps);
            quantise_pixels_reference(&x, n, channels, &mut want, &mut want_steps);
            prop_assert_eq!(got, want);
            prop_assert_eq!(got_steps.iter().map(|s| s.to_bits()).collect::<Vec<_>>(),
                want_steps.iter().map(|s| s.to_bits()).collect::<Vec<_>>());
            for p in 0..n {
                let finite = x[p * channels..(p + 1) * channels].iter().all(|v| v.is_finite());
                prop_assert!(finite || got_steps[p] == 0.0, "pixel {} with a non-finite value gets step 0", p);
            }
        }

        #[test]
        fn bytes_1x1_is_bit_exact_on_every_isa(n in 1usize..40, quarter_cin in 1usize..=MAX_CIN / 4,
            cout in prop::sample::select(vec![1usize, 7, 8, 9, 16, 17, 24, 32, 33, 40, 48, 96]), seed: u64) {
            let mut r = common::rng(seed);
            let w = Bytes1x1::new(&common::weights(&mut r, 1, 4 * quarter_cin, cout, false));
            let x: Vec<u8> = (0..n * 4 * quarter_cin).map(|_| r.below(256) as u8).collect();
            let steps: Vec<f32> = (0..n).map(|p| if p == 1 { 0.0 } else { r.below(1000) as f32 / 4096.0 }).collect();
            check_isas(&x, n, &w, &steps)?;
        }

        #[test]
        fn bytes_1x1_tracks_the_fp32_layer(n in 1usize..12, quarter_cin in 1usize..=MAX_CIN / 4,
            cout in 1usize..40, seed: u64) {
            let mut r = common::rng(seed);
            let cin = 4 * quarter_cin;
            let layer = common::weights(&mut r, 1, cin, cout, false);
            let w = Bytes1x1::new(&layer);
            let x = pixels(&mut r, n, cin);
            let (mut q, mut steps) = (vec![0u8; n * cin], vec![0.0f32; n]);
            quantise_pixels(&x, n, cin, &mut q, &mut steps);
            let (mut got, mut want) = (vec![f32::NAN; n * cout], vec![f32::NAN; n * cout]);
            bytes_1x1_reference(&q, n, &w, &steps, &mut got);
            conv1x1_reference(&x, n, &layer, Epilogue::Relu, &mut want);
            for p in 0..n {
                for o in 0..cout {
                    // Each product's error: |w|·s/2 + x·σ/2 + s·σ/4, summed; then fp32's.
                    let (s, sigma) = (steps[p], w.scales[o]);
                    let bound: f32 = (0..cin)
                        .map(|i| layer.hwio[i * cout + o].abs() * s / 2.0 + x[p * cin + i] * sigma / 2.0 + s * sigma / 4.0)
                        .sum::<f32>() * 1.01 + 1e-5 * (1.0 + want[p * cout + o].abs());
                    let err = (got[p * cout + o] - want[p * cout + o]).abs();
                    prop_assert!(err <= bound, "pixel {} output {}: {} vs {} (bound {})", p, o, got[p * cout + o],
                        want[p * cout + o], bound);
                }
            }
        }
    }

    /// The largest sums: 192 inputs at 255 against weights at ±127 (every
    /// weight ±1, so each output's step makes them whole): exact in i32, the
    /// same on every ISA, and the value the i64 sum gives.
    #[test]
    fn bytes_1x1_sums_exactly_at_the_largest_inputs() {
        let (cin, cout, n) = (MAX_CIN, 16, 13);
        let hwio: Vec<f32> =
            (0..cin * cout).map(|i| if (i / cout) % 5 == 0 && i % cout != 3 { -1.0 } else { 1.0 }).collect();
        let w = Bytes1x1::new(&ConvWeights::new(1, 1, cin, cout, &hwio, &vec![0.0; cout]));
        assert!(w.q.iter().all(|&q| q.unsigned_abs() == 127));
        let x = vec![255u8; n * cin];
        let steps = vec![1.0f32; n];
        check_isas(&x, n, &w, &steps).unwrap();
        let mut out = vec![0.0f32; n * cout];
        bytes_1x1_reference(&x, n, &w, &steps, &mut out);
        let sum = |o: usize| (0..cin).map(|i| 255i64 * i64::from(w.q[i * cout + o])).sum::<i64>();
        assert_eq!(sum(3), 192 * 255 * 127, "output 3 has every weight +1");
        for (o, got) in out[..cout].iter().enumerate() {
            let want = (w.scales[o] * sum(o) as f32).max(0.0);
            assert_eq!(got.to_bits(), want.to_bits(), "output {o}");
        }
    }
}

mod enc0_split {
    //! enc0 split by cost kind (`fdscs_kernels::int8_split`), in both forms:
    //! 15-bit Hamming weights (`new_split`, the `avx512-bf16` tier) and int8
    //! ones (`new_bytes`, the int8 tiers). The SIMD kernels bit for bit
    //! against the reference on ragged shapes; the reference against the pair
    //! form (15 bits on every kind, the AMX tier's) within the error-diffusion bound; the
    //! diffused weights' partial sums within half a step.
    use super::{common, raw_costs, skips};
    use fdscs_kernels::amx::int8::{Enc0Form, Enc0Int8, Enc0Split, STEP, enc0_int8_reference};
    use fdscs_kernels::cost::{DISPARITIES, FEATURES, SCALE};
    use fdscs_kernels::int8::{Enc0Isa, widen_costs};
    use fdscs_kernels::int8_split::{
        Clamped, available, clamped_suffix_sums, enc0_split, enc0_split_avx_vnni, enc0_split_avx2,
        enc0_split_neon_dotprod, enc0_split_reference, enc0_split_ymm_evex, suffix_len,
    };
    use fdscs_kernels::signature::Enc0SplitKernel;
    use proptest::prelude::*;

    /// The all-byte form or the 15-bit-Hamming one.
    fn form(bytes: bool) -> fn(&fdscs_kernels::ConvWeights) -> Enc0Int8 {
        if bytes { Enc0Int8::new_bytes } else { Enc0Int8::new_split }
    }

    /// `raw` as the signature tile widens it for `w`: only `w.form.widened()`
    /// a pixel, the rest garbage (a kernel that read it would fail).
    fn widened_for(raw: &[u8], w: &Enc0Split) -> Vec<u16> {
        let range = w.form.widened();
        let mut wide = vec![u16::MAX; raw.len()];
        for (r, o) in raw.chunks_exact(FEATURES).zip(wide.chunks_exact_mut(FEATURES)) {
            widen_costs(&r[range.clone()], &mut o[range.clone()]);
        }
        wide
    }

    /// Every enc0 split kernel this CPU runs, each with the form it reads
    /// (`w`, or for AVX2 `widened`: the same weights), the zmm one and the
    /// ymm loops, and on AArch64 the `sdot` one where `w` is the all-byte
    /// form (the only one it reads); the others are skipped, saying so.
    fn runnable_kernels<'a>(
        w: &'a Enc0Split,
        widened: &'a Enc0Split,
    ) -> Vec<(&'static str, Enc0SplitKernel, &'a Enc0Split)> {
        let kernels: [(&str, &str, bool, Enc0SplitKernel, &Enc0Split); 5] = [
            ("avx512-vnni zmm", "avx512-vnni", available(), enc0_split, w),
            ("avx512-vnni ymm", "avx512-vnni", Enc0Isa::Avx512Vnni.available(), enc0_split_ymm_evex, w),
            ("avx-vnni", "avx-vnni", Enc0Isa::AvxVnni.available(), enc0_split_avx_vnni, w),
            ("avx2", "avx2", Enc0Isa::Avx2.available(), enc0_split_avx2, widened),
            ("neon-dotprod", "neon-dotprod", Enc0Isa::NeonDot.available(), enc0_split_neon_dotprod, w),
        ];
        let mut runnable = Vec::new();
        for (name, isa, runs, kernel, form) in kernels {
            if isa == "neon-dotprod" && form.form != Enc0Form::Bytes {
                continue;
            }
            if runs {
                runnable.push((name, kernel, form));
            } else {
                skips::skip_cpu_feature(isa, skips::cpu_has_isa(isa), "its split enc0 cannot run here");
            }
        }
        runnable
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 32, failure_persistence: None, ..ProptestConfig::default() })]

        /// Every kernel this CPU runs (the zmm one; on AArch64 the `sdot`
        /// one, whose inputs are cost bytes read as `x − 128`, the colour
        /// weights' offsets added back) against the reference, both forms.
        #[test]
        fn enc0_split_is_bit_exact(pixels in 1usize..40,
            cout in prop::sample::select(vec![1usize, 7, 16, 17, 32, 33, 48, 192]), bytes: bool, seed: u64) {
            let mut r = common::rng(seed);
            let layer = common::weights(&mut r, 1, FEATURES, cout, false);
            let (q, widened_form) = (form(bytes)(&layer), Enc0Int8::new_bytes_widened(&layer));
            let (w, w_widened) = (q.split.as_ref().unwrap(), widened_form.split.as_ref().unwrap());
            let raw = raw_costs(&mut r, pixels);
            for (name, kernel, form) in runnable_kernels(w, w_widened) {
                let wide = widened_for(&raw, form);
                let mut expected = vec![f32::NAN; pixels * cout];
                enc0_split_reference(&raw, &wide, pixels, form, None, &mut expected);
                let mut out = vec![f32::NAN; pixels * cout];
                kernel(&raw, &wide, pixels, form, None, &mut out);
                if let Some(i) = (0..out.len()).find(|&i| out[i].to_bits() != expected[i].to_bits()) {
                    prop_assert!(false, "{name}: pixel {} output {}: {} vs {}", i / cout, i % cout, out[i], expected[i]);
                }
            }
        }

        /// The ymm kernels of the int8 tiers without AVX-512 (AVX2: every
        /// kind on 16-bit pairs, the widened form; AVX-VNNI: byte kinds on
        /// `vpdpbusd`, run here in its EVEX encoding where the CPU has no
        /// AVX-VNNI, on the byte and the split forms): the same bits as the
        /// reference, on each ISA this CPU has.
        #[test]
        fn enc0_split_ymm_is_bit_exact(pixels in 1usize..40,
            cout in prop::sample::select(vec![1usize, 7, 8, 9, 16, 17, 32, 33, 48, 192]), bytes: bool, seed: u64) {
            let mut r = common::rng(seed);
            let layer = common::weights(&mut r, 1, FEATURES, cout, false);
            let (q, widened_form) = (form(bytes)(&layer), Enc0Int8::new_bytes_widened(&layer));
            let raw = raw_costs(&mut r, pixels);
            // AVX2 reads the widened layouts of the all-byte weights: the same
            // weights, so the reference gives the same bits on either form.
            let reference = |w: &Enc0Split| {
                let mut expected = vec![f32::NAN; pixels * cout];
                enc0_split_reference(&raw, &widened_for(&raw, w), pixels, w, None, &mut expected);
                expected
            };
            let (w, w_widened) = (q.split.as_ref().unwrap(), widened_form.split.as_ref().unwrap());
            let expected_widened = reference(w_widened);
            if bytes {
                let same = reference(w).iter().zip(&expected_widened).all(|(a, b)| a.to_bits() == b.to_bits());
                prop_assert!(same, "the widened form's weights are the byte form's");
            }
            let kernels: [(&str, Enc0Isa, Enc0SplitKernel, _); 3] = [
                ("avx2", Enc0Isa::Avx2, enc0_split_avx2, w_widened),
                ("avx-vnni", Enc0Isa::AvxVnni, enc0_split_avx_vnni, w),
                ("avx512-vnni", Enc0Isa::Avx512Vnni, enc0_split_ymm_evex, w),
            ];
            for (name, isa, kernel, form) in kernels {
                if !isa.available() {
                    skips::skip_cpu_feature(name, skips::cpu_has_isa(name), "its split enc0 cannot run here");
                    continue;
                }
                let expected = reference(form);
                let mut out = vec![f32::NAN; pixels * cout];
                kernel(&raw, &widened_for(&raw, form), pixels, form, None, &mut out);
                if let Some(i) = (0..out.len()).find(|&i| out[i].to_bits() != expected[i].to_bits()) {
                    prop_assert!(false, "{name}: pixel {} output {}: {} vs {}", i / cout, i % cout, out[i], expected[i]);
                }
            }
        }

        /// Pixels `x < 127` of a row whose costs at `d > x` are the row's
        /// clamped ones (as `raw_costs` writes them): each kernel, given the
        /// row's suffix sums, skips those it can and still gives the
        /// reference's bits over every cost (tiles from `x0` before, across
        /// and past column 127; every form and ISA this CPU has).
        #[test]
        fn enc0_split_skips_the_clamped_disparities_exactly(pixels in 1usize..40, x0 in 0usize..140,
            cout in prop::sample::select(vec![1usize, 16, 17, 33, 192]), bytes: bool, seed: u64) {
            let mut r = common::rng(seed);
            let layer = common::weights(&mut r, 1, FEATURES, cout, false);
            let (q, widened_form) = (form(bytes)(&layer), Enc0Int8::new_bytes_widened(&layer));
            let first = raw_costs(&mut r, 1)[..FEATURES].to_vec();
            let mut raw = raw_costs(&mut r, pixels);
            for p in 0..pixels {
                for d in (x0 + p + 1).min(DISPARITIES)..DISPARITIES {
                    for k in 0..3 {
                        raw[p * FEATURES + k * DISPARITIES + d] = first[k * DISPARITIES + d];
                    }
                }
            }
            let (w, w_widened) = (q.split.as_ref().unwrap(), widened_form.split.as_ref().unwrap());
            for (name, kernel, form) in runnable_kernels(w, w_widened) {
                let wide = widened_for(&raw, form);
                let mut expected = vec![f32::NAN; pixels * cout];
                enc0_split_reference(&raw, &wide, pixels, form, None, &mut expected);
                let mut sums = vec![i32::MIN; suffix_len(form)];
                clamped_suffix_sums(&first, form, &mut sums);
                let mut out = vec![f32::NAN; pixels * cout];
                kernel(&raw, &wide, pixels, form, Some(Clamped { x0, sums: &sums }), &mut out);
                if let Some(i) = (0..out.len()).find(|&i| out[i].to_bits() != expected[i].to_bits()) {
                    prop_assert!(false, "{name}: pixel {} output {}: {} vs {}", i / cout, i % cout, out[i], expected[i]);
                }
            }
        }

        /// The split's weights are the layer's: the difference from the
        /// 15-bit pair form is within its bound (a misplaced weight is off by
        /// whole weights) — for an error-diffused kind half its step times the
        /// cost curve's total variation (plus its last value), for a 15-bit
        /// kind half its step times the curve's sum.
        #[test]
        fn enc0_split_tracks_the_pair_form(pixels in 1usize..12, cout in prop::sample::select(vec![1usize, 17, 32]),
            bytes: bool, seed: u64) {
            let mut r = common::rng(seed);
            let layer = common::weights(&mut r, 1, FEATURES, cout, false);
            let (q, split_form) = (Enc0Int8::new(&layer), form(bytes)(&layer));
            let w = split_form.split.as_ref().unwrap();
            let raw = raw_costs(&mut r, pixels);
            let wide = widened_for(&raw, w);
            let (mut split, mut pairs) = (vec![0.0f32; pixels * cout], vec![0.0f32; pixels * cout]);
            enc0_split_reference(&raw, &wide, pixels, w, None, &mut split);
            enc0_int8_reference(&raw, pixels, &q, &mut pairs);
            for p in 0..pixels {
                let x = |k: usize, d: usize| f32::from(raw[p * FEATURES + k * DISPARITIES + d]);
                let sum = |k: usize| (0..DISPARITIES).map(|d| x(k, d)).sum::<f32>();
                let variation = |k: usize| (1..DISPARITIES).map(|d| (x(k, d) - x(k, d - 1)).abs()).sum::<f32>() + x(k, DISPARITIES - 1);
                let diffused = |k: usize| if k > 0 || bytes { variation(k) } else { sum(k) };
                for o in 0..cout {
                    let bound = 0.5 * (0..3).map(|k| w.scales[k][o] * diffused(k)).sum::<f32>()
                        + 0.5 * q.scales[o] * (sum(0) + sum(1) + sum(2))
                        + 1e-4 * (1.0 + pairs[p * cout + o].abs());
                    let (a, b) = (split[p * cout + o], pairs[p * cout + o]);
                    prop_assert!((a - b).abs() <= bound, "pixel {} output {}: {} vs {} (bound {})", p, o, a, b, bound);
                }
            }
        }

        /// Error diffusion's defining property: along the disparities, every
        /// partial sum of an int8 kind's rounding errors `σ·q_d − E_d` stays
        /// within half a step (plain rounding lets them grow with `√d`); the
        /// 15-bit Hamming weights round each on its own, within half a step.
        #[test]
        fn enc0_int8_weights_carry_their_rounding_error(cout in prop::sample::select(vec![1usize, 5, 32]),
            bytes: bool, seed: u64) {
            let mut r = common::rng(seed);
            let layer = common::weights(&mut r, 1, FEATURES, cout, false);
            let quantised = form(bytes)(&layer);
            let w = quantised.split.as_ref().unwrap();
            for o in 0..cout {
                for k in 0..3 {
                    let real = |d: usize| {
                        f64::from(layer.hwio[(3 * d + k) * cout + o]) * f64::from(SCALE[k]) * f64::from(STEP[k])
                    };
                    let top = if k == 0 && !bytes { 16383.0 } else { 127.0 };
                    let sigma = (0..DISPARITIES).map(|d| real(d).abs()).fold(0.0, f64::max) / top;
                    let q = |d: usize| if k == 0 { f64::from(w.q0[d * cout + o]) } else {
                        f64::from(w.q12[((k - 1) * DISPARITIES + d) * cout + o])
                    };
                    let mut partial = 0.0f64;
                    for d in 0..DISPARITIES {
                        let error = sigma * q(d) - real(d);
                        partial += error;
                        let (checked, what) = if top <= 127.0 { (partial, "partial sum") } else { (error, "weight") };
                        prop_assert!(checked.abs() <= 0.5 * sigma * (1.0 + 1e-9),
                            "kind {} output {} disparity {}: {} error {} > σ/2 = {}", k, o, d, what, checked, 0.5 * sigma);
                    }
                }
            }
        }
    }

    /// The largest sums: every count 24 and every colour byte 255 against
    /// int8 weights at ±127 (one magnitude an output, so every weight is ±127
    /// and error diffusion leaves nothing to carry): each kernel gives the
    /// reference's bits (AVX2's `vpmaddubsw` would saturate on the colour
    /// bytes, which it takes as 16-bit pairs).
    #[test]
    fn enc0_split_sums_exactly_at_the_largest_counts() {
        let (cout, pixels) = (32usize, 13usize);
        let hwio: Vec<f32> =
            (0..FEATURES * cout).map(|i| if (i / cout) % 7 == 3 && i % cout != 5 { -1.0 } else { 1.0 }).collect();
        let layer = fdscs_kernels::ConvWeights::new(1, 1, FEATURES, cout, &hwio, &vec![0.0; cout]);
        let (q, widened) = (Enc0Int8::new_bytes(&layer), Enc0Int8::new_bytes_widened(&layer));
        let (w, w_widened) = (q.split.as_ref().unwrap(), widened.split.as_ref().unwrap());
        assert!(w.q0.iter().all(|&v| v.unsigned_abs() == 127), "every Hamming weight ±127");
        let raw: Vec<u8> = (0..pixels.div_ceil(super::JOB_PIXELS) * super::JOB_PIXELS * FEATURES)
            .map(|i| if i % FEATURES < DISPARITIES { 24 } else { 255 })
            .collect();
        let wide = widened_for(&raw, w);
        let mut expected = vec![f32::NAN; pixels * cout];
        enc0_split_reference(&raw, &wide, pixels, w, None, &mut expected);
        for (name, kernel, form) in runnable_kernels(w, w_widened) {
            let mut out = vec![f32::NAN; pixels * cout];
            kernel(&raw, &widened_for(&raw, form), pixels, form, None, &mut out);
            for (i, (a, b)) in out.iter().zip(&expected).enumerate() {
                assert_eq!(a.to_bits(), b.to_bits(), "{name}: pixel {} output {}: {a} vs {b}", i / cout, i % cout);
            }
        }
    }
}
