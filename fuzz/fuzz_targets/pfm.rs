//! `eval`'s PFM reader: a map whose size matches its header, or an error.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    if let Ok((d, w, h)) = fdscs::io::parse_pfm(data) {
        assert_eq!(d.len(), w * h);
    }
});
