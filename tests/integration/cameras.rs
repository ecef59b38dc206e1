//! The real OpenCV calibration files parse to exactly the numbers they hold.

use photopose_render::DistortionModel;
use photopose_render::camera::{CameraFormat, load_camera, save_camera};

use crate::common::data;

#[test]
fn opencv_yaml_parses_exactly() {
    let c = load_camera(&data("calib/left_intrinsics.yml")).unwrap();
    assert_eq!((c.width, c.height), (640, 480));
    // The literals of the file, bit for bit.
    assert_eq!(c.fx, 5.3591573396163199e+02);
    assert_eq!(c.fy, 5.3591573396163199e+02);
    assert_eq!(c.cx, 3.4228315473308373e+02);
    assert_eq!(c.cy, 2.3557082909788173e+02);
    assert_eq!(c.distortion.model(), DistortionModel::BrownConrady);
    assert_eq!(
        c.distortion.params(),
        &[
            -2.6637260909660682e-01,
            -3.8588898922304653e-02,
            1.7831947042852964e-03,
            -2.8122100441115472e-04,
            2.3839153080878486e-01
        ]
    );
}

#[test]
fn xml_without_a_camera_is_a_named_error() {
    // stereo_calib.xml is an OpenCV image list, not a calibration.
    let err = load_camera(&data("calib/stereo_calib.xml")).unwrap_err().to_string();
    assert!(err.contains("stereo_calib.xml") && err.contains("camera_matrix"), "{err}");
}

#[test]
fn real_file_survives_every_format() {
    let c = load_camera(&data("calib/left_intrinsics.yml")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    for (name, fmt) in [
        ("a.yml", CameraFormat::OpencvYaml),
        ("a.xml", CameraFormat::OpencvXml),
        ("ros.yaml", CameraFormat::Ros),
        ("cameras.txt", CameraFormat::Colmap),
        ("a.toml", CameraFormat::Toml),
        ("a.json", CameraFormat::Json),
    ] {
        let p = dir.path().join(name);
        save_camera(&c, &p, Some(fmt)).unwrap();
        let back = load_camera(&p).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(back.width, c.width);
        for (a, b) in [(back.fx, c.fx), (back.fy, c.fy), (back.cx, c.cx), (back.cy, c.cy)] {
            assert!((a - b).abs() < 1e-12, "{name}: {a} vs {b}");
        }
        assert_eq!(back.distortion.params(), c.distortion.params(), "{name}");
    }
    // BOP has no distortion: refused with a reason, nothing left behind.
    let p = dir.path().join("camera.json");
    assert!(save_camera(&c, &p, None).unwrap_err().to_string().contains("no distortion"));
    assert!(!p.exists());
}
