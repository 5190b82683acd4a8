//! Buffers that start on a cache line.
//!
//! A large `Vec` starts wherever the allocator puts it (glibc: 16 bytes past a
//! page for an mmap'd block), so every 64-byte vector or tile row read from it
//! spans two cache lines, and costs two L1 accesses: the AMX kernels run
//! markedly faster once the staged rows start on a line (docs/perf-log.md).

use bytemuck::Pod;
use std::ops::{Deref, DerefMut};

/// Bytes of a cache line (and of one AMX tile row, and of one 512-bit vector).
pub const CACHE_LINE: usize = 64;

/// A zero-initialised run of `T` whose first element starts on a cache line.
/// Dereferences to `[T]`. It over-allocates by one line and starts at the
/// first aligned element: an over-aligned allocation would be zeroed by
/// writing it (Rust's allocator only calls `calloc` for ordinary alignments),
/// which makes every page of a large, partly used buffer resident.
#[derive(Clone)]
pub struct AlignedBuf<T> {
    data: Vec<T>,
    start: usize,
    len: usize,
}

impl<T: Pod> AlignedBuf<T> {
    /// An empty buffer (allocates nothing).
    pub const fn new() -> Self {
        AlignedBuf { data: Vec::new(), start: 0, len: 0 }
    }

    /// `len` zeros.
    pub fn zeroed(len: usize) -> Self {
        assert!(size_of::<T>() > 0 && CACHE_LINE.is_multiple_of(size_of::<T>()), "elements tile a line");
        let slack = CACHE_LINE / size_of::<T>();
        let data: Vec<T> = bytemuck::zeroed_vec(len.checked_add(slack).expect("buffer size overflows"));
        let start = data.as_ptr().align_offset(CACHE_LINE);
        assert!(start < slack, "an aligned start inside the slack");
        AlignedBuf { data, start, len }
    }

    /// Makes the buffer at least `len` long, all zeros when it grows (the old
    /// contents are dropped first, so the two never coexist). Allocates only
    /// when it grows.
    pub fn reset_to_at_least(&mut self, len: usize) {
        if len > self.len {
            *self = Self::new();
            *self = Self::zeroed(len);
        }
    }
}

impl<T: Pod> Default for AlignedBuf<T> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T: Pod> Deref for AlignedBuf<T> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        &self.data[self.start..self.start + self.len]
    }
}

impl<T: Pod> DerefMut for AlignedBuf<T> {
    fn deref_mut(&mut self) -> &mut [T] {
        &mut self.data[self.start..self.start + self.len]
    }
}

impl<T> std::fmt::Debug for AlignedBuf<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "AlignedBuf({} elements)", self.len)
    }
}

/// `T` on a cache line (for stack buffers that tiles store into).
#[derive(Clone, Copy)]
#[repr(C, align(64))]
pub struct OnCacheLine<T>(pub T);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn starts_on_a_line_and_keeps_values() {
        for len in [0, 1, 31, 32, 33, 1000] {
            let mut buf = AlignedBuf::<u16>::zeroed(len);
            assert_eq!(buf.len(), len);
            assert!(buf.iter().all(|&v| v == 0));
            assert_eq!(buf.as_ptr() as usize % CACHE_LINE, 0, "len {len}");
            for (i, v) in buf.iter_mut().enumerate() {
                *v = i as u16;
            }
            buf.reset_to_at_least(len / 2);
            assert!(buf.iter().enumerate().all(|(i, &v)| v == i as u16), "a smaller length keeps the buffer");
            buf.reset_to_at_least(len + 100);
            assert_eq!(buf.len(), len + 100);
            assert_eq!(buf.as_ptr() as usize % CACHE_LINE, 0);
            assert!(buf.iter().all(|&v| v == 0));
        }
        assert_eq!(std::mem::align_of::<OnCacheLine<[f32; 4]>>(), CACHE_LINE);
    }
}
