//! Bytes from a BLED112 dongle (or to it): `wristemg_acquire::bgapi::Framer` in both
//! directions, fed in pieces, every packet decoded as the Myo driver decodes it.
#![no_main]
use libfuzzer_sys::fuzz_target;
use wristemg_acquire::bgapi::{Direction, Event, Framer, HEADER_LEN, MAX_BUFFER, MAX_PAYLOAD};

fuzz_target!(|data: &[u8]| {
    // The first byte picks the piece size, so splits are fuzzed too.
    let step = 1 + usize::from(data.first().copied().unwrap_or(0) % 64);
    for dir in [Direction::FromDongle, Direction::ToDongle] {
        let mut f = Framer::new(dir, "fuzz");
        for piece in data.chunks(step) {
            if f.push(piece).is_err() {
                assert!(f.pending() + piece.len() > MAX_BUFFER);
                f.clear();
                continue;
            }
            loop {
                match f.next_packet() {
                    Ok(Some(p)) => {
                        assert!(p.payload.len() <= MAX_PAYLOAD);
                        let _ = Event::decode(&p);
                        assert_eq!(p.encode().len(), HEADER_LEN + p.payload.len());
                    }
                    Ok(None) => break,
                    Err(_) => {}
                }
            }
            assert!(f.pending() <= MAX_BUFFER);
        }
    }
});
