//! `wristemg run --source stdin`: CSV lines read by `wristemg_stream::source::ReaderSource`
//! (8 channels, as live, no pacing) on its own source thread.
#![no_main]
use libfuzzer_sys::fuzz_target;
use wristemg_stream::source::{ReaderSource, StreamFormat};

fuzz_target!(|data: &[u8]| {
    let src = ReaderSource::new(
        std::io::Cursor::new(data.to_vec()),
        StreamFormat::Csv { channels: 8 },
        "fuzz",
        None,
    );
    let (samples, normal, result) = wristemg_fuzz::drain_source(Box::new(src));
    samples.iter().for_each(wristemg_fuzz::check_sample);
    assert_eq!(normal, result.is_ok(), "end message and result disagree");
});
