//! `eval`'s KITTI 16-bit ground-truth reader.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    if let Ok((d, w, h)) = fdscs::io::parse_kitti_png(data) {
        assert_eq!(d.len(), w * h);
    }
});
