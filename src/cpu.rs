//! Does this CPU run this build? Every target feature the build was compiled
//! with (recorded by `build.rs`) is looked up in CPUID — with the OS's consent
//! for the AVX and AVX-512 register state — so that a binary built with
//! `target-cpu=native` on a new machine refuses, with a clear error, to start
//! on an older one instead of dying on an illegal instruction.

include!(concat!(env!("OUT_DIR"), "/build_features.rs"));

/// The features of this build that the running CPU lacks (names as rustc
/// spells them). Features this table cannot look up are in [`unchecked_features`].
pub fn missing_build_features() -> Vec<&'static str> {
    missing_among(BUILD_TARGET_FEATURES)
}

/// The features of `wanted` that the running CPU lacks.
pub fn missing_among<'a>(wanted: &[&'a str]) -> Vec<&'a str> {
    wanted.iter().copied().filter(|f| detect(f) == Some(false)).collect()
}

/// Features of this build that CPUID cannot tell about (none on x86-64 today).
pub fn unchecked_features() -> Vec<&'static str> {
    BUILD_TARGET_FEATURES.iter().copied().filter(|f| detect(f).is_none()).collect()
}

/// `Some(present)` for a feature this module knows, `None` otherwise.
#[cfg(target_arch = "x86_64")]
pub fn detect(feature: &str) -> Option<bool> {
    use std::arch::x86_64::{__cpuid, __cpuid_count};
    // (feature, leaf, subleaf, register 0..=3 = eax ebx ecx edx, bit)
    const TABLE: &[(&str, u32, u32, u8, u8)] = &[
        ("sse3", 1, 0, 2, 0),
        ("pclmulqdq", 1, 0, 2, 1),
        ("ssse3", 1, 0, 2, 9),
        ("fma", 1, 0, 2, 12),
        ("cmpxchg16b", 1, 0, 2, 13),
        ("sse4.1", 1, 0, 2, 19),
        ("sse4.2", 1, 0, 2, 20),
        ("movbe", 1, 0, 2, 22),
        ("popcnt", 1, 0, 2, 23),
        ("aes", 1, 0, 2, 25),
        ("xsave", 1, 0, 2, 26),
        ("avx", 1, 0, 2, 28),
        ("f16c", 1, 0, 2, 29),
        ("rdrand", 1, 0, 2, 30),
        ("fxsr", 1, 0, 3, 24),
        ("sse", 1, 0, 3, 25),
        ("sse2", 1, 0, 3, 26),
        ("bmi1", 7, 0, 1, 3),
        ("avx2", 7, 0, 1, 5),
        ("bmi2", 7, 0, 1, 8),
        ("ermsb", 7, 0, 1, 9),
        ("rtm", 7, 0, 1, 11),
        ("avx512f", 7, 0, 1, 16),
        ("avx512dq", 7, 0, 1, 17),
        ("rdseed", 7, 0, 1, 18),
        ("adx", 7, 0, 1, 19),
        ("avx512ifma", 7, 0, 1, 21),
        ("avx512cd", 7, 0, 1, 28),
        ("sha", 7, 0, 1, 29),
        ("avx512bw", 7, 0, 1, 30),
        ("avx512vl", 7, 0, 1, 31),
        ("avx512vbmi", 7, 0, 2, 1),
        ("waitpkg", 7, 0, 2, 5),
        ("avx512vbmi2", 7, 0, 2, 6),
        ("gfni", 7, 0, 2, 8),
        ("vaes", 7, 0, 2, 9),
        ("vpclmulqdq", 7, 0, 2, 10),
        ("avx512vnni", 7, 0, 2, 11),
        ("avx512bitalg", 7, 0, 2, 12),
        ("avx512vpopcntdq", 7, 0, 2, 14),
        ("rdpid", 7, 0, 2, 22),
        ("kl", 7, 0, 2, 23),
        ("movdiri", 7, 0, 2, 27),
        ("movdir64b", 7, 0, 2, 28),
        ("avx512vp2intersect", 7, 0, 3, 8),
        ("serialize", 7, 0, 3, 14),
        ("amx-bf16", 7, 0, 3, 22),
        ("avx512fp16", 7, 0, 3, 23),
        ("amx-tile", 7, 0, 3, 24),
        ("amx-int8", 7, 0, 3, 25),
        ("sha512", 7, 1, 0, 0),
        ("sm3", 7, 1, 0, 1),
        ("sm4", 7, 1, 0, 2),
        ("avxvnni", 7, 1, 0, 4),
        ("avx512bf16", 7, 1, 0, 5),
        ("amx-fp16", 7, 1, 0, 21),
        ("avxifma", 7, 1, 0, 23),
        ("avxvnniint8", 7, 1, 3, 4),
        ("avxneconvert", 7, 1, 3, 5),
        ("amx-complex", 7, 1, 3, 8),
        ("avxvnniint16", 7, 1, 3, 10),
        ("xsaveopt", 0xd, 1, 0, 0),
        ("xsavec", 0xd, 1, 0, 1),
        ("xsaves", 0xd, 1, 0, 3),
        ("lahfsahf", 0x8000_0001, 0, 2, 0),
        ("lzcnt", 0x8000_0001, 0, 2, 5),
        ("sse4a", 0x8000_0001, 0, 2, 6),
        ("prfchw", 0x8000_0001, 0, 2, 8),
        ("xop", 0x8000_0001, 0, 2, 11),
        ("fma4", 0x8000_0001, 0, 2, 16),
        ("tbm", 0x8000_0001, 0, 2, 21),
    ];
    // Features that are always there on x86-64, or not instructions at all.
    if matches!(feature, "x87" | "crt-static" | "mmx") {
        return Some(true);
    }
    let &(_, leaf, sub, reg, bit) = TABLE.iter().find(|t| t.0 == feature)?;
    // Leaves above the maximum are not asked: "absent".
    // SAFETY: CPUID exists on every x86-64 CPU (the intrinsic is safe from Rust 1.94;
    // the block keeps the MSRV, 1.89, building).
    #[allow(unused_unsafe)]
    let max = unsafe { __cpuid(leaf & 0x8000_0000) }.eax;
    if leaf > max {
        return Some(false);
    }
    // SAFETY: as above.
    #[allow(unused_unsafe)]
    let r = unsafe { __cpuid_count(leaf, sub) };
    let word = [r.eax, r.ebx, r.ecx, r.edx][reg as usize];
    let cpu_has = word >> bit & 1 == 1;
    Some(cpu_has && os_enables(feature))
}

#[cfg(not(target_arch = "x86_64"))]
pub fn detect(feature: &str) -> Option<bool> {
    let _ = feature;
    None
}

/// AVX and AVX-512 registers need the OS's consent (XCR0), and AMX a request
/// the kernels crate makes; CPUID alone says only what the silicon has.
#[cfg(target_arch = "x86_64")]
fn os_enables(feature: &str) -> bool {
    let avx512 = feature.starts_with("avx512");
    let avx =
        avx512 || feature.starts_with("avx") || matches!(feature, "fma" | "f16c" | "vaes" | "vpclmulqdq" | "gfni");
    if !avx {
        return true;
    }
    // SAFETY: as in `detect`.
    #[allow(unused_unsafe)]
    let osxsave = unsafe { std::arch::x86_64::__cpuid(1) }.ecx >> 27 & 1 == 1;
    if !osxsave {
        return false;
    }
    let xcr0 = xgetbv0();
    let ymm = xcr0 & 0b110 == 0b110;
    let zmm = xcr0 & 0b1110_0000 == 0b1110_0000;
    if avx512 { ymm && zmm } else { ymm }
}

#[cfg(target_arch = "x86_64")]
fn xgetbv0() -> u64 {
    let (lo, hi): (u32, u32);
    // SAFETY: called only when CPUID reports OSXSAVE, which makes XGETBV legal;
    // register 0 (XCR0) is always readable then.
    unsafe { std::arch::asm!("xgetbv", in("ecx") 0u32, out("eax") lo, out("edx") hi, options(nomem, nostack)) };
    (hi as u64) << 32 | lo as u64
}

/// The error for a CPU that lacks features of this build, if it does.
pub fn check() -> crate::Result<()> {
    check_among(BUILD_TARGET_FEATURES)
}

fn check_among(wanted: &[&str]) -> crate::Result<()> {
    let missing = missing_among(wanted);
    if missing.is_empty() {
        return Ok(());
    }
    Err(crate::Error::UnsupportedCpu { missing: missing.iter().map(|s| s.to_string()).collect() })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_build_list_is_what_the_compiler_enabled() {
        assert!(!BUILD_TARGET_FEATURES.is_empty());
        macro_rules! agrees {
            ($($f:tt),*) => {$(
                assert_eq!(BUILD_TARGET_FEATURES.contains(&$f), cfg!(target_feature = $f), $f);
            )*};
        }
        agrees!("sse2", "avx", "avx2", "fma", "popcnt", "bmi2", "avx512f", "avx512bw", "avx512vnni", "avxvnni");
    }

    #[test]
    fn this_machine_runs_its_own_build() {
        assert_eq!(missing_build_features(), Vec::<&str>::new());
        assert_eq!(unchecked_features(), Vec::<&str>::new(), "features the CPUID table does not know");
        assert!(check().is_ok());
    }

    /// The table's bits against the standard library's detection, on whatever CPU runs the test.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn cpuid_table_agrees_with_std_detection() {
        macro_rules! same {
            ($($f:tt),*) => {$(
                assert_eq!(detect($f), Some(std::arch::is_x86_feature_detected!($f)), $f);
            )*};
        }
        same!(
            "sse3",
            "ssse3",
            "sse4.1",
            "sse4.2",
            "popcnt",
            "aes",
            "pclmulqdq",
            "fma",
            "f16c",
            "avx",
            "avx2",
            "bmi1",
            "bmi2",
            "lzcnt",
            "adx",
            "rdrand",
            "rdseed",
            "sha",
            "movbe",
            "xsave",
            "xsaveopt",
            "xsavec",
            "xsaves",
            "cmpxchg16b",
            "avx512f",
            "avx512dq",
            "avx512cd",
            "avx512bw",
            "avx512vl",
            "avx512ifma",
            "avx512vbmi",
            "avx512vbmi2",
            "avx512vnni",
            "avx512bitalg",
            "avx512vpopcntdq",
            "avx512bf16",
            "avx512fp16",
            "gfni",
            "vaes",
            "vpclmulqdq",
            "avxvnni",
            "sse4a",
            "tbm",
            "fxsr",
            "sse",
            "sse2",
            "rtm",
            "ermsb"
        );
        assert_eq!(detect("not-a-feature"), None);
    }

    /// A build for a newer CPU (here: every feature of the table) on this one.
    #[test]
    fn a_build_for_features_this_cpu_lacks_is_a_typed_error_naming_them() {
        let all = ["sse2", "avx2", "avx512f", "avx512vbmi", "avx512fp16", "amx-tile", "xop", "fma4", "avxvnniint16"];
        let absent: Vec<&str> = all.iter().copied().filter(|f| detect(f) == Some(false)).collect();
        assert!(!absent.is_empty(), "no CPU has all of {all:?}");
        assert_eq!(missing_among(&all), absent);
        let e = check_among(&all).unwrap_err();
        assert!(matches!(&e, crate::Error::UnsupportedCpu { missing } if missing.len() == absent.len()), "{e}");
        assert!(e.to_string().contains(absent[0]) && e.to_string().contains("x86-64-v3"), "{e}");
        assert!(check_among(&["sse2"]).is_ok());
    }
}
