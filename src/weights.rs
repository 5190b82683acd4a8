//! Reader for the authors' `bn600k.npz`: a zip of stored `.npy` arrays.
//!
//! Everything is checked before it is trusted: zip structure, CRC-32 of each
//! entry, the `.npy` header (little-endian float32, C order), the data size
//! against the header (computed with overflow checks and compared with the bytes
//! really present before anything is allocated), finiteness, and finally every
//! name and shape against the network's layer table.

use crate::error::{Error, Result};
use std::path::Path;

/// Largest weights file we agree to read (the real one is 3.8 MB).
pub const MAX_WEIGHTS_FILE_BYTES: u64 = 64 << 20;

/// One decoded `.npy` array.
#[derive(Clone, Debug, PartialEq)]
pub struct Tensor {
    pub name: String,
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

/// Reads a weights file from disk (at most [`MAX_WEIGHTS_FILE_BYTES`] read,
/// whatever its metadata says) and decodes all its tensors. Errors about the
/// contents name the file ([`Error::InFile`]).
pub fn read_npz_file(path: &Path) -> Result<Vec<Tensor>> {
    let bytes = crate::files::read_bounded(path, MAX_WEIGHTS_FILE_BYTES)?;
    read_npz(&bytes).map_err(|e| e.in_file(path))
}

fn corrupt(offset: u64, reason: impl Into<String>) -> Error {
    Error::CorruptArchive { offset, reason: reason.into() }
}

/// Little-endian field reader with bounds checks that report the offset.
struct Bytes<'a>(&'a [u8]);

impl Bytes<'_> {
    fn slice(&self, at: u64, len: u64) -> Result<&[u8]> {
        let end = at.checked_add(len).ok_or_else(|| corrupt(at, "offset overflow"))?;
        if end > self.0.len() as u64 {
            return Err(corrupt(at, format!("needs {len} bytes but the file ends at {}", self.0.len())));
        }
        Ok(&self.0[at as usize..end as usize])
    }
    fn u16(&self, at: u64) -> Result<u16> {
        Ok(u16::from_le_bytes(self.slice(at, 2)?.try_into().expect("2 bytes")))
    }
    fn u32(&self, at: u64) -> Result<u32> {
        Ok(u32::from_le_bytes(self.slice(at, 4)?.try_into().expect("4 bytes")))
    }
    fn u64(&self, at: u64) -> Result<u64> {
        Ok(u64::from_le_bytes(self.slice(at, 8)?.try_into().expect("8 bytes")))
    }
}

const EOCD_SIG: u32 = 0x0605_4b50;
const ZIP64_LOCATOR_SIG: u32 = 0x0706_4b50;
const ZIP64_EOCD_SIG: u32 = 0x0606_4b50;
const CENTRAL_SIG: u32 = 0x0201_4b50;
const LOCAL_SIG: u32 = 0x0403_4b50;

/// One central-directory entry, sizes resolved through zip64 extras.
struct Entry {
    name: String,
    method: u16,
    crc: u32,
    compressed: u64,
    uncompressed: u64,
    local_offset: u64,
}

/// Decodes every tensor of an in-memory `.npz`.
pub fn read_npz(data: &[u8]) -> Result<Vec<Tensor>> {
    let file = Bytes(data);
    let len = data.len() as u64;
    if len < 22 {
        return Err(corrupt(0, format!("{len} bytes is too short to be a zip archive")));
    }
    // End of central directory: the last 22..22+65535 bytes.
    let earliest = len.saturating_sub(22 + 0xFFFF);
    let eocd = (earliest..=len - 22)
        .rev()
        .find(|&at| file.u32(at).ok() == Some(EOCD_SIG))
        .ok_or_else(|| corrupt(len, "no end-of-central-directory record (not a zip archive?)"))?;
    let mut entries = file.u16(eocd + 10)? as u64;
    let mut cd_size = file.u32(eocd + 12)? as u64;
    let mut cd_offset = file.u32(eocd + 16)? as u64;
    if entries == 0xFFFF || cd_size == 0xFFFF_FFFF || cd_offset == 0xFFFF_FFFF {
        let locator = eocd.checked_sub(20).ok_or_else(|| corrupt(eocd, "zip64 locator missing"))?;
        if file.u32(locator)? != ZIP64_LOCATOR_SIG {
            return Err(corrupt(locator, "zip64 locator missing"));
        }
        let record = file.u64(locator + 8)?;
        if file.u32(record)? != ZIP64_EOCD_SIG {
            return Err(corrupt(record, "zip64 end record missing"));
        }
        entries = file.u64(record + 32)?;
        cd_size = file.u64(record + 40)?;
        cd_offset = file.u64(record + 48)?;
    }
    if cd_offset.checked_add(cd_size).is_none_or(|end| end > eocd) {
        return Err(corrupt(eocd, "central directory lies outside the file"));
    }
    if entries > cd_size / 46 {
        return Err(corrupt(eocd, format!("{entries} entries cannot fit in a {cd_size}-byte central directory")));
    }

    let mut tensors = Vec::with_capacity(entries as usize);
    let mut at = cd_offset;
    for _ in 0..entries {
        let entry = central_entry(&file, at)?;
        at += 46 + file.u16(at + 28)? as u64 + file.u16(at + 30)? as u64 + file.u16(at + 32)? as u64;
        tensors.push(read_entry(&file, &entry, cd_offset)?);
    }
    Ok(tensors)
}

fn central_entry(file: &Bytes, at: u64) -> Result<Entry> {
    if file.u32(at)? != CENTRAL_SIG {
        return Err(corrupt(at, "bad central directory entry signature"));
    }
    let method = file.u16(at + 10)?;
    let crc = file.u32(at + 16)?;
    let mut compressed = file.u32(at + 20)? as u64;
    let mut uncompressed = file.u32(at + 24)? as u64;
    let name_len = file.u16(at + 28)? as u64;
    let extra_len = file.u16(at + 30)? as u64;
    let mut local_offset = file.u32(at + 42)? as u64;
    let name = String::from_utf8(file.slice(at + 46, name_len)?.to_vec())
        .map_err(|_| corrupt(at + 46, "entry name is not UTF-8"))?;
    // Zip64 extra field (id 1): the 0xFFFFFFFF fields, in this order.
    let extra = file.slice(at + 46 + name_len, extra_len)?;
    let mut i = 0;
    while i + 4 <= extra.len() {
        let id = u16::from_le_bytes([extra[i], extra[i + 1]]);
        let size = u16::from_le_bytes([extra[i + 2], extra[i + 3]]) as usize;
        let body =
            extra.get(i + 4..i + 4 + size).ok_or_else(|| corrupt(at + 46 + name_len, "truncated extra field"))?;
        if id == 1 {
            let mut fields = body.chunks_exact(8).map(|c| u64::from_le_bytes(c.try_into().expect("8 bytes")));
            for slot in [&mut uncompressed, &mut compressed, &mut local_offset] {
                if *slot == 0xFFFF_FFFF {
                    *slot = fields.next().ok_or_else(|| corrupt(at, "zip64 extra field too short"))?;
                }
            }
        }
        i += 4 + size;
    }
    Ok(Entry { name, method, crc, compressed, uncompressed, local_offset })
}

fn read_entry(file: &Bytes, entry: &Entry, cd_offset: u64) -> Result<Tensor> {
    let Some(name) = entry.name.strip_suffix(".npy") else {
        return Err(Error::UnexpectedTensor { name: entry.name.clone() });
    };
    if entry.method != 0 {
        return Err(Error::CompressedEntry { name: name.to_string(), method: entry.method });
    }
    if entry.compressed != entry.uncompressed {
        return Err(corrupt(entry.local_offset, format!("stored entry {name} has differing sizes")));
    }
    let at = entry.local_offset;
    if file.u32(at)? != LOCAL_SIG {
        return Err(corrupt(at, format!("bad local header signature for {name}")));
    }
    let start = at + 30 + file.u16(at + 26)? as u64 + file.u16(at + 28)? as u64;
    if start.checked_add(entry.compressed).is_none_or(|end| end > cd_offset) {
        return Err(corrupt(start, format!("data of {name} runs past the end of the entries")));
    }
    let body = file.slice(start, entry.compressed)?;
    if crc32(body) != entry.crc {
        return Err(corrupt(start, format!("CRC-32 mismatch in {name} (damaged data)")));
    }
    parse_npy(name, body)
}

/// Parses one `.npy` (versions 1–3) holding little-endian float32 in C order.
pub fn parse_npy(name: &str, body: &[u8]) -> Result<Tensor> {
    let bad = |reason: &str| Error::BadTensorHeader { name: name.to_string(), reason: reason.to_string() };
    if body.len() < 10 || &body[..6] != b"\x93NUMPY" {
        return Err(bad("missing \\x93NUMPY magic"));
    }
    let (header_len, header_start) = match body[6] {
        1 => (u16::from_le_bytes([body[8], body[9]]) as usize, 10usize),
        2 | 3 if body.len() >= 12 => (u32::from_le_bytes(body[8..12].try_into().expect("4 bytes")) as usize, 12),
        v => return Err(bad(&format!("unsupported .npy version {v}"))),
    };
    let header = body
        .get(header_start..header_start.saturating_add(header_len))
        .ok_or_else(|| bad("header runs past the entry"))?;
    let header = std::str::from_utf8(header).map_err(|_| bad("header is not text"))?;
    let descr = dict_value(header, "descr").ok_or_else(|| bad("no 'descr'"))?;
    let descr = descr.trim_matches(|c| c == '\'' || c == '"');
    if descr != "<f4" {
        return Err(Error::WrongDtype { name: name.to_string(), descr: descr.to_string() });
    }
    match dict_value(header, "fortran_order") {
        Some("False") => {}
        Some("True") => {
            return Err(Error::FortranOrder { name: name.to_string() });
        }
        _ => return Err(bad("no boolean 'fortran_order'")),
    }
    let shape_text = dict_value(header, "shape").ok_or_else(|| bad("no 'shape'"))?;
    let shape_text =
        shape_text.strip_prefix('(').and_then(|s| s.strip_suffix(')')).ok_or_else(|| bad("shape is not a tuple"))?;
    let shape: Vec<usize> = shape_text
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<usize>().map_err(|_| bad("shape holds a non-integer")))
        .collect::<Result<_>>()?;
    let count =
        shape.iter().try_fold(1u64, |acc, &d| acc.checked_mul(d as u64)).ok_or_else(|| bad("shape overflows"))?;
    let expected = count.checked_mul(4).ok_or_else(|| bad("shape overflows"))?;
    let data = &body[header_start + header_len..];
    if data.len() as u64 != expected {
        return Err(Error::WrongDataSize { name: name.to_string(), expected, found: data.len() as u64 });
    }
    // Only now, with the size proven to be the bytes in hand, allocate.
    let values: Vec<f32> = data.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes"))).collect();
    if let Some((index, &value)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(Error::NonFinite { name: name.to_string(), index, value });
    }
    Ok(Tensor { name: name.to_string(), shape, data: values })
}

/// The raw text of `'key': value` in a numpy header dict (value up to the next
/// top-level comma or closing brace; tuples kept whole).
fn dict_value<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    let pattern = format!("'{key}':");
    let start = header.find(&pattern)? + pattern.len();
    let rest = header[start..].trim_start();
    let end = if rest.starts_with('(') { rest.find(')')? + 1 } else { rest.find([',', '}']).unwrap_or(rest.len()) };
    Some(rest[..end].trim())
}

/// CRC-32 (IEEE, reflected), as zip stores it.
pub fn crc32(data: &[u8]) -> u32 {
    const TABLE: [u32; 256] = {
        let mut table = [0u32; 256];
        let mut i = 0;
        while i < 256 {
            let mut c = i as u32;
            let mut k = 0;
            while k < 8 {
                c = if c & 1 != 0 { 0xEDB8_8320 ^ (c >> 1) } else { c >> 1 };
                k += 1;
            }
            table[i] = c;
            i += 1;
        }
        table
    };
    !data.iter().fold(!0u32, |c, &b| TABLE[((c ^ b as u32) & 0xFF) as usize] ^ (c >> 8))
}
