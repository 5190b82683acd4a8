//! Thin helpers around `wide::f32x16`, the one vector type of the SIMD kernels.
//! With `avx512f` it is one zmm register; on AVX2 two ymm; on NEON four q registers.

pub(crate) use wide::f32x16 as V;

/// Loads 16 floats from `s[at..at + 16]`.
#[inline(always)]
pub(crate) fn load(s: &[f32], at: usize) -> V {
    let a: [f32; 16] = s[at..at + 16].try_into().expect("16 lanes");
    V::from(a)
}

/// Stores the first `n` lanes of `v` into `s[at..at + n]` (n ≤ 16).
#[inline(always)]
pub(crate) fn store(s: &mut [f32], at: usize, v: V, n: usize) {
    if n == 16 {
        // A whole vector: one unaligned store, not a variable-length copy.
        let dst: &mut [f32; 16] = (&mut s[at..at + 16]).try_into().expect("16 lanes");
        *dst = v.to_array();
    } else {
        let dst = &mut s[at..at + n];
        #[cfg(all(target_arch = "x86_64", target_feature = "avx512f"))]
        // SAFETY: avx512f is enabled at compile time (cfg); the mask holds the
        // first `n` lanes, all inside `dst` (a slice of `n` floats), and masked-off
        // lanes are neither written nor faulted on.
        unsafe {
            use std::arch::x86_64::_mm512_mask_storeu_ps;
            let mask = ((1u32 << n) - 1) as u16;
            _mm512_mask_storeu_ps(dst.as_mut_ptr(), mask, std::mem::transmute::<V, std::arch::x86_64::__m512>(v));
            return;
        }
        #[cfg(all(target_arch = "x86_64", target_feature = "avx2", not(target_feature = "avx512f")))]
        // SAFETY: avx2 is enabled at compile time (cfg); the two masks hold the
        // first `n` lanes, all inside `dst`; masked-off lanes are neither
        // written nor faulted on (`vmaskmovps`).
        unsafe {
            use std::arch::x86_64::{__m256, _mm256_maskstore_ps};
            let [lo, hi] = std::mem::transmute::<V, [__m256; 2]>(v);
            let [mlo, mhi] = avx2_masks(n);
            _mm256_maskstore_ps(dst.as_mut_ptr(), mlo, lo);
            _mm256_maskstore_ps(dst.as_mut_ptr().wrapping_add(8), mhi, hi);
            return;
        }
        #[allow(unreachable_code)]
        dst.copy_from_slice(&v.to_array()[..n]);
    }
}

/// The `vmaskmovps` masks of the first `n < 16` lanes, low and high ymm: a
/// window into 16 set lanes followed by 16 clear ones.
#[cfg(all(target_arch = "x86_64", target_feature = "avx2", not(target_feature = "avx512f")))]
#[inline(always)]
fn avx2_masks(n: usize) -> [std::arch::x86_64::__m256i; 2] {
    use std::arch::x86_64::_mm256_loadu_si256;
    const WINDOW: [i32; 32] = {
        let mut w = [0i32; 32];
        let mut i = 0;
        while i < 16 {
            w[i] = -1;
            i += 1;
        }
        w
    };
    let window = &WINDOW[16 - n.min(16)..];
    assert!(window.len() >= 16, "16 lanes of mask");
    // SAFETY: avx2 is enabled at compile time (cfg); both loads read 8 i32
    // inside `window` (asserted above).
    unsafe { [_mm256_loadu_si256(window.as_ptr().cast()), _mm256_loadu_si256(window.as_ptr().add(8).cast())] }
}

/// Loads `s[at..at + n]` (n ≤ 16) into the first `n` lanes, zeros above.
#[inline(always)]
pub(crate) fn load_partial(s: &[f32], at: usize, n: usize) -> V {
    if n == 16 {
        return load(s, at);
    }
    let src = &s[at..at + n];
    #[cfg(all(target_arch = "x86_64", target_feature = "avx512f"))]
    // SAFETY: as in `store`: the mask covers the `n` floats of `src`; masked-off
    // lanes are not read (no fault past the slice) and come back zero.
    unsafe {
        use std::arch::x86_64::_mm512_maskz_loadu_ps;
        let mask = ((1u32 << n) - 1) as u16;
        return std::mem::transmute::<std::arch::x86_64::__m512, V>(_mm512_maskz_loadu_ps(mask, src.as_ptr()));
    }
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2", not(target_feature = "avx512f")))]
    // SAFETY: as in `store`: the masks cover the `n` floats of `src`;
    // masked-off lanes are not read (no fault past the slice) and come back zero.
    unsafe {
        use std::arch::x86_64::{__m256, _mm256_maskload_ps};
        let [mlo, mhi] = avx2_masks(n);
        let halves = [_mm256_maskload_ps(src.as_ptr(), mlo), _mm256_maskload_ps(src.as_ptr().wrapping_add(8), mhi)];
        return std::mem::transmute::<[__m256; 2], V>(halves);
    }
    #[allow(unreachable_code)]
    {
        let mut a = [0.0f32; 16];
        a[..n].copy_from_slice(src);
        V::from(a)
    }
}

/// Three vectors of 16 lanes (e.g. one a cost kind, or Y, U, V) as 48 values
/// in `3·lane + k` order (pixels' channels interleaved): two `vpermt2ps` a vector with
/// AVX-512, three `vpermps` and two blends an 8-lane half with AVX2, lane by lane otherwise.
#[inline(always)]
pub(crate) fn interleave3(kinds: [V; 3]) -> [V; 3] {
    #[cfg(all(target_arch = "x86_64", target_feature = "avx512f"))]
    {
        use std::arch::x86_64::{__m512, _mm512_loadu_si512, _mm512_permutex2var_ps};
        // Output vector j, element i is value g = 16j + i: lane g / 3 of kind g % 3.
        // First H and U (indices 0..16 and 16..32), then V into the kind-2 slots.
        const fn indices(j: usize, second: bool) -> [i32; 16] {
            let mut idx = [0i32; 16];
            let mut i = 0;
            while i < 16 {
                let (lane, kind) = (((16 * j + i) / 3) as i32, (16 * j + i) % 3);
                idx[i] = match (second, kind) {
                    (false, 0) => lane,
                    (false, 1) => 16 + lane,
                    (false, _) => 0,
                    (true, 2) => 16 + lane,
                    (true, _) => i as i32,
                };
                i += 1;
            }
            idx
        }
        const IDX: [[[i32; 16]; 2]; 3] = [
            [indices(0, false), indices(0, true)],
            [indices(1, false), indices(1, true)],
            [indices(2, false), indices(2, true)],
        ];
        // SAFETY: avx512f is enabled at compile time (cfg); V and __m512 are both
        // 64 plain bytes; the index loads read 64-byte constants.
        unsafe {
            let [h, u, v] = [0, 1, 2].map(|k| std::mem::transmute::<V, __m512>(kinds[k]));
            // Spelled out, not `from_fn` (which the AVX2 build left as calls).
            let out = |j: usize| {
                let first = _mm512_loadu_si512(IDX[j][0].as_ptr().cast());
                let second = _mm512_loadu_si512(IDX[j][1].as_ptr().cast());
                let hu = _mm512_permutex2var_ps(h, first, u);
                std::mem::transmute::<__m512, V>(_mm512_permutex2var_ps(hu, second, v))
            };
            return [out(0), out(1), out(2)];
        }
    }
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2", not(target_feature = "avx512f")))]
    {
        use std::arch::x86_64::{__m256, __m256i, _mm256_blendv_ps, _mm256_loadu_si256, _mm256_permutevar8x32_ps};
        // Each ymm half (8 lanes × 3 kinds = 24 values) makes three ymm of output
        // on its own: output ymm m, element i is value g = 8m + i, lane g / 3 of
        // kind g % 3 — one `vpermps` per kind, then two blends.
        const fn pattern(m: usize, kind: usize, mask: bool) -> [i32; 8] {
            let mut out = [0i32; 8];
            let mut i = 0;
            while i < 8 {
                let g = 8 * m + i;
                if g % 3 == kind {
                    out[i] = if mask { -1 } else { (g / 3) as i32 };
                }
                i += 1;
            }
            out
        }
        const IDX: [[[i32; 8]; 3]; 3] = {
            let mut t = [[[0; 8]; 3]; 3];
            let mut m = 0;
            while m < 3 {
                let mut k = 0;
                while k < 3 {
                    t[m][k] = pattern(m, k, false);
                    k += 1;
                }
                m += 1;
            }
            t
        };
        const MASK: [[[i32; 8]; 2]; 3] = {
            let mut t = [[[0; 8]; 2]; 3];
            let mut m = 0;
            while m < 3 {
                t[m][0] = pattern(m, 1, true);
                t[m][1] = pattern(m, 2, true);
                m += 1;
            }
            t
        };
        // SAFETY: avx2 is enabled at compile time (cfg); V is two __m256 (64 plain
        // bytes); the index and mask loads read 32-byte constants. Written out
        // without closures or `from_fn` (which LLVM left as calls, through the stack).
        unsafe {
            #[inline(always)]
            unsafe fn ymm(a: __m256, b: __m256, c: __m256, m: usize) -> __m256 {
                // SAFETY: as above (the caller's cfg).
                unsafe {
                    let ld = |t: &[i32; 8]| _mm256_loadu_si256(t.as_ptr().cast::<__m256i>());
                    let pa = _mm256_permutevar8x32_ps(a, ld(&IDX[m][0]));
                    let pb = _mm256_permutevar8x32_ps(b, ld(&IDX[m][1]));
                    let pc = _mm256_permutevar8x32_ps(c, ld(&IDX[m][2]));
                    let ab = _mm256_blendv_ps(pa, pb, std::mem::transmute::<__m256i, __m256>(ld(&MASK[m][0])));
                    _mm256_blendv_ps(ab, pc, std::mem::transmute::<__m256i, __m256>(ld(&MASK[m][1])))
                }
            }
            let [a0, a1] = std::mem::transmute::<V, [__m256; 2]>(kinds[0]);
            let [b0, b1] = std::mem::transmute::<V, [__m256; 2]>(kinds[1]);
            let [c0, c1] = std::mem::transmute::<V, [__m256; 2]>(kinds[2]);
            let pair = |x: __m256, y: __m256| std::mem::transmute::<[__m256; 2], V>([x, y]);
            return [
                pair(ymm(a0, b0, c0, 0), ymm(a0, b0, c0, 1)),
                pair(ymm(a0, b0, c0, 2), ymm(a1, b1, c1, 0)),
                pair(ymm(a1, b1, c1, 1), ymm(a1, b1, c1, 2)),
            ];
        }
    }
    #[allow(unreachable_code)]
    {
        let lanes = kinds.map(|k| k.to_array());
        std::array::from_fn(|j| {
            V::from(std::array::from_fn::<f32, 16, _>(|i| lanes[(16 * j + i) % 3][(16 * j + i) / 3]))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every partial width reads and writes exactly its lanes, at the very
    /// end of a slice too (the masked lanes must not touch memory past it).
    #[test]
    fn partial_loads_and_stores_touch_only_their_lanes() {
        let src: Vec<f32> = (0..40).map(|i| i as f32 + 0.5).collect();
        for n in 0..=16 {
            for at in [0, 3, 40 - n] {
                let v = load_partial(&src[..at + n], at, n).to_array();
                for (i, &x) in v.iter().enumerate() {
                    assert_eq!(x, if i < n { src[at + i] } else { 0.0 }, "load n={n} at={at} lane {i}");
                }
                let mut dst = vec![-1.0f32; at + n + 5];
                store(&mut dst[..at + n], at, V::from(v), n);
                for (i, &x) in dst.iter().enumerate() {
                    let want = if (at..at + n).contains(&i) { src[i] } else { -1.0 };
                    assert_eq!(x, want, "store n={n} at={at} index {i}");
                }
            }
        }
    }
}
