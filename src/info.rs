//! What a disparity map means: the fields of ROS 2's `stereo_msgs/DisparityImage`
//! and what ran, for `--meta OUT.json` and embedders.

use crate::depth::Camera;

/// The description of one disparity map an engine produced.
#[derive(Clone, Debug, PartialEq)]
pub struct DisparityInfo {
    pub width: usize,
    pub height: usize,
    /// Focal length, pixels (ROS `f`), when a camera is known.
    pub focal_px: Option<f64>,
    /// Baseline, metres (ROS `T`), when a camera is known.
    pub baseline_m: Option<f64>,
    /// Smallest disparity the network can report (ROS `min_disparity`), pixels.
    pub min_disparity: f32,
    /// Largest disparity the network matches (ROS `max_disparity`): 128
    /// half-resolution disparities, 256 full-resolution pixels, times `scale`.
    pub max_disparity: f32,
    /// The step of the KITTI PNG, 1/256 px (ROS `delta_d`); a PFM's floats have none (0).
    pub delta_d_png: f32,
    /// The region with estimates (ROS `valid_window`): x, y, width, height.
    pub valid_window: [usize; 4],
    /// Whether invalid pixels (+inf) can occur: the left–right check ran.
    pub lr_checked: bool,
    /// The precision that ran ("exact" or "fast") and the kernel tier ("fp32", "amx", …).
    pub precision: &'static str,
    pub tier: &'static str,
    /// Input pixels per network pixel: 1 unless the pair was downscaled to fit the disparity range.
    pub scale: f64,
}

impl DisparityInfo {
    /// With a camera's focal length and baseline (ROS `f` and `T`).
    pub fn with_camera(mut self, camera: &Camera) -> DisparityInfo {
        self.focal_px = Some(camera.focal);
        self.baseline_m = Some(camera.baseline);
        self
    }

    /// One JSON object (no trailing newline).
    pub fn to_json(&self) -> String {
        let opt = |v: Option<f64>| v.map_or("null".to_string(), |v| format!("{v}"));
        let [x, y, w, h] = self.valid_window;
        format!(
            "{{\"width\":{},\"height\":{},\"f\":{},\"T\":{},\"min_disparity\":{},\"max_disparity\":{},\
             \"delta_d\":{},\"delta_d_pfm\":0,\"valid_window\":{{\"x_offset\":{x},\"y_offset\":{y},\"width\":{w},\
             \"height\":{h}}},\"lr_checked\":{},\"precision\":\"{}\",\"tier\":\"{}\",\"scale\":{}}}",
            self.width,
            self.height,
            opt(self.focal_px),
            opt(self.baseline_m),
            self.min_disparity,
            self.max_disparity,
            self.delta_d_png,
            self.lr_checked,
            self.precision,
            self.tier,
            self.scale
        )
    }
}
