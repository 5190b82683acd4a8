//! From disparity to metric depth and coloured point clouds, for robots.
//!
//! A rectified pair with focal length `f` (pixels) and baseline `B` (metres)
//! gives depth `Z = f·B / d` for disparity `d > 0`; the pixel `(u, v)` is the
//! point `X = (u − cx)·Z/f`, `Y = (v − cy)·Z/f`, `Z` in the left camera's frame
//! (x right, y down, z forward).

use crate::error::{Error, Result};
use std::io::Write;
use std::path::Path;

/// The left camera of a rectified pair.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// Focal length, pixels.
    pub focal: f64,
    /// Baseline between the two cameras, metres.
    pub baseline: f64,
    /// Principal point, pixels.
    pub cx: f64,
    pub cy: f64,
}

impl Camera {
    /// A camera from focal length and baseline, principal point at the image centre.
    pub fn new(focal: f64, baseline: f64, width: usize, height: usize) -> Result<Camera> {
        if !(focal.is_finite() && focal > 0.0 && baseline.is_finite() && baseline > 0.0) {
            return Err(Error::InvalidArgument(format!(
                "focal length ({focal} px) and baseline ({baseline} m) must be positive"
            )));
        }
        Ok(Camera { focal, baseline, cx: width as f64 / 2.0, cy: height as f64 / 2.0 })
    }

    /// Reads KITTI's `calib_cam_to_cam.txt`: `P_rect_02` gives f, cx, cy, and the
    /// baseline is `(P_rect_02[3] − P_rect_03[3]) / f` (the colour cameras 2 and 3).
    pub fn from_kitti_calib(path: &Path) -> Result<Camera> {
        let text = crate::files::read_text(path)?;
        Camera::parse_kitti_calib(&text).map_err(|why| Error::InvalidArgument(format!("{}: {why}", path.display())))
    }

    /// [`Camera::from_kitti_calib`] on the file's text (the fuzzed entry point).
    pub fn parse_kitti_calib(text: &str) -> std::result::Result<Camera, String> {
        let row = |key: &str| -> std::result::Result<Vec<f64>, String> {
            let line = text.lines().find(|l| l.starts_with(&format!("{key}:"))).ok_or_else(|| format!("no {key}"))?;
            let values: Vec<f64> = line[key.len() + 1..]
                .split_whitespace()
                .map(str::parse)
                .collect::<std::result::Result<_, _>>()
                .map_err(|_| format!("{key} is not numeric"))?;
            if values.len() != 12 {
                return Err(format!("{key} needs 12 values"));
            }
            Ok(values)
        };
        let (p2, p3) = (row("P_rect_02")?, row("P_rect_03")?);
        let focal = p2[0];
        let camera = Camera { focal, baseline: (p2[3] - p3[3]) / focal, cx: p2[2], cy: p2[6] };
        if !(camera.focal.is_finite() && camera.focal > 0.0 && camera.baseline.is_finite() && camera.baseline > 0.0) {
            return Err("focal length and baseline must be positive".into());
        }
        Ok(camera)
    }

    /// Depth in metres of a disparity, or `None` where the disparity is not positive.
    pub fn depth(&self, disparity: f32) -> Option<f64> {
        (disparity > 0.0 && disparity.is_finite()).then(|| self.focal * self.baseline / disparity as f64)
    }
}

/// Depth map in metres (0 where the disparity is not positive).
pub fn depth_map(disparity: &[f32], camera: &Camera) -> Vec<f32> {
    disparity.iter().map(|&d| camera.depth(d).map_or(0.0, |z| z as f32)).collect()
}

/// Writes depth as a 16-bit PNG in millimetres (0 = invalid, and for depth beyond 65.535 m).
pub fn write_depth_png_mm(path: &Path, depth_m: &[f32], width: usize, height: usize) -> Result<()> {
    let mm: Vec<u16> = depth_m
        .iter()
        .map(|&z| if z > 0.0 && z * 1000.0 <= 65535.0 { (z * 1000.0).round() as u16 } else { 0 })
        .collect();
    let img = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(width as u32, height as u32, mm)
        .ok_or_else(|| Error::ImageEncode { path: path.to_path_buf(), reason: "size mismatch".into() })?;
    crate::io::write_png(path, &img)
}

/// One coloured 3-D point, metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Point {
    pub x: f32,
    pub y: f32,
    pub z: f32,
    pub rgb: [u8; 3],
}

/// Points of every pixel with positive disparity and depth ≤ `max_depth` metres
/// (far points are few pixels of disparity, where a 0.1 px error moves them metres).
pub fn point_cloud(disparity: &[f32], rgb: &[u8], width: usize, camera: &Camera, max_depth: f64) -> Vec<Point> {
    let mut points = Vec::new();
    for (i, &d) in disparity.iter().enumerate() {
        let Some(z) = camera.depth(d).filter(|&z| z <= max_depth) else { continue };
        let (u, v) = ((i % width) as f64, (i / width) as f64);
        let colour = [rgb[i * 3], rgb[i * 3 + 1], rgb[i * 3 + 2]];
        points.push(Point {
            x: ((u - camera.cx) * z / camera.focal) as f32,
            y: ((v - camera.cy) * z / camera.focal) as f32,
            z: z as f32,
            rgb: colour,
        });
    }
    points
}

/// Writes a PLY point cloud (`x y z` float, `red green blue` uchar), binary
/// little endian or ASCII.
pub fn write_ply(path: &Path, points: &[Point], ascii: bool) -> Result<()> {
    let err = |e: std::io::Error| Error::ImageEncode { path: path.to_path_buf(), reason: e.to_string() };
    let mut w = Vec::with_capacity(200 + points.len() * 15);
    let format = if ascii { "ascii" } else { "binary_little_endian" };
    write!(
        w,
        "ply\nformat {format} 1.0\ncomment fdscs disparity -> points, metres, left camera frame\nelement vertex {}\n\
         property float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n",
        points.len()
    )
    .map_err(err)?;
    for p in points {
        if ascii {
            writeln!(w, "{} {} {} {} {} {}", p.x, p.y, p.z, p.rgb[0], p.rgb[1], p.rgb[2]).map_err(err)?;
        } else {
            for v in [p.x, p.y, p.z] {
                w.write_all(&v.to_le_bytes()).map_err(err)?;
            }
            w.write_all(&p.rgb).map_err(err)?;
        }
    }
    crate::files::write_atomic(path, &w)
}
