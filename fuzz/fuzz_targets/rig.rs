//! The rig TOML: parse and validate (inline cameras only; a `file` is resolved in an empty
//! folder).
#![no_main]
use libfuzzer_sys::fuzz_target;
use photopose_dataset::rig::Rig;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let Ok(rig) = toml::from_str::<Rig>(text) else { return };
    let dir = tempfile::tempdir().unwrap();
    let _ = rig.validate(&dir.path().join("rig.toml"));
});
