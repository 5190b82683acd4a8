//! The command line's grammar (clap derive): every flag, its type and its range.
//! A repeated flag keeps its last value, as the hand-written parser did.

use clap::{Args, Parser, Subcommand, ValueEnum};
use std::path::PathBuf;

/// Most frames `bench` times; each is a full frame, so more is only waiting.
pub const MAX_RUNS: u64 = 100_000;
/// Largest pixel limit accepted (a 256 MP frame needs ~12 GB of buffers).
pub const MAX_PIXEL_LIMIT: u64 = 1 << 28;

#[derive(Parser, Debug)]
#[command(
    name = "fdscs",
    version,
    about = "fdscs — fast deep stereo (FDSCS, Yee & Chakrabarti, WACV 2020) on the CPU",
    after_help = "Weights: --weights, then $FDSCS_WEIGHTS, then the default location (fdscs fetch-weights puts them there).",
    args_override_self = true,
    propagate_version = true
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Disparity of a rectified pair (or of folders of pairs with --left-dir/--right-dir/--out-dir)
    #[command(args_override_self = true)]
    Run(Box<RunArgs>),
    /// Scores the engine on a dataset folder (KITTI 2015/2012, Middlebury, left/right/disp folders)
    #[command(args_override_self = true)]
    Eval(EvalArgs),
    /// Times frames and prints a per-stage table (or JSON)
    #[command(args_override_self = true)]
    Bench(BenchArgs),
    /// Downloads the authors' weights and checks their sha256
    #[command(args_override_self = true)]
    FetchWeights(FetchArgs),
    /// Renders a synthetic stereo scene, estimates its disparity and scores it
    #[command(args_override_self = true)]
    Demo(DemoArgs),
    /// Prints a shell completion script (bash, zsh, fish, elvish, powershell)
    Completions {
        #[arg(value_enum)]
        shell: clap_complete::Shell,
    },
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum BackendArg {
    Cpu,
    /// needs a build with --features wgpu
    Gpu,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum PrecisionArg {
    /// fp32, the golden-tested contract
    Exact,
    /// the fastest low-precision tier this CPU has (fp32 without one)
    Fast,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum KernelsArg {
    Simd,
    /// the scalar reference kernels (slow; for checking and porting)
    Reference,
}

/// Options of every command that builds an engine.
#[derive(Args, Debug)]
pub struct EngineArgs {
    /// Say which kernel tier runs (fp32, avx2, avx-vnni, avx512-vnni, amx; FDSCS_ISA caps it)
    #[arg(short = 'v', long)]
    pub verbose: bool,
    /// The weights file (bn600k.npz)
    #[arg(long, value_name = "FILE")]
    pub weights: Option<PathBuf>,
    /// Worker threads (default: one per core)
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..=1024))]
    pub threads: Option<u32>,
    /// Largest width × height accepted (default 4194304)
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1024..=MAX_PIXEL_LIMIT))]
    pub max_pixels: Option<u64>,
    #[arg(long, value_enum, default_value = "cpu")]
    pub backend: BackendArg,
    #[arg(long, value_enum, default_value = "exact")]
    pub precision: PrecisionArg,
}

/// Outputs beyond the plain disparity (`run` and `bench`).
#[derive(Args, Debug)]
pub struct OutputArgs {
    /// Left-right check: a second pass on the mirrored, swapped pair; pixels whose two views disagree become invalid (0 in the PNG, +inf in the PFM, no depth, no point)
    #[arg(long)]
    pub lr_check: bool,
    /// Largest left-right disagreement kept, pixels (needs --lr-check; default 1)
    #[arg(long, value_name = "PX", requires = "lr_check", allow_negative_numbers = true, value_parser = threshold_px)]
    pub lr_threshold: Option<f64>,
    /// The largest disparity of the scene, pixels: beyond 256 (the network's range) the pair is downscaled by the smallest integer factor that fits, and the map scaled back
    #[arg(long, value_name = "D", allow_negative_numbers = true, value_parser = max_disparity_px)]
    pub max_disparity: Option<f64>,
}

impl OutputArgs {
    pub fn lr_check(&self) -> Option<fdscs::LrCheck> {
        self.lr_check.then(|| fdscs::LrCheck { threshold: self.lr_threshold.unwrap_or(1.0) as f32 })
    }

    /// The outputs asked for, into `disparity` (and `confidence`, when given).
    pub fn outputs<'o>(
        &self,
        disparity: &'o mut [f32],
        confidence: Option<&'o mut [f32]>,
    ) -> fdscs::Outputs<'o, 'static> {
        let max_disparity = self.max_disparity.map(|d| d as f32);
        fdscs::Outputs { lr_check: self.lr_check(), max_disparity, confidence, ..fdscs::Outputs::disparity(disparity) }
    }

    /// The downscaling factor `--max-disparity` asks for (1 without).
    pub fn scale(&self) -> usize {
        self.max_disparity.map_or(1, |d| fdscs::scale::factor_for(d as f32).unwrap_or(1))
    }
}

#[derive(Args, Debug)]
pub struct RunArgs {
    /// Left image (PNG or JPEG)
    pub left: Option<PathBuf>,
    /// Right image, the same size
    pub right: Option<PathBuf>,
    /// KITTI 16-bit disparity PNG (disparity × 256)
    #[arg(short = 'o', value_name = "OUT.png")]
    pub out: Option<PathBuf>,
    /// Float disparity, Middlebury PFM
    #[arg(long, value_name = "OUT.pfm")]
    pub pfm: Option<PathBuf>,
    /// The KITTI devkit's colour map
    #[arg(long, value_name = "OUT.png")]
    pub color: Option<PathBuf>,
    /// Depth: 16-bit PNG in millimetres, or float metres for .pfm
    #[arg(long, value_name = "OUT.png|OUT.pfm")]
    pub depth: Option<PathBuf>,
    /// Coloured point cloud of valid pixels
    #[arg(long, value_name = "OUT.ply")]
    pub ply: Option<PathBuf>,
    /// What the map means, as JSON: ROS DisparityImage's f, T, min/max_disparity, delta_d, valid_window, and what ran (batch: --meta alone writes O/<name>.json)
    #[arg(long, value_name = "OUT.json", num_args = 0..=1)]
    pub meta: Option<Option<PathBuf>>,
    /// One-pass confidence map, 16-bit PNG: 65535 × confidence in (0, 1], higher = surer (batch: --confidence alone writes O/<name>_confidence.png)
    #[arg(long, value_name = "OUT.png", num_args = 0..=1)]
    pub confidence: Option<Option<PathBuf>>,
    /// Write the PLY as text instead of binary little endian
    #[arg(long)]
    pub ply_ascii: bool,
    /// Far cut of --ply, metres (default 80)
    #[arg(long, value_name = "M", allow_negative_numbers = true, value_parser = positive_metres)]
    pub max_depth: Option<f64>,
    /// KITTI calib_cam_to_cam.txt (P_rect_02, baseline from P_rect_03)
    #[arg(long, value_name = "FILE")]
    pub calib: Option<PathBuf>,
    /// Focal length, pixels (with --baseline; principal point at the centre)
    #[arg(long, value_name = "PX", allow_negative_numbers = true, value_parser = focal_px)]
    pub focal: Option<f64>,
    /// Baseline, metres
    #[arg(long, value_name = "M", allow_negative_numbers = true, value_parser = baseline_m)]
    pub baseline: Option<f64>,
    /// Batch: folder of left images
    #[arg(long, value_name = "L")]
    pub left_dir: Option<PathBuf>,
    /// Batch: folder of right images of the same names
    #[arg(long, value_name = "R")]
    pub right_dir: Option<PathBuf>,
    /// Batch: folder for O/<name>.png, .pfm and _color.png
    #[arg(long, value_name = "O")]
    pub out_dir: Option<PathBuf>,
    /// Batch: skip pairs whose outputs all exist already (outputs are written atomically)
    #[arg(long)]
    pub skip_existing: bool,
    #[command(flatten)]
    pub outputs: OutputArgs,
    #[command(flatten)]
    pub engine: EngineArgs,
}

#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Dataset folder
    pub dir: PathBuf,
    /// Write the scores as JSON
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// Write the scores as CSV
    #[arg(long, value_name = "FILE")]
    pub csv: Option<PathBuf>,
    /// Write the KITTI devkit's error maps and colour disparities here
    #[arg(long, value_name = "DIR")]
    pub errors: Option<PathBuf>,
    /// Rate the one-pass confidence map: sparsification curve (D1, EPE at 100…50 % density) and its area against the oracle's
    #[arg(long)]
    pub confidence: bool,
    /// Rate the left-right check: the share of pixels it keeps and their D1
    #[arg(long)]
    pub lr_check: bool,
    /// Largest left-right disagreement kept, pixels (needs --lr-check; default 1)
    #[arg(long, value_name = "PX", requires = "lr_check", allow_negative_numbers = true, value_parser = threshold_px)]
    pub lr_threshold: Option<f64>,
    /// Draw the sparsification curves (sparsification.png) and each image's confidence map (<name>_confidence.png) here (needs --confidence)
    #[arg(long, value_name = "DIR", requires = "confidence")]
    pub plots: Option<PathBuf>,
    #[command(flatten)]
    pub engine: EngineArgs,
}

#[derive(Args, Debug)]
pub struct BenchArgs {
    /// Left image (or use --synthetic)
    pub left: Option<PathBuf>,
    /// Right image
    pub right: Option<PathBuf>,
    /// Time the demo's synthetic scene at WIDTHxHEIGHT instead of a pair
    #[arg(long, value_name = "WxH", value_parser = size_arg)]
    pub synthetic: Option<(usize, usize)>,
    /// Frames timed (after two warm-up frames)
    #[arg(long, value_name = "N", default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..=MAX_RUNS))]
    pub runs: u64,
    /// Print one JSON object instead of the table
    #[arg(long)]
    pub json: bool,
    #[arg(long, value_enum, default_value = "simd")]
    pub kernels: KernelsArg,
    /// Compute the confidence map too (its time is one row of the table)
    #[arg(long)]
    pub confidence: bool,
    #[command(flatten)]
    pub outputs: OutputArgs,
    #[command(flatten)]
    pub engine: EngineArgs,
}

#[derive(Args, Debug)]
pub struct FetchArgs {
    /// Where to save the weights (default: the default location)
    #[arg(long, value_name = "FILE")]
    pub to: Option<PathBuf>,
    /// Download even if a verified copy is there
    #[arg(long)]
    pub force: bool,
}

#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Output folder
    #[arg(long, value_name = "DIR", default_value = "demo")]
    pub out: PathBuf,
    /// Never download the weights
    #[arg(long)]
    pub offline: bool,
    #[arg(long, value_name = "FILE")]
    pub weights: Option<PathBuf>,
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..=1024))]
    pub threads: Option<u32>,
}

fn number_in(s: &str, lo: f64, hi: f64, unit: &str) -> Result<f64, String> {
    let v: f64 = s.parse().map_err(|_| format!("expects a number of {unit}, got {s:?}"))?;
    if !(v.is_finite() && v > lo && v <= hi) {
        return Err(format!("expects {unit} in ({lo}, {hi}], got {s}"));
    }
    Ok(v)
}

fn positive_metres(s: &str) -> Result<f64, String> {
    number_in(s, 0.0, 1e6, "metres")
}

fn max_disparity_px(s: &str) -> Result<f64, String> {
    number_in(s, 0.0, 1e5, "pixels")
}

fn threshold_px(s: &str) -> Result<f64, String> {
    number_in(s, 0.0, 1e4, "pixels")
}

fn focal_px(s: &str) -> Result<f64, String> {
    number_in(s, 0.0, 1e6, "pixels")
}

fn baseline_m(s: &str) -> Result<f64, String> {
    number_in(s, 0.0, 1e3, "metres")
}

/// `WIDTHxHEIGHT`, each side 32 to 32768 px.
fn size_arg(s: &str) -> Result<(usize, usize), String> {
    let bad = || format!("expects WIDTHxHEIGHT (each 32 to 32768), got {s:?}");
    let (w, h) = s.split_once('x').ok_or_else(bad)?;
    let (w, h): (usize, usize) = (w.parse().map_err(|_| bad())?, h.parse().map_err(|_| bad())?);
    if !(32..=32768).contains(&w) || !(32..=32768).contains(&h) {
        return Err(bad());
    }
    Ok((w, h))
}
