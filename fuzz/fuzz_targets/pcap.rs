//! Any bytes into the pcap/pcapng reader: datagrams or an error, never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = storey_drivers::datagrams(data, "fuzz.pcap");
});
