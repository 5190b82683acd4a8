//! A synthetic stereo scene with exactly known disparity, for `fdscs demo`.
//!
//! Fronto-parallel textured layers — a far wall and boxes at several depths —
//! with integer disparities, rendered into a rectified pair: a surface at
//! disparity `d` shows texture column `u` at left column `u` and right column
//! `u − d`, so the left view's ground truth is exact everywhere (occluded
//! pixels included, as in KITTI's `disp_occ`).

/// One textured rectangle, in left-image coordinates, at a constant disparity.
#[derive(Clone, Copy, Debug)]
pub struct Layer {
    pub x0: usize,
    pub y0: usize,
    pub x1: usize,
    pub y1: usize,
    pub disparity: usize,
    pub seed: u64,
}

/// A rendered pair with its ground truth (left view, pixels).
pub struct Scene {
    pub width: usize,
    pub height: usize,
    pub left: Vec<u8>,
    pub right: Vec<u8>,
    pub truth: Vec<f32>,
}

fn hash(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Smooth value noise in [0, 1): octaves of bilinearly interpolated lattice values.
fn noise(seed: u64, u: f32, v: f32) -> f32 {
    let mut total = 0.0;
    let mut weight_sum = 0.0;
    for (octave, period) in [3.0f32, 7.0, 17.0, 41.0].into_iter().enumerate() {
        let (fu, fv) = (u / period, v / period);
        let (iu, iv) = (fu.floor(), fv.floor());
        let (tu, tv) = (fu - iu, fv - iv);
        let lattice = |a: f32, b: f32| {
            let h = hash(seed ^ (octave as u64) << 48 ^ ((a as i64 as u64) << 24) ^ (b as i64 as u64));
            (h >> 40) as f32 / (1u64 << 24) as f32
        };
        let top = lattice(iu, iv) * (1.0 - tu) + lattice(iu + 1.0, iv) * tu;
        let bottom = lattice(iu, iv + 1.0) * (1.0 - tu) + lattice(iu + 1.0, iv + 1.0) * tu;
        let w = 1.0 / (1.0 + octave as f32);
        total += w * (top * (1.0 - tv) + bottom * tv);
        weight_sum += w;
    }
    total / weight_sum
}

fn texel(seed: u64, u: usize, v: usize) -> [u8; 3] {
    std::array::from_fn(|c| (noise(seed.wrapping_add(c as u64 * 7919), u as f32, v as f32) * 255.0) as u8)
}

/// The demo's default scene: a KITTI-sized frame with a far wall and four boxes.
pub fn demo_layers(width: usize, height: usize) -> Vec<Layer> {
    let (w, h) = (width, height);
    vec![
        Layer { x0: 0, y0: 0, x1: w, y1: h, disparity: 12, seed: 1 },
        Layer { x0: w / 10, y0: h / 5, x1: w / 10 + w / 5, y1: h * 4 / 5, disparity: 28, seed: 2 },
        Layer { x0: w * 2 / 5, y0: h / 3, x1: w * 2 / 5 + w / 6, y1: h * 9 / 10, disparity: 46, seed: 3 },
        Layer { x0: w * 3 / 5, y0: h / 8, x1: w * 3 / 5 + w / 4, y1: h / 2, disparity: 64, seed: 4 },
        Layer { x0: w * 4 / 5, y0: h / 2, x1: w * 4 / 5 + w / 7, y1: h, disparity: 90, seed: 5 },
    ]
}

/// Renders `layers` (later ones in front) into a `width × height` pair.
pub fn render(width: usize, height: usize, layers: &[Layer]) -> Scene {
    let mut left = vec![0u8; width * height * 3];
    let mut right = vec![0u8; width * height * 3];
    let mut truth = vec![f32::NAN; width * height];
    // Depth test by disparity: nearer (larger d) wins in each view.
    let mut depth_l = vec![-1i64; width * height];
    let mut depth_r = vec![-1i64; width * height];
    for layer in layers {
        for y in layer.y0..layer.y1.min(height) {
            for u in layer.x0..layer.x1.min(width) {
                let colour = texel(layer.seed, u, y);
                let d = layer.disparity as i64;
                let i = y * width + u;
                if d > depth_l[i] {
                    depth_l[i] = d;
                    left[i * 3..i * 3 + 3].copy_from_slice(&colour);
                    truth[i] = layer.disparity as f32;
                }
                if let Some(xr) = u.checked_sub(layer.disparity) {
                    let j = y * width + xr;
                    if d > depth_r[j] {
                        depth_r[j] = d;
                        right[j * 3..j * 3 + 3].copy_from_slice(&colour);
                    }
                }
            }
        }
    }
    // Right-image columns no surface reaches (beyond the wall's left edge) get the wall's texture continued.
    for y in 0..height {
        for x in 0..width {
            let j = y * width + x;
            if depth_r[j] < 0 {
                right[j * 3..j * 3 + 3].copy_from_slice(&texel(layers[0].seed, x + layers[0].disparity, y));
            }
        }
    }
    Scene { width, height, left, right, truth }
}

/// End-point error and the share of pixels off by more than 3 px, over pixels with truth
/// whose match lies inside the right image (`x ≥ d`).
pub fn epe_and_bad3(estimate: &[f32], truth: &[f32], width: usize) -> (f64, f64) {
    epe_and_bad(estimate, truth, width, 3.0)
}

/// As [`epe_and_bad3`], with pixels off by more than `bad` px counted as bad (percent).
pub fn epe_and_bad(estimate: &[f32], truth: &[f32], width: usize, bad: f32) -> (f64, f64) {
    let (mut sum, mut over, mut count) = (0.0f64, 0usize, 0usize);
    for (i, (&e, &t)) in estimate.iter().zip(truth).enumerate() {
        if t.is_nan() || (i % width) < t as usize {
            continue;
        }
        let err = (e - t).abs();
        sum += f64::from(err);
        over += usize::from(err > bad);
        count += 1;
    }
    (sum / count.max(1) as f64, 100.0 * over as f64 / count.max(1) as f64)
}

/// Which left pixels of the scene `layers` renders have no match in the right
/// image: the surface they show is hidden there by a nearer one, or its match
/// `x − d` falls outside the image.
pub fn occluded_in_right(width: usize, height: usize, layers: &[Layer]) -> Vec<bool> {
    let mut depth_l = vec![-1i64; width * height];
    let mut depth_r = vec![-1i64; width * height];
    for layer in layers {
        let d = layer.disparity as i64;
        for y in layer.y0..layer.y1.min(height) {
            for u in layer.x0..layer.x1.min(width) {
                let i = y * width + u;
                depth_l[i] = depth_l[i].max(d);
                if let Some(xr) = u.checked_sub(layer.disparity) {
                    let j = y * width + xr;
                    depth_r[j] = depth_r[j].max(d);
                }
            }
        }
    }
    (0..width * height)
        .map(|i| {
            let d = depth_l[i];
            let x = i % width;
            d < 0 || (x as i64) < d || depth_r[i - d as usize] != d
        })
        .collect()
}
