//! `fdscs fetch-weights`: download the authors' weights, verify their sha256.
//! The engine itself never downloads (on a robot a silent network call is a bug);
//! the download needs the `cli` feature, so an embedder links no network code.

use sha2::{Digest, Sha256};
#[cfg(feature = "cli")]
use {
    crate::error::{Error, Result},
    crate::weights::MAX_WEIGHTS_FILE_BYTES,
    std::io::{Read, Write},
    std::path::Path,
};

/// Lower-case hex sha256 of a byte slice.
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// Downloads `url` to `dest` (through a `.part` file, renamed once verified),
/// printing progress to stderr when `progress` is set, and checks its sha256
/// against `expected_sha256` (normally [`crate::WEIGHTS_SHA256`]). On a mismatch the
/// file is deleted and the error says so.
#[cfg(feature = "cli")]
pub fn fetch_weights(url: &str, dest: &Path, expected_sha256: &str, progress: bool) -> Result<()> {
    let download_err = |reason: String| Error::Download { url: url.to_string(), reason };
    if let Some(dir) = dest.parent().filter(|d| !d.as_os_str().is_empty()) {
        crate::files::create_folder(dir)?;
    }
    let response = ureq::get(url).call().map_err(|e| download_err(e.to_string()))?;
    let total: Option<u64> =
        response.headers().get("content-length").and_then(|v| v.to_str().ok()).and_then(|v| v.parse().ok());
    if total.is_some_and(|t| t > MAX_WEIGHTS_FILE_BYTES) {
        return Err(download_err(format!("server announces {} bytes, more than any weights file", total.unwrap_or(0))));
    }
    let part = dest.with_extension("npz.part");
    let io_err = |e: std::io::Error| Error::Io { path: part.clone(), source: e };
    let mut file = std::fs::File::create(&part).map_err(io_err)?;
    let mut reader = response.into_body().into_reader();
    let mut hasher = Sha256::new();
    let mut buf = vec![0u8; 1 << 16];
    let mut received: u64 = 0;
    let mut last_report = 0;
    let result = loop {
        let n = match reader.read(&mut buf) {
            Ok(0) => break Ok(()),
            Ok(n) => n,
            Err(e) => break Err(download_err(e.to_string())),
        };
        received += n as u64;
        if received > MAX_WEIGHTS_FILE_BYTES {
            break Err(download_err("more data than any weights file; stopped".into()));
        }
        hasher.update(&buf[..n]);
        if let Err(e) = file.write_all(&buf[..n]) {
            break Err(io_err(e));
        }
        if progress && received - last_report >= 256 << 10 {
            last_report = received;
            match total {
                Some(t) => eprint!(
                    "\rdownloading weights: {:>5.1} % of {:.1} MB",
                    100.0 * received as f64 / t as f64,
                    t as f64 / 1e6
                ),
                None => eprint!("\rdownloading weights: {:.1} MB", received as f64 / 1e6),
            }
        }
    };
    if progress {
        eprintln!("\rdownloading weights: {:.1} MB received          ", received as f64 / 1e6);
    }
    drop(file);
    if let Err(e) = result {
        let _ = std::fs::remove_file(&part);
        return Err(e);
    }
    let found: String = hasher.finalize().iter().map(|b| format!("{b:02x}")).collect();
    if found != expected_sha256 {
        let _ = std::fs::remove_file(&part);
        return Err(Error::ChecksumMismatch { expected: expected_sha256.to_string(), found });
    }
    std::fs::rename(&part, dest).map_err(|e| Error::Io { path: dest.to_path_buf(), source: e })
}

/// The download URL: `$FDSCS_WEIGHTS_URL` if set (mirrors, tests), else the authors'.
pub fn weights_url() -> String {
    std::env::var("FDSCS_WEIGHTS_URL").ok().filter(|v| !v.is_empty()).unwrap_or_else(|| crate::WEIGHTS_URL.to_string())
}
