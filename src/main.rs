//! The `fdscs` command line: run, bench, fetch-weights, demo.

use fdscs::depth::Camera;
use fdscs::eval::Scores;
use fdscs::io::{color_image, load_rgb_limited, write_kitti_png, write_pfm, write_rgb_png};
use fdscs::{Engine, EngineOptions, Error, KernelSet, Model, Precision, Result};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

const USAGE: &str = "\
fdscs — fast deep stereo (FDSCS, Yee & Chakrabarti, WACV 2020) on the CPU

usage:
  fdscs run LEFT RIGHT -o OUT.png [--pfm OUT.pfm] [--color OUT.png] [--weights FILE] [--threads N] [--max-pixels N]
  fdscs bench LEFT RIGHT | --synthetic WxH  [--runs N] [--threads N] [--json] [--kernels simd|reference] [--weights FILE]

run, bench and eval take --backend cpu|gpu (gpu needs a build with --features wgpu) and
--precision exact|fast (fast: bf16 on AMX, see docs/PERFORMANCE.md; fp32 without AMX).
  fdscs run --left-dir L --right-dir R --out-dir O [--weights FILE] [--threads N]
  fdscs eval DIR [--json FILE] [--csv FILE] [--errors DIR] [--weights FILE] [--threads N]
  fdscs fetch-weights [--to FILE] [--force]
  fdscs demo [--out DIR] [--offline] [--weights FILE] [--threads N]

OUT.png is KITTI's 16-bit format (disparity × 256); --pfm writes float disparity;
--color writes the KITTI devkit colour map. Depth for robots: --depth OUT(.png: mm,
.pfm: m) and --ply OUT.ply [--ply-ascii] [--max-depth M (80)], with --calib
calib_cam_to_cam.txt or --focal PX --baseline M. Weights: --weights, then $FDSCS_WEIGHTS,
then the default location (fdscs fetch-weights puts them there).";

/// `println!` for the CLI's results, except that a closed stdout (`fdscs bench |
/// head -1`) ends the process quietly instead of panicking, as Unix tools do.
macro_rules! out {
    ($($arg:tt)*) => {{
        use std::io::Write;
        if let Err(e) = writeln!(std::io::stdout(), $($arg)*) {
            stdout_failed(e);
        }
    }};
}

/// A write to stdout failed: a reader that went away is not an error.
fn stdout_failed(e: std::io::Error) -> ! {
    if e.kind() == std::io::ErrorKind::BrokenPipe {
        std::process::exit(0);
    }
    eprintln!("error: cannot write to standard output: {e}");
    std::process::exit(1);
}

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
        "eval" => eval(rest),
        "-h" | "--help" | "help" => {
            out!("{USAGE}");
            Ok(())
        }
        "-V" | "--version" => {
            out!("fdscs {}", env!("CARGO_PKG_VERSION"));
            Ok(())
        }
        other => Err(Error::InvalidArgument(format!("unknown command {other:?}\n{USAGE}"))),
    }
}

fn engine(args: &Args, kernels: KernelSet) -> Result<Engine> {
    let threads = args.number("--threads")?;
    let max_pixels = args.number("--max-pixels")?.unwrap_or(fdscs::network::DEFAULT_MAX_PIXELS);
    let model = Model::load_default(args.path("--weights").as_deref())?;
    let backend = match args.get("--backend").unwrap_or("cpu") {
        "cpu" => fdscs::Backend::Cpu,
        "gpu" => fdscs::Backend::Gpu,
        other => return Err(Error::InvalidArgument(format!("--backend is cpu or gpu, not {other:?}"))),
    };
    let precision = match args.get("--precision").unwrap_or("exact") {
        "exact" => Precision::Exact,
        "fast" => Precision::Fast,
        other => return Err(Error::InvalidArgument(format!("--precision is exact or fast, not {other:?}"))),
    };
    let engine = Engine::with_options(model, EngineOptions { backend, threads, kernels, precision, max_pixels })?;
    if let Some(notice) = engine.notice() {
        eprintln!("note: {notice}");
    }
    Ok(engine)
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

const RUN_OPTIONS: [&str; 17] = [
    "--precision",
    "--backend",
    "-o",
    "--pfm",
    "--color",
    "--weights",
    "--threads",
    "--max-pixels",
    "--left-dir",
    "--right-dir",
    "--out-dir",
    "--depth",
    "--focal",
    "--baseline",
    "--calib",
    "--ply",
    "--max-depth",
];

fn run(words: &[String]) -> Result<()> {
    let args = Args::parse(words, &RUN_OPTIONS, &["--ply-ascii"])?;
    if args.get("--left-dir").is_some() || args.get("--right-dir").is_some() || args.get("--out-dir").is_some() {
        return run_batch(&args);
    }
    let (left, right) = args.pair("run")?;
    let out = args.path("-o").ok_or_else(|| Error::InvalidArgument("run needs -o OUT.png".into()))?;
    let outputs =
        [Some(out.clone()), args.path("--pfm"), args.path("--color"), args.path("--depth"), args.path("--ply")];
    for p in outputs.iter().flatten() {
        check_output(p)?;
    }
    let mut engine = engine(&args, KernelSet::Simd)?;
    let (l, r) = load_pair(&left, &right, engine.max_pixels())?;
    let camera = camera(&args, l.width, l.height)?;
    let disp = engine.infer(&l.view(), &r.view())?;
    write_kitti_png(&out, &disp, l.width, l.height)?;
    if let Some(p) = args.path("--pfm") {
        write_pfm(&p, &disp, l.width, l.height)?;
    }
    if let Some(p) = args.path("--color") {
        write_rgb_png(&p, &color_image(&disp, None), l.width, l.height)?;
    }
    write_depth_outputs(&args, camera.as_ref(), &disp, &l)
}

/// The camera for `--depth` / `--ply`: `--calib FILE` (KITTI) or `--focal PX --baseline M`.
fn camera(args: &Args, width: usize, height: usize) -> Result<Option<Camera>> {
    let wanted = args.get("--depth").is_some() || args.get("--ply").is_some();
    let number = |name: &str| -> Result<Option<f64>> {
        args.get(name)
            .map(|v| {
                v.parse::<f64>().map_err(|_| Error::InvalidArgument(format!("{name} expects a number, got {v:?}")))
            })
            .transpose()
    };
    let camera = match (args.path("--calib"), number("--focal")?, number("--baseline")?) {
        (Some(calib), None, None) => Some(Camera::from_kitti_calib(&calib)?),
        (None, Some(f), Some(b)) => Some(Camera::new(f, b, width, height)?),
        (None, None, None) => None,
        _ => return Err(Error::InvalidArgument("give either --calib FILE or both --focal PX and --baseline M".into())),
    };
    if wanted && camera.is_none() {
        return Err(Error::InvalidArgument("--depth and --ply need --calib FILE or --focal PX --baseline M".into()));
    }
    Ok(camera)
}

/// Default far cut of `--ply`, metres: beyond ~80 m a KITTI-like rig measures a
/// disparity of under 5 px, where 0.1 px of error moves a point by metres.
const DEFAULT_MAX_DEPTH_M: f64 = 80.0;

fn write_depth_outputs(args: &Args, camera: Option<&Camera>, disp: &[f32], left: &fdscs::io::RgbImage) -> Result<()> {
    let Some(camera) = camera else { return Ok(()) };
    if let Some(p) = args.path("--depth") {
        let depth = fdscs::depth::depth_map(disp, camera);
        if p.extension().is_some_and(|e| e == "pfm") {
            write_pfm(&p, &depth, left.width, left.height)?;
        } else {
            fdscs::depth::write_depth_png_mm(&p, &depth, left.width, left.height)?;
        }
    }
    if let Some(p) = args.path("--ply") {
        let max_depth = match args.get("--max-depth") {
            Some(v) => v
                .parse::<f64>()
                .ok()
                .filter(|m| *m > 0.0)
                .ok_or_else(|| Error::InvalidArgument(format!("--max-depth expects metres > 0, got {v:?}")))?,
            None => DEFAULT_MAX_DEPTH_M,
        };
        let points = fdscs::depth::point_cloud(disp, &left.rgb, left.width, camera, max_depth);
        fdscs::depth::write_ply(&p, &points, args.has("--ply-ascii"))?;
    }
    Ok(())
}

/// `run --left-dir L --right-dir R --out-dir O`: every left image with a right
/// image of the same name, in name order, through one engine. Writes
/// `O/<stem>.png` (KITTI 16-bit), `O/<stem>.pfm` and `O/<stem>_color.png`; a bad
/// pair is reported and skipped; the exit status is non-zero if any was.
fn run_batch(args: &Args) -> Result<()> {
    let need = |name: &str| {
        args.path(name).ok_or_else(|| {
            Error::InvalidArgument(format!("batch runs need --left-dir, --right-dir and --out-dir ({name} missing)"))
        })
    };
    let (left_dir, right_dir, out_dir) = (need("--left-dir")?, need("--right-dir")?, need("--out-dir")?);
    if !out_dir.is_dir() {
        return Err(Error::ImageEncode { path: out_dir, reason: "output folder does not exist".into() });
    }
    let mut lefts: Vec<PathBuf> = std::fs::read_dir(&left_dir)
        .map_err(|e| Error::Io { path: left_dir.clone(), source: e })?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file())
        .collect();
    lefts.sort();
    let mut engine = engine(args, KernelSet::Simd)?;
    let bar = progress_bar(lefts.len() as u64);
    let mut skipped = Vec::new();
    let mut done = 0;
    for left in &lefts {
        bar.inc(1);
        let Some(name) = left.file_name() else { continue };
        let right = right_dir.join(name);
        let stem = left.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        let result = (|| -> Result<()> {
            if !right.exists() {
                return Err(Error::InvalidArgument("no right image of that name".into()));
            }
            let (l, r) = load_pair(left, &right, engine.max_pixels())?;
            let disp = engine.infer(&l.view(), &r.view())?;
            write_kitti_png(&out_dir.join(format!("{stem}.png")), &disp, l.width, l.height)?;
            write_pfm(&out_dir.join(format!("{stem}.pfm")), &disp, l.width, l.height)?;
            write_rgb_png(&out_dir.join(format!("{stem}_color.png")), &color_image(&disp, None), l.width, l.height)
        })();
        match result {
            Ok(()) => done += 1,
            Err(e) => skipped.push(format!("{}: {e}", left.display())),
        }
    }
    bar.finish_and_clear();
    eprintln!("{done} pairs written to {}, {} skipped", out_dir.display(), skipped.len());
    for s in &skipped {
        eprintln!("skipped {s}");
    }
    if skipped.is_empty() {
        Ok(())
    } else {
        Err(Error::InvalidArgument(format!("{} of {} pairs skipped", skipped.len(), lefts.len())))
    }
}

/// A progress bar on stderr, hidden when stderr is not a terminal.
fn progress_bar(len: u64) -> indicatif::ProgressBar {
    use std::io::IsTerminal;
    if !std::io::stderr().is_terminal() {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(len);
    if let Ok(style) =
        indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} pairs, {elapsed} elapsed, ETA {eta}")
    {
        bar.set_style(style);
    }
    bar
}

fn eval(words: &[String]) -> Result<()> {
    let args = Args::parse(
        words,
        &["--json", "--csv", "--errors", "--weights", "--threads", "--max-pixels", "--backend", "--precision"],
        &[],
    )?;
    let [dir] = args.positional.as_slice() else {
        return Err(Error::InvalidArgument(format!("eval needs one dataset folder\n{USAGE}")));
    };
    let dir = PathBuf::from(dir);
    let samples = fdscs::eval::discover(&dir)?;
    if samples.is_empty() {
        return Err(Error::InvalidArgument(format!(
            "no stereo pairs with ground truth in {} (layouts: KITTI 2015, KITTI 2012, Middlebury, <scene>/left.png right.png disp.png)",
            dir.display()
        )));
    }
    if let Some(errors) = args.path("--errors") {
        std::fs::create_dir_all(&errors).map_err(|e| Error::Io { path: errors.clone(), source: e })?;
    }
    let mut engine = engine(&args, KernelSet::Simd)?;
    let bar = progress_bar(samples.len() as u64);
    let mut rows = Vec::new();
    let mut total = Scores::default();
    let mut skipped = 0;
    for sample in &samples {
        bar.inc(1);
        let result = (|| -> Result<(Scores, f64)> {
            let (l, r) = load_pair(&sample.left, &sample.right, engine.max_pixels())?;
            let truth = fdscs::eval::load_truth(sample)?;
            if (truth.width, truth.height) != (l.width, l.height) {
                return Err(Error::InvalidArgument(format!(
                    "ground truth is {}x{}, images {}x{}",
                    truth.width, truth.height, l.width, l.height
                )));
            }
            let start = Instant::now();
            let disp = engine.infer(&l.view(), &r.view())?;
            let ms = start.elapsed().as_secs_f64() * 1e3;
            if let Some(errors) = args.path("--errors") {
                let stem = sample.name.replace(['/', '\\'], "_");
                let max = truth.all.iter().copied().filter(|v| v.is_finite()).fold(0.0, f32::max);
                write_rgb_png(
                    &errors.join(format!("{stem}_disp_color.png")),
                    &color_image(&disp, Some(max)),
                    l.width,
                    l.height,
                )?;
                write_rgb_png(
                    &errors.join(format!("{stem}_errors.png")),
                    &fdscs::eval::error_image(&disp, &truth.all),
                    l.width,
                    l.height,
                )?;
            }
            Ok((fdscs::eval::score(&disp, &truth), ms))
        })();
        match result {
            Ok((scores, ms)) => {
                total.add(&scores);
                rows.push((sample.name.clone(), scores, ms));
            }
            Err(e) => {
                skipped += 1;
                bar.suspend(|| eprintln!("skipped {}: {e}", sample.name));
            }
        }
    }
    bar.finish_and_clear();
    let mean_ms = rows.iter().map(|r| r.2).sum::<f64>() / rows.len().max(1) as f64;
    print_eval_table(&rows, &total, mean_ms);
    if let Some(p) = args.path("--json") {
        write_text(&p, &eval_json(&rows, &total, mean_ms))?;
    }
    if let Some(p) = args.path("--csv") {
        write_text(&p, &eval_csv(&rows, &total, mean_ms))?;
    }
    if skipped > 0 {
        return Err(Error::InvalidArgument(format!("{skipped} of {} samples skipped", samples.len())));
    }
    Ok(())
}

fn write_text(path: &Path, text: &str) -> Result<()> {
    std::fs::write(path, text).map_err(|e| Error::ImageEncode { path: path.to_path_buf(), reason: e.to_string() })
}

/// The columns of a result row: (header, value) pairs; `None` prints as empty / null.
fn eval_columns(s: &Scores, ms: f64) -> Vec<(&'static str, Option<f64>)> {
    let noc = s.noc.as_ref();
    vec![
        ("pixels", Some(s.all.pixels as f64)),
        ("epe", Some(s.all.epe())),
        ("out_all_2", Some(s.all.out(2))),
        ("out_all_3", Some(s.all.out(3))),
        ("out_all_4", Some(s.all.out(4))),
        ("out_all_5", Some(s.all.out(5))),
        ("epe_noc", noc.map(|c| c.epe())),
        ("out_noc_2", noc.map(|c| c.out(2))),
        ("out_noc_3", noc.map(|c| c.out(3))),
        ("out_noc_4", noc.map(|c| c.out(4))),
        ("out_noc_5", noc.map(|c| c.out(5))),
        ("d1_all", Some(s.all.d1())),
        ("d1_noc", noc.map(|c| c.d1())),
        ("d1_bg", s.bg.as_ref().map(|c| c.d1())),
        ("d1_fg", s.fg.as_ref().map(|c| c.d1())),
        ("ms", Some(ms)),
    ]
}

fn print_eval_table(rows: &[(String, Scores, f64)], total: &Scores, mean_ms: f64) {
    let cell = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.3}"));
    out!(
        "{:<34} {:>8} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>8}",
        "sample",
        "pixels",
        "EPE",
        ">2px",
        ">3px",
        ">3 noc",
        "D1-all",
        "D1-noc",
        "D1-bg",
        "D1-fg",
        "ms"
    );
    let line = |name: &str, s: &Scores, ms: f64| {
        let c: Vec<Option<f64>> = eval_columns(s, ms).into_iter().map(|c| c.1).collect();
        out!(
            "{name:<34} {:>8} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>8.1}",
            s.all.pixels,
            cell(c[1]),
            cell(c[2]),
            cell(c[3]),
            cell(c[8]),
            cell(c[11]),
            cell(c[12]),
            cell(c[13]),
            cell(c[14]),
            ms
        );
    };
    for (name, s, ms) in rows {
        line(name, s, *ms);
    }
    line("all (pixel-pooled)", total, mean_ms);
}

fn eval_json(rows: &[(String, Scores, f64)], total: &Scores, mean_ms: f64) -> String {
    let object = |name: &str, s: &Scores, ms: f64| {
        let fields: Vec<String> = eval_columns(s, ms)
            .into_iter()
            .map(|(k, v)| format!("\"{k}\":{}", v.map_or("null".into(), |v| format!("{v}"))))
            .collect();
        format!("{{\"name\":{:?},{}}}", name, fields.join(","))
    };
    let samples: Vec<String> = rows.iter().map(|(n, s, ms)| object(n, s, *ms)).collect();
    format!("{{\"samples\":[{}],\"overall\":{}}}\n", samples.join(","), object("all", total, mean_ms))
}

fn eval_csv(rows: &[(String, Scores, f64)], total: &Scores, mean_ms: f64) -> String {
    let header: Vec<&str> = eval_columns(total, 0.0).into_iter().map(|c| c.0).collect();
    let mut out = format!("name,{}\n", header.join(","));
    let mut line = |name: &str, s: &Scores, ms: f64| {
        let cells: Vec<String> =
            eval_columns(s, ms).into_iter().map(|(_, v)| v.map_or(String::new(), |v| format!("{v}"))).collect();
        out.push_str(&format!("{},{}\n", name.replace(',', ";"), cells.join(",")));
    };
    for (n, s, ms) in rows {
        line(n, s, *ms);
    }
    line("all", total, mean_ms);
    out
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
    let args = Args::parse(
        words,
        &["--runs", "--threads", "--weights", "--kernels", "--synthetic", "--backend", "--precision"],
        &["--json"],
    )?;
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
        out!(
            "{{\"width\":{},\"height\":{},\"median_ms\":{med:.3},\"min_ms\":{min:.3},\"max_ms\":{max:.3},\"runs\":{runs},\"threads\":{},\"peak_rss_mb\":{rss:.1},\"layers\":[{}]}}",
            l.width,
            l.height,
            engine.threads(),
            layer_json.join(",")
        );
    } else {
        out!(
            "{}x{}, {} threads, {runs} runs: median {med:.1} ms (min {min:.1}, max {max:.1}), peak RSS {rss:.1} MB",
            l.width,
            l.height,
            engine.threads()
        );
        out!("{:<18} {:>9} {:>9} {:>7}", "stage", "ms", "GMAC/s", "share");
        let total: f64 = layers.iter().map(|(_, ms, _)| ms).sum();
        for (name, ms, g) in &layers {
            out!("{name:<18} {ms:>9.2} {g:>9.1} {:>6.1}%", 100.0 * ms / total.max(1e-9));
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
    out!("synthetic {width}x{height} scene: a wall and four boxes at disparities 12, 28, 46, 64, 90 px");
    out!("EPE {epe:.3} px, bad-3px {bad3:.2} % (pixels whose match is inside the right image)");
    out!(
        "frame time: {:.1} ms first (allocates buffers), {:.1} ms steady state, {} threads",
        first.as_secs_f64() * 1e3,
        steady.as_secs_f64() * 1e3,
        engine.threads()
    );
    out!(
        "wrote {}/{{left,right,disparity_color,truth_color,error}}.png, disparity.png (KITTI 16-bit), disparity.pfm",
        out_dir.display()
    );
    Ok(())
}
