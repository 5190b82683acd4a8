//! The `fdscs` command line: run, eval, bench, fetch-weights, demo, completions.

use clap::Parser;
use fdscs::depth::Camera;
use fdscs::eval::Scores;
use fdscs::io::{color_image, load_rgb_limited, write_kitti_png, write_pfm, write_rgb_png};
use fdscs::{Engine, EngineOptions, Error, KernelSet, Model, Precision, Result};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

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

#[path = "cli/args.rs"]
mod args;
#[path = "cli/batch.rs"]
mod batch;
#[path = "cli/plots.rs"]
mod plots;
#[path = "cli/report.rs"]
mod report;
#[path = "cli/signals.rs"]
mod signals;

use args::{
    BackendArg, BenchArgs, Cli, Command, DemoArgs, EngineArgs, EvalArgs, FetchArgs, KernelsArg, OutputArgs,
    PrecisionArg, RunArgs,
};
use signals::SIGNALS;

fn main() -> ExitCode {
    fixed_mmap_threshold();
    // Every feature the build enabled, before anything else runs.
    if let Err(e) = fdscs::cpu::check() {
        eprintln!("error: {e}");
        return ExitCode::from(3);
    }
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => return clap_exit(e),
    };
    let result = match cli.command {
        Command::Run(a) => run(*a),
        Command::Eval(a) => eval(a),
        Command::Bench(a) => bench(a),
        Command::FetchWeights(a) => fetch(a),
        Command::Demo(a) => demo(a),
        Command::Completions { shell } => {
            let mut command = <Cli as clap::CommandFactory>::command();
            clap_complete::generate(shell, &mut command, "fdscs", &mut std::io::stdout());
            Ok(())
        }
    };
    match result {
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
        Ok(()) if SIGNALS.interrupted() => ExitCode::from(SIGNALS.exit_status()),
        Ok(()) => ExitCode::SUCCESS,
    }
}

/// clap's help and version go to stdout as usual; its errors become the one
/// `error:` line every failure of this program prints (with clap's suggestion).
fn clap_exit(e: clap::Error) -> ExitCode {
    use clap::error::ErrorKind;
    match e.kind() {
        ErrorKind::DisplayHelp | ErrorKind::DisplayVersion => {
            use std::io::Write;
            let mut stdout = std::io::stdout();
            if let Err(err) = write!(stdout, "{}", e.render()).and_then(|_| stdout.flush()) {
                stdout_failed(err);
            }
            return ExitCode::SUCCESS;
        }
        ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand | ErrorKind::MissingSubcommand => {
            eprintln!("error: no command given (run, eval, bench, fetch-weights, demo, completions); see fdscs --help");
            return ExitCode::from(2);
        }
        _ => {}
    }
    let text = e.render().to_string();
    let mut lines = text.lines().map(str::trim).filter(|l| !l.is_empty());
    let mut first = lines.next().unwrap_or("bad arguments").trim_start_matches("error: ").to_string();
    if first.ends_with(':') {
        // "the following required arguments were not provided:" lists them on the next lines.
        let named: Vec<&str> =
            lines.take_while(|l| !l.starts_with("Usage:")).filter(|l| l.starts_with(['-', '<'])).collect();
        first = format!("{} {}", first, named.join(", "));
    }
    // clap's hints (the possible values, a similar flag) sit on later lines: keep them on this one.
    let hints: String = text
        .lines()
        .map(str::trim)
        .filter(|l| l.starts_with("tip:") || l.starts_with("[possible values:"))
        .map(|t| format!(" ({})", t.trim_start_matches('[').trim_end_matches(']')))
        .collect();
    eprintln!("error: {first}{hints}; see --help");
    ExitCode::from(2)
}

fn engine(args: &EngineArgs, kernels: KernelsArg) -> Result<Engine> {
    let model = Model::load_default(args.weights.as_deref())?;
    let options = EngineOptions {
        backend: match args.backend {
            BackendArg::Cpu => fdscs::Backend::Cpu,
            BackendArg::Gpu => fdscs::Backend::Gpu,
        },
        threads: args.threads.map(|t| t as usize),
        kernels: match kernels {
            KernelsArg::Simd => KernelSet::Simd,
            KernelsArg::Reference => KernelSet::Reference,
        },
        precision: match args.precision {
            PrecisionArg::Exact => Precision::Exact,
            PrecisionArg::Fast => Precision::Fast,
        },
        max_pixels: args.max_pixels.map_or(fdscs::frame::DEFAULT_MAX_PIXELS, |m| m as usize),
        isa: None,
    };
    let engine = Engine::with_options(model, options)?;
    if let Some(notice) = engine.notice() {
        eprintln!("note: {notice}");
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    if let Some(t) = args.threads.filter(|&t| t as usize > cores) {
        // Measured: 4 and 8 threads on 2 cores, 1.1x and 1.3x the time of 2 (docs/PERFORMANCE.md).
        eprintln!("note: {t} threads on {cores} cores: a frame runs slower than with {cores}, in more memory");
    }
    if args.verbose {
        eprintln!("note: running the {} tier ({} precision)", engine.tier(), engine.precision().name());
    }
    Ok(engine)
}

/// Loads a pair (each refused from its header if over `max_pixels`), reporting
/// conversions on stderr; a pair the network cannot take names its files.
fn load_pair(left: &Path, right: &Path, max_pixels: usize) -> Result<(fdscs::io::RgbImage, fdscs::io::RgbImage)> {
    let (l, r) = (load_rgb_limited(left, max_pixels)?, load_rgb_limited(right, max_pixels)?);
    for notice in l.notices.iter().chain(&r.notices) {
        eprintln!("note: {notice}");
    }
    fdscs::validate_pair(&l.view(), &r.view(), max_pixels)
        .map_err(|e| e.in_file(&PathBuf::from(format!("{} and {}", left.display(), right.display()))))?;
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

/// What `run` and `eval` write for each output flag, by the extensions its
/// name may end in (in any case). A name whose extension says another format
/// (`-o out.jpg`: a PNG under a JPEG name) is refused; any other name (none,
/// as for a device or a FIFO, or `out.png.part`) gets the flag's format.
const OUTPUT_KINDS: [(&str, &[&str], &str); 10] = [
    ("-o", &["png"], "a KITTI 16-bit PNG"),
    ("--pfm", &["pfm"], "a PFM"),
    ("--color", &["png"], "a PNG"),
    ("--depth", &["png", "pfm"], "a 16-bit PNG in millimetres or a PFM in metres"),
    ("--ply", &["ply"], "a PLY point cloud"),
    ("--meta", &["json"], "JSON"),
    ("--confidence", &["png"], "a 16-bit PNG"),
    ("--json", &["json"], "JSON"),
    ("--csv", &["csv"], "CSV"),
    ("--to", &["npz"], "the weights (an .npz archive)"),
];

/// Extensions that name a file format a reader would expect to find.
const FORMAT_EXTENSIONS: [&str; 23] = [
    "png", "pfm", "jpg", "jpeg", "tif", "tiff", "bmp", "gif", "webp", "ppm", "pgm", "pnm", "exr", "hdr", "ply", "pcd",
    "obj", "xyz", "json", "csv", "npy", "txt", "npz",
];

fn check_output_kind(flag: &str, path: &Path) -> Result<()> {
    let Some((_, exts, what)) = OUTPUT_KINDS.iter().find(|(f, ..)| *f == flag) else { return Ok(()) };
    let Some(e) = path.extension().map(|e| e.to_string_lossy()) else { return Ok(()) };
    let says_another = FORMAT_EXTENSIONS.iter().any(|x| e.eq_ignore_ascii_case(x));
    if says_another && !exts.iter().any(|x| e.eq_ignore_ascii_case(x)) {
        return Err(Error::InvalidArgument(format!(
            "{flag} {}: writes {what}, so its name ends in .{}, not .{e}",
            path.display(),
            exts.join(" or .")
        )));
    }
    Ok(())
}

fn run(args: RunArgs) -> Result<()> {
    if args.left_dir.is_some() || args.right_dir.is_some() || args.out_dir.is_some() {
        return batch::run_batch(&args);
    }
    if args.skip_existing {
        return Err(Error::InvalidArgument(
            "--skip-existing is for batch runs (--left-dir, --right-dir, --out-dir)".into(),
        ));
    }
    let (Some(left), Some(right)) = (args.left.clone(), args.right.clone()) else {
        return Err(Error::InvalidArgument("run needs LEFT and RIGHT image paths; see fdscs run --help".into()));
    };
    let out = args.out.clone().ok_or_else(|| Error::InvalidArgument("run needs -o OUT.png".into()))?;
    let meta = single_run_file(&args.meta, "--meta", "OUT.json")?;
    let confidence = single_run_file(&args.confidence, "--confidence", "OUT.png")?;
    let outputs: Vec<(&str, PathBuf)> = [
        ("-o", Some(out.clone())),
        ("--pfm", args.pfm.clone()),
        ("--color", args.color.clone()),
        ("--depth", args.depth.clone()),
        ("--ply", args.ply.clone()),
        ("--meta", meta.clone()),
        ("--confidence", confidence.clone()),
    ]
    .into_iter()
    .filter_map(|(k, p)| p.map(|p| (k, p)))
    .collect();
    for (_, p) in &outputs {
        check_output(p)?;
    }
    let mut inputs: Vec<(&str, &Path)> = vec![("left image", &left), ("right image", &right)];
    if let Some(w) = args.engine.weights.as_deref() {
        inputs.push(("weights file", w));
    }
    if let Some(c) = args.calib.as_deref() {
        inputs.push(("calibration file", c));
    }
    let outs: Vec<(&str, &Path)> = outputs.iter().map(|(k, p)| (*k, p.as_path())).collect();
    fdscs::files::check_distinct(&inputs, &outs)?;
    // After the clobber check: an output over an input is the graver error to name.
    for (flag, p) in &outs {
        check_output_kind(flag, p)?;
    }
    let mut engine = engine(&args.engine, KernelsArg::Simd)?;
    let (l, r) = load_pair(&left, &right, engine.max_pixels())?;
    let camera = camera(&args, kitti_calib(&args)?, l.width, l.height)?;
    let (disp, rated) = infer(&mut engine, &args.outputs, confidence.is_some(), &l, &r)?;
    // The signal flags only once every input is read: until then a signal ends
    // the process at once (nothing is written, and a read that blocks, as of a
    // FIFO with no writer, stays killable); from here it lets the outputs finish.
    std::sync::LazyLock::force(&SIGNALS);
    let beyond = disp.iter().filter(|d| d.is_finite() && **d > 255.99).count();
    if beyond > 0 {
        eprintln!(
            "note: {beyond} pixels are beyond 255.99 px, the most a KITTI PNG holds; -o clamps them, --pfm keeps them"
        );
    }
    write_kitti_png(&out, &disp, l.width, l.height)?;
    if let Some(p) = &args.pfm {
        write_pfm(p, &disp, l.width, l.height)?;
    }
    if let Some(p) = &args.color {
        write_rgb_png(p, &color_image(&disp, None), l.width, l.height)?;
    }
    if let (Some(p), Some(c)) = (&confidence, &rated) {
        fdscs::io::write_confidence_png(p, c, l.width, l.height)?;
    }
    if let Some(p) = &meta {
        write_meta(p, &engine, &args.outputs, camera.as_ref(), l.width, l.height)?;
    }
    write_depth_outputs(&args, camera.as_ref(), &disp, &l)
}

/// The file of `--meta` / `--confidence` in a single run: the flag needs one.
fn single_run_file(flag: &Option<Option<PathBuf>>, name: &str, value: &str) -> Result<Option<PathBuf>> {
    match flag {
        Some(None) => Err(Error::InvalidArgument(format!(
            "{name} needs {value} in a single run (alone it is for batch runs, which name each pair's file)"
        ))),
        Some(Some(p)) => Ok(Some(p.clone())),
        None => Ok(None),
    }
}

/// Whether a batch run writes the output of `--meta` / `--confidence` (which then takes no file name).
fn batch_flag(flag: &Option<Option<PathBuf>>, name: &str, pattern: &str) -> Result<bool> {
    match flag {
        Some(Some(p)) => Err(Error::InvalidArgument(format!(
            "{name} {}: a batch run names each pair's file itself ({pattern}); give {name} alone",
            p.display()
        ))),
        Some(None) => Ok(true),
        None => Ok(false),
    }
}

fn write_meta(
    path: &Path,
    engine: &Engine,
    outputs: &OutputArgs,
    camera: Option<&Camera>,
    width: usize,
    height: usize,
) -> Result<()> {
    let mut info = engine.disparity_info(width, height, outputs.lr_check, outputs.scale());
    if let Some(c) = camera {
        info = info.with_camera(c);
    }
    fdscs::files::write_atomic(path, format!("{}\n", info.to_json()).as_bytes())
}

/// The disparity of a pair with the outputs asked for (`--lr-check`, …), and its confidence map when `rate`.
fn infer(
    engine: &mut Engine,
    outputs: &OutputArgs,
    rate: bool,
    l: &fdscs::io::RgbImage,
    r: &fdscs::io::RgbImage,
) -> Result<(Vec<f32>, Option<Vec<f32>>)> {
    let mut disp = vec![0.0; l.width * l.height];
    let mut confidence = rate.then(|| vec![0.0; l.width * l.height]);
    engine.run(&l.view(), &r.view(), outputs.outputs(&mut disp, confidence.as_deref_mut()))?;
    Ok((disp, confidence))
}

/// The camera of `--calib FILE` (KITTI), its file read (once a run: a batch shares it).
fn kitti_calib(args: &RunArgs) -> Result<Option<Camera>> {
    args.calib.as_deref().map(Camera::from_kitti_calib).transpose()
}

/// The camera for `--depth` / `--ply` / `--meta`: `calib` (from [`kitti_calib`])
/// or `--focal PX --baseline M` for an image of `width × height`.
fn camera(args: &RunArgs, calib: Option<Camera>, width: usize, height: usize) -> Result<Option<Camera>> {
    let wanted = args.depth.is_some() || args.ply.is_some();
    let camera = match (calib, args.focal, args.baseline) {
        (Some(calib), None, None) => Some(calib),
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

fn write_depth_outputs(
    args: &RunArgs,
    camera: Option<&Camera>,
    disp: &[f32],
    left: &fdscs::io::RgbImage,
) -> Result<()> {
    let Some(camera) = camera else { return Ok(()) };
    if let Some(p) = &args.depth {
        let depth = fdscs::depth::depth_map(disp, camera);
        if p.extension().is_some_and(|e| e.eq_ignore_ascii_case("pfm")) {
            write_pfm(p, &depth, left.width, left.height)?;
        } else {
            fdscs::depth::write_depth_png_mm(p, &depth, left.width, left.height)?;
        }
    }
    if let Some(p) = &args.ply {
        let max_depth = args.max_depth.unwrap_or(DEFAULT_MAX_DEPTH_M);
        let points = fdscs::depth::point_cloud(disp, &left.rgb, left.width, camera, max_depth);
        fdscs::depth::write_ply(p, &points, args.ply_ascii)?;
    }
    Ok(())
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

fn eval(args: EvalArgs) -> Result<()> {
    let dir = args.dir.clone();
    let samples = fdscs::eval::discover(&dir)?;
    if samples.is_empty() {
        return Err(Error::InvalidArgument(format!(
            "no stereo pairs with ground truth in {} (layouts: KITTI 2015, KITTI 2012, Middlebury, <scene>/left.png right.png disp.png)",
            dir.display()
        )));
    }
    // Scores never overwrite a dataset file or each other.
    let inputs: Vec<(&str, &Path)> = samples
        .iter()
        .flat_map(|s| [Some(&s.left), Some(&s.right), Some(&s.truth), s.noc.as_ref(), s.obj_map.as_ref()])
        .flatten()
        .map(|p| ("dataset file", p.as_path()))
        .collect();
    let outputs: Vec<(&str, &Path)> = [("--json", args.json.as_deref()), ("--csv", args.csv.as_deref())]
        .into_iter()
        .filter_map(|(k, p)| Some((k, p?)))
        .collect();
    fdscs::files::check_distinct(&inputs, &outputs)?;
    for (flag, p) in &outputs {
        check_output_kind(flag, p)?;
    }
    for dir in [&args.errors, &args.plots].into_iter().flatten() {
        fdscs::files::create_folder(dir)?;
    }
    let mut engine = engine(&args.engine, KernelsArg::Simd)?;
    let lr_check = args.lr_check.then(|| fdscs::LrCheck { threshold: args.lr_threshold.unwrap_or(1.0) as f32 });
    let mut sparsification = fdscs::eval::Sparsification::default();
    let mut checked = fdscs::eval::CheckedScores::default();
    let mut per_image_curves = Vec::new();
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
            let mut disp = vec![0.0; l.width * l.height];
            let mut confidence = args.confidence.then(|| vec![0.0; l.width * l.height]);
            let outputs =
                fdscs::Outputs { confidence: confidence.as_deref_mut(), ..fdscs::Outputs::disparity(&mut disp) };
            engine.run(&l.view(), &r.view(), outputs)?;
            let ms = start.elapsed().as_secs_f64() * 1e3;
            if let Some(c) = &confidence {
                let mut one = fdscs::eval::Sparsification::default();
                one.add(&disp, &truth.all, c);
                sparsification.merge(&one);
                per_image_curves.push((sample.name.clone(), one));
                if let Some(dir) = &args.plots {
                    let stem = sample.name.replace(['/', '\\'], "_");
                    fdscs::io::write_confidence_png(&dir.join(format!("{stem}_confidence.png")), c, l.width, l.height)?;
                }
            }
            if let Some(check) = lr_check {
                let mut with_check = vec![0.0; l.width * l.height];
                let outputs = fdscs::Outputs { lr_check: Some(check), ..fdscs::Outputs::disparity(&mut with_check) };
                engine.run(&l.view(), &r.view(), outputs)?;
                checked.add(&fdscs::eval::CheckedScores::of(&with_check, &disp, &truth.all));
            }
            if let Some(errors) = &args.errors {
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
    // No table or file of scores over no pixels: they would read as perfect.
    if rows.is_empty() {
        return Err(Error::InvalidArgument(format!("no sample could be evaluated ({skipped} skipped)")));
    }
    if total.all.pixels == 0 {
        return Err(Error::InvalidArgument(format!(
            "the ground truth of the {} samples evaluated has no valid pixel (0 or not finite everywhere)",
            rows.len()
        )));
    }
    let mean_ms = rows.iter().map(|r| r.2).sum::<f64>() / rows.len() as f64;
    report::print_eval_table(&rows, &total, mean_ms);
    if args.confidence {
        report::print_sparsification(&sparsification);
    }
    if args.lr_check {
        report::print_lr_check(&checked);
    }
    if let Some(dir) = &args.plots {
        plots::sparsification_png(&dir.join("sparsification.png"), &sparsification, &per_image_curves)?;
    }
    if let Some(p) = &args.json {
        let extra = report::extra_json(args.confidence.then_some(&sparsification), args.lr_check.then_some(&checked));
        write_text(p, &report::eval_json(&rows, &total, mean_ms, &extra))?;
    }
    if let Some(p) = &args.csv {
        write_text(p, &report::eval_csv(&rows, &total, mean_ms))?;
    }
    if skipped > 0 {
        return Err(Error::InvalidArgument(format!("{skipped} of {} samples skipped", samples.len())));
    }
    Ok(())
}

fn write_text(path: &Path, text: &str) -> Result<()> {
    fdscs::files::write_atomic(path, text.as_bytes())
}

/// Fixes glibc's mmap threshold at 128 KB (glibc only; nothing elsewhere).
/// glibc serves blocks under its mmap threshold from the heap, and raises the
/// threshold (up to 32 MB) whenever a larger mapped block is freed, as loading
/// the weights does: the frame's buffers then come from a heap holding the
/// loader's freed chunks, which stay resident (a few MB of peak RSS). A fixed
/// threshold gives every block of 128 KB or more a mapping of its own, unmapped
/// when freed. An embedder sets it for its own process (docs/embedding.md).
fn fixed_mmap_threshold() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: `mallopt` sets an allocator parameter; called first in `main`,
    // before any other thread exists.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 128 * 1024);
    }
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

/// Where a `bench --json` figure comes from: the CPU's model name (Linux's
/// `/proc/cpuinfo`; "unknown" elsewhere), the architecture, and the widest
/// vectors the build was compiled for (a native AVX-512 build and an
/// `x86-64-v3` one run different fp32 kernels on the same CPU).
fn machine_json() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines().find_map(|l| {
                l.split_once(':').filter(|(k, _)| k.trim() == "model name").map(|(_, v)| v.trim().to_string())
            })
        })
        .unwrap_or_else(|| "unknown".into());
    let cpu: String = cpu.chars().filter(|c| !c.is_control() && *c != '"' && *c != '\\').collect();
    let features = fdscs::cpu::BUILD_TARGET_FEATURES;
    let build = ["avx512f", "avx2", "neon"].into_iter().find(|f| features.contains(f)).unwrap_or("baseline");
    format!("\"cpu\":\"{cpu}\",\"arch\":\"{}\",\"build\":\"{build}\"", std::env::consts::ARCH)
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) }
}

fn bench(args: BenchArgs) -> Result<()> {
    let runs = args.runs as usize; // 1..=MAX_RUNS, checked by the parser
    let pair = match (&args.synthetic, &args.left, &args.right) {
        (Some(_), None, None) | (None, Some(_), Some(_)) => (args.left.clone(), args.right.clone()),
        _ => return Err(Error::InvalidArgument("bench needs LEFT and RIGHT image paths, or --synthetic WxH".into())),
    };
    let mut engine = engine(&args.engine, args.kernels)?;
    let (l, r) = match (args.synthetic, pair) {
        (Some(size), _) => synthetic_pair(size, engine.max_pixels())?,
        (None, (Some(left), Some(right))) => load_pair(&left, &right, engine.max_pixels())?,
        _ => unreachable!("checked above"),
    };
    let mut out = vec![0.0; l.width * l.height];
    let mut confidence = args.confidence.then(|| vec![0.0; l.width * l.height]);
    for _ in 0..2 {
        engine.run(&l.view(), &r.view(), args.outputs.outputs(&mut out, confidence.as_deref_mut()))?;
    }
    let mut frames = Vec::with_capacity(runs);
    // Per stage name (a name may occur several times a frame): summed time of each run.
    let mut stages: Vec<(&'static str, u64, Vec<f64>)> = Vec::new();
    for _ in 0..runs {
        let start = Instant::now();
        engine.run(&l.view(), &r.view(), args.outputs.outputs(&mut out, confidence.as_deref_mut()))?;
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
    if args.json {
        let layer_json: Vec<String> = layers
            .iter()
            .map(|(n, ms, g)| format!("{{\"name\":\"{n}\",\"ms\":{ms:.4},\"gmacs_per_s\":{g:.3}}}"))
            .collect();
        out!(
            "{{\"width\":{},\"height\":{},\"median_ms\":{med:.3},\"min_ms\":{min:.3},\"max_ms\":{max:.3},\"runs\":{runs},\"threads\":{},\"isa\":\"{}\",\"precision\":\"{}\",\"peak_rss_mb\":{rss:.1},{},\"layers\":[{}]}}",
            l.width,
            l.height,
            engine.threads(),
            engine.tier(),
            engine.precision().name(),
            machine_json(),
            layer_json.join(",")
        );
    } else {
        out!(
            "{}x{}, {} threads, {} tier, {runs} runs: median {med:.1} ms (min {min:.1}, max {max:.1}), peak RSS {rss:.1} MB",
            l.width,
            l.height,
            engine.threads(),
            engine.tier()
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
fn synthetic_pair(
    (width, height): (usize, usize),
    max_pixels: usize,
) -> Result<(fdscs::io::RgbImage, fdscs::io::RgbImage)> {
    if width.saturating_mul(height) > max_pixels {
        return Err(Error::ImageTooLarge { width, height, limit: max_pixels });
    }
    let scene = fdscs::scene::render(width, height, &fdscs::scene::demo_layers(width, height));
    let image = |rgb| fdscs::io::RgbImage { width, height, rgb, notices: Vec::new() };
    Ok((image(scene.left), image(scene.right)))
}

fn fetch(args: FetchArgs) -> Result<()> {
    let dest = args.to.unwrap_or_else(fdscs::default_weights_path);
    check_output_kind("--to", &dest)?;
    // Only a weights file (or an empty one) is replaced: `--to README.md` or a
    // device (rename(2) would replace its node) is left alone.
    if dest.exists() && !replaceable_weights(&dest) {
        return Err(Error::InvalidArgument(format!(
            "{}: exists and is not an .npz archive; not replaced (remove it or give another --to)",
            dest.display()
        )));
    }
    if dest.exists() && !args.force {
        let bytes = fdscs::files::read_bounded(&dest, fdscs::weights::MAX_WEIGHTS_FILE_BYTES)?;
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

/// A regular file named `.npz` that is empty or starts as a zip archive does.
fn replaceable_weights(path: &Path) -> bool {
    let named = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("npz"));
    named && fdscs::files::head(path, 4).is_some_and(|h| h.is_empty() || h.starts_with(b"PK"))
}

/// The file that marks a folder as a demo's own: a later demo may write over it.
const DEMO_MARK: &str = ".fdscs-demo";

/// `--out` is new, empty, or a demo's: the demo writes `left.png`, `right.png`
/// and five more, which in a folder of the user's would be their files.
fn check_demo_folder(dir: &Path) -> Result<()> {
    if !dir.is_dir() || dir.join(DEMO_MARK).is_file() {
        return Ok(());
    }
    let entries = std::fs::read_dir(dir).map_err(|e| Error::Io { path: dir.to_path_buf(), source: e })?;
    match entries.filter_map(|e| e.ok()).next() {
        Some(e) => Err(Error::InvalidArgument(format!(
            "--out {}: holds files no demo wrote ({}, …); give a new or empty folder",
            dir.display(),
            e.file_name().to_string_lossy()
        ))),
        None => Ok(()),
    }
}

fn demo(args: DemoArgs) -> Result<()> {
    let out_dir = args.out.clone();
    let explicit = args.weights.clone();
    check_demo_folder(&out_dir)?;
    if fdscs::locate_weights(explicit.as_deref()).is_err() {
        if args.offline || explicit.is_some() {
            fdscs::locate_weights(explicit.as_deref())?;
        }
        let dest = fdscs::default_weights_path();
        eprintln!("weights not found; fetching them first (use --offline to refuse)");
        fdscs::fetch::fetch_weights(&fdscs::fetch::weights_url(), &dest, fdscs::WEIGHTS_SHA256, true)?;
    }
    fdscs::files::create_folder(&out_dir)?;
    fdscs::files::write_atomic(
        &out_dir.join(DEMO_MARK),
        b"written by fdscs demo: a later demo writes over this folder\n",
    )?;
    let engine_args = EngineArgs {
        verbose: false,
        weights: args.weights,
        threads: args.threads,
        max_pixels: None,
        backend: BackendArg::Cpu,
        precision: PrecisionArg::Exact,
    };
    let mut engine = engine(&engine_args, KernelsArg::Simd)?;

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
