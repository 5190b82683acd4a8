//! The parsers' replay corpus, built in code rather than checked in as files:
//! edge cases, and every input that ever broke a parser. Names starting with
//! `valid` must parse; the others must be errors.

/// One input: which parser reads it, a name, its bytes.
pub struct Seed {
    pub parser: &'static str,
    pub name: &'static str,
    pub bytes: Vec<u8>,
}

const P2: &str = "P_rect_02: 721.5377 0 609.5593 44.8 0 721.5377 172.854 0 0 0 1 0\n";
const P3: &str = "P_rect_03: 721.5377 0 609.5593 -339.5 0 721.5377 172.854 0 0 0 1 0\n";

fn pfm(header: &str, data: &[u8]) -> Vec<u8> {
    [header.as_bytes(), data].concat()
}

fn floats(values: &[f32], big_endian: bool) -> Vec<u8> {
    values.iter().flat_map(|v| if big_endian { v.to_be_bytes() } else { v.to_le_bytes() }).collect()
}

/// A 40×12 16-bit grey PNG, a KITTI disparity map.
fn kitti_png() -> Vec<u8> {
    let data: Vec<u16> = (0..40 * 12).map(|i| (i * 97 % 65536) as u16).collect();
    let img = image::ImageBuffer::<image::Luma<u16>, _>::from_raw(40, 12, data).unwrap();
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png).unwrap();
    out.into_inner()
}

/// A 48×40 RGB JPEG.
fn jpeg() -> Vec<u8> {
    let img = image::RgbImage::from_fn(48, 40, |x, y| image::Rgb([(x * 5) as u8, (y * 6) as u8, ((x + y) * 3) as u8]));
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Jpeg).unwrap();
    out.into_inner()
}

pub fn corpus() -> Vec<Seed> {
    let seed = |parser, name, bytes: Vec<u8>| Seed { parser, name, bytes };
    let png = kitti_png();
    let mut huge = png.clone();
    // The IHDR claims 30000 × 30000 (its CRC no longer matches either).
    huge[16..20].copy_from_slice(&30000u32.to_be_bytes());
    huge[20..24].copy_from_slice(&30000u32.to_be_bytes());
    let jpg = jpeg();
    vec![
        seed("pfm", "colour", pfm("PF\n1 1\n-1\n", &[0; 12])),
        seed("pfm", "header-only", pfm("Pf\n2 2\n", &[])),
        seed("pfm", "huge-dims", pfm("Pf\n99999999999999 99999999999999\n-1\n", &[0; 4])),
        seed("pfm", "short-data", pfm("Pf\n2 2\n-1\n", &[0; 3])),
        seed("pfm", "valid-0x0", pfm("Pf\n0 0\n-1\n", &[])),
        seed("pfm", "valid-2x2-le", pfm("Pf\n2 2\n-1\n", &floats(&[1.0, 2.0, 3.0, 4.0], false))),
        seed("pfm", "valid-3x1-be", pfm("Pf\n3 1\n1.0\n", &floats(&[1.5, 2.5, 3.5], true))),
        seed("pfm", "zero-scale", pfm("Pf\n1 1\n0\n", &[0; 4])),
        seed(
            "calib",
            "eleven-values",
            format!("P_rect_02: 1 2 3 4 5 6 7 8 9 10 11\n{}", P3.replace("-339.5", "1")).into(),
        ),
        seed("calib", "nan-focal", format!("{}{P3}", P2.replacen("721.5377", "NaN", 1)).into()),
        seed("calib", "negative-baseline", format!("{}{}", P3.replace("03", "02"), P2.replace("02", "03")).into()),
        seed("calib", "no-p3", P2.into()),
        seed("calib", "valid-kitti", {
            let (p2, p3) = (P2.replace("44.8 ", "44.85728 "), P3.replace("-339.5 ", "-339.5242 "));
            format!("calib_time: 09-Jan-2012 13:57:47\n{p2}{p3}").into()
        }),
        seed("calib", "zero-focal", format!("{}{P3}", P2.replacen("721.5377", "0", 1)).into()),
        seed("image", "text-named-png", b"this is not an image\n".to_vec()),
        seed("image", "truncated-jpg", jpg[..jpg.len() / 3].to_vec()),
        seed("image", "valid-jpg", jpg),
        seed("kitti_png", "huge-header", huge),
        seed("kitti_png", "truncated", png[..png.len() / 2].to_vec()),
        seed("kitti_png", "valid-16bit", png),
    ]
}
