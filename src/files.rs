//! Every file the engine reads or writes goes through here.
//!
//! Reads are bounded by the bytes actually read, never by the size a file's
//! metadata claims (a device or a FIFO has none: `--weights /dev/zero` must
//! fail, not fill memory). Writes are atomic: a temporary file in the same
//! folder, renamed into place, so a run killed while writing leaves the old
//! file or the new one, never a truncated one — except that an existing output
//! that is not a regular file (`/dev/stdout`, a FIFO, a device, a link to one)
//! is written in place and never replaced.

use crate::error::{Error, Result};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// Largest calibration or text file read (KITTI's calib_cam_to_cam.txt is 5 kB).
pub const MAX_TEXT_FILE_BYTES: u64 = 1 << 20;

/// Bytes an image file of at most `max_pixels` pixels may take: 16-bit RGBA
/// stored uncompressed (8 bytes a pixel) plus room for headers and metadata.
pub fn max_image_file_bytes(max_pixels: usize) -> u64 {
    (max_pixels as u64).saturating_mul(8).saturating_add(16 << 20)
}

fn io_err(path: &Path, source: std::io::Error) -> Error {
    Error::Io { path: path.to_path_buf(), source }
}

/// Reads at most `limit` bytes of `path`; a file with more is
/// [`Error::FileTooLarge`], found without reading past `limit + 1` bytes.
pub fn read_bounded(path: &Path, limit: u64) -> Result<Vec<u8>> {
    if path.is_dir() {
        return Err(io_err(path, std::io::Error::other("is a directory, not a file")));
    }
    let file = std::fs::File::open(path).map_err(|e| io_err(path, e))?;
    let mut bytes = Vec::new();
    file.take(limit.saturating_add(1)).read_to_end(&mut bytes).map_err(|e| io_err(path, e))?;
    if bytes.len() as u64 > limit {
        return Err(Error::FileTooLarge { path: path.to_path_buf(), limit });
    }
    Ok(bytes)
}

/// The first `n` bytes of a regular file (fewer if it is shorter); `None` for
/// anything else, which is not opened (a FIFO's open would block).
pub fn head(path: &Path, n: u64) -> Option<Vec<u8>> {
    if !path.is_file() {
        return None;
    }
    let mut bytes = Vec::new();
    std::fs::File::open(path).and_then(|f| f.take(n).read_to_end(&mut bytes)).ok()?;
    Some(bytes)
}

/// A text file (UTF-8) of at most [`MAX_TEXT_FILE_BYTES`].
pub fn read_text(path: &Path) -> Result<String> {
    String::from_utf8(read_bounded(path, MAX_TEXT_FILE_BYTES)?)
        .map_err(|_| Error::InvalidArgument(format!("{}: not a UTF-8 text file", path.display())))
}

static TEMP_COUNTER: AtomicU64 = AtomicU64::new(0);

/// The prefix of this process's temporary files: `.NAME.fdscs-tmp-PID-N`.
pub const TEMP_MARKER: &str = ".fdscs-tmp-";

/// Writes `bytes` to `path` atomically (see the module doc). Errors name the path.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let fail = |e: std::io::Error| Error::ImageEncode { path: path.to_path_buf(), reason: e.to_string() };
    // metadata() follows links: a link to a FIFO or device is written through.
    if let Ok(meta) = std::fs::metadata(path)
        && !meta.is_file()
    {
        if meta.is_dir() {
            return Err(Error::ImageEncode { path: path.to_path_buf(), reason: "is a directory".into() });
        }
        let mut f = std::fs::OpenOptions::new().write(true).open(path).map_err(fail)?;
        return f.write_all(bytes).and_then(|_| f.flush()).map_err(fail);
    }
    // A link to a regular file: replace the file it points to, keep the link.
    let target: PathBuf = match std::fs::symlink_metadata(path) {
        Ok(m) if m.file_type().is_symlink() => std::fs::canonicalize(path).map_err(fail)?,
        _ => path.to_path_buf(),
    };
    let dir = target.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let name = target.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let n = TEMP_COUNTER.fetch_add(1, Ordering::Relaxed);
    let temp = dir.join(format!(".{name}{TEMP_MARKER}{}-{n}", std::process::id()));
    let result = (|| {
        let mut f = std::fs::File::create(&temp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        drop(f);
        std::fs::rename(&temp, &target)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&temp);
    }
    result.map_err(fail)
}

/// The identity of an existing file (device and inode on Unix), to catch two
/// names of one file: hard links, symbolic links, `./a` and `a`.
#[cfg(unix)]
fn identity(path: &Path) -> Option<(u64, u64)> {
    use std::os::unix::fs::MetadataExt;
    std::fs::metadata(path).ok().filter(|m| m.is_file()).map(|m| (m.dev(), m.ino()))
}

#[cfg(not(unix))]
fn identity(_path: &Path) -> Option<(u64, u64)> {
    None
}

/// A path as it will be resolved: canonical if it exists, else its canonical
/// folder joined with its name.
fn resolved(path: &Path) -> PathBuf {
    if let Ok(p) = std::fs::canonicalize(path) {
        return p;
    }
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    match (std::fs::canonicalize(dir), path.file_name()) {
        (Ok(d), Some(name)) => d.join(name),
        _ => path.to_path_buf(),
    }
}

fn same_file(a: &Path, b: &Path) -> bool {
    // Non-regular files (/dev/null, /dev/stdout) may be named by several outputs.
    let special = |p: &Path| std::fs::metadata(p).is_ok_and(|m| !m.is_file() && !m.is_dir());
    if special(a) || special(b) {
        return false;
    }
    resolved(a) == resolved(b) || identity(a).is_some_and(|id| identity(b) == Some(id))
}

/// `create_dir_all`, with an error that names the file in the way when the
/// folder or one above it exists as something else (`EEXIST` / `ENOTDIR`
/// alone read "File exists").
pub fn create_folder(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| match dir.ancestors().find(|a| a.exists() && !a.is_dir()) {
        Some(a) if a == dir => Error::InvalidArgument(format!("{}: exists and is not a folder", dir.display())),
        Some(a) => Error::InvalidArgument(format!("{}: {} is not a folder", dir.display(), a.display())),
        None => Error::Io { path: dir.to_path_buf(), source: e },
    })
}

/// Refuses, before any work, an output that is one of the inputs or another
/// output of the same run. `inputs` and `outputs` are (role, path) pairs.
pub fn check_distinct(inputs: &[(&str, &Path)], outputs: &[(&str, &Path)]) -> Result<()> {
    for (i, (role, out)) in outputs.iter().enumerate() {
        if let Some((what, input)) = inputs.iter().find(|(_, p)| same_file(out, p)) {
            return Err(Error::InvalidArgument(format!(
                "{role} {} is the {what} {}; refusing to overwrite an input",
                out.display(),
                input.display()
            )));
        }
        if let Some((other, _)) = outputs[..i].iter().find(|(_, p)| same_file(out, p)) {
            return Err(Error::InvalidArgument(format!(
                "{role} and {other} name the same file {}; give each output its own path",
                out.display()
            )));
        }
    }
    Ok(())
}
