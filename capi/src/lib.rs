//! The C ABI of fdscs. `include/fdscs.h` is generated from this file by
//! cbindgen (`capi/tests/header.rs` fails when it is out of date; regenerate with
//! `FDSCS_BLESS=1 cargo test -p fdscs-capi --test header`).
//!
//! Contract, as the header states it:
//! - Every function returns an [`FdscsStatus`] (or a value that cannot fail);
//!   on failure `fdscs_last_error()` holds a one-line message on the calling thread.
//! - Nothing unwinds across the boundary: a Rust panic becomes
//!   `FDSCS_ERR_INTERNAL` and the engine that panicked refuses further work.
//! - Handles are opaque numbers, never dereferenced: a handle that was destroyed
//!   (or never created) is `FDSCS_ERR_INVALID_HANDLE`, not a crash, because
//!   numbers are never reused within a process.
//! - Engines are independent: run one engine per thread. Two calls on one
//!   engine at once get `FDSCS_ERR_BUSY` for the later one, never a data race.
//! - What cannot be checked is undefined: a non-NULL pointer to memory smaller
//!   than the size the caller states, or a string that is not NUL-terminated.

#![allow(non_camel_case_types)]

use engine::{Engine, EngineOptions, Error, ErrorKind, Image, Model, Precision};
use std::cell::RefCell;
use std::collections::HashMap;
use std::ffi::{CStr, CString, c_char};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, TryLockError};

/// Version of this C interface; grows when a function or a struct field is added.
pub const FDSCS_ABI_VERSION: u32 = 1;
/// `fdscs_options.precision`: fp32 throughout, the golden-tested contract (default).
pub const FDSCS_PRECISION_EXACT: u32 = 0;
/// `fdscs_options.precision`: the fastest low-precision tier this CPU has
/// (falls back to exact, with a note in `fdscs_engine_notice`, where it has none).
pub const FDSCS_PRECISION_FAST: u32 = 1;

/// What a call did. 0 is success; every other value has a message in
/// `fdscs_last_error()`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum fdscs_status {
    FDSCS_OK = 0,
    /// A required pointer argument was NULL.
    FDSCS_ERR_NULL = 1,
    /// A bad value: options, strides, buffer sizes.
    FDSCS_ERR_INVALID_ARGUMENT = 2,
    /// The handle was destroyed or never created.
    FDSCS_ERR_INVALID_HANDLE = 3,
    /// The weights file is not at any place searched.
    FDSCS_ERR_WEIGHTS_NOT_FOUND = 4,
    /// The weights file is not the authors' FDSCS weights (corrupt, wrong tensors).
    FDSCS_ERR_BAD_WEIGHTS = 5,
    /// The pair is unusable: sizes differ, too small, over the pixel limit.
    FDSCS_ERR_BAD_IMAGE = 6,
    /// Reading a file failed.
    FDSCS_ERR_IO = 7,
    /// Another thread is running this engine.
    FDSCS_ERR_BUSY = 8,
    /// Not available in this build or on this machine.
    FDSCS_ERR_UNSUPPORTED = 9,
    /// A bug in fdscs (a caught panic); the engine refuses further work.
    FDSCS_ERR_INTERNAL = 10,
}
use fdscs_status::*;

/// Engine options. Fill with `fdscs_options_default(&o, sizeof o)`, then set
/// fields: the size field lets later versions add fields at the end.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct fdscs_options {
    /// `sizeof(fdscs_options)` as the caller compiled it (set by `fdscs_options_default`).
    pub struct_size: u32,
    /// Worker threads; 0 = one per available core.
    pub threads: u32,
    /// `FDSCS_PRECISION_EXACT` or `FDSCS_PRECISION_FAST`.
    pub precision: u32,
    /// Reserved, must be 0.
    pub reserved: u32,
    /// Largest `width × height` accepted; 0 = the default (4 megapixels).
    pub max_pixels: u64,
}

/// A borrowed 8-bit RGB image: rows top to bottom, `R G B` interleaved,
/// `stride` bytes from one row's start to the next (at least `3 × width`).
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct fdscs_image {
    pub data: *const u8,
    pub width: u32,
    pub height: u32,
    /// Bytes between row starts.
    pub stride: usize,
    /// Bytes readable at `data`: at least `stride × (height − 1) + 3 × width`.
    pub size: usize,
}

/// Caller-owned output buffers; a NULL pointer means "not wanted".
/// Fill with `fdscs_outputs_default(&o, sizeof o)`: later versions add outputs
/// at the end (a caller compiled against an older header gets their defaults).
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct fdscs_outputs {
    /// `sizeof(fdscs_outputs)` as the caller compiled it.
    pub struct_size: u32,
    pub reserved: u32,
    /// float32 disparity in left-image pixels, rows top to bottom.
    pub disparity: *mut f32,
    /// Floats (not bytes) between row starts, at least `width`.
    pub disparity_stride: usize,
    /// Floats writable at `disparity`: at least `stride × (height − 1) + width`.
    pub disparity_size: usize,
    /// Nonzero: the left–right check. A second pass on the mirrored, swapped
    /// pair; pixels whose two views disagree by more than `lr_threshold` (or
    /// whose match is outside the image) are written as +INFINITY.
    pub lr_check: u32,
    /// Largest disagreement kept, pixels; 0 means the default, 1.
    pub lr_threshold: f32,
    /// The scene's largest disparity, pixels; beyond 256 the pair is
    /// downscaled by the smallest integer factor that fits it and the map
    /// scaled back. 0: as is.
    pub max_disparity: f32,
    pub reserved2: u32,
    /// float32 confidence of each pixel's disparity in (0, 1], higher = surer
    /// (docs/model.md §11; one pass, about 0.5 % of a frame); NULL: not computed.
    /// The left–right check's invalid pixels keep the rating of the first pass.
    pub confidence: *mut f32,
    /// Floats between row starts of `confidence`, at least `width`.
    pub confidence_stride: usize,
    /// Floats writable at `confidence`: at least `stride × (height − 1) + width`.
    pub confidence_size: usize,
}

/// An engine: the loaded model, its buffers and threads.
/// Opaque; create with `fdscs_engine_create`, release with `fdscs_engine_destroy`.
pub struct fdscs_engine {
    _private: [u8; 0],
}

/// One engine and the staging buffers that carry strided images to and from
/// the engine's contiguous layout (kept, so a steady-state call allocates nothing).
struct Slot {
    engine: Engine,
    left: Vec<u8>,
    right: Vec<u8>,
    disparity: Vec<f32>,
    confidence: Vec<f32>,
    notice: CString,
    tier: CString,
}

type Shared = Arc<Mutex<Slot>>;

/// Live engines by handle number. An `Arc` so that a destroy on one thread
/// cannot free an engine another thread is still running.
static ENGINES: Mutex<Option<HashMap<u64, Shared>>> = Mutex::new(None);
static NEXT_HANDLE: AtomicU64 = AtomicU64::new(1);

thread_local! {
    static LAST_ERROR: RefCell<CString> = RefCell::new(CString::default());
}

struct Failure(fdscs_status, String);
type CallResult = Result<(), Failure>;

fn fail<T>(status: fdscs_status, message: impl Into<String>) -> Result<T, Failure> {
    Err(Failure(status, message.into()))
}

fn set_last_error(message: &str) {
    // Interior NULs cannot end a C string early: drop them.
    let text = CString::new(message.replace('\0', "")).unwrap_or_default();
    LAST_ERROR.with(|e| *e.borrow_mut() = text);
}

/// Runs `body`, turning its error or panic into a status and the thread's message.
fn guard(body: impl FnOnce() -> CallResult) -> fdscs_status {
    match catch_unwind(AssertUnwindSafe(body)) {
        Ok(Ok(())) => {
            set_last_error("");
            FDSCS_OK
        }
        Ok(Err(Failure(status, message))) => {
            set_last_error(&message);
            status
        }
        Err(payload) => {
            let what = payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            set_last_error(&format!("internal error in fdscs (please report): {what}"));
            FDSCS_ERR_INTERNAL
        }
    }
}

fn status_of(e: &Error) -> fdscs_status {
    match e.kind() {
        ErrorKind::WeightsNotFound => FDSCS_ERR_WEIGHTS_NOT_FOUND,
        ErrorKind::BadWeights => FDSCS_ERR_BAD_WEIGHTS,
        ErrorKind::BadImage => FDSCS_ERR_BAD_IMAGE,
        ErrorKind::Io => FDSCS_ERR_IO,
        ErrorKind::InvalidArgument => FDSCS_ERR_INVALID_ARGUMENT,
        ErrorKind::Unsupported => FDSCS_ERR_UNSUPPORTED,
        ErrorKind::Other => FDSCS_ERR_INTERNAL,
    }
}

fn engine_failure(e: Error) -> Failure {
    Failure(status_of(&e), e.to_string())
}

/// Copies the first `size` bytes of `value` to `out` (a caller's struct of
/// `size` bytes, possibly from an older or newer header) and sets its size field.
///
/// # Safety
/// `out` is valid for `size` bytes of writes.
unsafe fn write_prefix<T: Copy>(out: *mut T, size: usize, value: &T) -> Result<(), Failure> {
    if size < 4 {
        return fail(FDSCS_ERR_INVALID_ARGUMENT, format!("struct size {size} is too small"));
    }
    let n = size.min(size_of::<T>());
    // SAFETY: `value` is a live T of size_of::<T>() ≥ n bytes; the caller
    // guarantees `out` holds `size` ≥ n writable bytes; the two cannot overlap
    // (one is our stack value).
    unsafe { std::ptr::copy_nonoverlapping(value as *const T as *const u8, out as *mut u8, n) };
    // SAFETY: size ≥ 4 bytes are writable and every such struct starts with its u32 size.
    unsafe { std::ptr::write_unaligned(out as *mut u32, n as u32) };
    Ok(())
}

/// Reads a caller's struct that starts with its `u32` size: fields past that
/// size keep `default`'s values; a struct larger than this library knows is
/// accepted only when its unknown tail is zero (a newer header's defaults).
///
/// # Safety
/// `ptr` is NULL or points to a struct whose first `u32` is its size in bytes.
unsafe fn read_sized<T: Copy>(ptr: *const T, default: T, what: &str) -> Result<T, Failure> {
    if ptr.is_null() {
        return Ok(default);
    }
    // SAFETY: the caller guarantees at least the leading u32 size field is readable.
    let size = unsafe { std::ptr::read_unaligned(ptr as *const u32) } as usize;
    if size < 8 {
        return fail(FDSCS_ERR_INVALID_ARGUMENT, format!("{what}.struct_size is {size}; fill it with {what}_default"));
    }
    if size > size_of::<T>() {
        // SAFETY: the caller states `size` bytes are readable.
        let tail = unsafe { std::slice::from_raw_parts((ptr as *const u8).add(size_of::<T>()), size - size_of::<T>()) };
        if tail.iter().any(|&b| b != 0) {
            return fail(
                FDSCS_ERR_UNSUPPORTED,
                format!(
                    "{what} is {size} bytes, from a newer fdscs.h than this library (ABI {FDSCS_ABI_VERSION}, {} bytes)",
                    size_of::<T>()
                ),
            );
        }
    }
    let mut value = default;
    let n = size.min(size_of::<T>());
    // SAFETY: `n` bytes are readable at `ptr` (the caller's size) and writable in `value`.
    unsafe { std::ptr::copy_nonoverlapping(ptr as *const u8, &mut value as *mut T as *mut u8, n) };
    Ok(value)
}

const DEFAULT_OPTIONS: fdscs_options = fdscs_options {
    struct_size: size_of::<fdscs_options>() as u32,
    threads: 0,
    precision: FDSCS_PRECISION_EXACT,
    reserved: 0,
    max_pixels: 0,
};

const DEFAULT_OUTPUTS: fdscs_outputs = fdscs_outputs {
    struct_size: size_of::<fdscs_outputs>() as u32,
    reserved: 0,
    disparity: std::ptr::null_mut(),
    disparity_stride: 0,
    disparity_size: 0,
    lr_check: 0,
    lr_threshold: 0.0,
    max_disparity: 0.0,
    reserved2: 0,
    confidence: std::ptr::null_mut(),
    confidence_stride: 0,
    confidence_size: 0,
};

/// The library's version, e.g. "0.1.0" (a static string).
#[unsafe(no_mangle)]
pub extern "C" fn fdscs_version() -> *const c_char {
    concat!(env!("CARGO_PKG_VERSION"), "\0").as_ptr() as *const c_char
}

/// `FDSCS_ABI_VERSION` of the library that is loaded (compare with the header's).
#[unsafe(no_mangle)]
pub extern "C" fn fdscs_abi_version() -> u32 {
    FDSCS_ABI_VERSION
}

/// The message of the last failed call on this thread ("" after a success).
/// Valid until the next fdscs call on the same thread; never NULL.
#[unsafe(no_mangle)]
pub extern "C" fn fdscs_last_error() -> *const c_char {
    LAST_ERROR.with(|e| e.borrow().as_ptr())
}

/// A static name for a status value ("FDSCS_ERR_BAD_IMAGE", …; "unknown" for
/// a value that is no status). Takes an `int` so any value is safe to pass.
#[unsafe(no_mangle)]
pub extern "C" fn fdscs_status_name(status: i32) -> *const c_char {
    const NAMES: [&std::ffi::CStr; 11] = [
        c"FDSCS_OK",
        c"FDSCS_ERR_NULL",
        c"FDSCS_ERR_INVALID_ARGUMENT",
        c"FDSCS_ERR_INVALID_HANDLE",
        c"FDSCS_ERR_WEIGHTS_NOT_FOUND",
        c"FDSCS_ERR_BAD_WEIGHTS",
        c"FDSCS_ERR_BAD_IMAGE",
        c"FDSCS_ERR_IO",
        c"FDSCS_ERR_BUSY",
        c"FDSCS_ERR_UNSUPPORTED",
        c"FDSCS_ERR_INTERNAL",
    ];
    usize::try_from(status).ok().and_then(|i| NAMES.get(i)).map_or(c"unknown".as_ptr(), |n| n.as_ptr())
}

/// Writes the default options into `options`, a struct of `size` bytes
/// (pass `sizeof *options`), and sets its `struct_size`.
///
/// # Safety
/// `options` is NULL or valid for `size` bytes of writes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fdscs_options_default(options: *mut fdscs_options, size: usize) -> fdscs_status {
    guard(|| {
        if options.is_null() {
            return fail(FDSCS_ERR_NULL, "fdscs_options_default: options is NULL");
        }
        // SAFETY: non-NULL, and the caller states `size` writable bytes.
        unsafe { write_prefix(options, size, &DEFAULT_OPTIONS) }
    })
}

/// Clears `outputs` (a struct of `size` bytes: pass `sizeof *outputs`): no
/// output wanted, and sets its `struct_size`.
///
/// # Safety
/// `outputs` is NULL or valid for `size` bytes of writes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fdscs_outputs_default(outputs: *mut fdscs_outputs, size: usize) -> fdscs_status {
    guard(|| {
        if outputs.is_null() {
            return fail(FDSCS_ERR_NULL, "fdscs_outputs_default: outputs is NULL");
        }
        // SAFETY: non-NULL, and the caller states `size` writable bytes.
        unsafe { write_prefix(outputs, size, &DEFAULT_OUTPUTS) }
    })
}

fn engine_options(o: &fdscs_options) -> Result<EngineOptions, Failure> {
    let mut options = EngineOptions::default();
    if o.threads != 0 {
        options.threads = Some(o.threads as usize);
    }
    options.precision = match o.precision {
        FDSCS_PRECISION_EXACT => Precision::Exact,
        FDSCS_PRECISION_FAST => Precision::Fast,
        p => {
            return fail(
                FDSCS_ERR_INVALID_ARGUMENT,
                format!("fdscs_options.precision is {p}; use 0 (exact) or 1 (fast)"),
            );
        }
    };
    if o.reserved != 0 {
        return fail(FDSCS_ERR_INVALID_ARGUMENT, "fdscs_options.reserved must be 0");
    }
    if o.max_pixels != 0 {
        options.max_pixels = usize::try_from(o.max_pixels).unwrap_or(usize::MAX);
    }
    Ok(options)
}

/// Creates an engine. `weights_path` NULL = the usual lookup (`$FDSCS_WEIGHTS`,
/// then `$XDG_DATA_HOME/fdscs/bn600k.npz` or `~/.local/share/fdscs/bn600k.npz`);
/// `options` NULL = defaults. On success `*engine` is the new handle; on
/// failure it is NULL.
///
/// # Safety
/// `weights_path` is NULL or a NUL-terminated string; `options` is NULL or a
/// filled `fdscs_options`; `engine` is NULL or writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fdscs_engine_create(
    weights_path: *const c_char,
    options: *const fdscs_options,
    engine: *mut *mut fdscs_engine,
) -> fdscs_status {
    guard(|| {
        if engine.is_null() {
            return fail(FDSCS_ERR_NULL, "fdscs_engine_create: engine (the handle's address) is NULL");
        }
        // SAFETY: non-NULL and writable by the contract.
        unsafe { engine.write(std::ptr::null_mut()) };
        // SAFETY: NULL or a filled options struct, by the contract.
        let o = unsafe { read_sized(options, DEFAULT_OPTIONS, "fdscs_options") }?;
        let options = engine_options(&o)?;
        let path = if weights_path.is_null() {
            None
        } else {
            // SAFETY: a NUL-terminated string by the contract.
            let bytes = unsafe { CStr::from_ptr(weights_path) }.to_bytes();
            Some(path_of(bytes))
        };
        let model = Model::load_default(path.as_deref()).map_err(engine_failure)?;
        let built = Engine::with_options(model, options).map_err(engine_failure)?;
        let notice = CString::new(built.notice().unwrap_or("").replace('\0', "")).unwrap_or_default();
        let tier = CString::new(built.tier()).unwrap_or_default();
        let slot = Slot {
            engine: built,
            left: Vec::new(),
            right: Vec::new(),
            disparity: Vec::new(),
            confidence: Vec::new(),
            notice,
            tier,
        };
        let id = NEXT_HANDLE.fetch_add(1, Ordering::Relaxed);
        registry(|map| map.insert(id, Arc::new(Mutex::new(slot))));
        // SAFETY: as above. The handle is a number, never dereferenced.
        unsafe { engine.write(id as usize as *mut fdscs_engine) };
        Ok(())
    })
}

#[cfg(unix)]
fn path_of(bytes: &[u8]) -> std::path::PathBuf {
    use std::os::unix::ffi::OsStrExt;
    std::path::PathBuf::from(std::ffi::OsStr::from_bytes(bytes))
}

#[cfg(not(unix))]
fn path_of(bytes: &[u8]) -> std::path::PathBuf {
    std::path::PathBuf::from(String::from_utf8_lossy(bytes).into_owned())
}

fn registry<R>(f: impl FnOnce(&mut HashMap<u64, Shared>) -> R) -> R {
    // A panic never happens while the registry is held, so poison carries no
    // broken state: take the map either way.
    let mut guard = ENGINES.lock().unwrap_or_else(|p| p.into_inner());
    f(guard.get_or_insert_with(HashMap::new))
}

fn lookup(engine: *mut fdscs_engine, call: &str) -> Result<Shared, Failure> {
    if engine.is_null() {
        return fail(FDSCS_ERR_NULL, format!("{call}: engine is NULL"));
    }
    let id = engine as usize as u64;
    registry(|map| map.get(&id).cloned()).ok_or_else(|| {
        Failure(FDSCS_ERR_INVALID_HANDLE, format!("{call}: {id:#x} is not a live engine (destroyed, or never created)"))
    })
}

fn with_slot(engine: *mut fdscs_engine, call: &str, body: impl FnOnce(&mut Slot) -> CallResult) -> CallResult {
    let shared = lookup(engine, call)?;
    let mut slot = match shared.try_lock() {
        Ok(slot) => slot,
        Err(TryLockError::WouldBlock) => {
            return fail(
                FDSCS_ERR_BUSY,
                format!("{call}: another thread is using this engine; use one engine per thread"),
            );
        }
        Err(TryLockError::Poisoned(_)) => {
            return fail(FDSCS_ERR_INTERNAL, format!("{call}: this engine failed internally earlier; destroy it"));
        }
    };
    body(&mut slot)
}

/// Releases an engine and its memory. NULL is a no-op; a handle that was
/// already destroyed is `FDSCS_ERR_INVALID_HANDLE`. If another thread is still
/// inside a call on it, the memory goes when that call returns.
#[unsafe(no_mangle)]
pub extern "C" fn fdscs_engine_destroy(engine: *mut fdscs_engine) -> fdscs_status {
    guard(|| {
        if engine.is_null() {
            return Ok(());
        }
        let id = engine as usize as u64;
        match registry(|map| map.remove(&id)) {
            Some(_) => Ok(()),
            None => fail(FDSCS_ERR_INVALID_HANDLE, format!("fdscs_engine_destroy: {id:#x} is not a live engine")),
        }
    })
}

/// One of a slot's strings, or "" for a handle that is not a live engine or
/// one that another thread is running (the accessors never wait for a frame).
/// The CString lives in the slot, which lives until the handle is destroyed.
fn slot_text(engine: *mut fdscs_engine, function: &str, text: fn(&Slot) -> &CString) -> *const c_char {
    match lookup(engine, function) {
        Ok(shared) => match shared.try_lock() {
            Ok(slot) => text(&slot).as_ptr(),
            Err(_) => c"".as_ptr(),
        },
        Err(_) => c"".as_ptr(),
    }
}

/// The engine's notice: why it runs differently from what its options asked
/// (e.g. "fast" on a CPU without the instructions), or "". Valid until the engine is destroyed.
#[unsafe(no_mangle)]
pub extern "C" fn fdscs_engine_notice(engine: *mut fdscs_engine) -> *const c_char {
    slot_text(engine, "fdscs_engine_notice", |slot| &slot.notice)
}

/// The kernel tier the engine runs: "fp32", "neon-dotprod", "avx2", "avx-vnni", "avx512-vnni",
/// "avx512-bf16", "amx" (`FDSCS_ISA` caps it), a reference entry's name, or
/// "gpu"; "" for a handle that is not a live engine or while another thread
/// runs it. Valid until the engine is destroyed.
#[unsafe(no_mangle)]
pub extern "C" fn fdscs_engine_tier(engine: *mut fdscs_engine) -> *const c_char {
    slot_text(engine, "fdscs_engine_tier", |slot| &slot.tier)
}

/// Checks a caller's image and returns its pixels as one contiguous
/// `width × height × 3` slice: itself when rows are packed, else a copy in `staging`.
///
/// # Safety
/// `img.data` is valid for `img.size` bytes of reads (the caller's statement).
unsafe fn packed_rgb<'a>(img: &'a fdscs_image, side: &str, staging: &'a mut Vec<u8>) -> Result<&'a [u8], Failure> {
    if img.data.is_null() {
        return fail(FDSCS_ERR_NULL, format!("{side} image: data is NULL"));
    }
    let (w, h) = (img.width as usize, img.height as usize);
    let row = w.checked_mul(3).ok_or_else(|| Failure(FDSCS_ERR_INVALID_ARGUMENT, "width overflows".into()))?;
    if w == 0 || h == 0 {
        return fail(FDSCS_ERR_BAD_IMAGE, format!("{side} image is {w}x{h}"));
    }
    if img.stride < row {
        return fail(
            FDSCS_ERR_INVALID_ARGUMENT,
            format!("{side} image: stride {} is below 3 x width = {row}", img.stride),
        );
    }
    let needed = img.stride.checked_mul(h - 1).and_then(|n| n.checked_add(row));
    if needed.is_none_or(|n| img.size < n) {
        return fail(
            FDSCS_ERR_INVALID_ARGUMENT,
            format!(
                "{side} image: buffer of {} bytes is too small for {w}x{h} with stride {} (needs {})",
                img.size,
                img.stride,
                needed.map_or("more than memory holds".to_string(), |n| n.to_string())
            ),
        );
    }
    // SAFETY: non-NULL, and the caller states `size` readable bytes, checked to
    // cover every row read below.
    let bytes = unsafe { std::slice::from_raw_parts(img.data, img.size) };
    if img.stride == row {
        return Ok(&bytes[..row * h]);
    }
    staging.clear();
    for y in 0..h {
        staging.extend_from_slice(&bytes[y * img.stride..y * img.stride + row]);
    }
    Ok(staging)
}

/// The bytes `n` values at `p` span, as addresses (saturating: a stated size
/// past the address space still meets everything after `p`).
fn span<T>(p: *const T, n: usize) -> (usize, usize) {
    let start = p as usize;
    (start, start.saturating_add(n.saturating_mul(std::mem::size_of::<T>())))
}

/// Each output buffer apart from both images' data and from the other output,
/// by the sizes the caller states (the slices made of them).
fn check_disjoint(left: &fdscs_image, right: &fdscs_image, o: &fdscs_outputs) -> Result<(), Failure> {
    let meet = |a: (usize, usize), b: (usize, usize)| a.0 < b.1 && b.0 < a.1;
    let outs = [("disparity", o.disparity, o.disparity_size), ("confidence", o.confidence, o.confidence_size)];
    for (name, p, n) in outs.into_iter().filter(|(_, p, _)| !p.is_null()) {
        for (side, img) in [("left", left), ("right", right)] {
            if !img.data.is_null() && meet(span(p, n), span(img.data, img.size)) {
                return fail(FDSCS_ERR_INVALID_ARGUMENT, format!("outputs->{name} overlaps the {side} image's data"));
            }
        }
    }
    if !o.disparity.is_null()
        && !o.confidence.is_null()
        && meet(span(o.disparity, o.disparity_size), span(o.confidence, o.confidence_size))
    {
        return fail(FDSCS_ERR_INVALID_ARGUMENT, "the confidence and disparity buffers overlap");
    }
    Ok(())
}

/// Estimates the disparity of a rectified pair into the caller's buffers.
/// Both images have one size; `outputs->disparity` receives `height` rows of
/// `width` floats (left-image pixels, the authors' model's output).
///
/// # Safety
/// `left`/`right` are NULL or point to `fdscs_image`s whose `data` holds
/// `size` readable bytes; `outputs` is NULL or a filled `fdscs_outputs` whose
/// buffers hold their stated sizes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fdscs_engine_infer(
    engine: *mut fdscs_engine,
    left: *const fdscs_image,
    right: *const fdscs_image,
    outputs: *const fdscs_outputs,
) -> fdscs_status {
    guard(|| {
        if left.is_null() || right.is_null() || outputs.is_null() {
            return fail(FDSCS_ERR_NULL, "fdscs_engine_infer: left, right and outputs must not be NULL");
        }
        // SAFETY: non-NULL pointers to caller structs, by the contract.
        let (left, right) = unsafe { (*left, *right) };
        // SAFETY: a filled outputs struct, by the contract.
        let outputs = unsafe { read_sized(outputs, DEFAULT_OUTPUTS, "fdscs_outputs") }?;
        // Before any slice is made of them: an output that shares memory with
        // an image or with the other output would be written while read.
        check_disjoint(&left, &right, &outputs)?;
        with_slot(engine, "fdscs_engine_infer", |slot| {
            let Slot { engine, left: left_buf, right: right_buf, disparity: disp_buf, confidence: conf_buf, .. } = slot;
            // SAFETY: each image's data holds its stated size, by the contract.
            let l = unsafe { packed_rgb(&left, "left", left_buf) }?;
            // SAFETY: as above.
            let r = unsafe { packed_rgb(&right, "right", right_buf) }?;
            let li = Image { width: left.width as usize, height: left.height as usize, rgb: l };
            let ri = Image { width: right.width as usize, height: right.height as usize, rgb: r };
            engine::validate_pair(&li, &ri, engine.max_pixels()).map_err(engine_failure)?;
            let (w, h) = (li.width, li.height);
            if outputs.disparity.is_null() && !outputs.confidence.is_null() {
                return fail(FDSCS_ERR_NULL, "outputs->confidence needs outputs->disparity too");
            }
            if outputs.disparity.is_null() {
                // Nothing asked for: still a valid call (checks the pair, warms the buffers).
                disp_buf.resize(w * h, 0.0);
                return engine.infer_into(&li, &ri, disp_buf).map_err(engine_failure);
            }
            // SAFETY: the caller states `disparity_size` writable floats at `disparity`.
            let out = unsafe {
                Strided::new(outputs.disparity, outputs.disparity_stride, outputs.disparity_size, w, h, "disparity")
            }?;
            let confidence = if outputs.confidence.is_null() {
                None
            } else {
                // SAFETY: as above, for `confidence`; apart from `disparity` (`check_disjoint`).
                Some(unsafe {
                    Strided::new(
                        outputs.confidence,
                        outputs.confidence_stride,
                        outputs.confidence_size,
                        w,
                        h,
                        "confidence",
                    )
                }?)
            };
            let lr_check = (outputs.lr_check != 0).then(|| {
                let threshold = if outputs.lr_threshold == 0.0 { 1.0 } else { outputs.lr_threshold };
                engine::LrCheck { threshold }
            });
            let max_disparity = (outputs.max_disparity != 0.0).then_some(outputs.max_disparity);
            let mut out = out;
            let mut confidence = confidence;
            let disparity = out.packed(disp_buf);
            let rated = confidence.as_mut().map(|c| c.packed(conf_buf));
            let asked =
                engine::Outputs { lr_check, max_disparity, confidence: rated, ..engine::Outputs::disparity(disparity) };
            engine.run(&li, &ri, asked).map_err(engine_failure)?;
            out.unstage(disp_buf);
            if let Some(c) = &mut confidence {
                c.unstage(conf_buf);
            }
            Ok(())
        })
    })
}

/// A caller's strided float map, `h` rows of `w`, checked to fit its stated size.
struct Strided<'a> {
    data: &'a mut [f32],
    stride: usize,
    width: usize,
    height: usize,
}

impl<'a> Strided<'a> {
    /// # Safety
    /// `ptr` is non-NULL (the caller checks) and points to `size` writable
    /// floats that nothing else uses during the call.
    unsafe fn new(
        ptr: *mut f32,
        stride: usize,
        size: usize,
        w: usize,
        h: usize,
        name: &str,
    ) -> Result<Strided<'a>, Failure> {
        if stride < w {
            return fail(
                FDSCS_ERR_INVALID_ARGUMENT,
                format!("{name}_stride {stride} is below the width {w} (strides count floats)"),
            );
        }
        let needed = stride.checked_mul(h - 1).and_then(|n| n.checked_add(w));
        if needed.is_none_or(|n| size < n) {
            return fail(
                FDSCS_ERR_INVALID_ARGUMENT,
                format!("{name} buffer of {size} floats is too small for {w}x{h} with stride {stride}"),
            );
        }
        // SAFETY: non-NULL, `size` writable floats by the contract, checked to
        // cover every row written; not aliased during the call.
        let data = unsafe { std::slice::from_raw_parts_mut(ptr, size) };
        Ok(Strided { data, stride, width: w, height: h })
    }

    /// Where the engine writes: the caller's buffer when its rows are packed, else `staging`.
    fn packed<'s>(&'s mut self, staging: &'s mut Vec<f32>) -> &'s mut [f32] {
        let n = self.width * self.height;
        if self.stride == self.width {
            return &mut self.data[..n];
        }
        staging.resize(n, 0.0);
        staging
    }

    /// Copies `staging` into the caller's rows (nothing when the engine wrote them directly).
    fn unstage(&mut self, staging: &[f32]) {
        if self.stride == self.width {
            return;
        }
        for (y, row) in staging.chunks_exact(self.width).enumerate() {
            self.data[y * self.stride..y * self.stride + self.width].copy_from_slice(row);
        }
    }
}
