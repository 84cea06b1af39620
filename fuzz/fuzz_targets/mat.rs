//! MATLAB 5.0 MAT-files (`wristemg_io::mat`): the element parser, decompression and the
//! grip-force recording built from `emg`, `Force` and `Ts`.
#![no_main]
use libfuzzer_sys::fuzz_target;
use wristemg_io::Format;

fuzz_target!(|data: &[u8]| {
    wristemg_fuzz::read_both_ways(Some(Format::Mat), "recording_force_v9.mat", data);
});
