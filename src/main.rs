//! The `fdscs` command line: run, bench, fetch-weights, demo.

use fdscs::io::{color_image, load_rgb_limited, write_kitti_png, write_pfm, write_rgb_png};
use fdscs::{Engine, EngineOptions, Error, KernelSet, Model, Result};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

const USAGE: &str = "\
fdscs — fast deep stereo (FDSCS, Yee & Chakrabarti, WACV 2020) on the CPU

usage:
  fdscs run LEFT RIGHT -o OUT.png [--pfm OUT.pfm] [--color OUT.png] [--weights FILE] [--threads N] [--max-pixels N]
  fdscs bench LEFT RIGHT | --synthetic WxH  [--runs N] [--threads N] [--json] [--kernels simd|reference] [--weights FILE]
  fdscs fetch-weights [--to FILE] [--force]
  fdscs demo [--out DIR] [--offline] [--weights FILE] [--threads N]

OUT.png is KITTI's 16-bit format (disparity × 256); --pfm writes float disparity;
--color writes the KITTI devkit colour map. Weights: --weights, then $FDSCS_WEIGHTS,
then the default location (fdscs fetch-weights puts them there).";

fn main() -> ExitCode {
    if let Some(missing) = missing_cpu_feature() {
        eprintln!(
            "error: this fdscs binary was built for a CPU with {missing}, which this CPU lacks; \
             rebuild it for this machine (see docs/PERFORMANCE.md)"
        );
        return ExitCode::from(3);
    }
    let args: Vec<String> = std::env::args().skip(1).collect();
    match dispatch(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

/// The first SIMD feature the binary was compiled for that the running CPU lacks.
fn missing_cpu_feature() -> Option<&'static str> {
    #[cfg(target_arch = "x86_64")]
    {
        macro_rules! require {
            ($($f:tt),*) => {$(
                if cfg!(target_feature = $f) && !std::arch::is_x86_feature_detected!($f) {
                    return Some($f);
                }
            )*};
        }
        require!("sse4.2", "popcnt", "avx", "avx2", "fma", "avx512f", "avx512bw", "avx512dq", "avx512vl");
    }
    None
}

/// Parsed command-line words: positionals, `--flag value` options and bare switches.
struct Args {
    positional: Vec<String>,
    options: Vec<(String, String)>,
    switches: Vec<String>,
}

impl Args {
    fn parse(words: &[String], with_value: &[&str], bare: &[&str]) -> Result<Args> {
        let mut args = Args { positional: vec![], options: vec![], switches: vec![] };
        let mut it = words.iter();
        while let Some(w) = it.next() {
            if with_value.contains(&w.as_str()) {
                let v = it.next().ok_or_else(|| Error::InvalidArgument(format!("{w} needs a value")))?;
                args.options.push((w.clone(), v.clone()));
            } else if bare.contains(&w.as_str()) {
                args.switches.push(w.clone());
            } else if w.starts_with('-') && w.len() > 1 {
                return Err(Error::InvalidArgument(format!("unknown option {w}\n{USAGE}")));
            } else {
                args.positional.push(w.clone());
            }
        }
        Ok(args)
    }

    fn get(&self, name: &str) -> Option<&str> {
        self.options.iter().rev().find(|(k, _)| k == name).map(|(_, v)| v.as_str())
    }

    fn path(&self, name: &str) -> Option<PathBuf> {
        self.get(name).map(PathBuf::from)
    }

    fn has(&self, name: &str) -> bool {
        self.switches.iter().any(|s| s == name)
    }

    fn number(&self, name: &str) -> Result<Option<usize>> {
        self.get(name)
            .map(|v| {
                v.parse::<usize>()
                    .map_err(|_| Error::InvalidArgument(format!("{name} expects a whole number, got {v:?}")))
            })
            .transpose()
    }

    fn pair(&self, command: &str) -> Result<(PathBuf, PathBuf)> {
        match self.positional.as_slice() {
            [l, r] => Ok((PathBuf::from(l), PathBuf::from(r))),
            _ => Err(Error::InvalidArgument(format!("{command} needs LEFT and RIGHT image paths\n{USAGE}"))),
        }
    }
}

fn dispatch(words: &[String]) -> Result<()> {
    let (command, rest) = match words.split_first() {
        Some((c, rest)) => (c.as_str(), rest),
        None => return Err(Error::InvalidArgument(format!("no command given\n{USAGE}"))),
    };
    match command {
        "run" => run(rest),
        "bench" => bench(rest),
        "fetch-weights" => fetch(rest),
        "demo" => demo(rest),
        "-h" | "--help" | "help" => {
            println!("{USAGE}");
            Ok(())
        }
        "-V" | "--version" => {
            println!("fdscs {}", env!("CARGO_PKG_VERSION"));
            Ok(())
        }
        other => Err(Error::InvalidArgument(format!("unknown command {other:?}\n{USAGE}"))),
    }
}

fn engine(args: &Args, kernels: KernelSet) -> Result<Engine> {
    let threads = args.number("--threads")?;
    let max_pixels = args.number("--max-pixels")?.unwrap_or(fdscs::network::DEFAULT_MAX_PIXELS);
    let model = Model::load_default(args.path("--weights").as_deref())?;
    Engine::with_options(model, EngineOptions { threads, kernels, max_pixels })
}

/// Loads a pair (each refused from its header if over `max_pixels`), reporting conversions on stderr.
fn load_pair(left: &Path, right: &Path, max_pixels: usize) -> Result<(fdscs::io::RgbImage, fdscs::io::RgbImage)> {
    let (l, r) = (load_rgb_limited(left, max_pixels)?, load_rgb_limited(right, max_pixels)?);
    for notice in l.notices.iter().chain(&r.notices) {
        eprintln!("note: {notice}");
    }
    Ok((l, r))
}

/// Fails early, before any work, if an output's folder does not exist.
fn check_output(path: &Path) -> Result<()> {
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    if !dir.is_dir() {
        return Err(Error::ImageEncode { path: path.to_path_buf(), reason: "its folder does not exist".into() });
    }
    if path.is_dir() {
        return Err(Error::ImageEncode { path: path.to_path_buf(), reason: "is a directory".into() });
    }
    Ok(())
}

fn run(words: &[String]) -> Result<()> {
    let args = Args::parse(words, &["-o", "--pfm", "--color", "--weights", "--threads", "--max-pixels"], &[])?;
    let (left, right) = args.pair("run")?;
    let out = args.path("-o").ok_or_else(|| Error::InvalidArgument("run needs -o OUT.png".into()))?;
    for p in [Some(&out), args.path("--pfm").as_ref(), args.path("--color").as_ref()].into_iter().flatten() {
        check_output(p)?;
    }
    let mut engine = engine(&args, KernelSet::Simd)?;
    let (l, r) = load_pair(&left, &right, engine.max_pixels())?;
    let disp = engine.infer(&l.view(), &r.view())?;
    write_kitti_png(&out, &disp, l.width, l.height)?;
    if let Some(p) = args.path("--pfm") {
        write_pfm(&p, &disp, l.width, l.height)?;
    }
    if let Some(p) = args.path("--color") {
        write_rgb_png(&p, &color_image(&disp, None), l.width, l.height)?;
    }
    Ok(())
}

/// Peak resident set size of this process, in MB (Linux; 0 elsewhere).
fn peak_rss_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines().find(|l| l.starts_with("VmHWM:")).and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map_or(0.0, |kb| kb / 1024.0)
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) }
}

fn bench(words: &[String]) -> Result<()> {
    let args = Args::parse(words, &["--runs", "--threads", "--weights", "--kernels", "--synthetic"], &["--json"])?;
    let runs = args.number("--runs")?.unwrap_or(10);
    if runs == 0 {
        return Err(Error::InvalidArgument("--runs must be at least 1".into()));
    }
    let kernels = match args.get("--kernels").unwrap_or("simd") {
        "simd" => KernelSet::Simd,
        "reference" => KernelSet::Reference,
        other => {
            return Err(Error::InvalidArgument(format!("--kernels is simd or reference, not {other:?}")));
        }
    };
    let mut engine = engine(&args, kernels)?;
    let (l, r) = match args.get("--synthetic") {
        Some(size) => synthetic_pair(size)?,
        None => {
            let (left, right) = args.pair("bench")?;
            load_pair(&left, &right, engine.max_pixels())?
        }
    };
    let mut out = vec![0.0; l.width * l.height];
    for _ in 0..2 {
        engine.infer_into(&l.view(), &r.view(), &mut out)?;
    }
    let mut frames = Vec::with_capacity(runs);
    // Per stage name (a name may occur several times a frame): summed time of each run.
    let mut stages: Vec<(&'static str, u64, Vec<f64>)> = Vec::new();
    for _ in 0..runs {
        let start = Instant::now();
        engine.infer_into(&l.view(), &r.view(), &mut out)?;
        frames.push(start.elapsed().as_secs_f64() * 1e3);
        let mut this_run: Vec<(&'static str, u64, f64)> = Vec::new();
        for s in engine.last_profile() {
            match this_run.iter_mut().find(|(n, _, _)| *n == s.name) {
                Some(entry) => {
                    entry.1 += s.macs;
                    entry.2 += s.time.as_secs_f64() * 1e3;
                }
                None => this_run.push((s.name, s.macs, s.time.as_secs_f64() * 1e3)),
            }
        }
        for (name, macs, ms) in this_run {
            match stages.iter_mut().find(|(n, _, _)| *n == name) {
                Some(entry) => entry.2.push(ms),
                None => stages.push((name, macs, vec![ms])),
            }
        }
    }
    let (min, max) = frames.iter().fold((f64::MAX, 0.0f64), |(lo, hi), &v| (lo.min(v), hi.max(v)));
    let med = median(&mut frames);
    let rss = peak_rss_mb();
    let layers: Vec<(&str, f64, f64)> = stages
        .iter_mut()
        .map(|(name, macs, times)| {
            let ms = median(times);
            (*name, ms, if ms > 0.0 { *macs as f64 / (ms * 1e-3) / 1e9 } else { 0.0 })
        })
        .collect();
    if args.has("--json") {
        let layer_json: Vec<String> = layers
            .iter()
            .map(|(n, ms, g)| format!("{{\"name\":\"{n}\",\"ms\":{ms:.4},\"gmacs_per_s\":{g:.3}}}"))
            .collect();
        println!(
            "{{\"width\":{},\"height\":{},\"median_ms\":{med:.3},\"min_ms\":{min:.3},\"max_ms\":{max:.3},\"runs\":{runs},\"threads\":{},\"peak_rss_mb\":{rss:.1},\"layers\":[{}]}}",
            l.width,
            l.height,
            engine.threads(),
            layer_json.join(",")
        );
    } else {
        println!(
            "{}x{}, {} threads, {runs} runs: median {med:.1} ms (min {min:.1}, max {max:.1}), peak RSS {rss:.1} MB",
            l.width,
            l.height,
            engine.threads()
        );
        println!("{:<18} {:>9} {:>9} {:>7}", "stage", "ms", "GMAC/s", "share");
        let total: f64 = layers.iter().map(|(_, ms, _)| ms).sum();
        for (name, ms, g) in &layers {
            println!("{name:<18} {ms:>9.2} {g:>9.1} {:>6.1}%", 100.0 * ms / total.max(1e-9));
        }
    }
    Ok(())
}

/// The demo's synthetic scene rendered at `WxH` (for timing at any size).
fn synthetic_pair(size: &str) -> Result<(fdscs::io::RgbImage, fdscs::io::RgbImage)> {
    let bad = || Error::InvalidArgument(format!("--synthetic expects WIDTHxHEIGHT, got {size:?}"));
    let (w, h) = size.split_once('x').ok_or_else(bad)?;
    let (width, height): (usize, usize) = (w.parse().map_err(|_| bad())?, h.parse().map_err(|_| bad())?);
    if width.saturating_mul(height) > fdscs::network::DEFAULT_MAX_PIXELS {
        return Err(Error::ImageTooLarge { width, height, limit: fdscs::network::DEFAULT_MAX_PIXELS });
    }
    let scene = fdscs::scene::render(width, height, &fdscs::scene::demo_layers(width, height));
    let image = |rgb| fdscs::io::RgbImage { width, height, rgb, notices: Vec::new() };
    Ok((image(scene.left), image(scene.right)))
}

fn fetch(words: &[String]) -> Result<()> {
    let args = Args::parse(words, &["--to"], &["--force"])?;
    if !args.positional.is_empty() {
        return Err(Error::InvalidArgument(format!("fetch-weights takes no paths\n{USAGE}")));
    }
    let dest = args.path("--to").unwrap_or_else(fdscs::default_weights_path);
    if dest.exists() && !args.has("--force") {
        let bytes = std::fs::read(&dest).map_err(|e| Error::Io { path: dest.clone(), source: e })?;
        if fdscs::fetch::sha256_hex(&bytes) == fdscs::WEIGHTS_SHA256 {
            eprintln!("weights already at {} (sha256 verified)", dest.display());
            return Ok(());
        }
        eprintln!("note: {} has the wrong checksum; downloading again", dest.display());
    }
    let url = fdscs::fetch::weights_url();
    eprintln!("fetching {url}\n      -> {}", dest.display());
    fdscs::fetch::fetch_weights(&url, &dest, fdscs::WEIGHTS_SHA256, true)?;
    eprintln!("weights saved to {} (sha256 verified)", dest.display());
    Ok(())
}

fn demo(words: &[String]) -> Result<()> {
    let args = Args::parse(words, &["--out", "--weights", "--threads"], &["--offline"])?;
    let out_dir = args.path("--out").unwrap_or_else(|| PathBuf::from("demo"));
    let explicit = args.path("--weights");
    if fdscs::locate_weights(explicit.as_deref()).is_err() {
        if args.has("--offline") || explicit.is_some() {
            fdscs::locate_weights(explicit.as_deref())?;
        }
        let dest = fdscs::default_weights_path();
        eprintln!("weights not found; fetching them first (use --offline to refuse)");
        fdscs::fetch::fetch_weights(&fdscs::fetch::weights_url(), &dest, fdscs::WEIGHTS_SHA256, true)?;
    }
    std::fs::create_dir_all(&out_dir).map_err(|e| Error::Io { path: out_dir.clone(), source: e })?;
    let mut engine = engine(&args, KernelSet::Simd)?;

    let (width, height) = (1242, 375);
    let scene = fdscs::scene::render(width, height, &fdscs::scene::demo_layers(width, height));
    let view = |rgb| fdscs::Image { width, height, rgb };
    let start = Instant::now();
    let disp = engine.infer(&view(&scene.left), &view(&scene.right))?;
    let first = start.elapsed();
    let start = Instant::now();
    let disp_again = engine.infer(&view(&scene.left), &view(&scene.right))?;
    let steady = start.elapsed();
    debug_assert_eq!(disp, disp_again);

    let (epe, bad3) = fdscs::scene::epe_and_bad3(&disp, &scene.truth, width);
    let max = scene.truth.iter().copied().filter(|v| v.is_finite()).fold(0.0, f32::max);
    let error: Vec<f32> = disp.iter().zip(&scene.truth).map(|(d, t)| (d - t).abs()).collect();
    let files = [
        ("left.png", scene.left.clone()),
        ("right.png", scene.right.clone()),
        ("disparity_color.png", color_image(&disp, Some(max))),
        ("truth_color.png", color_image(&scene.truth, Some(max))),
        ("error.png", color_image(&error, Some(5.0))),
    ];
    for (name, rgb) in &files {
        write_rgb_png(&out_dir.join(name), rgb, width, height)?;
    }
    write_kitti_png(&out_dir.join("disparity.png"), &disp, width, height)?;
    write_pfm(&out_dir.join("disparity.pfm"), &disp, width, height)?;
    println!("synthetic {width}x{height} scene: a wall and four boxes at disparities 12, 28, 46, 64, 90 px");
    println!("EPE {epe:.3} px, bad-3px {bad3:.2} % (pixels whose match is inside the right image)");
    println!(
        "frame time: {:.1} ms first (allocates buffers), {:.1} ms steady state, {} threads",
        first.as_secs_f64() * 1e3,
        steady.as_secs_f64() * 1e3,
        engine.threads()
    );
    println!(
        "wrote {}/{{left,right,disparity_color,truth_color,error}}.png, disparity.png (KITTI 16-bit), disparity.pfm",
        out_dir.display()
    );
    Ok(())
}
