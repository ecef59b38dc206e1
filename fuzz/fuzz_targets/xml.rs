//! The one XML reader (camera XML and X3P main.xml go through it).
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    if let Ok(doc) = photopose_io::xml::parse(text) {
        let _ = photopose_io::xml::path(doc.root_element(), &["Record1", "FeatureType"]).map(photopose_io::xml::text);
    }
});
