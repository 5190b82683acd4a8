//! The fast path's calibration: the mean of every input channel of every bf16
//! 3×3 and learned-upsampling layer, measured by running the exact (fp32)
//! network once on the project's own synthetic scene (`scene::demo_layers` at
//! [`WIDTH`] × [`HEIGHT`]) when a fast engine is built (`Engine::build`). The means decide how
//! those layers' weights round to bf16 (`ConvWeights::round_to_bf16_balanced`,
//! docs/fast-path.md).
//!
//! The calibration input is fixed and recorded in the repository (the scene
//! generator), so the correction depends on the weights alone, never on the
//! frames being processed. It runs once per engine (~40 ms: one exact frame at
//! 160×64 plus the engine's set-up), on the model itself, so it holds no second
//! copy of the weights.

use crate::frame::Probe;
use crate::layers::{LAYERS, unet_channels};
use crate::scene;
use std::collections::HashMap;

/// Size of the calibration scene (full resolution). Small, for load time and
/// memory; the means it gives served as well as larger inputs: Middlebury
/// Tsukuba fast-path D1 21.54 % with this scene, 21.66 % with 320×128 (fp32:
/// 21.86 %), and in an earlier bias-correction variant 320×128, 624×188 and
/// KITTI 2015 #000000 alike (docs/fast-path.md).
pub const WIDTH: usize = 160;
pub const HEIGHT: usize = 64;

/// Per-channel means of the inputs of the layers named in `layers_needing_means`.
pub struct InputMeans(HashMap<&'static str, Vec<f64>>);

impl InputMeans {
    /// The means of `layer`'s input channels, if it is calibrated.
    pub fn of(&self, layer: &str) -> Option<&[f64]> {
        self.0.get(layer).map(Vec::as_slice)
    }
}

/// The calibration input: the synthetic scene's left and right RGB images, [`WIDTH`] × [`HEIGHT`].
pub(crate) fn scene_pair() -> (Vec<u8>, Vec<u8>) {
    let scene = scene::render(WIDTH, HEIGHT, &scene::demo_layers(WIDTH, HEIGHT));
    (scene.left, scene.right)
}

/// Collects the channel means of the probed tensors of an exact run on
/// [`scene_pair`] (the engine hands it every probe), then the layers' means.
#[derive(Default)]
pub(crate) struct MeansCollector {
    tensor_means: HashMap<String, Vec<f64>>,
}

impl MeansCollector {
    pub fn record(&mut self, name: &str, tensor: Probe) {
        if let (Probe::F32(values), Some(channels)) = (tensor, probed_channels(name)) {
            self.tensor_means.insert(name.to_string(), channel_means(values, channels));
        }
    }

    /// The means of every calibrated layer's input channels.
    pub fn finish(self) -> InputMeans {
        let mut means = HashMap::new();
        for layer in layers_needing_means() {
            let mean: Vec<f64> = input_tensors(layer)
                .iter()
                .flat_map(|s| {
                    self.tensor_means.get(s.as_str()).expect("the exact engine probes every calibrated input")
                })
                .copied()
                .collect();
            means.insert(layer, mean);
        }
        InputMeans(means)
    }
}

/// The bf16 layers whose inputs the probes show: every 3×3 layer and the
/// learned upsamplings. (enc1–enc3 run inside the fused signature stage, whose
/// intermediate maps are never whole; `out` stays fp32; enc0 is int8.)
fn layers_needing_means() -> impl Iterator<Item = &'static str> {
    LAYERS.iter().filter(|l| l.kernel == 3 || l.name.starts_with("u1u3")).map(|l| l.name)
}

/// The probed tensors a layer reads, in channel order.
fn input_tensors(layer: &str) -> Vec<String> {
    let (stem, level) = layer.rsplit_once('_').map_or((layer, 0), |(s, l)| (s, l.parse().unwrap_or(0)));
    match (stem, level) {
        ("cenc", _) => vec!["lrl".into(), "enc3".into()],
        ("cenc1", _) => vec!["cenc".into()],
        ("cenc2", _) => vec!["cenc1".into()],
        ("u1u1", 5) => vec!["unet_in_padded".into()],
        ("u1u1", l) => vec![format!("pool_{l}")],
        ("u2", l) => vec![format!("u1u1_{l}")],
        // A level's output: u2_1 at the bottom, else its refine layer.
        ("u1u3", 2) => vec!["u2_1".into()],
        ("u1u3", l) => vec![format!("u1u5_{}", l - 1)],
        ("u4", l) => vec![format!("u2_{l}"), format!("u1u3_{l}")],
        ("u1u5", l) => vec![format!("u4_{l}")],
        _ => unreachable!("{layer} is not a calibrated layer"),
    }
}

/// Channels of a probed tensor the calibration reads (`None`: not needed).
fn probed_channels(name: &str) -> Option<usize> {
    match name {
        "lrl" => Some(3),
        "enc3" | "cenc" | "cenc1" | "cenc2" => Some(32),
        "unet_in_padded" => Some(35),
        _ => {
            let (stem, level) = name.rsplit_once('_')?;
            let level: usize = level.parse().ok()?;
            match stem {
                // u1u3_L is probed after depth_to_space: n channels at level L.
                "u1u1" | "u2" | "u4" | "u1u5" | "u1u3" => Some(unet_channels(level)),
                // pool_L, the input of level L, is level L + 1's skip map pooled.
                "pool" => Some(unet_channels(level + 1)),
                _ => None,
            }
        }
    }
}

fn channel_means(values: &[f32], channels: usize) -> Vec<f64> {
    let mut sums = vec![0.0f64; channels];
    for pixel in values.chunks_exact(channels) {
        for (s, &v) in sums.iter_mut().zip(pixel) {
            *s += f64::from(v);
        }
    }
    let pixels = (values.len() / channels).max(1) as f64;
    sums.iter().map(|s| s / pixels).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_calibrated_layer_reads_tensors_of_its_width() {
        for layer in layers_needing_means() {
            let spec = LAYERS.iter().find(|l| l.name == layer).unwrap();
            let channels: usize = input_tensors(layer).iter().map(|t| probed_channels(t).unwrap()).sum();
            assert_eq!(channels, spec.cin, "{layer}");
        }
    }
}
