//! Broken and hostile weights files: each gives its own typed error naming the
//! tensor or offset, and nothing allocates beyond the file's real size.

mod common;

use common::*;
use fdscs::weights::{crc32, read_npz};
use fdscs::{Error, Model};

/// A stored zip built in the test, like numpy's `savez`.
fn zip(entries: &[(&str, Vec<u8>)], method: u16) -> Vec<u8> {
    let mut out = Vec::new();
    let mut central = Vec::new();
    for (name, data) in entries {
        let offset = out.len() as u32;
        let crc = crc32(data);
        let header = |sig: u32, central: bool| {
            let mut h = Vec::new();
            h.extend_from_slice(&sig.to_le_bytes());
            if central {
                h.extend_from_slice(&20u16.to_le_bytes());
            }
            h.extend_from_slice(&20u16.to_le_bytes());
            h.extend_from_slice(&0u16.to_le_bytes());
            h.extend_from_slice(&method.to_le_bytes());
            h.extend_from_slice(&[0; 4]);
            h.extend_from_slice(&crc.to_le_bytes());
            h.extend_from_slice(&(data.len() as u32).to_le_bytes());
            h.extend_from_slice(&(data.len() as u32).to_le_bytes());
            h.extend_from_slice(&(name.len() as u16).to_le_bytes());
            h.extend_from_slice(&0u16.to_le_bytes());
            if central {
                h.extend_from_slice(&[0; 10]);
                h.extend_from_slice(&offset.to_le_bytes());
            }
            h.extend_from_slice(name.as_bytes());
            h
        };
        out.extend(header(0x0403_4b50, false));
        out.extend_from_slice(data);
        central.extend(header(0x0201_4b50, true));
    }
    let cd_offset = out.len() as u32;
    out.extend_from_slice(&central);
    out.extend_from_slice(&0x0605_4b50u32.to_le_bytes());
    out.extend_from_slice(&[0; 4]);
    out.extend_from_slice(&(entries.len() as u16).to_le_bytes());
    out.extend_from_slice(&(entries.len() as u16).to_le_bytes());
    out.extend_from_slice(&(central.len() as u32).to_le_bytes());
    out.extend_from_slice(&cd_offset.to_le_bytes());
    out.extend_from_slice(&0u16.to_le_bytes());
    out
}

fn npy(descr: &str, fortran: bool, shape: &str, values: &[u8]) -> Vec<u8> {
    let mut header = format!(
        "{{'descr': '{descr}', 'fortran_order': {}, 'shape': {shape}, }}",
        if fortran { "True" } else { "False" }
    );
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(values);
    out
}

fn f32s(values: &[f32]) -> Vec<u8> {
    values.iter().flat_map(|v| v.to_le_bytes()).collect()
}

/// The real weights as (entry name, bytes), to mutate one at a time.
fn real_entries() -> Option<Vec<(String, Vec<u8>)>> {
    let path = weights_path()?;
    let tensors = fdscs::weights::read_npz_file(&path).unwrap();
    Some(
        tensors
            .into_iter()
            .map(|t| {
                let shape = match t.shape.len() {
                    1 => format!("({},)", t.shape[0]),
                    _ => format!("({})", t.shape.iter().map(|d| d.to_string()).collect::<Vec<_>>().join(", ")),
                };
                (format!("{}.npy", t.name), npy("<f4", false, &shape, &f32s(&t.data)))
            })
            .collect(),
    )
}

fn model_from(entries: &[(String, Vec<u8>)]) -> Result<Model, Error> {
    let borrowed: Vec<(&str, Vec<u8>)> = entries.iter().map(|(n, d)| (n.as_str(), d.clone())).collect();
    Model::from_npz_bytes(&zip(&borrowed, 0))
}

#[test]
fn the_authors_file_loads_with_every_parameter() {
    let Some(model) = model() else { return };
    assert_eq!(model.parameter_count(), 946_289);
    // Our rebuilt archive of the same tensors loads too (the test's zip writer is sound).
    let Some(entries) = real_entries() else {
        return;
    };
    assert_eq!(entries.len(), 60);
    model_from(&entries).unwrap();
}

#[test]
fn missing_extra_duplicate_and_misshapen_tensors_are_named() {
    let Some(entries) = real_entries() else {
        return;
    };
    let without: Vec<_> = entries.iter().filter(|(n, _)| n != "u4_3_b.npy").cloned().collect();
    assert!(matches!(model_from(&without), Err(Error::MissingTensor { name }) if name == "u4_3_b"));

    let mut extra = entries.clone();
    extra.push(("bonus_w.npy".into(), npy("<f4", false, "(1,)", &f32s(&[1.0]))));
    let e = model_from(&extra).unwrap_err();
    assert!(matches!(&e, Error::UnexpectedTensor { name } if name == "bonus_w"), "{e}");
    assert!(e.to_string().contains("bonus_w"));

    let mut twice = entries.clone();
    twice.push(entries[3].clone());
    assert!(matches!(model_from(&twice), Err(Error::DuplicateTensor { name }) if name == "enc1_b"));

    let mut wrong = entries.clone();
    wrong[1] = ("enc0_b.npy".into(), npy("<f4", false, "(191,)", &f32s(&[0.5; 191])));
    let e = model_from(&wrong).unwrap_err();
    assert!(
        matches!(&e, Error::WrongShape { name, expected, found } if name == "enc0_b" && expected == &[192] && found == &[191]),
        "{e}"
    );
}

#[test]
fn dtype_order_and_values_are_checked() {
    for (descr, fortran) in [("<f8", false), (">f4", false), ("<i4", false)] {
        let data = npy(descr, fortran, "(2,)", &[0; 8]);
        let e = read_npz(&zip(&[("w.npy", data)], 0)).unwrap_err();
        assert!(matches!(&e, Error::WrongDtype { name, descr: d } if name == "w" && d == descr), "{e}");
    }
    let e = read_npz(&zip(&[("w.npy", npy("<f4", true, "(2,)", &f32s(&[1.0, 2.0])))], 0)).unwrap_err();
    assert!(matches!(e, Error::FortranOrder { .. }));
    for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        let e = read_npz(&zip(&[("w.npy", npy("<f4", false, "(3,)", &f32s(&[1.0, bad, 2.0])))], 0)).unwrap_err();
        assert!(matches!(e, Error::NonFinite { index: 1, .. }), "{e}");
    }
}

#[test]
fn a_header_claiming_a_huge_shape_is_refused_without_allocating() {
    // 2^62 floats claimed, 8 bytes present: must be a size error, not an allocation.
    let data = npy("<f4", false, "(4611686018427387904,)", &[0; 8]);
    let e = read_npz(&zip(&[("w.npy", data)], 0)).unwrap_err();
    assert!(matches!(e, Error::BadTensorHeader { .. } | Error::WrongDataSize { .. }), "{e}");
    let data = npy("<f4", false, "(1000000, 1000)", &[0; 8]);
    let e = read_npz(&zip(&[("w.npy", data)], 0)).unwrap_err();
    assert!(matches!(e, Error::WrongDataSize { expected: 4_000_000_000, found: 8, .. }), "{e}");
}

#[test]
fn archive_damage_is_a_corrupt_archive_error() {
    let good = zip(&[("w.npy", npy("<f4", false, "(4,)", &f32s(&[1.0, 2.0, 3.0, 4.0])))], 0);
    assert!(read_npz(&good).is_ok());
    assert!(matches!(read_npz(&[]), Err(Error::CorruptArchive { .. })));
    assert!(matches!(read_npz(b"this is plainly not a zip file at all, just text"), Err(Error::CorruptArchive { .. })));
    // Every truncation fails cleanly.
    for cut in 0..good.len() {
        assert!(read_npz(&good[..cut]).is_err(), "truncated at {cut} was accepted");
    }
    // A damaged central directory.
    let mut broken = good.clone();
    let cd = good.len() - 22 - (46 + 5);
    broken[cd] ^= 0xFF;
    assert!(matches!(read_npz(&broken), Err(Error::CorruptArchive { offset, .. }) if offset == cd as u64));
    // A flipped bit in the data: the CRC catches it.
    let mut flipped = good.clone();
    flipped[30 + 5 + 70] ^= 0x01;
    let e = read_npz(&flipped).unwrap_err();
    assert!(e.to_string().contains("CRC"), "{e}");
    // A compressed (deflate) entry.
    let compressed = zip(&[("w.npy", npy("<f4", false, "(4,)", &f32s(&[1.0; 4])))], 8);
    assert!(matches!(read_npz(&compressed), Err(Error::CompressedEntry { method: 8, .. })));
}

#[test]
fn missing_weights_say_where_to_get_them() {
    let e = fdscs::locate_weights(Some(std::path::Path::new("/nonexistent/bn600k.npz"))).unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains(fdscs::WEIGHTS_URL) && msg.contains(fdscs::WEIGHTS_SHA256) && msg.contains("fetch-weights"),
        "{msg}"
    );
}
