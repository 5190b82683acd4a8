//! 1×1 convolution (a GEMM over pixels): the signature layers enc0–enc3 and `out`.
//!
//! Contract: `out[p][co] = epilogue( Σ_ci in[p][ci] · W[0][0][ci][co] + 2·b[co] )`
//! for `p < pixels`, with `in` `pixels × cin` and `out` `pixels × cout`, both HWC.
//! The sum runs over `ci` in increasing order (the SIMD kernel fuses each
//! multiply-add; the reference rounds twice, so random inputs agree to a few ulps
//! of the dot product and multiples of 0.25 agree exactly).

use crate::vector::{V, load, store};
use crate::{ConvWeights, Epilogue, LANES};

fn check(input: &[f32], pixels: usize, w: &ConvWeights, out: &[f32]) {
    assert_eq!((w.kh, w.kw), (1, 1), "conv1x1 needs a 1×1 kernel");
    assert_eq!(input.len(), pixels * w.cin, "input size");
    assert_eq!(out.len(), pixels * w.cout, "output size");
}

/// Scalar oracle.
pub fn conv1x1_reference(
    input: &[f32],
    pixels: usize,
    w: &ConvWeights,
    epilogue: Epilogue,
    out: &mut [f32],
) {
    check(input, pixels, w, out);
    let (cin, cout) = (w.cin, w.cout);
    for p in 0..pixels {
        for co in 0..cout {
            let mut acc = 0.0f32;
            for ci in 0..cin {
                acc += input[p * cin + ci] * w.hwio[ci * cout + co];
            }
            out[p * cout + co] = epilogue.apply(acc + w.bias2[co]);
        }
    }
}

/// SIMD kernel: tiles of 8 pixels × 32 output channels held in registers,
/// weights streamed from the packed layout, bias and epilogue fused into the store.
pub fn conv1x1(input: &[f32], pixels: usize, w: &ConvWeights, epilogue: Epilogue, out: &mut [f32]) {
    check(input, pixels, w, out);
    let cout = w.cout;
    for_each_tile(input, pixels, w, epilogue, |p, block, v| {
        let co = block * LANES;
        store(out, p * cout + co, v, (cout - co).min(LANES));
    });
}

/// Runs the register-blocked micro-kernel over all pixels and output blocks and
/// hands each finished vector (pixel `p`, output block `b`, 16 channels) to `emit`.
/// Shared by [`conv1x1`] and the learned upsampling, which only stores elsewhere.
#[inline(always)]
pub(crate) fn for_each_tile(
    input: &[f32],
    pixels: usize,
    w: &ConvWeights,
    epilogue: Epilogue,
    mut emit: impl FnMut(usize, usize, V),
) {
    let blocks = w.blocks();
    let mut b = 0;
    while b < blocks {
        let nb = if blocks - b >= 2 { 2 } else { 1 };
        let mut p = 0;
        while p + 8 <= pixels {
            if nb == 2 {
                emit_tile(&tile::<8, 2>(input, p, w, b, epilogue), p, b, &mut emit);
            } else {
                emit_tile(&tile::<8, 1>(input, p, w, b, epilogue), p, b, &mut emit);
            }
            p += 8;
        }
        while p < pixels {
            if nb == 2 {
                emit_tile(&tile::<1, 2>(input, p, w, b, epilogue), p, b, &mut emit);
            } else {
                emit_tile(&tile::<1, 1>(input, p, w, b, epilogue), p, b, &mut emit);
            }
            p += 1;
        }
        b += nb;
    }
}

#[inline(always)]
fn emit_tile<const P: usize, const NB: usize>(
    acc: &[[V; NB]; P],
    p0: usize,
    b0: usize,
    emit: &mut impl FnMut(usize, usize, V),
) {
    for (p, row) in acc.iter().enumerate() {
        for (j, &v) in row.iter().enumerate() {
            emit(p0 + p, b0 + j, v);
        }
    }
}

/// `P` pixels from `p0` × `NB` blocks from `b0`: accumulate, add bias, apply epilogue.
#[inline(always)]
fn tile<const P: usize, const NB: usize>(
    input: &[f32],
    p0: usize,
    w: &ConvWeights,
    b0: usize,
    epilogue: Epilogue,
) -> [[V; NB]; P] {
    let cin = w.cin;
    let pixels: [&[f32]; P] = std::array::from_fn(|p| &input[(p0 + p) * cin..(p0 + p + 1) * cin]);
    let streams: [&[f32]; NB] = std::array::from_fn(|j| {
        let start = w.packed_at(b0 + j, 0, 0);
        &w.packed[start..start + cin * LANES]
    });
    let mut acc = [[V::ZERO; NB]; P];
    for ci in 0..cin {
        let wv: [V; NB] = std::array::from_fn(|j| load(streams[j], ci * LANES));
        for p in 0..P {
            let x = V::splat(pixels[p][ci]);
            for j in 0..NB {
                acc[p][j] = x.mul_add(wv[j], acc[p][j]);
            }
        }
    }
    finish(acc, w, b0, epilogue)
}

/// Bias + epilogue on a register tile (shared with the 3×3 kernel).
#[inline(always)]
pub(crate) fn finish<const P: usize, const NB: usize>(
    mut acc: [[V; NB]; P],
    w: &ConvWeights,
    b0: usize,
    epilogue: Epilogue,
) -> [[V; NB]; P] {
    let bias: [V; NB] = std::array::from_fn(|j| load(&w.packed_bias2, (b0 + j) * LANES));
    for row in acc.iter_mut() {
        for (v, &b) in row.iter_mut().zip(bias.iter()) {
            *v = match epilogue {
                Epilogue::Relu => (*v + b).max(V::ZERO),
                Epilogue::Linear => *v + b,
                Epilogue::ReluAfterOffset(o) => ((*v + b) + V::splat(o)).max(V::ZERO),
            };
        }
    }
    acc
}
