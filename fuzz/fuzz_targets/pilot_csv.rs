//! The pilot logger's CSV (`wristemg_io::pilot`), read as a `dynamic` task file so that the
//! protocol labels are built too.
#![no_main]
use libfuzzer_sys::fuzz_target;
use wristemg_io::Format;

fuzz_target!(|data: &[u8]| {
    wristemg_fuzz::read_both_ways(
        Some(Format::PilotCsv),
        "dm_log_2022-11-07_22%3A48%3A42_p1_dynamic.dat.csv",
        data,
    );
});
