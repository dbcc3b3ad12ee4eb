//! Any text into the OSM reader and the graph import: an error or a graph, never a panic;
//! a graph it makes validates (errors are reported, not thrown).
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    if let Ok(doc) = storey_map::read_osm(text, "fuzz.osm")
        && let Ok((g, _)) = storey_map::graph_from_osm(&doc, "fuzz.osm", None)
    {
        let _ = storey_map::validate(&g);
        let _ = storey_map::interpolate(&g, 0.5);
    }
});
