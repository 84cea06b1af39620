//! `wristemg run --source stdin:binary`: back-to-back binary frames read by
//! `wristemg_stream::source::ReaderSource` on its own source thread.
#![no_main]
use libfuzzer_sys::fuzz_target;
use wristemg_stream::source::{ReaderSource, StreamFormat};

fuzz_target!(|data: &[u8]| {
    let src = ReaderSource::new(
        std::io::Cursor::new(data.to_vec()),
        StreamFormat::Binary,
        "fuzz",
        None,
    );
    let (samples, normal, result) = wristemg_fuzz::drain_source(Box::new(src));
    samples.iter().for_each(wristemg_fuzz::check_sample);
    assert_eq!(normal, result.is_ok(), "end message and result disagree");
});
