//! Files, as a user meets them: reads bounded by the bytes really read, no
//! output over an input, atomic writes (and what is written in place),
//! SIGINT/SIGTERM in a batch, errors that name their file.

mod common;

use common::*;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// Runs with a deadline: a read that never ends must not hang the test run.
fn output_within(mut c: Command, limit: Duration) -> Output {
    let mut child = c.stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > limit {
            let _ = child.kill();
            panic!("still running after {limit:?}: an unbounded read");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().unwrap()
}

fn no_temp_files(dir: &Path) {
    let left: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(fdscs::files::TEMP_MARKER))
        .collect();
    assert!(left.is_empty(), "temporary files left behind: {left:?}");
}

#[test]
fn a_device_with_no_end_is_refused_after_a_bounded_read() {
    let Some(case) = golden_case("min_32x32") else { return };
    let Some(w) = weights_path() else { return };
    let dir = temp_dir("zero");
    let (l, r) = (case.join("left.png"), case.join("right.png"));
    let mut c = fdscs();
    c.arg("run").arg(&l).arg(&r).arg("-o").arg(dir.join("o.png")).args(["--weights", "/dev/zero"]);
    assert_fails_with(&output_within(c, Duration::from_secs(60)), "/dev/zero: more than 67108864 bytes");
    for (left, right) in [(Path::new("/dev/zero"), r.as_path()), (l.as_path(), Path::new("/dev/urandom"))] {
        let mut c = fdscs();
        c.arg("run").arg(left).arg(right).arg("-o").arg(dir.join("o.png")).arg("--weights").arg(&w);
        assert_fails_with(&output_within(c, Duration::from_secs(60)), "more than");
    }
    let mut c = fdscs();
    c.arg("run").arg(&l).arg(&r).arg("-o").arg(dir.join("o.png")).arg("--weights").arg(&w);
    c.args(["--depth", "d.png", "--calib", "/dev/zero"]);
    assert_fails_with(&output_within(c, Duration::from_secs(60)), "/dev/zero: more than 1048576 bytes");
    // The library's reader, too.
    let e = fdscs::Model::load("/dev/zero").unwrap_err();
    assert!(matches!(e, fdscs::Error::FileTooLarge { .. }), "{e}");
    assert!(!dir.join("o.png").exists());
}

#[test]
fn an_output_that_is_an_input_or_another_output_is_refused_before_any_work() {
    let Some(case) = golden_case("min_32x32") else { return };
    let Some(w) = weights_path() else { return };
    let dir = temp_dir("clobber");
    let (l, r) = (dir.join("l.png"), dir.join("r.png"));
    std::fs::copy(case.join("left.png"), &l).unwrap();
    std::fs::copy(case.join("right.png"), &r).unwrap();
    let before = (std::fs::read(&l).unwrap(), std::fs::read(&r).unwrap());
    std::fs::hard_link(&l, dir.join("hard.png")).unwrap();
    std::os::unix::fs::symlink(&r, dir.join("soft.png")).unwrap();
    let run = |extra: &[&str]| {
        fdscs().current_dir(&dir).args(["run", "l.png", "r.png"]).args(extra).arg("--weights").arg(&w).output().unwrap()
    };
    assert_fails_with(&run(&["-o", "l.png"]), "-o l.png is the left image l.png");
    assert_fails_with(&run(&["-o", "o.png", "--pfm", "r.png"]), "--pfm r.png is the right image r.png");
    assert_fails_with(&run(&["-o", "./l.png"]), "is the left image");
    assert_fails_with(&run(&["-o", "hard.png"]), "is the left image");
    assert_fails_with(&run(&["-o", "soft.png"]), "is the right image");
    assert_fails_with(&run(&["-o", "o.png", "--color", "o.png"]), "--color and -o name the same file");
    std::fs::copy(&w, dir.join("w.npz")).unwrap();
    let o = fdscs()
        .current_dir(&dir)
        .args(["run", "l.png", "r.png", "-o", "w.npz", "--weights", "w.npz"])
        .output()
        .unwrap();
    assert_fails_with(&o, "-o w.npz is the weights file w.npz");
    assert_eq!((std::fs::read(&l).unwrap(), std::fs::read(&r).unwrap()), before, "an input was written");
    // A batch whose output folder is an input folder.
    let o = fdscs()
        .current_dir(&dir)
        .args(["run", "--left-dir", ".", "--right-dir", ".", "--out-dir", "./"])
        .arg("--weights")
        .arg(&w)
        .output()
        .unwrap();
    assert_fails_with(&o, "is the --left-dir");
    // Non-regular files may be named twice (both written in place).
    let ok = run(&["-o", "/dev/null", "--pfm", "/dev/null"]);
    assert!(ok.status.success(), "{}", stderr(&ok));
}

#[test]
fn writes_are_atomic_and_special_files_are_written_in_place() {
    let Some(case) = golden_case("min_32x32") else { return };
    let Some(w) = weights_path() else { return };
    let dir = temp_dir("atomic");
    let (l, r) = (case.join("left.png"), case.join("right.png"));
    let run = |extra: &[&str]| {
        fdscs().current_dir(&dir).arg("run").arg(&l).arg(&r).args(extra).arg("--weights").arg(&w).output().unwrap()
    };
    // Overwriting an existing output replaces it whole (a new inode, never a truncated old one).
    std::fs::write(dir.join("o.pfm"), b"old contents").unwrap();
    let o = run(&["-o", "o.png", "--pfm", "o.pfm"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let (disp, w32, h32) = fdscs::io::read_pfm(&dir.join("o.pfm")).unwrap();
    assert_eq!((w32, h32, disp.len()), (32, 32, 1024));
    no_temp_files(&dir);
    // A link to a regular file stays a link; the file it names gets the output.
    std::fs::write(dir.join("target.pfm"), b"x").unwrap();
    std::os::unix::fs::symlink("target.pfm", dir.join("link.pfm")).unwrap();
    let o = run(&["-o", "o.png", "--pfm", "link.pfm"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(std::fs::symlink_metadata(dir.join("link.pfm")).unwrap().file_type().is_symlink());
    assert_eq!(std::fs::read(dir.join("target.pfm")).unwrap(), std::fs::read(dir.join("o.pfm")).unwrap());
    // A FIFO is written through, not replaced.
    let fifo_pfm = dir.join("fifo.pfm");
    make_fifo(&fifo_pfm);
    let reader = {
        let fifo_pfm = fifo_pfm.clone();
        std::thread::spawn(move || std::fs::read(fifo_pfm).unwrap())
    };
    let o = run(&["-o", "o.png", "--pfm", "fifo.pfm"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(reader.join().unwrap(), std::fs::read(dir.join("o.pfm")).unwrap(), "the FIFO's reader got the PFM");
    assert!(std::fs::symlink_metadata(&fifo_pfm).unwrap().file_type().is_fifo_like());
    // /dev/stdout: the PFM reaches the pipe.
    let o = run(&["-o", "o.png", "--pfm", "/dev/stdout"]);
    assert!(o.status.success() && o.stdout.starts_with(b"Pf\n32 32\n"), "{}", stderr(&o));
    no_temp_files(&dir);
}

trait FifoLike {
    fn is_fifo_like(&self) -> bool;
}
impl FifoLike for std::fs::FileType {
    fn is_fifo_like(&self) -> bool {
        use std::os::unix::fs::FileTypeExt;
        self.is_fifo()
    }
}

/// A batch of `n` copies of a KITTI crop, for the signal tests.
fn batch_folder(tag: &str, n: usize) -> Option<(PathBuf, PathBuf, PathBuf, PathBuf)> {
    let kitti = require(shared_dir().join("data/kitti2015/000000"))?;
    let dir = temp_dir(tag);
    let (ld, rd, od) = (dir.join("L"), dir.join("R"), dir.join("O"));
    for d in [&ld, &rd, &od] {
        std::fs::create_dir_all(d).unwrap();
    }
    for (side, folder) in [("left", &ld), ("right", &rd)] {
        let img = image::open(kitti.join(format!("{side}.png"))).unwrap().to_rgb8();
        let crop = image::imageops::crop_imm(&img, 0, 0, 480, 240).to_image();
        for i in 0..n {
            crop.save(folder.join(format!("{i:03}.png"))).unwrap();
        }
    }
    Some((dir, ld, rd, od))
}

fn signal_stops_a_batch_cleanly(signal: &str, status: i32) {
    let Some(w) = weights_path() else { return };
    let Some((_dir, ld, rd, od)) = batch_folder(&format!("signal-{signal}"), 12) else { return };
    let batch = |extra: &str| {
        let mut c = fdscs();
        c.args(["run", extra, "--left-dir"]).arg(&ld).arg("--right-dir").arg(&rd).arg("--out-dir").arg(&od);
        c.arg("--weights").arg(&w);
        c
    };
    let mut child = batch("--threads=1").stderr(Stdio::piped()).spawn().unwrap();
    let start = Instant::now();
    while !od.join("000_color.png").exists() {
        assert!(start.elapsed() < Duration::from_secs(120), "no output after two minutes");
        assert!(child.try_wait().unwrap().is_none(), "the batch ended before it was signalled");
        std::thread::sleep(Duration::from_millis(2));
    }
    let kill = Command::new("kill").arg(format!("-{signal}")).arg(child.id().to_string()).status().unwrap();
    assert!(kill.success());
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(status), "{}", stderr(&o));
    assert!(stderr(&o).contains("rerun with --skip-existing"), "{}", stderr(&o));
    no_temp_files(&od);
    // Every output there is whole, and pairs are either complete or absent.
    let written: Vec<PathBuf> = std::fs::read_dir(&od).unwrap().map(|e| e.unwrap().path()).collect();
    assert!(written.len().is_multiple_of(3) && written.len() < 36, "{} outputs", written.len());
    for p in written.iter().filter(|p| p.extension().is_some_and(|e| e == "pfm")) {
        let (d, w, h) = fdscs::io::read_pfm(p).unwrap();
        assert_eq!((w, h, d.len()), (480, 240, 480 * 240), "{}", p.display());
    }
    // A rerun finishes the folder, skipping what is done.
    let o = batch("--skip-existing").output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let done = written.len() / 3;
    assert!(stderr(&o).contains(&format!("{} pairs written", 12 - done)), "{}", stderr(&o));
    assert!(stderr(&o).contains(&format!("{done} already done")), "{}", stderr(&o));
    assert_eq!(std::fs::read_dir(&od).unwrap().count(), 36);
}

#[test]
fn sigint_stops_a_batch_after_the_current_pair() {
    signal_stops_a_batch_cleanly("INT", 130);
}

#[test]
fn sigterm_stops_a_batch_after_the_current_pair() {
    signal_stops_a_batch_cleanly("TERM", 143);
}

#[test]
fn errors_about_a_file_name_it() {
    let Some(case) = golden_case("min_32x32") else { return };
    let Some(w) = weights_path() else { return };
    let dir = temp_dir("names");
    // Weights with a NaN: the message names the file and the tensor.
    let mut bytes = std::fs::read(&w).unwrap();
    let model = fdscs::Model::load(&w).unwrap();
    drop(model);
    let nan = f32::NAN.to_le_bytes();
    // The first stored entry's data starts after its local header and the .npy header.
    let name_len = u16::from_le_bytes([bytes[26], bytes[27]]) as usize;
    let extra = u16::from_le_bytes([bytes[28], bytes[29]]) as usize;
    let npy = 30 + name_len + extra;
    let header_len = u16::from_le_bytes([bytes[npy + 8], bytes[npy + 9]]) as usize;
    let data = npy + 10 + header_len;
    bytes[data..data + 4].copy_from_slice(&nan);
    let bad = dir.join("nan.npz");
    std::fs::write(&bad, &bytes).unwrap();
    let e = fdscs::Model::load(&bad).unwrap_err();
    let text = e.to_string();
    assert!(text.starts_with(&format!("{}: ", bad.display())), "{text}");
    assert!(text.contains("non-finite") || text.contains("CRC"), "{text}");
    // A pair the network cannot take names both images.
    let small = dir.join("small.png");
    image::RgbImage::new(20, 20).save(&small).unwrap();
    let run = |left: &Path, right: &Path| {
        fdscs().arg("run").arg(left).arg(right).arg("-o").arg(dir.join("o.png")).arg("--weights").arg(&w).output()
    };
    assert_fails_with(
        &run(&small, &small).unwrap(),
        &format!("{} and {}: image is 20x20", small.display(), small.display()),
    );
    let o = run(&case.join("left.png"), &small).unwrap();
    assert_fails_with(&o, "small.png: left image is 32x32 but right image is 20x20");
}

#[test]
fn an_output_name_with_another_format_s_extension_is_refused() {
    let Some(case) = golden_case("min_32x32") else { return };
    let Some(w) = weights_path() else { return };
    let dir = temp_dir("kinds");
    let (l, r) = (case.join("left.png"), case.join("right.png"));
    let at = |name: &str| dir.join(name).to_string_lossy().into_owned();
    let run = |extra: &[String]| {
        let mut c = fdscs();
        c.arg("run").arg(&l).arg(&r).arg("--weights").arg(&w).args(extra);
        c.output().unwrap()
    };
    let camera = ["--focal", "700", "--baseline", "0.5"].map(String::from);
    let cases: [(Vec<String>, &str); 6] = [
        (vec!["-o".into(), at("d.jpg")], "d.jpg: writes a KITTI 16-bit PNG, so its name ends in .png, not .jpg"),
        (vec!["-o".into(), at("d.png"), "--pfm".into(), at("d.png.txt")], "--pfm"),
        (vec!["-o".into(), at("d.png"), "--color".into(), at("c.jpeg")], "--color"),
        (
            [vec!["-o".into(), at("d.png"), "--depth".into(), at("z.jpg")], camera.to_vec()].concat(),
            "ends in .png or .pfm, not .jpg",
        ),
        ([vec!["-o".into(), at("d.png"), "--ply".into(), at("p.xyz")], camera.to_vec()].concat(), "--ply"),
        (vec!["-o".into(), at("d.png"), "--meta".into(), at("m.txt")], "--meta"),
    ];
    for (extra, needle) in &cases {
        assert_fails_with(&run(extra), needle);
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 0, "{extra:?}: a refused run wrote a file");
    }
    // The extension in any case, and `--depth`'s format follows it.
    let o = run(&[vec!["-o".into(), at("D.PNG"), "--depth".into(), at("Z.PFM")], camera.to_vec()].concat());
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(std::fs::read(dir.join("Z.PFM")).unwrap().starts_with(b"Pf\n"), "--depth Z.PFM is a PFM");
    assert!(std::fs::read(dir.join("D.PNG")).unwrap().starts_with(b"\x89PNG"));
    // A name without an extension (a device, a FIFO, a bare name), or with one
    // that names no format, gets the flag's format.
    for name in ["disparity", "d.png.part"] {
        let o = run(&["-o".into(), at(name)]);
        assert!(o.status.success(), "{}", stderr(&o));
        assert!(std::fs::read(dir.join(name)).unwrap().starts_with(b"\x89PNG"), "{name}");
    }
    // eval's score files, the same way.
    let Some(data) = require(shared_dir().join("data/middlebury2001")) else { return };
    for (flag, name, needle) in [("--json", "s.csv", "--json"), ("--csv", "s.json", "so its name ends in .csv")] {
        let o = fdscs().arg("eval").arg(&data).arg(flag).arg(at(name)).arg("--weights").arg(&w).output().unwrap();
        assert_fails_with(&o, needle);
        assert!(!dir.join(name).exists());
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Starts `c`, checks that it is still running (blocked) after a moment,
/// sends it SIGTERM and returns how it ended, within ten seconds.
fn terminated_while_blocked(mut c: Command) -> std::process::ExitStatus {
    let mut child = c.stdout(Stdio::null()).stderr(Stdio::piped()).spawn().unwrap();
    std::thread::sleep(Duration::from_millis(700));
    assert!(child.try_wait().unwrap().is_none(), "ended before it was signalled: it did not block");
    assert!(Command::new("kill").arg("-TERM").arg(child.id().to_string()).status().unwrap().success());
    let start = Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status;
        }
        if start.elapsed() > Duration::from_secs(10) {
            let _ = child.kill();
            panic!("SIGTERM did not end a run blocked on an input");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn an_input_that_blocks_stays_killable_and_a_batch_skips_a_right_fifo() {
    use std::os::unix::process::ExitStatusExt;
    let Some(case) = golden_case("min_32x32") else { return };
    let Some(w) = weights_path() else { return };
    let dir = temp_dir("fifo");
    let (l, r, pipe) = (case.join("left.png"), case.join("right.png"), dir.join("pipe"));
    make_fifo(&pipe);
    // A single run blocked on an image, the weights or the calibration.
    let single = |left: &Path, weights: &Path, calib: Option<&Path>| {
        let mut c = fdscs();
        c.arg("run").arg(left).arg(&r).arg("-o").arg(dir.join("o.png")).arg("--weights").arg(weights);
        if let Some(calib) = calib {
            c.arg("--depth").arg(dir.join("d.png")).arg("--calib").arg(calib);
        }
        c
    };
    for c in [single(&pipe, &w, None), single(&l, &pipe, None), single(&l, &w, Some(&pipe))] {
        assert_eq!(terminated_while_blocked(c).signal(), Some(15), "ended by SIGTERM itself");
        assert!(!dir.join("o.png").exists() && !dir.join("d.png").exists());
        no_temp_files(&dir);
    }
    // A batch blocked on its weights.
    let (ld, rd, od) = (dir.join("L"), dir.join("R"), dir.join("O"));
    for d in [&ld, &rd, &od] {
        std::fs::create_dir_all(d).unwrap();
    }
    let batch = |weights: &Path| {
        let mut c = fdscs();
        c.arg("run").arg("--left-dir").arg(&ld).arg("--right-dir").arg(&rd).arg("--out-dir").arg(&od);
        c.arg("--weights").arg(weights);
        c
    };
    for name in ["a.png", "b.png"] {
        std::fs::copy(&l, ld.join(name)).unwrap();
    }
    std::fs::copy(&r, rd.join("a.png")).unwrap();
    make_fifo(&rd.join("b.png"));
    assert_eq!(terminated_while_blocked(batch(&pipe)).signal(), Some(15));
    // A FIFO as a right image is skipped, not opened: the batch ends by itself.
    let o = output_within(batch(&w), Duration::from_secs(60));
    let err = stderr(&o);
    assert!(!o.status.success(), "{err}");
    assert!(
        err.contains("1 pairs written") && err.contains("b.png: the right image of that name is not a regular file")
    );
    assert!(od.join("a.png").is_file() && !od.join("b.png").exists(), "{err}");
}

#[test]
fn a_batch_reads_its_calibration_once() {
    let Some(case) = golden_case("min_32x32") else { return };
    let Some(w) = weights_path() else { return };
    let dir = temp_dir("calib-once");
    let (ld, rd, od, pipe) = (dir.join("L"), dir.join("R"), dir.join("O"), dir.join("calib"));
    for d in [&ld, &rd, &od] {
        std::fs::create_dir_all(d).unwrap();
    }
    for name in ["a.png", "b.png", "c.png"] {
        std::fs::copy(case.join("left.png"), ld.join(name)).unwrap();
        std::fs::copy(case.join("right.png"), rd.join(name)).unwrap();
    }
    // Through a FIFO, which holds the text only for its first reader.
    make_fifo(&pipe);
    let row = |k: &str, t: f64| format!("{k}: 721.5 0 16.0 {t} 0 721.5 16.0 0 0 0 1 0\n");
    let text = format!("calib_time: x\n{}{}", row("P_rect_02", 44.9), row("P_rect_03", -339.5));
    let writer = {
        let pipe = pipe.clone();
        // Its error (a reader gone) shows as the run's own failure below.
        std::thread::spawn(move || {
            let _ = std::fs::write(pipe, text);
        })
    };
    let mut c = fdscs();
    c.arg("run").arg("--left-dir").arg(&ld).arg("--right-dir").arg(&rd).arg("--out-dir").arg(&od);
    c.arg("--weights").arg(&w).arg("--meta").arg("--calib").arg(&pipe);
    let o = output_within(c, Duration::from_secs(60));
    if !writer.is_finished() {
        // The run ended without opening the calibration: a reader that does not
        // block lets the writer finish.
        use std::os::unix::fs::OpenOptionsExt;
        let _ = std::fs::OpenOptions::new().read(true).custom_flags(libc::O_NONBLOCK).open(&pipe);
    }
    writer.join().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    for name in ["a", "b", "c"] {
        let meta = std::fs::read_to_string(od.join(format!("{name}.json"))).unwrap();
        assert!(meta.contains("\"f\": 721.5") || meta.contains("\"f\":721.5"), "{name}.json: {meta}");
    }
}

#[test]
fn an_output_folder_that_is_a_file_is_named_and_left_alone() {
    let Some(w) = weights_path() else { return };
    let Some(kitti) = require(shared_dir().join("data/kitti2015")) else { return };
    let dir = temp_dir("folder-is-file");
    let file = dir.join("f");
    std::fs::write(&file, b"keep").unwrap();
    let demo = |out: &Path| {
        let mut c = fdscs();
        c.args(["demo", "--offline", "--out"]).arg(out).arg("--weights").arg(&w);
        c.output().unwrap()
    };
    assert_fails_with(&demo(&file), &format!("{}: exists and is not a folder", file.display()));
    let below = file.join("sub");
    assert_fails_with(&demo(&below), &format!("{}: {} is not a folder", below.display(), file.display()));
    let mut c = fdscs();
    c.arg("eval").arg(&kitti).arg("--errors").arg(&file).arg("--weights").arg(&w);
    assert_fails_with(&c.output().unwrap(), "exists and is not a folder");
    assert_eq!(std::fs::read(&file).unwrap(), b"keep");
}
