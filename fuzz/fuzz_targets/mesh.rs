//! Mesh readers (STL, OBJ/MTL, PLY, glTF, GLB): the first byte picks the format, the rest is
//! the file. Any input must give a mesh or an error, never a panic or an unbounded allocation.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&pick, body)) = data.split_first() else { return };
    let ext = ["stl", "obj", "ply", "gltf", "glb"][pick as usize % 5];
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(format!("m.{ext}"));
    std::fs::write(&path, body).unwrap();
    if let Ok((mesh, _)) = photopose_render::mesh::load_mesh(&path, &Default::default()) {
        let _ = mesh.properties();
    }
});
