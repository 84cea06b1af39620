//! The binary sample frame (see `PROTOCOL.md` in this crate for the byte layout).
//!
//! One frame carries one sample; the same frame is used on byte streams (stdin, files, pipes)
//! and as the payload of one UDP datagram.

use crate::{MAX_CHANNELS, Sample, StreamError};

/// The four magic bytes every frame starts with: ASCII `WEMG`.
pub const MAGIC: [u8; 4] = *b"WEMG";
/// The protocol version this crate writes and reads.
pub const VERSION: u8 = 1;
/// Header length, bytes.
pub const HEADER_LEN: usize = 24;
/// The longest frame: header, 8 f32 samples, f32 force.
pub const MAX_FRAME_LEN: usize = HEADER_LEN + MAX_CHANNELS * 4 + 4;

/// Flag bit: a force value follows the samples.
pub const FLAG_FORCE: u8 = 1;
/// Flag bit: samples are little-endian f32 (otherwise little-endian i16).
pub const FLAG_F32: u8 = 2;
/// Flag bit: end of stream (channel count 0, no body).
pub const FLAG_END: u8 = 4;

/// How the EMG values of a frame are encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SampleEncoding {
    /// Little-endian i16 (Myo counts fit in one byte; values are rounded and clamped).
    I16,
    /// Little-endian f32 (can carry NaN and infinity, for testing the fault paths).
    F32,
}

/// A decoded frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Frame {
    /// One sample.
    Sample(Sample),
    /// The sender's end of stream.
    End,
}

fn bad(msg: String) -> StreamError {
    StreamError::Frame { message: msg }
}

/// Checks a header and returns the whole frame's length in bytes.
pub fn frame_len(header: &[u8]) -> Result<usize, StreamError> {
    if header.len() < HEADER_LEN {
        return Err(bad(format!(
            "frame header needs {HEADER_LEN} bytes, got {}",
            header.len()
        )));
    }
    if header[0..4] != MAGIC {
        return Err(bad(format!(
            "bad magic {:02x?}, expected {:02x?} (\"WEMG\")",
            &header[0..4],
            MAGIC
        )));
    }
    if header[4] != VERSION {
        return Err(bad(format!(
            "unsupported frame version {}, expected {VERSION}",
            header[4]
        )));
    }
    let k = header[5] as usize;
    let flags = header[6];
    if flags & !(FLAG_FORCE | FLAG_F32 | FLAG_END) != 0 {
        return Err(bad(format!("unknown flag bits in {flags:#04x}")));
    }
    if flags & FLAG_END != 0 {
        if k != 0 {
            return Err(bad(format!("end-of-stream frame with {k} channels")));
        }
        return Ok(HEADER_LEN);
    }
    if k == 0 || k > MAX_CHANNELS {
        return Err(bad(format!(
            "channel count {k} out of range 1..={MAX_CHANNELS}"
        )));
    }
    let width = if flags & FLAG_F32 != 0 { 4 } else { 2 };
    let force = if flags & FLAG_FORCE != 0 { 4 } else { 0 };
    Ok(HEADER_LEN + k * width + force)
}

/// Decodes one frame from the start of `buf`; returns it and the bytes it used.
pub fn decode_frame(buf: &[u8]) -> Result<(Frame, usize), StreamError> {
    let len = frame_len(buf)?;
    if buf.len() < len {
        return Err(bad(format!(
            "truncated frame: {} of {len} bytes",
            buf.len()
        )));
    }
    let flags = buf[6];
    if flags & FLAG_END != 0 {
        return Ok((Frame::End, len));
    }
    let k = buf[5] as usize;
    let seq = u64::from_le_bytes(buf[8..16].try_into().expect("8 bytes"));
    let t_s = f64::from_le_bytes(buf[16..24].try_into().expect("8 bytes"));
    let mut emg = [0.0; MAX_CHANNELS];
    let mut at = HEADER_LEN;
    for v in emg.iter_mut().take(k) {
        if flags & FLAG_F32 != 0 {
            *v = f32::from_le_bytes(buf[at..at + 4].try_into().expect("4 bytes")) as f64;
            at += 4;
        } else {
            *v = i16::from_le_bytes(buf[at..at + 2].try_into().expect("2 bytes")) as f64;
            at += 2;
        }
    }
    let force = (flags & FLAG_FORCE != 0)
        .then(|| f32::from_le_bytes(buf[at..at + 4].try_into().expect("4 bytes")) as f64);
    Ok((
        Frame::Sample(Sample {
            t_s,
            seq,
            emg,
            channels: k as u8,
            force,
        }),
        len,
    ))
}

/// Encodes a sample into `out`; returns the frame length.
pub fn encode_frame(s: &Sample, enc: SampleEncoding, out: &mut [u8; MAX_FRAME_LEN]) -> usize {
    let mut flags = 0;
    if s.force.is_some() {
        flags |= FLAG_FORCE;
    }
    if enc == SampleEncoding::F32 {
        flags |= FLAG_F32;
    }
    out[0..4].copy_from_slice(&MAGIC);
    out[4] = VERSION;
    out[5] = s.channels;
    out[6] = flags;
    out[7] = 0;
    out[8..16].copy_from_slice(&s.seq.to_le_bytes());
    out[16..24].copy_from_slice(&s.t_s.to_le_bytes());
    let mut at = HEADER_LEN;
    for &v in s.emg() {
        match enc {
            SampleEncoding::F32 => {
                out[at..at + 4].copy_from_slice(&(v as f32).to_le_bytes());
                at += 4;
            }
            SampleEncoding::I16 => {
                // `as` saturates and maps NaN to 0: i16 cannot carry non-finite values.
                out[at..at + 2].copy_from_slice(&(v.round() as i16).to_le_bytes());
                at += 2;
            }
        }
    }
    if let Some(f) = s.force {
        out[at..at + 4].copy_from_slice(&(f as f32).to_le_bytes());
        at += 4;
    }
    at
}

/// Encodes an end-of-stream frame into `out`; returns its length.
pub fn encode_end(seq: u64, out: &mut [u8; MAX_FRAME_LEN]) -> usize {
    out[..HEADER_LEN].fill(0);
    out[0..4].copy_from_slice(&MAGIC);
    out[4] = VERSION;
    out[6] = FLAG_END;
    out[8..16].copy_from_slice(&seq.to_le_bytes());
    HEADER_LEN
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_both_encodings() {
        let s = Sample::new(1.25, 7, &[1.0, -128.0, 127.0], Some(0.5)).unwrap();
        let mut buf = [0u8; MAX_FRAME_LEN];
        for enc in [SampleEncoding::I16, SampleEncoding::F32] {
            let n = encode_frame(&s, enc, &mut buf);
            let w = if enc == SampleEncoding::F32 { 4 } else { 2 };
            assert_eq!(n, HEADER_LEN + 3 * w + 4);
            let (f, used) = decode_frame(&buf[..n]).unwrap();
            assert_eq!(used, n);
            assert_eq!(f, Frame::Sample(s));
        }
        let n = encode_end(9, &mut buf);
        assert_eq!(decode_frame(&buf[..n]).unwrap(), (Frame::End, HEADER_LEN));
    }

    #[test]
    fn f32_carries_nan() {
        let s = Sample::new(0.0, 0, &[f64::NAN, 1.0], None).unwrap();
        let mut buf = [0u8; MAX_FRAME_LEN];
        let n = encode_frame(&s, SampleEncoding::F32, &mut buf);
        let Frame::Sample(d) = decode_frame(&buf[..n]).unwrap().0 else {
            panic!("not a sample")
        };
        assert!(d.emg[0].is_nan());
        assert_eq!(d.force, None);
    }

    #[test]
    fn rejects_bad_frames() {
        let s = Sample::new(0.0, 0, &[1.0, 2.0], None).unwrap();
        let mut buf = [0u8; MAX_FRAME_LEN];
        let n = encode_frame(&s, SampleEncoding::I16, &mut buf);
        assert!(
            decode_frame(&buf[..n - 1])
                .unwrap_err()
                .to_string()
                .contains("truncated")
        );
        let mut b = buf;
        b[0] = b'X';
        assert!(
            decode_frame(&b[..n])
                .unwrap_err()
                .to_string()
                .contains("magic")
        );
        let mut b = buf;
        b[5] = 9;
        assert!(
            decode_frame(&b[..n])
                .unwrap_err()
                .to_string()
                .contains("channel count")
        );
        let mut b = buf;
        b[4] = 2;
        assert!(
            decode_frame(&b[..n])
                .unwrap_err()
                .to_string()
                .contains("version")
        );
        let mut b = buf;
        b[6] = 0x80;
        assert!(
            decode_frame(&b[..n])
                .unwrap_err()
                .to_string()
                .contains("flag")
        );
    }
}
