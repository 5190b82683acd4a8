//! Convolution weights in two layouts: the authors' HWIO (read by the
//! references) and a packed, output-channel-blocked copy (read by SIMD kernels).

/// Output channels per packed block: one `f32x16`.
pub const LANES: usize = 16;

/// What happens to `acc + 2*bias` before it is stored.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Epilogue {
    /// `max(0, acc + 2b)`: every layer but `out`.
    Relu,
    /// `acc + 2b`: the `out` layer as saved in the golden `out.npy`.
    Linear,
    /// `max(0, (acc + 2b) + offset)`: the `out` layer with SPEC §5's `relu(x + 128)`.
    ReluAfterOffset(f32),
}

impl Epilogue {
    #[inline(always)]
    pub fn apply(self, v: f32) -> f32 {
        match self {
            Epilogue::Relu => v.max(0.0),
            Epilogue::Linear => v,
            Epilogue::ReluAfterOffset(o) => (v + o).max(0.0),
        }
    }
}

/// One convolution layer, ready for both the reference and the SIMD kernels.
///
/// - `hwio`: `[kh][kw][cin][cout]`, TensorFlow's layout as stored in `bn600k.npz`.
/// - `bias2`: `2 * b` (SPEC §5: every convolution adds its bias twice).
/// - `packed`: for each block of 16 output channels (zero-padded past `cout`),
///   `[block][kh][kw][cin][16]`, so a micro-kernel streams one contiguous run of
///   weights while it broadcasts input values.
#[derive(Clone, Debug)]
pub struct ConvWeights {
    pub kh: usize,
    pub kw: usize,
    pub cin: usize,
    pub cout: usize,
    pub hwio: Vec<f32>,
    pub bias2: Vec<f32>,
    pub packed: Vec<f32>,
    /// `bias2` zero-padded to a whole number of blocks.
    pub packed_bias2: Vec<f32>,
}

impl ConvWeights {
    /// Builds both layouts. `hwio.len()` must be `kh*kw*cin*cout` and `bias.len()` `cout`.
    /// Subnormal weights are flushed to zero here (never through MXCSR).
    pub fn new(kh: usize, kw: usize, cin: usize, cout: usize, hwio: &[f32], bias: &[f32]) -> Self {
        assert_eq!(hwio.len(), kh * kw * cin * cout, "weight size");
        assert_eq!(bias.len(), cout, "bias size");
        let flush = |v: f32| if v.is_subnormal() { 0.0 } else { v };
        let hwio: Vec<f32> = hwio.iter().map(|&v| flush(v)).collect();
        let bias2: Vec<f32> = bias.iter().map(|&v| flush(2.0 * v)).collect();
        let blocks = cout.div_ceil(LANES);
        let taps = kh * kw;
        let mut packed = vec![0.0f32; blocks * taps * cin * LANES];
        for b in 0..blocks {
            for t in 0..taps {
                for ci in 0..cin {
                    for l in 0..LANES {
                        let co = b * LANES + l;
                        if co < cout {
                            packed[((b * taps + t) * cin + ci) * LANES + l] =
                                hwio[(t * cin + ci) * cout + co];
                        }
                    }
                }
            }
        }
        let mut packed_bias2 = vec![0.0f32; blocks * LANES];
        packed_bias2[..cout].copy_from_slice(&bias2);
        ConvWeights {
            kh,
            kw,
            cin,
            cout,
            hwio,
            bias2,
            packed,
            packed_bias2,
        }
    }

    /// Number of 16-channel output blocks.
    pub fn blocks(&self) -> usize {
        self.cout.div_ceil(LANES)
    }

    /// Offset in `packed` of block `b`, tap `t`, input channel `ci`.
    #[inline(always)]
    pub(crate) fn packed_at(&self, b: usize, t: usize, ci: usize) -> usize {
        ((b * self.kh * self.kw + t) * self.cin + ci) * LANES
    }
}
