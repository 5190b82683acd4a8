//! Register-only multiply-add rates on one core: what an int8 (or bf16) tier
//! could gain over fp32 FMA on this CPU — AVX2 always, and with AVX-512 the
//! zmm and ymm forms of `vpdpbusd`, `vpdpwssd` and `vdpbf16ps` where the CPU
//! has them (docs/fast-path.md quotes both tables).
//!
//!   cargo run --release -p fdscs-kernels --example int8_rates
//!
//! Each integer loop keeps 6 independent accumulators and 6 weight vectors in
//! ymm registers, as a kernel's register tile does (the fp32 loop 12 and 2:
//! FMA's latency needs more chains), with an input that changes every step (so
//! nothing can be hoisted), and counts the multiply-accumulates it retires:
//! - fp32: `vfmadd231ps`, 8 MACs an instruction;
//! - `vpmaddubsw` + `vpmaddwd` (× 1) + `vpaddd`: u8 × s8 pairs summed in i16,
//!   widened to i32, 32 MACs for three instructions (the weights must keep a
//!   pair's sum within i16: |w| ≤ 64 for u8 inputs up to 255);
//! - `vpmaddwd` + `vpaddd` on i16 inputs: 16 MACs for two instructions (no
//!   saturation at all).

#[cfg(target_arch = "x86_64")]
mod rates {
    use std::arch::x86_64::*;
    use std::hint::black_box;
    use std::time::Instant;

    const ITERS: usize = 20_000_000;
    const ACC: usize = 6;

    #[target_feature(enable = "avx2,fma")]
    fn fp32() -> f32 {
        let (mut a, step) = (_mm256_set1_ps(black_box(1.0001)), _mm256_set1_ps(black_box(1e-9)));
        // FMA's latency (4 cycles, 2 a cycle) needs 8 chains or more: 12
        // accumulators over 2 weight vectors, as the 1×1 tile of 6 pixels × 16 channels.
        let w = [_mm256_set1_ps(black_box(0.9999)), _mm256_set1_ps(black_box(0.9998))];
        let mut acc = [_mm256_setzero_ps(); 2 * ACC];
        for _ in 0..ITERS / 2 {
            for (j, v) in acc.iter_mut().enumerate() {
                *v = _mm256_fmadd_ps(a, w[j % 2], *v);
            }
            a = _mm256_add_ps(a, step);
        }
        let mut s = _mm256_setzero_ps();
        for v in acc {
            s = _mm256_add_ps(s, v);
        }
        let mut out = [0.0f32; 8];
        // SAFETY: an 8-float array is 32 writable bytes.
        unsafe { _mm256_storeu_ps(out.as_mut_ptr(), s) };
        out[0]
    }

    #[target_feature(enable = "avx2")]
    fn maddubs() -> i32 {
        let (mut a, step, ones) =
            (_mm256_set1_epi8(black_box(3)), _mm256_set1_epi8(black_box(1)), _mm256_set1_epi16(1));
        let w: [__m256i; ACC] = std::array::from_fn(|j| _mm256_set1_epi8(black_box(-2 - j as i8)));
        let mut acc = [_mm256_setzero_si256(); ACC];
        for _ in 0..ITERS {
            for (v, w) in acc.iter_mut().zip(&w) {
                *v = _mm256_add_epi32(*v, _mm256_madd_epi16(_mm256_maddubs_epi16(a, *w), ones));
            }
            a = _mm256_add_epi8(a, step);
        }
        acc.iter().fold(0, |s, v| s.wrapping_add(_mm256_extract_epi32::<0>(*v)))
    }

    #[target_feature(enable = "avx2")]
    fn maddwd() -> i32 {
        let (mut a, step) = (_mm256_set1_epi16(black_box(3)), _mm256_set1_epi16(black_box(1)));
        let w: [__m256i; ACC] = std::array::from_fn(|j| _mm256_set1_epi16(black_box(-2 - j as i16)));
        let mut acc = [_mm256_setzero_si256(); ACC];
        for _ in 0..ITERS {
            for (v, w) in acc.iter_mut().zip(&w) {
                *v = _mm256_add_epi32(*v, _mm256_madd_epi16(a, *w));
            }
            a = _mm256_add_epi16(a, step);
        }
        acc.iter().fold(0, |s, v| s.wrapping_add(_mm256_extract_epi32::<0>(*v)))
    }

    pub fn main() {
        assert!(is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma"), "needs AVX2 and FMA");
        let time = |name: &str, macs_per_op: usize, f: &dyn Fn() -> i64| {
            let start = Instant::now();
            black_box(f());
            let s = start.elapsed().as_secs_f64();
            let gmacs = (ITERS * ACC * macs_per_op) as f64 / s / 1e9;
            println!("{name:<34} {gmacs:>7.1} GMAC/s");
            gmacs
        };
        // SAFETY (all three): AVX2 and FMA are present (asserted above).
        let f = time("fp32 vfmadd231ps", 8, &|| unsafe { fp32() } as i64);
        let u = time("u8 x s8 vpmaddubsw+vpmaddwd+vpaddd", 32, &|| unsafe { maddubs() } as i64);
        let w = time("i16 x i16 vpmaddwd+vpaddd", 16, &|| unsafe { maddwd() } as i64);
        println!("vs fp32: u8 x s8 {:.2}x, i16 {:.2}x", u / f, w / f);
        if is_x86_feature_detected!("avx512f") {
            super::avx512::main(ITERS, &time);
        }
    }
}

/// The AVX-512 loops: 12 accumulators each (the zmm FMA needs 8 or more
/// chains; a VNNI instruction has FMA's latency), one input changing every step.
#[cfg(target_arch = "x86_64")]
mod avx512 {
    use std::arch::x86_64::*;
    use std::hint::black_box;

    const ACC: usize = 12;
    /// Steps a loop runs: `iters / 2`, as the AVX2 loops' 6-accumulator count.
    type Timer<'a> = &'a dyn Fn(&str, usize, &dyn Fn() -> i64) -> f64;

    #[target_feature(enable = "avx512f")]
    fn fma_zmm(steps: usize) -> f32 {
        let (mut a, step) = (_mm512_set1_ps(black_box(1.0001)), _mm512_set1_ps(black_box(1e-9)));
        let w = [_mm512_set1_ps(black_box(0.9999)), _mm512_set1_ps(black_box(0.9998))];
        let mut acc = [_mm512_setzero_ps(); ACC];
        for _ in 0..steps {
            for (j, v) in acc.iter_mut().enumerate() {
                *v = _mm512_fmadd_ps(a, w[j % 2], *v);
            }
            a = _mm512_add_ps(a, step);
        }
        _mm512_reduce_add_ps(acc.iter().fold(_mm512_setzero_ps(), |s, &v| _mm512_add_ps(s, v)))
    }

    #[target_feature(enable = "avx512f,avx512bw,avx512vnni")]
    fn dpbusd_zmm(steps: usize) -> i32 {
        let (mut a, step) = (_mm512_set1_epi8(black_box(3)), _mm512_set1_epi8(black_box(1)));
        let w = [_mm512_set1_epi8(black_box(-2)), _mm512_set1_epi8(black_box(-3))];
        let mut acc = [_mm512_setzero_si512(); ACC];
        for _ in 0..steps {
            for (j, v) in acc.iter_mut().enumerate() {
                *v = _mm512_dpbusd_epi32(*v, a, w[j % 2]);
            }
            a = _mm512_add_epi8(a, step);
        }
        _mm512_reduce_add_epi32(acc.iter().fold(_mm512_setzero_si512(), |s, &v| _mm512_add_epi32(s, v)))
    }

    #[target_feature(enable = "avx512f,avx512bw,avx512vnni")]
    fn dpwssd_zmm(steps: usize) -> i32 {
        let (mut a, step) = (_mm512_set1_epi16(black_box(3)), _mm512_set1_epi16(black_box(1)));
        let w = [_mm512_set1_epi16(black_box(-2)), _mm512_set1_epi16(black_box(-3))];
        let mut acc = [_mm512_setzero_si512(); ACC];
        for _ in 0..steps {
            for (j, v) in acc.iter_mut().enumerate() {
                *v = _mm512_dpwssd_epi32(*v, a, w[j % 2]);
            }
            a = _mm512_add_epi16(a, step);
        }
        _mm512_reduce_add_epi32(acc.iter().fold(_mm512_setzero_si512(), |s, &v| _mm512_add_epi32(s, v)))
    }

    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512vnni")]
    fn dpbusd_ymm(steps: usize) -> i32 {
        let (mut a, step) = (_mm256_set1_epi8(black_box(3)), _mm256_set1_epi8(black_box(1)));
        let w = [_mm256_set1_epi8(black_box(-2)), _mm256_set1_epi8(black_box(-3))];
        let mut acc = [_mm256_setzero_si256(); ACC];
        for _ in 0..steps {
            for (j, v) in acc.iter_mut().enumerate() {
                *v = _mm256_dpbusd_epi32(*v, a, w[j % 2]);
            }
            a = _mm256_add_epi8(a, step);
        }
        acc.iter().fold(0, |s, v| s.wrapping_add(_mm256_extract_epi32::<0>(*v)))
    }

    #[target_feature(enable = "avx512f,avx512bf16")]
    fn dpbf16_zmm(steps: usize) -> f32 {
        let (mut a, step) = (_mm512_set1_ps(black_box(1.0001)), _mm512_set1_ps(black_box(1e-3)));
        let w =
            [_mm512_set1_ps(black_box(0.9999)), _mm512_set1_ps(black_box(0.9998))].map(|v| _mm512_cvtne2ps_pbh(v, v));
        let mut acc = [_mm512_setzero_ps(); ACC];
        for _ in 0..steps {
            let x = _mm512_cvtne2ps_pbh(a, a);
            for (j, v) in acc.iter_mut().enumerate() {
                *v = _mm512_dpbf16_ps(*v, x, w[j % 2]);
            }
            a = _mm512_add_ps(a, step);
        }
        _mm512_reduce_add_ps(acc.iter().fold(_mm512_setzero_ps(), |s, &v| _mm512_add_ps(s, v)))
    }

    /// Times each loop the CPU has; `time` counts `iters · 6 · macs` MACs, so
    /// each loop runs `iters / 2` steps of 12 instructions.
    pub fn main(iters: usize, time: Timer) {
        let steps = iters / 2;
        // SAFETY (every call): each runs only after its features were detected.
        let f = time("fp32 vfmadd231ps zmm", 16, &|| unsafe { fma_zmm(steps) } as i64);
        if is_x86_feature_detected!("avx512vnni") && is_x86_feature_detected!("avx512bw") {
            let b = time("u8 x s8 vpdpbusd zmm", 64, &|| unsafe { dpbusd_zmm(steps) } as i64);
            let w = time("i16 x i16 vpdpwssd zmm", 32, &|| unsafe { dpwssd_zmm(steps) } as i64);
            println!("vs zmm fp32: vpdpbusd {:.2}x, vpdpwssd {:.2}x", b / f, w / f);
            if is_x86_feature_detected!("avx512vl") {
                let y = time("u8 x s8 vpdpbusd ymm (EVEX)", 32, &|| unsafe { dpbusd_ymm(steps) } as i64);
                println!("vs zmm fp32: vpdpbusd ymm {:.2}x", y / f);
            }
        }
        if is_x86_feature_detected!("avx512bf16") {
            let h = time("bf16 vdpbf16ps zmm", 32, &|| unsafe { dpbf16_zmm(steps) } as i64);
            println!("vs zmm fp32: vdpbf16ps {:.2}x", h / f);
        }
    }
}

fn main() {
    #[cfg(target_arch = "x86_64")]
    rates::main();
}
