//! The AMX instructions, through stable `asm!` (the `_tile_*` intrinsics are not
//! stable): detection, the one tile configuration every fast kernel uses, and
//! thin wrappers for load / store / multiply-accumulate.
//!
//! Register plan of every kernel: `tmm0..tmm3` accumulators (2 pixel blocks ×
//! 2 output blocks), `tmm4`, `tmm5` the two pixel blocks of A, `tmm6`, `tmm7` the
//! two output blocks of B. Every tile is 16 rows × 64 bytes.

use std::sync::OnceLock;

/// Rows of every tile (pixels of A and C; K-pairs or K-quads of B).
pub const TILE_ROWS: usize = 16;
/// Bytes of every tile row.
pub const TILE_ROW_BYTES: usize = 64;

/// Whether AMX-BF16 and AMX-INT8 can run in this process: CPUID says so, the
/// Linux kernel granted the tile-data state (without that grant the first tile
/// instruction dies of SIGILL), and `FDSCS_NO_AMX` is not set. Asked once;
/// later calls are free.
pub fn available() -> bool {
    static AVAILABLE: OnceLock<bool> = OnceLock::new();
    *AVAILABLE.get_or_init(detect)
}

/// Set to anything but `0` to run as if the CPU had no AMX (checks the fallback).
pub const DISABLE_ENV: &str = "FDSCS_NO_AMX";

#[cfg(all(target_arch = "x86_64", target_os = "linux"))]
fn detect() -> bool {
    use std::arch::x86_64::{__cpuid, __cpuid_count};
    if std::env::var_os(DISABLE_ENV).is_some_and(|v| v != "0") {
        return false;
    }
    // SAFETY: CPUID exists on every x86-64 CPU; leaf 7 is asked only when the max
    // leaf allows it. (The intrinsics are safe fns from Rust 1.91, unsafe before.)
    #[allow(unused_unsafe)]
    let max_leaf = unsafe { __cpuid(0) }.eax;
    if max_leaf < 7 {
        return false;
    }
    // SAFETY: as above, leaf 7 subleaf 0 is in range.
    #[allow(unused_unsafe)]
    let edx = unsafe { __cpuid_count(7, 0) }.edx;
    let (bf16, tile, int8) = (edx >> 22 & 1, edx >> 24 & 1, edx >> 25 & 1);
    if bf16 & tile & int8 == 0 {
        return false;
    }
    // arch_prctl(ARCH_REQ_XCOMP_PERM, XFEATURE_XTILEDATA): ask the kernel for the
    // 8 KB tile state. Old kernels answer EINVAL; we then run the fp32 path.
    const SYS_ARCH_PRCTL: i64 = 158;
    const ARCH_REQ_XCOMP_PERM: i64 = 0x1023;
    const XFEATURE_XTILEDATA: i64 = 18;
    let ret: i64;
    // SAFETY: a raw Linux syscall with integer arguments only; it touches no user
    // memory, and rcx/r11 (clobbered by `syscall`) are declared.
    unsafe {
        std::arch::asm!(
            "syscall",
            inlateout("rax") SYS_ARCH_PRCTL => ret,
            in("rdi") ARCH_REQ_XCOMP_PERM,
            in("rsi") XFEATURE_XTILEDATA,
            lateout("rcx") _,
            lateout("r11") _,
            options(nostack),
        );
    }
    ret == 0
}

#[cfg(not(all(target_arch = "x86_64", target_os = "linux")))]
fn detect() -> bool {
    false
}

/// The 64-byte operand of `ldtilecfg` (palette 1).
#[repr(C, align(64))]
struct TileConfig {
    palette: u8,
    start_row: u8,
    reserved: [u8; 14],
    bytes_per_row: [u16; 16],
    rows: [u8; 16],
}

/// A scope in which the eight tiles are configured as 16 × 64 bytes; the tile
/// state is released when it ends, so an idle thread carries no 8 KB of tile
/// data through context switches.
pub(crate) struct TileScope(());

impl TileScope {
    /// Configures the tiles. Callers must only create a scope when [`available`] is true.
    #[inline]
    pub(crate) fn begin() -> TileScope {
        assert!(available(), "AMX tile scope without AMX");
        let mut config =
            TileConfig { palette: 1, start_row: 0, reserved: [0; 14], bytes_per_row: [0; 16], rows: [0; 16] };
        for t in 0..8 {
            config.bytes_per_row[t] = TILE_ROW_BYTES as u16;
            config.rows[t] = TILE_ROWS as u8;
        }
        // SAFETY: AMX is present and permitted (asserted); `config` is a valid
        // 64-byte palette-1 configuration that lives across the instruction.
        #[cfg(target_arch = "x86_64")]
        unsafe {
            std::arch::asm!("ldtilecfg [{}]", in(reg) &config, options(nostack, readonly));
        }
        TileScope(())
    }
}

impl Drop for TileScope {
    fn drop(&mut self) {
        // SAFETY: a scope exists only after a successful `ldtilecfg`.
        #[cfg(target_arch = "x86_64")]
        unsafe {
            std::arch::asm!("tilerelease", options(nostack, nomem));
        }
    }
}

/// Tile instructions on fixed registers (register numbers must be immediates).
/// Each is `unsafe`: the caller guarantees a live [`TileScope`] and that every
/// row `ptr + r·stride .. + 64` (r < 16) is readable (loads) or writable (stores).
#[cfg(target_arch = "x86_64")]
macro_rules! tile {
    (zero $t:literal) => {
        std::arch::asm!(concat!("tilezero tmm", $t), options(nostack, nomem))
    };
    (load $t:literal, $ptr:expr, $stride:expr) => {
        std::arch::asm!(
            concat!("tileloadd tmm", $t, ", [{p} + {s}*1]"),
            p = in(reg) $ptr,
            s = in(reg) $stride,
            options(nostack, readonly)
        )
    };
    (store $t:literal, $ptr:expr, $stride:expr) => {
        std::arch::asm!(
            concat!("tilestored [{p} + {s}*1], tmm", $t),
            p = in(reg) $ptr,
            s = in(reg) $stride,
            options(nostack)
        )
    };
    (bf16 $c:literal += $a:literal * $b:literal) => {
        std::arch::asm!(concat!("tdpbf16ps tmm", $c, ", tmm", $a, ", tmm", $b), options(nostack, nomem))
    };
    (u8s8 $c:literal += $a:literal * $b:literal) => {
        std::arch::asm!(concat!("tdpbusd tmm", $c, ", tmm", $a, ", tmm", $b), options(nostack, nomem))
    };
}
#[cfg(target_arch = "x86_64")]
pub(crate) use tile;
