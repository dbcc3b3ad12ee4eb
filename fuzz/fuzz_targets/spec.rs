//! Any text into the building spec reader: an error or a spec, never a panic; a spec it
//! accepts compiles into a world (the grid allocations are bounded by its checks).
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    if let Ok(spec) = storey_sim::BuildingSpec::parse(text, "fuzz.toml") {
        let _ = storey_sim::World::new(spec);
    }
});
