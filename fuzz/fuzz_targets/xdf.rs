//! LabRecorder's XDF (`wristemg_io::xdf`): the magic, chunk lengths of every width, stream
//! headers (XML), sample chunks of every channel format, clock offsets and footers.
#![no_main]
use libfuzzer_sys::fuzz_target;
use wristemg_io::Format;

fuzz_target!(|data: &[u8]| {
    wristemg_fuzz::read_both_ways(Some(Format::Xdf), "recording.xdf", data);
});
