//! Any text into the Open-RMF building.yaml import: an error or a graph, never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    if let Ok(g) = storey_map::import_rmf(text, "fuzz.building.yaml") {
        let _ = storey_map::validate(&g);
    }
});
