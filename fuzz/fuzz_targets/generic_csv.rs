//! Generic CSV with the default column mapping (`wristemg_io::generic`).
#![no_main]
use libfuzzer_sys::fuzz_target;
use wristemg_io::Format;

fuzz_target!(|data: &[u8]| {
    wristemg_fuzz::read_both_ways(Some(Format::GenericCsv), "recording.csv", data);
});
