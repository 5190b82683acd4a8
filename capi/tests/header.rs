//! include/fdscs.h is cbindgen's rendering of capi/src/lib.rs: fails when the
//! committed header is stale. `FDSCS_BLESS=1` rewrites it.

use std::path::PathBuf;

#[test]
fn header_matches_the_source() {
    let crate_dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let config = cbindgen::Config::from_file(crate_dir.join("cbindgen.toml")).expect("cbindgen.toml");
    let mut generated = Vec::new();
    cbindgen::Builder::new()
        .with_crate(&crate_dir)
        .with_config(config)
        .generate()
        .expect("cbindgen parses capi/src/lib.rs")
        .write(&mut generated);
    let header = crate_dir.join("../include/fdscs.h");
    if std::env::var_os("FDSCS_BLESS").is_some() {
        std::fs::write(&header, &generated).expect("write include/fdscs.h");
    }
    let committed = std::fs::read(&header).unwrap_or_default();
    assert!(
        committed == generated,
        "include/fdscs.h is out of date with capi/src/lib.rs; regenerate it with \
         `FDSCS_BLESS=1 cargo test --release -p fdscs-capi --test header`"
    );
}
