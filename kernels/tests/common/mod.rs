//! Helpers shared by the kernel tests: a seeded generator, exact and random
//! data, weights, and the comparison rule.
#![allow(dead_code)]

use fdscs_kernels::{ConvWeights, Epilogue};

/// A small deterministic generator (splitmix64), seeded by proptest.
pub struct Rng(u64);

impl Rng {
    pub fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    pub fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
    pub fn u32(&mut self) -> u32 {
        self.next() as u32
    }
}

pub fn rng(seed: u64) -> Rng {
    Rng(seed)
}

/// Multiples of 0.25 in [−2, 2]: every product and sum below stays exact in f32.
pub fn quarters(rng: &mut Rng, n: usize) -> Vec<f32> {
    (0..n).map(|_| (rng.below(17) as i32 - 8) as f32 * 0.25).collect()
}

pub fn floats(rng: &mut Rng, n: usize) -> Vec<f32> {
    (0..n).map(|_| (rng.next() >> 40) as f32 / (1u64 << 23) as f32 - 1.0).collect()
}

pub fn bytes(rng: &mut Rng, n: usize) -> Vec<u8> {
    (0..n).map(|_| rng.next() as u8).collect()
}

/// Exact equality for exact data; otherwise |a−b| ≤ 1e-6·len·(1+|a|).
pub fn assert_close(simd: &[f32], reference: &[f32], exact: bool, len: usize) {
    assert_eq!(simd.len(), reference.len());
    for (i, (&a, &b)) in simd.iter().zip(reference).enumerate() {
        assert!(!a.is_nan() && !b.is_nan(), "unwritten element {i}");
        if exact {
            assert_eq!(a.to_bits(), b.to_bits(), "element {i}: {a} vs {b}");
        } else {
            let tol = 1e-6 * len as f32 * (1.0 + b.abs());
            assert!((a - b).abs() <= tol, "element {i}: {a} vs {b} (tol {tol})");
        }
    }
}

pub fn weights(rng: &mut Rng, k: usize, cin: usize, cout: usize, exact: bool) -> ConvWeights {
    let draw = |rng: &mut Rng, n| {
        if exact { quarters(rng, n) } else { floats(rng, n) }
    };
    let w = draw(rng, k * k * cin * cout);
    let b = draw(rng, cout);
    ConvWeights::new(k, k, cin, cout, &w, &b)
}

pub fn epilogue(i: u8) -> Epilogue {
    match i % 3 {
        0 => Epilogue::Relu,
        1 => Epilogue::Linear,
        _ => Epilogue::ReluAfterOffset(128.0),
    }
}

pub const EDGE_SIZES: [usize; 11] = [1, 2, 7, 8, 9, 15, 16, 17, 31, 32, 33];
