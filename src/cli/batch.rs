//! `run --left-dir L --right-dir R --out-dir O`: a folder of pairs through one engine.

use super::{
    KernelsArg, RunArgs, SIGNALS, batch_flag, camera, color_image, engine, infer, kitti_calib, load_pair, progress_bar,
    write_kitti_png, write_meta, write_pfm, write_rgb_png,
};
use fdscs::{Error, Result};
use std::path::{Path, PathBuf};

/// `run --left-dir L --right-dir R --out-dir O`: every left image with a right
/// image of the same name, in name order, through one engine. Writes
/// `O/<stem>.png` (KITTI 16-bit), `O/<stem>.pfm` and `O/<stem>_color.png`
/// (atomically); a bad pair is reported and skipped, and the exit status is
/// non-zero if any was. SIGINT/SIGTERM stop it after the current pair;
/// `--skip-existing` then lets a rerun finish the folder.
pub fn run_batch(args: &RunArgs) -> Result<()> {
    let need = |p: &Option<PathBuf>, name: &str| {
        p.clone().ok_or_else(|| {
            Error::InvalidArgument(format!("batch runs need --left-dir, --right-dir and --out-dir ({name} missing)"))
        })
    };
    let (left_dir, right_dir, out_dir) =
        (need(&args.left_dir, "--left-dir")?, need(&args.right_dir, "--right-dir")?, need(&args.out_dir, "--out-dir")?);
    // A single run's files have no place in a batch: say so rather than drop them.
    let single = [
        ("LEFT", args.left.is_some()),
        ("RIGHT", args.right.is_some()),
        ("-o", args.out.is_some()),
        ("--pfm", args.pfm.is_some()),
        ("--color", args.color.is_some()),
        ("--depth", args.depth.is_some()),
        ("--ply", args.ply.is_some()),
        ("--ply-ascii", args.ply_ascii),
        ("--max-depth", args.max_depth.is_some()),
    ];
    let given: Vec<&str> = single.iter().filter(|(_, on)| *on).map(|(name, _)| *name).collect();
    if !given.is_empty() {
        return Err(Error::InvalidArgument(format!(
            "{} {} for a single run; a batch writes O/<name>.png, .pfm and _color.png (.json with --meta, \
             _confidence.png with --confidence)",
            given.join(", "),
            if given.len() == 1 { "is" } else { "are" }
        )));
    }
    let meta = batch_flag(&args.meta, "--meta", "O/<name>.json")?;
    let rate = batch_flag(&args.confidence, "--confidence", "O/<name>_confidence.png")?;
    if !out_dir.is_dir() {
        return Err(Error::ImageEncode { path: out_dir, reason: "output folder does not exist".into() });
    }
    let canonical = |p: &Path| std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf());
    for (what, dir) in [("--left-dir", &left_dir), ("--right-dir", &right_dir)] {
        if canonical(dir) == canonical(&out_dir) {
            return Err(Error::InvalidArgument(format!(
                "--out-dir {} is the {what}; outputs could overwrite inputs, give another folder",
                out_dir.display()
            )));
        }
    }
    let mut lefts: Vec<PathBuf> = std::fs::read_dir(&left_dir)
        .map_err(|e| Error::Io { path: left_dir.clone(), source: e })?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file())
        .collect();
    lefts.sort();
    let mut engine = engine(&args.engine, KernelsArg::Simd)?;
    let calib = if meta { kitti_calib(args)? } else { None };
    // After the weights and calibration are read (a signal until then ends the
    // process at once); each pair's images are regular files, as below.
    std::sync::LazyLock::force(&SIGNALS);
    let bar = progress_bar(lefts.len() as u64);
    let (mut skipped, mut done, mut existing) = (Vec::new(), 0, 0);
    let mut claimed: std::collections::HashMap<PathBuf, PathBuf> = std::collections::HashMap::new();
    for left in &lefts {
        if SIGNALS.interrupted() {
            break;
        }
        bar.inc(1);
        let Some(name) = left.file_name() else { continue };
        let right = right_dir.join(name);
        let stem = left.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        let mut outs = vec![
            out_dir.join(format!("{stem}.png")),
            out_dir.join(format!("{stem}.pfm")),
            out_dir.join(format!("{stem}_color.png")),
        ];
        let meta_path = meta.then(|| out_dir.join(format!("{stem}.json")));
        let confidence_path = rate.then(|| out_dir.join(format!("{stem}_confidence.png")));
        outs.extend(meta_path.iter().chain(&confidence_path).cloned());
        // Before --skip-existing: `a.png` after `a.jpg` (or `a_color.png` beside
        // `a.png`) would overwrite, or count as done, the outputs of another
        // pair. Every pair of a right image and a left that starts as an image
        // claims its names, in name order, whatever becomes of it, so a rerun
        // sees the same owners (`a.json` beside `a.png` claims nothing).
        if let Some((out, owner)) = outs.iter().find_map(|o| claimed.get(o).map(|l| (o, l))) {
            let owner = owner.file_name().unwrap_or_default().to_string_lossy();
            skipped.push(format!("{}: its output {} is {owner}'s too; rename one", left.display(), out.display()));
            continue;
        }
        let pair = right.is_file() && starts_as_image(left);
        if pair {
            claimed.extend(outs.iter().map(|o| (o.clone(), left.clone())));
        }
        if args.skip_existing && pair && outs.iter().all(|p| p.is_file()) {
            existing += 1;
            continue;
        }
        let result = (|| -> Result<()> {
            if !right.exists() {
                return Err(Error::InvalidArgument("no right image of that name".into()));
            }
            if !right.is_file() {
                // As the left images: a FIFO could block the batch past its signals.
                return Err(Error::InvalidArgument("the right image of that name is not a regular file".into()));
            }
            let named: Vec<(&str, &Path)> = outs.iter().map(|p| ("output", p.as_path())).collect();
            fdscs::files::check_distinct(&[("left image", left), ("right image", &right)], &named)?;
            let (l, r) = load_pair(left, &right, engine.max_pixels())?;
            let (disp, rated) = infer(&mut engine, &args.outputs, rate, &l, &r)?;
            write_kitti_png(&outs[0], &disp, l.width, l.height)?;
            write_pfm(&outs[1], &disp, l.width, l.height)?;
            write_rgb_png(&outs[2], &color_image(&disp, None), l.width, l.height)?;
            if let (Some(p), Some(c)) = (&confidence_path, &rated) {
                fdscs::io::write_confidence_png(p, c, l.width, l.height)?;
            }
            match &meta_path {
                Some(p) => {
                    let camera = camera(args, calib, l.width, l.height)?;
                    write_meta(p, &engine, &args.outputs, camera.as_ref(), l.width, l.height)
                }
                None => Ok(()),
            }
        })();
        match result {
            Ok(()) => done += 1,
            Err(e) => skipped.push(format!("{}: {e}", left.display())),
        }
    }
    bar.finish_and_clear();
    let already = if existing > 0 { format!(", {existing} already done") } else { String::new() };
    eprintln!("{done} pairs written to {}{already}, {} skipped", out_dir.display(), skipped.len());
    for s in &skipped {
        eprintln!("skipped {s}");
    }
    if SIGNALS.interrupted() {
        eprintln!("note: interrupted; rerun with --skip-existing to finish the folder");
    }
    if skipped.is_empty() {
        Ok(())
    } else {
        Err(Error::InvalidArgument(format!("{} of {} pairs skipped", skipped.len(), lefts.len())))
    }
}

/// Whether a regular file starts as a PNG or a JPEG does (the images a pair
/// takes; the decoder says more of a file that does).
fn starts_as_image(path: &Path) -> bool {
    fdscs::files::head(path, 16)
        .is_some_and(|h| matches!(image::guess_format(&h), Ok(image::ImageFormat::Png | image::ImageFormat::Jpeg)))
}
