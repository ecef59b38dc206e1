//! The safetensors header check that runs before libtorch reads a bundle's weights.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = photopose_io::weights::check_safetensors(data);
});
