//! wristemg's own `.wemg` (`wristemg_io::wemg`): the JSON preamble and the sample rows.
#![no_main]
use libfuzzer_sys::fuzz_target;
use wristemg_io::Format;

fuzz_target!(|data: &[u8]| {
    wristemg_fuzz::read_both_ways(Some(Format::Wemg), "recording.wemg", data);
});
