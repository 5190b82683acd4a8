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
        let a = v.to_array();
        s[at..at + n].copy_from_slice(&a[..n]);
    }
}
