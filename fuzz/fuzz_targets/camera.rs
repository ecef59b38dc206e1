//! Calibration readers: OpenCV YAML and XML, ROS, COLMAP, BOP, TOML, JSON (the first byte
//! picks the format).
#![no_main]
use libfuzzer_sys::fuzz_target;
use photopose_render::camera::{CameraFormat, parse_cameras};

fuzz_target!(|data: &[u8]| {
    let Some((&pick, body)) = data.split_first() else { return };
    let Ok(text) = std::str::from_utf8(body) else { return };
    let format = CameraFormat::ALL[pick as usize % CameraFormat::ALL.len()];
    if let Ok(cams) = parse_cameras(std::path::Path::new("c"), text, format) {
        for c in cams {
            let _ = c.undistorted_bounds();
            let _ = c.max_valid_radius();
        }
    }
});
