//! Convolution weights in two layouts: the authors' HWIO (read by the
//! references) and a packed, output-channel-blocked copy (read by SIMD kernels).

/// Output channels per packed block: one `f32x16`.
pub const LANES: usize = 16;
/// Blocks of 16 output channels in one packed panel (a micro-kernel tile's
/// width): 4 with AVX-512 (32 zmm registers), `AVX2_PANEL_BLOCKS` without
/// (16 ymm: narrow panels let a tile span more pixels, so each weight vector
/// loaded serves several of them). The panel width never changes an output's
/// arithmetic, only which outputs one tile computes.
pub const PANEL_BLOCKS: usize = if cfg!(target_feature = "avx512f") { WIDEST_PANEL_BLOCKS } else { AVX2_PANEL_BLOCKS };
const AVX2_PANEL_BLOCKS: usize = 1;
/// The widest panel any build packs (AVX-512's), which sizes the Winograd ring.
pub(crate) const WIDEST_PANEL_BLOCKS: usize = 4;

/// What happens to `acc + 2*bias` before it is stored.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Epilogue {
    /// `max(0, acc + 2b)`: every layer but `out`.
    Relu,
    /// `acc + 2b`: the `out` layer as saved in the golden `out.npy`.
    Linear,
    /// `max(0, (acc + 2b) + offset)`: the `out` layer with model.md §5's `relu(x + 128)`.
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

/// What a layer is to the kernels, for preparing its weights
/// (`table::Kernels::prepare_weights`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LayerRole {
    /// enc0, on the cost volume (int8 on the fast path).
    CostInput,
    /// enc1…enc3, the signature's other 1×1 layers (int8 on the int8 tiers).
    SignatureTail,
    /// `out`, fp32 in every precision.
    Output,
    /// Every other layer.
    Hidden,
}

/// One convolution layer, ready for both the reference and the SIMD kernels.
///
/// - `hwio`: `[kh][kw][cin][cout]`, TensorFlow's layout as stored in `bn600k.npz`.
/// - `bias2`: `2 * b` (model.md §5: every convolution adds its bias twice).
/// - `packed`: output channels in blocks of 16 (zero-padded past `cout`), blocks
///   grouped in panels of up to `PANEL_BLOCKS` (4 with AVX-512, else 1): `[panel][kh·kw][cin][block in panel][16]`.
///   A micro-kernel tile covers one panel, so its weights are one contiguous,
///   prefetch-friendly stream.
///
/// The backends' layouts (`packed`, the AMX `tiles`, the `winograd` form) are
/// private to this crate: a kernel-table entry packs and frees them
/// (`table::Kernels::prepare_weights`); outside, a layer is its shape and its
/// HWIO weights.
#[derive(Clone, Debug)]
pub struct ConvWeights {
    pub kh: usize,
    pub kw: usize,
    pub cin: usize,
    pub cout: usize,
    pub hwio: Vec<f32>,
    pub bias2: Vec<f32>,
    pub(crate) packed: Vec<f32>,
    /// `bias2` zero-padded to a whole number of blocks.
    pub(crate) packed_bias2: Vec<f32>,
    /// bf16 B tiles of the AMX kernels; empty until `ConvWeights::pack_tiles` (`amx::conv`).
    pub(crate) tiles: crate::AlignedBuf<u16>,
    /// The Winograd F(4, 3) form of a 3×3 layer; `None` until
    /// `ConvWeights::pack_winograd` (`winograd.rs`).
    pub(crate) winograd: Option<Box<ConvWeights>>,
    /// The bf16 F(2, 3) form (`winograd_bf16.rs`); empty until
    /// `ConvWeights::pack_winograd_bf16`.
    pub(crate) winograd_bf16: Vec<u16>,
    /// The F(4×4, 3×3) form (`winograd2d.rs`); `None` until
    /// `ConvWeights::pack_winograd_2d`.
    pub(crate) winograd_2d: Option<Box<ConvWeights>>,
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
        let mut packed_bias2 = vec![0.0f32; blocks * LANES];
        packed_bias2[..cout].copy_from_slice(&bias2);
        let packed = vec![0.0f32; blocks * taps * cin * LANES];
        let mut weights = ConvWeights {
            kh,
            kw,
            cin,
            cout,
            hwio,
            bias2,
            packed,
            packed_bias2,
            tiles: crate::AlignedBuf::new(),
            winograd: None,
            winograd_bf16: Vec::new(),
            winograd_2d: None,
        };
        weights.pack_panels();
        weights
    }

    /// Fills `packed` from `hwio` (at construction, and again when the fast
    /// path rewrites `hwio` with its rounded weights).
    pub(crate) fn pack_panels(&mut self) {
        let (taps, cin, cout) = (self.kh * self.kw, self.cin, self.cout);
        for b in 0..self.blocks() {
            for t in 0..taps {
                for ci in 0..cin {
                    let at = self.packed_at(b, t, ci);
                    for l in 0..LANES {
                        let co = b * LANES + l;
                        if co < cout {
                            self.packed[at + l] = self.hwio[(t * cin + ci) * cout + co];
                        }
                    }
                }
            }
        }
    }

    /// Frees the HWIO copy (3.8 MB for FDSCS) when only SIMD kernels will run;
    /// the reference kernels then must not be called with these weights.
    pub fn drop_reference_layout(&mut self) {
        self.hwio = Vec::new();
    }

    /// Number of 16-channel output blocks.
    /// Whether `pack_winograd` gave this layer a Winograd form.
    pub fn has_winograd(&self) -> bool {
        self.winograd.is_some()
    }

    pub fn blocks(&self) -> usize {
        self.cout.div_ceil(LANES)
    }

    /// Blocks in the panel holding block `b`.
    #[inline(always)]
    pub(crate) fn panel_width(&self, b: usize) -> usize {
        (self.blocks() - b / PANEL_BLOCKS * PANEL_BLOCKS).min(PANEL_BLOCKS)
    }

    /// Offset in `packed` of the 16 weights of block `b`, tap `t`, input channel `ci`.
    #[inline(always)]
    #[allow(clippy::modulo_one)] // PANEL_BLOCKS is 1 in an AVX2 build
    pub(crate) fn packed_at(&self, b: usize, t: usize, ci: usize) -> usize {
        let (panel, within) = (b / PANEL_BLOCKS, b % PANEL_BLOCKS);
        let panel_start = panel * PANEL_BLOCKS * self.kh * self.kw * self.cin * LANES;
        panel_start + ((t * self.cin + ci) * self.panel_width(b) + within) * LANES
    }
}
