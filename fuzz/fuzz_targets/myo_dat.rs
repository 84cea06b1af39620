//! The Myo data set's raw int16 `classe_<i>.dat` (`wristemg_io::myo`).
#![no_main]
use libfuzzer_sys::fuzz_target;
use wristemg_io::Format;

fuzz_target!(|data: &[u8]| {
    wristemg_fuzz::read_both_ways(Some(Format::MyoDat), "classe_9.dat", data);
});
