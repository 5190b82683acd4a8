//! KITTI's calib_cam_to_cam.txt parser: a camera with a positive focal length and baseline, or an error.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    if let Ok(c) = fdscs::depth::Camera::parse_kitti_calib(&text) {
        assert!(c.focal > 0.0 && c.baseline > 0.0);
    }
});
