//! `fdscs fetch-weights` against a small HTTP server on 127.0.0.1 serving the
//! real weights and a corrupted copy.

mod common;

use common::*;
use std::io::{BufRead, BufReader, Write};
use std::net::TcpListener;
use std::process::Command;

/// Serves `/good` (the weights) and `/bad` (one byte flipped) for a bounded number
/// of requests, then stops. Returns the base URL.
fn serve(weights: Vec<u8>, requests: usize) -> String {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap();
    std::thread::spawn(move || {
        let mut bad = weights.clone();
        bad[1000] ^= 0x40;
        for stream in listener.incoming().take(requests) {
            let Ok(mut stream) = stream else { continue };
            let mut line = String::new();
            let mut reader = BufReader::new(stream.try_clone().unwrap());
            if reader.read_line(&mut line).is_err() {
                continue;
            }
            // Drain the headers.
            let mut header = String::new();
            while reader.read_line(&mut header).is_ok_and(|n| n > 2) {
                header.clear();
            }
            let body = if line.contains("/good") {
                &weights
            } else if line.contains("/bad") {
                &bad
            } else {
                &Vec::new()
            };
            let status = if body.is_empty() { "404 Not Found" } else { "200 OK" };
            let _ = write!(stream, "HTTP/1.1 {status}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n", body.len());
            let _ = stream.write_all(body);
        }
    });
    format!("http://{addr}")
}

/// `fdscs fetch-weights [extra] --to dest` from `url`.
fn fetch(url: &str, extra: &[&str], dest: &std::path::Path) -> std::process::Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_fdscs"));
    c.env("FDSCS_WEIGHTS_URL", url).arg("fetch-weights").args(extra).arg("--to").arg(dest);
    c.output().unwrap()
}

#[test]
fn fetch_weights_downloads_and_verifies() {
    let Some(weights) = weights_path() else {
        return;
    };
    let base = serve(std::fs::read(&weights).unwrap(), 4);
    let dir = temp_dir("good");
    let dest = dir.join("nested/bn600k.npz");
    let o = fetch(&format!("{base}/good"), &[], &dest);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("downloading weights") && err.contains("sha256 verified"), "{err}");
    assert_eq!(std::fs::read(&dest).unwrap(), std::fs::read(&weights).unwrap());
    fdscs::Model::load(&dest).unwrap();
}

#[test]
fn a_checksum_mismatch_deletes_the_file_and_fails() {
    let Some(weights) = weights_path() else {
        return;
    };
    let base = serve(std::fs::read(&weights).unwrap(), 4);
    let dir = temp_dir("bad");
    let dest = dir.join("bn600k.npz");
    let o = fetch(&format!("{base}/bad"), &[], &dest);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(err.contains("error: downloaded weights have sha256") && err.contains("the file was deleted"), "{err}");
    assert!(!dest.exists(), "a corrupt download was left behind");
    assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 0, "partial file left behind");
    // A 404 is a download error, not a panic.
    let e = fdscs::fetch::fetch_weights(&format!("{base}/missing"), &dest, fdscs::WEIGHTS_SHA256, false).unwrap_err();
    assert!(matches!(e, fdscs::Error::Download { .. }), "{e}");
}

#[test]
fn only_a_weights_archive_is_replaced() {
    let Some(weights) = weights_path() else {
        return;
    };
    let base = serve(std::fs::read(&weights).unwrap(), 4);
    let dir = temp_dir("replace");
    let url = format!("{base}/good");
    let fetch = |dest: &std::path::Path| fetch(&url, &["--force"], dest);
    // Another file, a FIFO, another format's name: refused before any download.
    let notes = dir.join("notes.md");
    std::fs::write(&notes, "keep me").unwrap();
    let unnamed = dir.join("weights");
    std::fs::write(&unnamed, "keep me too").unwrap();
    // (A FIFO stands for a device: rename(2) would replace the node.)
    let fifo = dir.join("pipe.npz");
    make_fifo(&fifo);
    for dest in [&notes, &unnamed, &fifo] {
        assert_fails_with(&fetch(dest), "exists and is not an .npz archive; not replaced");
    }
    assert_fails_with(&fetch(&dir.join("w.png")), "so its name ends in .npz, not .png");
    assert_eq!(std::fs::read(&notes).unwrap(), b"keep me");
    assert_eq!(std::fs::read(&unnamed).unwrap(), b"keep me too");
    use std::os::unix::fs::FileTypeExt;
    assert!(std::fs::metadata(&fifo).unwrap().file_type().is_fifo());
    // A damaged archive or an empty file of that name is what a download replaces.
    for (name, bytes) in [("damaged.npz", &b"PK\x03\x04 not the weights"[..]), ("empty.npz", &b""[..])] {
        let dest = dir.join(name);
        std::fs::write(&dest, bytes).unwrap();
        let o = fetch(&dest);
        assert!(o.status.success(), "{}", stderr(&o));
        assert_eq!(std::fs::read(&dest).unwrap(), std::fs::read(&weights).unwrap());
    }
}

#[test]
fn demo_fetches_missing_weights_first() {
    let Some(weights) = weights_path() else {
        return;
    };
    let base = serve(std::fs::read(&weights).unwrap(), 4);
    let home = temp_dir("demo");
    let o = Command::new(env!("CARGO_BIN_EXE_fdscs"))
        .env_remove("FDSCS_WEIGHTS")
        .env_remove("XDG_DATA_HOME")
        .env("HOME", &home)
        .env("FDSCS_WEIGHTS_URL", format!("{base}/good"))
        .args(["demo", "--out"])
        .arg(home.join("out"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(home.join(".local/share/fdscs/bn600k.npz").exists());
    assert!(String::from_utf8_lossy(&o.stdout).contains("EPE"));
}
