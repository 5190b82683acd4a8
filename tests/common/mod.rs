//! Test helpers: finding `../shared`, reading golden `.npy` files, loading the model.
#![allow(dead_code)]

use fdscs::Model;
use std::path::{Path, PathBuf};

mod cli;
pub mod corpus;
#[allow(unused_imports)] // not every test binary drives the CLI
pub use cli::*;
#[path = "skips.rs"]
mod skips;
pub use skips::*;

/// `$FDSCS_SHARED`, else `../shared` beside the repository.
pub fn shared_dir() -> PathBuf {
    std::env::var_os("FDSCS_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared"))
}

/// `Some(path)` if it exists; otherwise panics under CI and prints a visible skip elsewhere.
pub fn require(path: PathBuf) -> Option<PathBuf> {
    if path.exists() {
        return Some(path);
    }
    skip_missing(&path.display().to_string());
    None
}

pub fn weights_path() -> Option<PathBuf> {
    match std::env::var_os("FDSCS_WEIGHTS") {
        Some(p) => require(PathBuf::from(p)),
        None => require(shared_dir().join("weights/bn600k.npz")),
    }
}

pub fn model() -> Option<Model> {
    Some(Model::load(weights_path()?).expect("the authors' weights load"))
}

pub fn golden_case(case: &str) -> Option<PathBuf> {
    require(shared_dir().join("golden").join(case))
}

/// A golden array: shape and raw little-endian values (`<f4` or `<u4`).
pub struct Npy {
    pub shape: Vec<usize>,
    pub descr: String,
    raw: Vec<u8>,
}

impl Npy {
    pub fn f32(&self) -> Vec<f32> {
        assert_eq!(self.descr, "<f4");
        self.raw.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect()
    }
    pub fn u32(&self) -> Vec<u32> {
        assert_eq!(self.descr, "<u4");
        self.raw.chunks_exact(4).map(|c| u32::from_le_bytes(c.try_into().unwrap())).collect()
    }
}

pub fn read_npy(path: &Path) -> Npy {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(&bytes[..6], b"\x93NUMPY", "{}", path.display());
    let (len, start) = if bytes[6] == 1 {
        (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10)
    } else {
        (u32::from_le_bytes(bytes[8..12].try_into().unwrap()) as usize, 12)
    };
    let header = std::str::from_utf8(&bytes[start..start + len]).unwrap();
    let field = |key: &str| {
        let at = header.find(&format!("'{key}':")).unwrap() + key.len() + 3;
        header[at..].trim_start().to_string()
    };
    let descr = field("descr")[1..4].to_string();
    let shape_text = field("shape");
    let shape = shape_text[1..shape_text.find(')').unwrap()]
        .split(',')
        .filter(|s| !s.trim().is_empty())
        .map(|s| s.trim().parse().unwrap())
        .collect();
    Npy { shape, descr, raw: bytes[start + len..].to_vec() }
}

pub fn golden_f32(case_dir: &Path, name: &str) -> Vec<f32> {
    read_npy(&case_dir.join(format!("{name}.npy"))).f32()
}

/// Loads a case's `left.png` / `right.png`.
pub fn pair(case_dir: &Path) -> (fdscs::io::RgbImage, fdscs::io::RgbImage) {
    let l = fdscs::io::load_rgb(&case_dir.join("left.png")).unwrap();
    let r = fdscs::io::load_rgb(&case_dir.join("right.png")).unwrap();
    (l, r)
}

/// max |a − b| / max |b|: the error relative to the tensor's scale.
pub fn relative_max_error(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    let scale = b.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-12);
    a.iter().zip(b).fold(0.0f32, |m, (x, y)| m.max((x - y).abs())) / scale
}

pub fn max_abs_error(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).fold(0.0f32, |m, (x, y)| m.max((x - y).abs()))
}

/// The `q`-quantile of |a − b|.
pub fn quantile_abs_error(a: &[f32], b: &[f32], q: f64) -> f32 {
    let mut d: Vec<f32> = a.iter().zip(b).map(|(x, y)| (x - y).abs()).collect();
    d.sort_by(f32::total_cmp);
    d[((d.len() - 1) as f64 * q).round() as usize]
}
