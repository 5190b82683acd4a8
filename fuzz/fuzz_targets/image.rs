//! The image front end (PNG and JPEG in any colour type), under a 1 MP limit.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    if let Ok(img) = fdscs::io::rgb_from_bytes(data, 1 << 20, std::path::Path::new("fuzz")) {
        assert_eq!(img.rgb.len(), img.width * img.height * 3);
    }
});
