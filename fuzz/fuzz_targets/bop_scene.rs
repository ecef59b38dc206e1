//! A BOP scene (scene_camera.json and scene_gt.json; the first byte splits the input).
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&cut, body)) = data.split_first() else { return };
    let cut = (cut as usize * body.len() / 255).min(body.len());
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("test/000002");
    std::fs::create_dir_all(&scene).unwrap();
    std::fs::write(scene.join("scene_camera.json"), &body[..cut]).unwrap();
    std::fs::write(scene.join("scene_gt.json"), &body[cut..]).unwrap();
    if let Ok(s) = photopose_refine::bop::read_scene(dir.path(), "test", 2, 1e-3) {
        for v in &s.images {
            let _ = v.camera(640, 480);
        }
    }
});
