//! A dataset's manifest.json and a label: read through the store, as `dataset verify` does
//! (the first byte splits the input between the two files).
#![no_main]
use libfuzzer_sys::fuzz_target;
use photopose_dataset::store::{Store, verify};

fuzz_target!(|data: &[u8]| {
    let Some((&cut, body)) = data.split_first() else { return };
    let cut = (cut as usize * body.len() / 255).min(body.len());
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("manifest.json"), &body[..cut]).unwrap();
    std::fs::create_dir_all(dir.path().join("labels")).unwrap();
    std::fs::write(dir.path().join("labels/000000.json"), &body[cut..]).unwrap();
    let _ = verify(&Store::new(dir.path()));
});
