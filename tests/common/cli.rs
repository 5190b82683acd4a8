//! Helpers of the tests that drive the `fdscs` binary.

use std::path::PathBuf;
use std::process::{Command, Output};

/// The binary under test, never downloading from a URL the environment sets.
pub fn fdscs() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_fdscs"));
    c.env_remove("FDSCS_WEIGHTS_URL");
    c
}

/// A fresh, empty folder under the system temp dir, named by the test binary, `tag` and the process.
pub fn temp_dir(tag: &str) -> PathBuf {
    let name = format!("fdscs-{}-{tag}-{}", env!("CARGO_CRATE_NAME"), std::process::id());
    let dir = std::env::temp_dir().join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Asserts a failed run with exactly one stderr line, starting `error: ` and containing `needle`.
pub fn assert_fails_with(o: &Output, needle: &str) {
    let err = stderr(o);
    assert!(!o.status.success(), "expected failure, stderr: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "one-line error expected, got: {err}");
    assert!(err.starts_with("error: ") && err.contains(needle), "stderr {err:?} lacks {needle:?}");
}

/// A FIFO at `path`: with no writer, opening it to read blocks.
pub fn make_fifo(path: &std::path::Path) {
    assert!(Command::new("mkfifo").arg(path).status().unwrap().success(), "mkfifo {}", path.display());
}
