//! Format recognition (`wristemg_io::detect_format` inside `read_recording`): the same bytes
//! under each kind of file name the data sets use, format not forced.
#![no_main]
use libfuzzer_sys::fuzz_target;

const NAMES: [&str; 7] = [
    "dm_log_2022-11-07_22%3A46%3A11_p1_mvcext.dat.csv",
    "a.csv",
    "experiment.csv",
    "classe_3.dat",
    "recording_force_v2.mat",
    "r.wemg",
    "unknown.bin",
];

fuzz_target!(|data: &[u8]| {
    for name in NAMES {
        wristemg_fuzz::read_both_ways(None, name, data);
    }
});
