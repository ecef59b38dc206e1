//! Surface readers: X3P, SUR, SDF, text grids (the first byte picks the format).
#![no_main]
use libfuzzer_sys::fuzz_target;
use photopose_texture::formats::{RasterOptions, load};

fuzz_target!(|data: &[u8]| {
    let Some((&pick, body)) = data.split_first() else { return };
    let ext = ["x3p", "sur", "sdf", "csv", "txt"][pick as usize % 5];
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(format!("s.{ext}"));
    std::fs::write(&path, body).unwrap();
    let raster = RasterOptions { pitch_mm: Some((0.001, 0.001)), ..Default::default() };
    let _ = load(&path, &raster);
});
