//! Any text into the Ouster metadata parser, then a frame assembler for what it accepts
//! fed the input's bytes as a packet: errors, never a panic or a huge allocation.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    if let Ok(info) = storey_drivers::SensorInfo::parse(text, "fuzz.json") {
        let mut asm = storey_drivers::FrameAssembler::new(info);
        let _ = asm.push(data);
        let _ = asm.flush();
    }
});
