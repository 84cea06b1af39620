//! One UDP datagram: `wristemg_stream::frame::decode_frame` (and `frame_len` on its header),
//! as `UdpSource` decodes each datagram.
#![no_main]
use libfuzzer_sys::fuzz_target;
use wristemg_stream::frame::{Frame, HEADER_LEN, MAX_FRAME_LEN, decode_frame, frame_len};

fuzz_target!(|data: &[u8]| {
    let declared = frame_len(data);
    match decode_frame(data) {
        Ok((frame, used)) => {
            assert!((HEADER_LEN..=MAX_FRAME_LEN).contains(&used));
            assert!(used <= data.len());
            assert_eq!(
                declared.ok(),
                Some(used),
                "frame_len and decode_frame disagree"
            );
            if let Frame::Sample(s) = frame {
                wristemg_fuzz::check_sample(&s);
            }
        }
        Err(_) => {
            if let Ok(n) = declared {
                assert!(n > data.len(), "a complete frame was refused");
            }
        }
    }
});
