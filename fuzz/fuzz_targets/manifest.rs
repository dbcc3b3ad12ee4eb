//! Any text into the map bundle's manifest parser: an error or a manifest, never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let _ = storey_map::Manifest::parse(text, "storey-map.toml");
});
