//! Records the CPU features this build was compiled for (`-C target-cpu=native`
//! enables dozens), so the binary and `Engine::new` can check every one of them
//! against the running CPU instead of dying with SIGILL on an older machine.

fn main() {
    let features = std::env::var("CARGO_CFG_TARGET_FEATURE").unwrap_or_default();
    let mut names: Vec<&str> = features.split(',').filter(|f| !f.is_empty()).collect();
    names.sort_unstable();
    let list: Vec<String> = names.iter().map(|n| format!("{n:?}")).collect();
    let out = std::path::PathBuf::from(std::env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    let code = format!(
        "/// The target features this build was compiled with (`CARGO_CFG_TARGET_FEATURE`).\n\
         pub const BUILD_TARGET_FEATURES: &[&str] = &[{}];\n",
        list.join(", ")
    );
    std::fs::write(out.join("build_features.rs"), code).expect("write build_features.rs");
    println!("cargo::rerun-if-env-changed=CARGO_CFG_TARGET_FEATURE");
    println!("cargo::rerun-if-changed=build.rs");
}
