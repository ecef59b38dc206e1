//! A model bundle's `bundle.json`: parsed and validated as `Predictor::load` does before it
//! builds the network (built with `--features net`, which links libtorch; see scripts/fuzz).
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("bundle.json"), data).unwrap();
    if let Ok(meta) = photopose_net::bundle::BundleMeta::load(dir.path()) {
        // What a prediction derives from the metadata must not panic either.
        let _ = meta.cam_rotation();
        let _ = meta.camera.clone().into_camera();
    }
});
