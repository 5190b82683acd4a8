//! Skipped checks, made visible: each skip goes to stderr and to the log that
//! `tests/all.sh` prints at the end of the run (`$FDSCS_SKIP_LOG`), because
//! cargo hides the output of passing tests. Under `CI=true` a skip for a
//! missing file fails, and so does a CPU feature that is present but whose
//! tests could not run.
#![allow(dead_code)]

use std::io::Write;

pub fn in_ci() -> bool {
    std::env::var("CI").is_ok_and(|v| v == "true" || v == "1")
}

fn log(line: &str) {
    eprintln!("SKIPPED: {line}");
    if let Some(path) = std::env::var_os("FDSCS_SKIP_LOG") {
        // One write per line, appended: tests in parallel threads and processes interleave whole lines.
        if let Ok(mut f) = std::fs::OpenOptions::new().create(true).append(true).open(path) {
            let _ = f.write_all(format!("{}: {line}\n", test_name()).as_bytes());
        }
    }
}

fn test_name() -> String {
    let exe = std::env::current_exe().ok().and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()));
    let binary = exe.map(|n| n.split('-').next().unwrap_or("").to_string()).unwrap_or_default();
    format!("{binary}::{}", std::thread::current().name().unwrap_or("?"))
}

/// A check that needs a file the machine lacks: a failure under CI.
pub fn skip_missing(what: &str) {
    assert!(!in_ci(), "required test input missing under CI: {what}");
    log(&format!("{what} not found (set FDSCS_SHARED)"));
}

/// A check that this machine cannot run for a reason other than a file
/// (no /dev/full, one core, no GPU adapter outside CI).
pub fn skip_because(why: &str) {
    log(why);
}

/// A check that needs a CPU feature: skipped where the CPU lacks it; under CI
/// a failure where the CPU has it (the OS refused it, or detection broke).
pub fn skip_cpu_feature(feature: &str, cpu_has_it: bool, why: &str) {
    assert!(!(in_ci() && cpu_has_it), "this CPU has {feature} but its tests did not run under CI: {why}");
    log(&format!("{feature}: {why}"));
}

/// AMX-TILE in CPUID (leaf 7, EDX bit 24), whatever the OS allows.
pub fn cpu_has_amx() -> bool {
    cpuid_bit(0, 3, 24)
}

/// A CPUID feature bit (`leaf 7`, `subleaf`, register 0..4 = EAX, EBX, ECX,
/// EDX, `bit`), whatever the OS allows.
pub fn cpuid_bit(subleaf: u32, register: usize, bit: u32) -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        // SAFETY: CPUID exists on every x86-64 CPU; leaf 7 is asked only when the maximum leaf allows.
        #[allow(unused_unsafe)]
        let max = unsafe { std::arch::x86_64::__cpuid(0) }.eax;
        if max < 7 {
            return false;
        }
        // SAFETY: as above.
        #[allow(unused_unsafe)]
        let r = unsafe { std::arch::x86_64::__cpuid_count(7, subleaf) };
        return [r.eax, r.ebx, r.ecx, r.edx][register] >> bit & 1 == 1;
    }
    #[allow(unreachable_code)]
    {
        let _ = (subleaf, register, bit);
        false
    }
}

/// AArch64's dot-product extension, as the kernel reads it from the OS (`HWCAP_ASIMDDP`).
fn cpu_has_dotprod() -> bool {
    #[cfg(target_arch = "aarch64")]
    return std::arch::is_aarch64_feature_detected!("dotprod");
    #[allow(unreachable_code)]
    false
}

/// Whether CPUID lists the int8 tiers' instructions, by the names `FDSCS_ISA` uses.
pub fn cpu_has_isa(name: &str) -> bool {
    match name {
        "avx2" => cpuid_bit(0, 1, 5),
        "avx-vnni" => cpuid_bit(1, 0, 4),
        "avx512-vnni" => cpuid_bit(0, 2, 11),
        "avx512-bf16" => cpuid_bit(1, 0, 5),
        "amx" => cpu_has_amx(),
        "neon-dotprod" => cpu_has_dotprod(),
        _ => false,
    }
}
