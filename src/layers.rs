//! The network's layers: the table of every convolution in the order the data
//! meet them, and the U-Net's layer names by role and level, read by the CPU
//! and the GPU backend alike.

use fdscs_kernels::ConvWeights;
use fdscs_kernels::pad::padded_len;

/// One convolution of FDSCS: `name_w` is `[k, k, cin, cout]` (HWIO), `name_b` `[cout]`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LayerSpec {
    pub name: &'static str,
    pub kernel: usize,
    pub cin: usize,
    pub cout: usize,
}

const fn layer(name: &'static str, kernel: usize, cin: usize, cout: usize) -> LayerSpec {
    LayerSpec { name, kernel, cin, cout }
}

/// Channels of U-Net level `L` (5 = full U-Net size … 1 = coarsest): `32 + 16·(5 − L)`.
pub const fn unet_channels(level: usize) -> usize {
    32 + 16 * (5 - level)
}

/// Every layer of FDSCS in the order the data meet them (model.md §5, §7).
pub const LAYERS: [LayerSpec; 30] = [
    // Signature: per-pixel 1×1 layers over the 384 matching costs.
    layer("enc0", 1, 384, 192),
    layer("enc1", 1, 192, 96),
    layer("enc2", 1, 96, 48),
    layer("enc3", 1, 48, 32),
    // Context: 3×3 layers over [lrl, signature].
    layer("cenc", 3, 35, 32),
    layer("cenc1", 3, 32, 32),
    layer("cenc2", 3, 32, 32),
    // U-Net, going down: two 3×3 layers a level.
    layer("u1u1_5", 3, 35, 32),
    layer("u2_5", 3, 32, 32),
    layer("u1u1_4", 3, 32, 48),
    layer("u2_4", 3, 48, 48),
    layer("u1u1_3", 3, 48, 64),
    layer("u2_3", 3, 64, 64),
    layer("u1u1_2", 3, 64, 80),
    layer("u2_2", 3, 80, 80),
    layer("u1u1_1", 3, 80, 96),
    layer("u2_1", 3, 96, 96),
    // U-Net, going up: learned upsampling (1×1 to 4n, depth_to_space), then two 3×3.
    layer("u1u3_2", 1, 96, 320),
    layer("u4_2", 3, 160, 80),
    layer("u1u5_2", 3, 80, 80),
    layer("u1u3_3", 1, 80, 256),
    layer("u4_3", 3, 128, 64),
    layer("u1u5_3", 3, 64, 64),
    layer("u1u3_4", 1, 64, 192),
    layer("u4_4", 3, 96, 48),
    layer("u1u5_4", 3, 48, 48),
    layer("u1u3_5", 1, 48, 128),
    layer("u4_5", 3, 64, 32),
    layer("u1u5_5", 3, 32, 32),
    // Output: one disparity per pixel.
    layer("out", 1, 32, 1),
];

/// The U-Net's depth.
pub const LEVELS: usize = 5;

/// Multiply-accumulates of a convolution layer over `pixels` output pixels.
pub(crate) fn layer_macs(weights: &ConvWeights, pixels: usize) -> u64 {
    (weights.kh * weights.kw * weights.cin * weights.cout * pixels) as u64
}

pub(crate) struct UnetNames {
    pub first: [&'static str; 6],
    pub second: [&'static str; 6],
    pub upsample: [&'static str; 6],
    pub merge: [&'static str; 6],
    pub refine: [&'static str; 6],
    /// Profile names of the streamed down pairs (first + second, and the max-pool below level 1) ...
    pub down_pair: [&'static str; 6],
    /// ... and of the streamed up paths (learned upsampling, merge, refine).
    pub up_chain: [&'static str; 6],
    /// Probe names of the max-pooled maps, by the level they are the input of.
    pub pooled: [&'static str; 6],
}

pub(crate) const NAMES: UnetNames = UnetNames {
    first: ["", "u1u1_1", "u1u1_2", "u1u1_3", "u1u1_4", "u1u1_5"],
    second: ["", "u2_1", "u2_2", "u2_3", "u2_4", "u2_5"],
    upsample: ["", "", "u1u3_2", "u1u3_3", "u1u3_4", "u1u3_5"],
    merge: ["", "", "u4_2", "u4_3", "u4_4", "u4_5"],
    refine: ["", "", "u1u5_2", "u1u5_3", "u1u5_4", "u1u5_5"],
    down_pair: ["", "u1u1_1+u2_1", "u1u1_2+u2_2+pool", "u1u1_3+u2_3+pool", "u1u1_4+u2_4+pool", ""],
    up_chain: ["", "", "u1u3_2+u4_2+u1u5_2", "u1u3_3+u4_3+u1u5_3", "u1u3_4+u4_4+u1u5_4", ""],
    pooled: ["", "pool_1", "pool_2", "pool_3", "pool_4", ""],
};

/// The U-Net level of a layer (`u2_3` → 3), `None` outside the U-Net.
fn unet_level(name: &str) -> Option<usize> {
    name.rsplit_once('_').and_then(|(_, level)| level.parse().ok())
}

/// Multiply-accumulates of one frame of `width × height` (model.md's layers at
/// their map sizes: half resolution for the signature, context and `out`;
/// level `L` of the padded U-Net map for its layers, the learned upsampling
/// at the coarser level it reads). 25.56 GMAC for a KITTI frame.
pub fn frame_macs(height: usize, width: usize) -> u64 {
    let (h, w) = (height.div_ceil(2), width.div_ceil(2));
    let (ph, pw) = (padded_len(h), padded_len(w));
    LAYERS
        .iter()
        .map(|l| {
            let pixels = match unet_level(l.name) {
                None => h * w,
                Some(level) => {
                    let level = if l.name.starts_with("u1u3") { level - 1 } else { level };
                    (ph >> (LEVELS - level)) * (pw >> (LEVELS - level))
                }
            };
            (l.kernel * l.kernel * l.cin * l.cout * pixels) as u64
        })
        .sum()
}
