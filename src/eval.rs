//! Disparity evaluation: metrics, the dataset layouts `fdscs eval` understands,
//! and the KITTI devkit's error colour map.

use crate::error::{Error, Result};
use std::path::{Path, PathBuf};

/// Errors of one estimate against ground truth.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Metrics {
    /// Pixels with ground truth that were scored.
    pub pixels: usize,
    /// Mean |estimate − truth|, px.
    pub epe: f64,
    /// % of scored pixels with error > 3 px.
    pub bad3: f64,
    /// KITTI D1: % with error > 3 px and > 5 % of the true disparity.
    pub d1: f64,
}

impl Metrics {
    /// Scores `estimate` against `truth` wherever `truth` is finite and positive.
    pub fn compute(estimate: &[f32], truth: &[f32]) -> Metrics {
        Counts::over(estimate, truth, |_| true).metrics()
    }
}

/// Error counts over a set of pixels; sums of counts pool images the way the
/// KITTI devkit does (every pixel weighs the same).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Counts {
    pub pixels: usize,
    pub abs_error_sum: f64,
    /// Pixels with error > 2, 3, 4, 5 px.
    pub over: [usize; 4],
    /// Pixels with error > 3 px and > 5 % of the truth.
    pub d1: usize,
}

impl Counts {
    /// Counts over pixels with finite, positive truth where `keep(index)` holds.
    pub fn over(estimate: &[f32], truth: &[f32], keep: impl Fn(usize) -> bool) -> Counts {
        assert_eq!(estimate.len(), truth.len(), "estimate and truth have one size");
        let mut c = Counts::default();
        for (i, (&e, &t)) in estimate.iter().zip(truth).enumerate() {
            if !(t.is_finite() && t > 0.0 && keep(i)) {
                continue;
            }
            let err = (e as f64 - t as f64).abs();
            c.pixels += 1;
            c.abs_error_sum += err;
            for (k, n) in c.over.iter_mut().enumerate() {
                *n += usize::from(err > (k + 2) as f64);
            }
            c.d1 += usize::from(err > 3.0 && err > 0.05 * t as f64);
        }
        c
    }

    pub fn add(&mut self, other: &Counts) {
        self.pixels += other.pixels;
        self.abs_error_sum += other.abs_error_sum;
        for (a, b) in self.over.iter_mut().zip(other.over) {
            *a += b;
        }
        self.d1 += other.d1;
    }

    fn pct(&self, n: usize) -> f64 {
        100.0 * n as f64 / self.pixels.max(1) as f64
    }

    pub fn epe(&self) -> f64 {
        self.abs_error_sum / self.pixels.max(1) as f64
    }

    /// % of pixels with error > `px` for px = 2, 3, 4, 5.
    pub fn out(&self, px: usize) -> f64 {
        self.pct(self.over[px - 2])
    }

    pub fn d1(&self) -> f64 {
        self.pct(self.d1)
    }

    pub fn metrics(&self) -> Metrics {
        Metrics { pixels: self.pixels, epe: self.epe(), bad3: self.out(3), d1: self.d1() }
    }
}

/// Scores of one image: all pixels with truth, non-occluded ones, and KITTI's
/// background / foreground split where an object map exists.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Scores {
    pub all: Counts,
    pub noc: Option<Counts>,
    pub bg: Option<Counts>,
    pub fg: Option<Counts>,
}

impl Scores {
    pub fn add(&mut self, other: &Scores) {
        self.all.add(&other.all);
        for (mine, theirs) in [(&mut self.noc, other.noc), (&mut self.bg, other.bg), (&mut self.fg, other.fg)] {
            if let Some(t) = theirs {
                mine.get_or_insert_with(Counts::default).add(&t);
            }
        }
    }
}

/// Ground truth of one sample, decoded: disparity (NaN = none), non-occluded mask, object map.
pub struct Truth {
    pub width: usize,
    pub height: usize,
    pub all: Vec<f32>,
    pub noc: Option<Vec<bool>>,
    pub foreground: Option<Vec<bool>>,
}

/// Scores `estimate` against `truth`.
pub fn score(estimate: &[f32], truth: &Truth) -> Scores {
    let all = Counts::over(estimate, &truth.all, |_| true);
    let noc = truth.noc.as_ref().map(|m| Counts::over(estimate, &truth.all, |i| m[i]));
    let (bg, fg) = match &truth.foreground {
        Some(f) => {
            (Some(Counts::over(estimate, &truth.all, |i| !f[i])), Some(Counts::over(estimate, &truth.all, |i| f[i])))
        }
        None => (None, None),
    };
    Scores { all, noc, bg, fg }
}

/// One stereo pair with ground truth, as found in a dataset folder.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Sample {
    pub name: String,
    pub left: PathBuf,
    pub right: PathBuf,
    pub truth: PathBuf,
    pub noc: Option<PathBuf>,
    pub obj_map: Option<PathBuf>,
}

fn sorted_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| Error::Io { path: dir.to_path_buf(), source: e })?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    files.sort();
    Ok(files)
}

fn existing(p: PathBuf) -> Option<PathBuf> {
    p.exists().then_some(p)
}

/// Finds the samples of a dataset folder in one of four layouts:
/// KITTI 2015 (`image_2/ image_3/ disp_occ_0/ [disp_noc_0/] [obj_map/]`, frames `*_10.png`),
/// KITTI 2012 (`colored_0/ colored_1/ disp_occ/ [disp_noc/]`),
/// Middlebury (scene folders with `im0.png im1.png disp0GT.pfm [mask0nocc.png]`, or one such folder),
/// and the simple layout (folders, at any depth, with `left.png right.png disp.png [noc.png]`).
pub fn discover(dir: &Path) -> Result<Vec<Sample>> {
    if !dir.is_dir() {
        return Err(Error::InvalidArgument(format!("{} is not a folder", dir.display())));
    }
    let kitti = |left: &str, right: &str, occ: &str, noc: &str| -> Result<Vec<Sample>> {
        let mut out = Vec::new();
        for truth in sorted_files(&dir.join(occ))? {
            let Some(file) = truth.file_name().map(|f| f.to_owned()) else { continue };
            if truth.extension().is_none_or(|e| e != "png") {
                continue;
            }
            out.push(Sample {
                name: file.to_string_lossy().trim_end_matches(".png").to_string(),
                left: dir.join(left).join(&file),
                right: dir.join(right).join(&file),
                noc: existing(dir.join(noc).join(&file)),
                obj_map: existing(dir.join("obj_map").join(&file)),
                truth,
            });
        }
        Ok(out)
    };
    if dir.join("image_2").is_dir() && dir.join("disp_occ_0").is_dir() {
        return kitti("image_2", "image_3", "disp_occ_0", "disp_noc_0");
    }
    if dir.join("colored_0").is_dir() && dir.join("disp_occ").is_dir() {
        return kitti("colored_0", "colored_1", "disp_occ", "disp_noc");
    }
    let middlebury = |scene: &Path| -> Option<Sample> {
        let truth = existing(scene.join("disp0GT.pfm"))?;
        Some(Sample {
            name: scene.file_name()?.to_string_lossy().into_owned(),
            left: existing(scene.join("im0.png"))?,
            right: existing(scene.join("im1.png"))?,
            truth,
            noc: existing(scene.join("mask0nocc.png")),
            obj_map: None,
        })
    };
    if let Some(s) = middlebury(dir) {
        return Ok(vec![s]);
    }
    let scenes: Vec<Sample> = sorted_files(dir)?.iter().filter(|p| p.is_dir()).filter_map(|p| middlebury(p)).collect();
    if !scenes.is_empty() {
        return Ok(scenes);
    }
    // Simple layout, searched recursively (bounded depth).
    let mut out = Vec::new();
    simple_layout(dir, dir, 0, &mut out)?;
    Ok(out)
}

fn simple_layout(root: &Path, dir: &Path, depth: usize, out: &mut Vec<Sample>) -> Result<()> {
    let (left, right, truth) = (dir.join("left.png"), dir.join("right.png"), dir.join("disp.png"));
    if left.exists() && right.exists() && truth.exists() {
        let name = dir.strip_prefix(root).ok().filter(|p| !p.as_os_str().is_empty()).unwrap_or(dir);
        out.push(Sample {
            name: name.to_string_lossy().into_owned(),
            left,
            right,
            truth,
            noc: existing(dir.join("noc.png")),
            obj_map: None,
        });
        return Ok(());
    }
    if depth < 4 {
        for sub in sorted_files(dir)?.into_iter().filter(|p| p.is_dir()) {
            simple_layout(root, &sub, depth + 1, out)?;
        }
    }
    Ok(())
}

/// Decodes a sample's ground truth: KITTI 16-bit PNG (`v/256`, 0 = none) or PFM
/// (infinite = none); a non-occluded map that is a 16-bit disparity PNG (valid
/// where > 0) or an 8-bit mask (non-occluded where 255, as Middlebury's); an
/// object map (foreground where > 0).
pub fn load_truth(sample: &Sample) -> Result<Truth> {
    let (all, width, height) = if sample.truth.extension().is_some_and(|e| e == "pfm") {
        let (mut d, w, h) = crate::io::read_pfm(&sample.truth)?;
        d.iter_mut().filter(|v| !v.is_finite()).for_each(|v| *v = f32::NAN);
        (d, w, h)
    } else {
        crate::io::read_kitti_png(&sample.truth)?
    };
    let mask = |path: &Path, eight_bit_rule: fn(u16) -> bool| -> Result<Vec<bool>> {
        let img = crate::io::decode_image(path, crate::io::MAX_TRUTH_PIXELS)?;
        if (img.width() as usize, img.height() as usize) != (width, height) {
            return Err(Error::ImageDecode {
                path: path.to_path_buf(),
                reason: "size differs from the ground truth".into(),
            });
        }
        let sixteen = matches!(
            img.color(),
            image::ColorType::L16 | image::ColorType::La16 | image::ColorType::Rgb16 | image::ColorType::Rgba16
        );
        Ok(if sixteen {
            img.to_luma16().into_raw().into_iter().map(|v| v > 0).collect()
        } else {
            img.to_luma8().into_raw().into_iter().map(|v| eight_bit_rule(v as u16)).collect()
        })
    };
    let noc = sample.noc.as_deref().map(|p| mask(p, |v| v == 255)).transpose()?;
    let foreground = sample.obj_map.as_deref().map(|p| mask(p, |v| v > 0)).transpose()?;
    Ok(Truth { width, height, all, noc, foreground })
}

/// KITTI's error colour map (`errorImage` of the 2015 devkit): the error
/// normalised as `min(err / 3 px, (err / truth) / 5 %)` picks one of ten colours
/// from blue (tiny) to dark red (≥ 48); pixels without truth are black.
pub fn error_image(estimate: &[f32], truth: &[f32]) -> Vec<u8> {
    const LC: [(f64, f64, [u8; 3]); 10] = [
        (0.0, 0.1875, [49, 54, 149]),
        (0.1875, 0.375, [69, 117, 180]),
        (0.375, 0.75, [116, 173, 209]),
        (0.75, 1.5, [171, 217, 233]),
        (1.5, 3.0, [224, 243, 248]),
        (3.0, 6.0, [254, 224, 144]),
        (6.0, 12.0, [253, 174, 97]),
        (12.0, 24.0, [244, 109, 67]),
        (24.0, 48.0, [215, 48, 39]),
        (48.0, f64::INFINITY, [165, 0, 38]),
    ];
    estimate
        .iter()
        .zip(truth)
        .flat_map(|(&e, &t)| {
            if !(t.is_finite() && t > 0.0) {
                return [0, 0, 0];
            }
            let err = (e as f64 - t as f64).abs();
            let n = (err / 3.0).min(err / t as f64 / 0.05);
            LC.iter().find(|(lo, hi, _)| n >= *lo && n < *hi).map_or([165, 0, 38], |c| c.2)
        })
        .collect()
}

/// Densities of a sparsification curve: 100 %, 95 %, …, 50 % of the pixels with truth.
pub const DENSITIES: [f64; 11] = [1.0, 0.95, 0.9, 0.85, 0.8, 0.75, 0.7, 0.65, 0.6, 0.55, 0.5];

/// How well a confidence map ranks an estimate's pixels. At each density of
/// [`DENSITIES`], each image keeps that share of its pixels with truth, the
/// most confident first (ties: the first in row order), and the counts of the
/// kept pixels are pooled over images as [`Counts`] are; the oracle keeps the
/// pixels of smallest true error instead (the best any confidence could do).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Sparsification {
    pub by_confidence: [Counts; DENSITIES.len()],
    pub oracle: [Counts; DENSITIES.len()],
}

impl Sparsification {
    /// Adds one image: `estimate`, its `truth` (NaN or ≤ 0 = none) and its
    /// `confidence` (higher = surer), all the same size.
    pub fn add(&mut self, estimate: &[f32], truth: &[f32], confidence: &[f32]) {
        assert!(estimate.len() == truth.len() && confidence.len() == truth.len(), "one size");
        let mut scored: Vec<usize> = (0..truth.len()).filter(|&i| truth[i].is_finite() && truth[i] > 0.0).collect();
        let error = |i: usize| (estimate[i] - truth[i]).abs();
        let kept_counts = |order: &[usize], out: &mut [Counts; DENSITIES.len()]| {
            let mut keep = vec![false; truth.len()];
            for (k, density) in DENSITIES.iter().enumerate() {
                keep.iter_mut().for_each(|v| *v = false);
                for &i in &order[..kept(order.len(), *density)] {
                    keep[i] = true;
                }
                out[k].add(&Counts::over(estimate, truth, |i| keep[i]));
            }
        };
        // Most confident first; NaN confidence ranks last.
        scored.sort_by(|&a, &b| confidence[b].total_cmp(&confidence[a]).then(a.cmp(&b)));
        kept_counts(&scored, &mut self.by_confidence);
        scored.sort_by(|&a, &b| error(a).total_cmp(&error(b)).then(a.cmp(&b)));
        kept_counts(&scored, &mut self.oracle);
    }

    /// Pools another set of images into this one.
    pub fn merge(&mut self, other: &Sparsification) {
        for (mine, theirs) in self.by_confidence.iter_mut().zip(&other.by_confidence) {
            mine.add(theirs);
        }
        for (mine, theirs) in self.oracle.iter_mut().zip(&other.oracle) {
            mine.add(theirs);
        }
    }

    /// D1 (%) of the kept pixels at `DENSITIES[k]` over D1 of all of them:
    /// how much of the error the confidence removes (lower is better).
    pub fn d1_ratio(&self, k: usize) -> f64 {
        self.by_confidence[k].d1() / self.by_confidence[0].d1().max(1e-12)
    }

    /// Area under the D1 (%) curve over densities 50…100 % (trapezoids, in
    /// %·density), for the confidence and for the oracle.
    pub fn d1_areas(&self) -> (f64, f64) {
        let area = |c: &[Counts; DENSITIES.len()]| {
            DENSITIES.windows(2).zip(c.windows(2)).map(|(d, c)| (d[0] - d[1]) * 0.5 * (c[0].d1() + c[1].d1())).sum()
        };
        (area(&self.by_confidence), area(&self.oracle))
    }
}

/// Pixels kept of `n` at `density`.
fn kept(n: usize, density: f64) -> usize {
    ((n as f64 * density).round() as usize).min(n)
}

/// The left–right check's effect on one image or a pool of them: the pixels
/// with truth it keeps (finite estimates) and their counts, and all of them
/// as the plain map scores them.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CheckedScores {
    pub kept: Counts,
    pub plain: Counts,
}

impl CheckedScores {
    /// `checked`: the map with the check's invalid pixels non-finite; `plain`: the map without the check.
    pub fn of(checked: &[f32], plain: &[f32], truth: &[f32]) -> CheckedScores {
        CheckedScores {
            kept: Counts::over(checked, truth, |i| checked[i].is_finite()),
            plain: Counts::over(plain, truth, |_| true),
        }
    }

    pub fn add(&mut self, other: &CheckedScores) {
        self.kept.add(&other.kept);
        self.plain.add(&other.plain);
    }

    /// Share of the pixels with truth that the check keeps.
    pub fn density(&self) -> f64 {
        self.kept.pixels as f64 / self.plain.pixels.max(1) as f64
    }
}
