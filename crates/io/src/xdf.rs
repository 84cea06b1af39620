//! XDF, the Extensible Data Format that LabRecorder writes from Lab Streaming Layer streams.
//!
//! Our own reader: the format is a short list of length-prefixed chunks, and the one Rust
//! crate for it reads whole files without the limits every reader here enforces.
//!
//! # Layout (what is read)
//! - The magic `XDF:`, then chunks: `[n u8 in {1,4,8}][length, n bytes LE][tag u16][content]`,
//!   where the length counts the tag and the content.
//! - Tag 1 file header (XML), 2 stream header (stream id u32 + the stream's info XML), 3 samples
//!   (stream id, a variable-length count `[n u8][n bytes]`, then per sample a timestamp byte
//!   `0` = "the previous + 1/rate" or `8` + f64 seconds, then the channel values: little-endian
//!   numbers of the stream's `channel_format`, or for `string` a variable-length byte count and
//!   the bytes per channel), 4 clock offset (stream id, collection time f64, offset f64),
//!   5 boundary (a fixed 16-byte UUID), 6 stream footer (stream id + XML). Other tags (e.g. the
//!   experimental 7) are skipped with a quirk.
//!
//! # Into a [`Recording`]
//! - The EMG is the first stream of type `EMG` (any case) that holds samples; every other
//!   stream is listed in an `other_streams` quirk unless used as force.
//! - Timestamps are the sender's clock (LSL `local_clock`, s) plus the clock offsets the
//!   recorder measured: the offset at each sample is interpolated linearly between the
//!   neighbouring measurements (held before the first and after the last), so every stream is
//!   on the recorder's clock. `time_s` holds the EMG's corrected timestamps, as recorded (not
//!   shifted to zero). The nominal rate is the stream's `nominal_srate`; an irregular stream
//!   (rate 0) takes its effective rate, with an `irregular_stream` quirk.
//! - Force: every stream of type `Force` becomes force channels (one per channel, named by
//!   the channel label, unit from the channel's `unit`), interpolated linearly onto the EMG
//!   sample times (a `force_resampled` quirk says so; outside the force stream's span the
//!   nearest value is held).
//! - EMG unit: Myo counts when the stream says it comes from a Myo (`desc/acquisition`
//!   manufacturer Thalmic Labs or model Myo) or its channels' unit is `counts`; otherwise
//!   unknown, values as stored.
//! - Subject, session and task come from a LabRecorder/BIDS file name
//!   (`sub-P1_ses-S1_task-grip_run-001_eeg.xdf`), else the subject is the file stem. The hand is
//!   `desc/acquisition/hand` when present (wristemg's outlet writes it).
//! - A file cut off inside its last chunk (LabRecorder stopped abruptly) is read up to the last
//!   whole chunk, with a `truncated` quirk; a stream without footer gets a `no_footer` quirk.
//!
//! # Limits
//! Everything a chunk claims is checked before allocation: a chunk length beyond
//! [`limits::MAX_FILE_BYTES`] is refused, a sample count must
//! fit in the bytes of its chunk, at most [`limits::MAX_SAMPLES`]
//! samples per stream, [`limits::MAX_CHANNELS`] channels,
//! [`limits::MAX_VALUES`] values kept over all streams,
//! [`limits::MAX_XDF_STREAMS`] streams and XML of
//! [`limits::MAX_XML_BYTES`] per chunk. Errors name the file,
//! the chunk (index, tag and stream), the byte offset in the file and the field.

use crate::limits::{self, QuirkLog, clip};
use crate::{IoError, ReadOptions};
use std::collections::HashMap;
use std::path::Path;
use wristemg_core::{EmgUnit, ForceChannel, Hand, Meta, Recording, Signals};

/// The first four bytes of every XDF file.
pub const MAGIC: &[u8; 4] = b"XDF:";

/// The boundary chunk's fixed content (a UUID that lets a reader find its place again).
pub const BOUNDARY_UUID: [u8; 16] = [
    0x43, 0xA5, 0x46, 0xDC, 0xCB, 0xF5, 0x41, 0x0F, 0xB3, 0x0E, 0xD5, 0x46, 0x73, 0x83, 0xCB, 0xE4,
];

/// True when the bytes start with the XDF magic.
pub fn sniff(bytes: &[u8]) -> bool {
    bytes.starts_with(MAGIC)
}

/// The chunk tags of XDF 1.0.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tag {
    /// 1: the file header (XML).
    FileHeader,
    /// 2: a stream header (id + info XML).
    StreamHeader,
    /// 3: samples of one stream.
    Samples,
    /// 4: one clock-offset measurement of one stream.
    ClockOffset,
    /// 5: a boundary (resynchronisation) marker.
    Boundary,
    /// 6: a stream footer (id + XML).
    StreamFooter,
}

impl Tag {
    /// The tag's number in the file.
    pub fn code(self) -> u16 {
        match self {
            Tag::FileHeader => 1,
            Tag::StreamHeader => 2,
            Tag::Samples => 3,
            Tag::ClockOffset => 4,
            Tag::Boundary => 5,
            Tag::StreamFooter => 6,
        }
    }

    fn from_code(c: u16) -> Option<Tag> {
        Some(match c {
            1 => Tag::FileHeader,
            2 => Tag::StreamHeader,
            3 => Tag::Samples,
            4 => Tag::ClockOffset,
            5 => Tag::Boundary,
            6 => Tag::StreamFooter,
            _ => return None,
        })
    }

    fn name(self) -> &'static str {
        match self {
            Tag::FileHeader => "FileHeader",
            Tag::StreamHeader => "StreamHeader",
            Tag::Samples => "Samples",
            Tag::ClockOffset => "ClockOffset",
            Tag::Boundary => "Boundary",
            Tag::StreamFooter => "StreamFooter",
        }
    }
}

/// A stream's value type (`channel_format`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChannelFormat {
    /// `int8`.
    Int8,
    /// `int16`.
    Int16,
    /// `int32`.
    Int32,
    /// `int64`.
    Int64,
    /// `float32`.
    Float32,
    /// `double64`.
    Double64,
    /// `string` (a length and bytes per channel).
    String,
}

impl ChannelFormat {
    /// The format of a `channel_format` value, as LSL names it.
    pub fn parse(s: &str) -> Option<ChannelFormat> {
        Some(match s.trim() {
            "int8" => ChannelFormat::Int8,
            "int16" => ChannelFormat::Int16,
            "int32" => ChannelFormat::Int32,
            "int64" => ChannelFormat::Int64,
            "float32" => ChannelFormat::Float32,
            "double64" => ChannelFormat::Double64,
            "string" => ChannelFormat::String,
            _ => return None,
        })
    }

    /// The LSL name.
    pub fn name(self) -> &'static str {
        match self {
            ChannelFormat::Int8 => "int8",
            ChannelFormat::Int16 => "int16",
            ChannelFormat::Int32 => "int32",
            ChannelFormat::Int64 => "int64",
            ChannelFormat::Float32 => "float32",
            ChannelFormat::Double64 => "double64",
            ChannelFormat::String => "string",
        }
    }

    /// Bytes per value of a numeric format, `None` for `string`.
    pub fn value_bytes(self) -> Option<usize> {
        match self {
            ChannelFormat::Int8 => Some(1),
            ChannelFormat::Int16 => Some(2),
            ChannelFormat::Int32 | ChannelFormat::Float32 => Some(4),
            ChannelFormat::Int64 | ChannelFormat::Double64 => Some(8),
            ChannelFormat::String => None,
        }
    }

    /// One value from its little-endian bytes (of length [`ChannelFormat::value_bytes`]).
    fn decode(self, b: &[u8]) -> f64 {
        match self {
            ChannelFormat::Int8 => f64::from(b[0] as i8),
            ChannelFormat::Int16 => f64::from(i16::from_le_bytes([b[0], b[1]])),
            ChannelFormat::Int32 => f64::from(i32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            // Integers beyond 2^53 lose their lowest bits, as they would in any f64 pipeline.
            ChannelFormat::Int64 => i64::from_le_bytes(b[..8].try_into().unwrap_or([0; 8])) as f64,
            ChannelFormat::Float32 => f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            ChannelFormat::Double64 => f64::from_le_bytes(b[..8].try_into().unwrap_or([0; 8])),
            ChannelFormat::String => f64::NAN,
        }
    }
}

/// One channel's description (`desc/channels/channel`).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct ChannelInfo {
    /// `label`.
    pub label: String,
    /// `unit`.
    pub unit: String,
    /// `type`.
    pub kind: String,
}

/// A stream header's info.
#[derive(Debug, Clone, PartialEq)]
pub struct StreamInfo {
    /// The stream id in the file.
    pub id: u32,
    /// `name`.
    pub name: String,
    /// `type` (the content type: `EMG`, `Force`, `Markers`, ...).
    pub kind: String,
    /// `channel_count`.
    pub channel_count: usize,
    /// `nominal_srate`, Hz (0 for an irregular stream).
    pub nominal_srate: f64,
    /// `channel_format`.
    pub format: ChannelFormat,
    /// `source_id`.
    pub source_id: String,
    /// `hostname`.
    pub hostname: String,
    /// `desc/channels/channel`, in order (empty when the header has none).
    pub channels: Vec<ChannelInfo>,
    /// `desc/acquisition/manufacturer`.
    pub manufacturer: String,
    /// `desc/acquisition/model`.
    pub model: String,
    /// `desc/acquisition/hand` (written by wristemg's outlet).
    pub hand: String,
}

/// One stream as read.
#[derive(Debug, Clone, PartialEq)]
pub struct XdfStream {
    /// The header.
    pub info: StreamInfo,
    /// Samples in the file.
    pub sample_count: usize,
    /// The timestamps as stored (sender's clock, s), when the stream's values were kept.
    pub time_stamps: Vec<f64>,
    /// The values, sample-major (`sample_count x channel_count`), when kept (numeric streams
    /// chosen by the caller).
    pub values: Option<Vec<f64>>,
    /// Clock-offset measurements `(collection time, offset)`, s, in file order.
    pub clock_offsets: Vec<(f64, f64)>,
    /// Whether the stream's footer was found.
    pub has_footer: bool,
    /// The first non-finite value kept: (byte offset of its sample, sample, channel).
    pub first_non_finite: Option<(u64, usize, usize)>,
}

impl XdfStream {
    /// The stored timestamps mapped onto the recorder's clock with the clock offsets (the
    /// offset at each sample interpolated between measurements, held outside them).
    pub fn corrected_times(&self) -> Vec<f64> {
        let o = &self.clock_offsets;
        if o.is_empty() {
            return self.time_stamps.clone();
        }
        let mut j = 0usize;
        self.time_stamps
            .iter()
            .map(|&t| {
                // Timestamps and measurements are both in time order, so the bracketing pair
                // only moves forward (a reordered timestamp just restarts the walk).
                if j > 0 && t < o[j - 1].0 {
                    j = 0;
                }
                while j < o.len() && o[j].0 <= t {
                    j += 1;
                }
                let off = if j == 0 {
                    o[0].1
                } else if j == o.len() {
                    o[o.len() - 1].1
                } else {
                    let (t0, v0) = o[j - 1];
                    let (t1, v1) = o[j];
                    if t1 > t0 {
                        v0 + (v1 - v0) * (t - t0) / (t1 - t0)
                    } else {
                        v1
                    }
                };
                t + off
            })
            .collect()
    }
}

/// A whole file: its header's version, the streams in header order, and what was odd.
#[derive(Debug, Clone, PartialEq)]
pub struct XdfFile {
    /// `<info><version>` of the file header (empty when there is none).
    pub version: String,
    /// The streams.
    pub streams: Vec<XdfStream>,
    /// Quirks (truncation, unknown chunks, missing footers, ...).
    pub quirks: Vec<wristemg_core::Quirk>,
}

/// Where in the file an error is, for [`IoError::Xdf`].
struct Place {
    chunk: usize,
    tag: String,
    offset: u64,
}

/// A reader over one chunk's content that knows its absolute position in the file.
struct Cur<'a> {
    b: &'a [u8],
    pos: usize,
    /// The content's offset in the file.
    base: usize,
}

impl<'a> Cur<'a> {
    fn at(&self) -> u64 {
        (self.base + self.pos) as u64
    }

    fn take(&mut self, n: usize, field: &str) -> Result<&'a [u8], (u64, String)> {
        if self.b.len() - self.pos < n {
            return Err((
                self.at(),
                format!(
                    "{field} needs {n} bytes but the chunk has {} left (the chunk's length is \
                     too short for its content)",
                    self.b.len() - self.pos
                ),
            ));
        }
        let s = &self.b[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    fn u8(&mut self, field: &str) -> Result<u8, (u64, String)> {
        Ok(self.take(1, field)?[0])
    }

    fn u32(&mut self, field: &str) -> Result<u32, (u64, String)> {
        let b = self.take(4, field)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    fn u64(&mut self, field: &str) -> Result<u64, (u64, String)> {
        let b = self.take(8, field)?;
        Ok(u64::from_le_bytes(b.try_into().unwrap_or([0; 8])))
    }

    fn f64(&mut self, field: &str) -> Result<f64, (u64, String)> {
        Ok(f64::from_bits(self.u64(field)?))
    }

    /// XDF's variable-length integer: a byte giving the width (1, 4 or 8), then the value.
    fn varlen(&mut self, field: &str) -> Result<u64, (u64, String)> {
        let at = self.at();
        match self.u8(field)? {
            1 => Ok(u64::from(self.u8(field)?)),
            4 => Ok(u64::from(self.u32(field)?)),
            8 => self.u64(field),
            n => Err((
                at,
                format!("{field}: a length prefix of {n} bytes (expected 1, 4 or 8)"),
            )),
        }
    }

    fn left(&self) -> usize {
        self.b.len() - self.pos
    }

    fn rest(&mut self) -> &'a [u8] {
        let s = &self.b[self.pos..];
        self.pos = self.b.len();
        s
    }
}

/// The text of a child element (trimmed), or "".
fn child_text<'a>(node: roxmltree::Node<'a, '_>, name: &str) -> &'a str {
    node.children()
        .find(|c| c.is_element() && c.tag_name().name() == name)
        .and_then(|c| c.text())
        .map(str::trim)
        .unwrap_or("")
}

fn child<'a, 'i>(node: roxmltree::Node<'a, 'i>, name: &str) -> Option<roxmltree::Node<'a, 'i>> {
    node.children()
        .find(|c| c.is_element() && c.tag_name().name() == name)
}

/// Parses XML bytes of a chunk (bounded by [`limits::MAX_XML_BYTES`]).
fn xml_text<'a>(bytes: &'a [u8], what: &str) -> Result<&'a str, String> {
    if bytes.len() > limits::MAX_XML_BYTES {
        return Err(format!(
            "{what} XML of {} bytes is beyond the limit (at most {})",
            bytes.len(),
            limits::MAX_XML_BYTES
        ));
    }
    std::str::from_utf8(bytes).map_err(|e| format!("{what} XML is not UTF-8 ({e})"))
}

fn stream_info(id: u32, xml: &str) -> Result<StreamInfo, String> {
    let doc = roxmltree::Document::parse(xml)
        .map_err(|e| format!("stream header XML: {}", clip(&e.to_string())))?;
    let info = doc.root_element();
    if info.tag_name().name() != "info" {
        return Err(format!(
            "stream header XML: root element <{}> (expected <info>)",
            clip(info.tag_name().name())
        ));
    }
    let field = |name: &str| child_text(info, name);
    let cc_text = field("channel_count");
    let channel_count: usize = cc_text.parse().map_err(|_| {
        format!(
            "field channel_count: '{}' is not a whole number",
            clip(cc_text)
        )
    })?;
    if channel_count == 0 || channel_count > limits::MAX_CHANNELS {
        return Err(format!(
            "field channel_count: {channel_count} (expected 1..={})",
            limits::MAX_CHANNELS
        ));
    }
    let rate_text = field("nominal_srate");
    let nominal_srate: f64 = rate_text
        .parse()
        .map_err(|_| format!("field nominal_srate: '{}' is not a number", clip(rate_text)))?;
    if !(0.0..=limits::MAX_RATE_HZ).contains(&nominal_srate) {
        return Err(format!(
            "field nominal_srate: {nominal_srate} Hz (expected 0 for irregular, or up to {} Hz)",
            limits::MAX_RATE_HZ
        ));
    }
    let fmt_text = field("channel_format");
    let format = ChannelFormat::parse(fmt_text).ok_or_else(|| {
        format!(
            "field channel_format: unknown format '{}' (expected int8, int16, int32, int64, \
             float32, double64 or string)",
            clip(fmt_text)
        )
    })?;
    let desc = child(info, "desc");
    let mut channels = Vec::new();
    if let Some(chs) = desc.and_then(|d| child(d, "channels")) {
        for c in chs
            .children()
            .filter(|c| c.is_element() && c.tag_name().name() == "channel")
            .take(channel_count)
        {
            channels.push(ChannelInfo {
                label: child_text(c, "label").to_string(),
                unit: child_text(c, "unit").to_string(),
                kind: child_text(c, "type").to_string(),
            });
        }
    }
    let acq = desc.and_then(|d| child(d, "acquisition"));
    let acq_text = |name: &str| acq.map(|a| child_text(a, name)).unwrap_or("").to_string();
    Ok(StreamInfo {
        id,
        name: field("name").to_string(),
        kind: field("type").to_string(),
        channel_count,
        nominal_srate,
        format,
        source_id: field("source_id").to_string(),
        hostname: field("hostname").to_string(),
        channels,
        manufacturer: acq_text("manufacturer"),
        model: acq_text("model"),
        hand: acq_text("hand"),
    })
}

/// Per-stream decoding state.
struct State {
    stream: XdfStream,
    keep: bool,
    last_ts: f64,
}

/// Reads the chunks of an XDF file. `keep` says of which streams the timestamps and values
/// are kept (only numeric streams can be); the others are checked and counted.
pub fn read_streams(
    path: &Path,
    bytes: &[u8],
    keep: impl Fn(&StreamInfo) -> bool,
) -> Result<XdfFile, IoError> {
    let err = |p: &Place, message: String| IoError::Xdf {
        path: path.to_path_buf(),
        context: format!("chunk {} ({})", p.chunk, p.tag),
        offset: p.offset,
        message,
    };
    if !sniff(bytes) {
        return Err(IoError::Xdf {
            path: path.to_path_buf(),
            context: "file start".into(),
            offset: 0,
            message: "does not start with the magic 'XDF:' (not an XDF file)".into(),
        });
    }
    let mut pos = MAGIC.len();
    let mut streams: Vec<State> = Vec::new();
    let mut by_id: HashMap<u32, usize> = HashMap::new();
    let mut version = String::new();
    let mut quirks = QuirkLog::default();
    let mut kept_values = 0usize;
    let mut chunk = 0usize;
    while pos < bytes.len() {
        chunk += 1;
        let start = pos;
        let mut place = Place {
            chunk,
            tag: "framing".into(),
            offset: start as u64,
        };
        let nlb = bytes[pos] as usize;
        if !matches!(nlb, 1 | 4 | 8) {
            return Err(err(
                &place,
                format!("NumLengthBytes is {nlb} (expected 1, 4 or 8); the file is corrupt here"),
            ));
        }
        if bytes.len() - pos - 1 < nlb + 2 {
            quirks.push(
                "truncated",
                format!(
                    "the file ends inside the framing of chunk {chunk} at byte {start}; read up \
                     to the chunk before"
                ),
            );
            break;
        }
        let lb = &bytes[pos + 1..pos + 1 + nlb];
        let mut len_bytes = [0u8; 8];
        len_bytes[..nlb].copy_from_slice(lb);
        let length = u64::from_le_bytes(len_bytes);
        if length > limits::MAX_FILE_BYTES {
            return Err(err(
                &place,
                format!(
                    "chunk length {length} bytes is beyond the limit (at most {} bytes)",
                    limits::MAX_FILE_BYTES
                ),
            ));
        }
        if length < 2 {
            return Err(err(
                &place,
                format!("chunk length {length} cannot hold the 2-byte tag"),
            ));
        }
        let body = pos + 1 + nlb;
        let avail = (bytes.len() - body) as u64;
        if length > avail {
            quirks.push(
                "truncated",
                format!(
                    "chunk {chunk} at byte {start} claims {length} bytes but the file has {avail} \
                     left (cut off while recording?); read up to the chunk before"
                ),
            );
            break;
        }
        let length = length as usize;
        let tag_code = u16::from_le_bytes([bytes[body], bytes[body + 1]]);
        let content = &bytes[body + 2..body + length];
        pos = body + length;
        let Some(tag) = Tag::from_code(tag_code) else {
            quirks.push(
                "unknown_chunk",
                format!("chunk {chunk} at byte {start} has tag {tag_code} (skipped)"),
            );
            continue;
        };
        place.tag = tag.name().into();
        let mut cur = Cur {
            b: content,
            pos: 0,
            base: body + 2,
        };
        let fail = |place: &Place, (at, m): (u64, String)| {
            err(
                &Place {
                    chunk: place.chunk,
                    tag: place.tag.clone(),
                    offset: at,
                },
                m,
            )
        };
        match tag {
            Tag::FileHeader => {
                let xml = xml_text(content, "file header").map_err(|m| err(&place, m))?;
                let doc = roxmltree::Document::parse(xml).map_err(|e| {
                    err(&place, format!("file header XML: {}", clip(&e.to_string())))
                })?;
                version = child_text(doc.root_element(), "version").to_string();
            }
            Tag::StreamHeader => {
                let id = cur.u32("StreamId").map_err(|e| fail(&place, e))?;
                place.tag = format!("StreamHeader of stream {id}");
                if by_id.contains_key(&id) {
                    return Err(err(&place, format!("a second header for stream id {id}")));
                }
                if streams.len() >= limits::MAX_XDF_STREAMS {
                    return Err(err(
                        &place,
                        format!("more than {} streams (the limit)", limits::MAX_XDF_STREAMS),
                    ));
                }
                let xml = xml_text(cur.rest(), "stream header").map_err(|m| err(&place, m))?;
                let info = stream_info(id, xml).map_err(|m| err(&place, m))?;
                let keep = info.format != ChannelFormat::String && keep(&info);
                by_id.insert(id, streams.len());
                streams.push(State {
                    stream: XdfStream {
                        info,
                        sample_count: 0,
                        time_stamps: Vec::new(),
                        values: keep.then(Vec::new),
                        clock_offsets: Vec::new(),
                        has_footer: false,
                        first_non_finite: None,
                    },
                    keep,
                    last_ts: 0.0,
                });
            }
            Tag::Samples => {
                let id = cur.u32("StreamId").map_err(|e| fail(&place, e))?;
                place.tag = format!("Samples of stream {id}");
                let Some(&ix) = by_id.get(&id) else {
                    return Err(err(
                        &place,
                        format!("samples of stream id {id}, which has no header before them"),
                    ));
                };
                let count_at = cur.at();
                let n = cur.varlen("NumSamples").map_err(|e| fail(&place, e))?;
                let st = &mut streams[ix];
                decode_samples(st, n, count_at, &mut cur, &mut kept_values)
                    .map_err(|e| fail(&place, e))?;
            }
            Tag::ClockOffset => {
                let id = cur.u32("StreamId").map_err(|e| fail(&place, e))?;
                place.tag = format!("ClockOffset of stream {id}");
                let t = cur.f64("CollectionTime").map_err(|e| fail(&place, e))?;
                let v = cur.f64("OffsetValue").map_err(|e| fail(&place, e))?;
                let Some(&ix) = by_id.get(&id) else {
                    return Err(err(
                        &place,
                        format!("clock offset of stream id {id}, which has no header before it"),
                    ));
                };
                let offsets = &mut streams[ix].stream.clock_offsets;
                if !t.is_finite() || !v.is_finite() {
                    quirks.push(
                        "bad_clock_offset",
                        format!("chunk {chunk}: non-finite clock offset ({t}, {v}) skipped"),
                    );
                } else if offsets.len() < limits::MAX_SAMPLES {
                    offsets.push((t, v));
                }
            }
            Tag::Boundary => {
                if content != BOUNDARY_UUID {
                    quirks.push(
                        "bad_boundary",
                        format!(
                            "chunk {chunk} at byte {start}: a boundary chunk without the \
                             boundary UUID"
                        ),
                    );
                }
            }
            Tag::StreamFooter => {
                let id = cur.u32("StreamId").map_err(|e| fail(&place, e))?;
                place.tag = format!("StreamFooter of stream {id}");
                let Some(&ix) = by_id.get(&id) else {
                    return Err(err(
                        &place,
                        format!("footer of stream id {id}, which has no header before it"),
                    ));
                };
                let xml = xml_text(cur.rest(), "stream footer").map_err(|m| err(&place, m))?;
                let st = &mut streams[ix];
                st.stream.has_footer = true;
                // The footer repeats the sample count; a different one means lost chunks.
                if let Ok(doc) = roxmltree::Document::parse(xml) {
                    let claimed = child_text(doc.root_element(), "sample_count");
                    let count = claimed.parse::<usize>().ok();
                    if let Some(c) = count.filter(|&c| c != st.stream.sample_count) {
                        quirks.push(
                            "sample_count_mismatch",
                            format!(
                                "stream {id} '{}': the footer counts {c} samples, the file holds {}",
                                clip(&st.stream.info.name),
                                st.stream.sample_count
                            ),
                        );
                    }
                } else {
                    quirks.push(
                        "bad_footer",
                        format!("stream {id}: the footer's XML does not parse (ignored)"),
                    );
                }
            }
        }
    }
    for st in &streams {
        if !st.stream.has_footer {
            quirks.push(
                "no_footer",
                format!(
                    "stream {} '{}' has no footer (the recording was not closed normally)",
                    st.stream.info.id,
                    clip(&st.stream.info.name)
                ),
            );
        }
    }
    Ok(XdfFile {
        version,
        streams: streams.into_iter().map(|s| s.stream).collect(),
        quirks: quirks.into_vec(),
    })
}

/// Decodes one Samples chunk's samples after its count.
fn decode_samples(
    st: &mut State,
    n: u64,
    count_at: u64,
    cur: &mut Cur<'_>,
    kept_values: &mut usize,
) -> Result<(), (u64, String)> {
    let info = &st.stream.info;
    let cc = info.channel_count;
    // The fewest bytes one sample can take: its timestamp byte and the values (a string is at
    // least a 2-byte length).
    let min_bytes = 1 + cc * info.format.value_bytes().unwrap_or(2);
    if n > (cur.left() / min_bytes) as u64 {
        return Err((
            count_at,
            format!(
                "NumSamples {n} cannot fit in the {} bytes left in the chunk (each sample takes \
                 at least {min_bytes})",
                cur.left()
            ),
        ));
    }
    let n = n as usize;
    let total = st.stream.sample_count + n;
    if total > limits::MAX_SAMPLES {
        return Err((
            count_at,
            format!(
                "stream {} would hold {total} samples, beyond the limit (at most {})",
                info.id,
                limits::MAX_SAMPLES
            ),
        ));
    }
    let dt = if info.nominal_srate > 0.0 {
        1.0 / info.nominal_srate
    } else {
        0.0
    };
    if st.keep {
        let add = n * cc;
        if *kept_values + add > limits::MAX_VALUES {
            return Err((
                count_at,
                format!(
                    "the streams read would hold more than {} values (the limit)",
                    limits::MAX_VALUES
                ),
            ));
        }
        let oom = |_| (count_at, format!("out of memory for {n} samples"));
        wristemg_core::alloc::fallible(|| st.stream.time_stamps.try_reserve(n)).map_err(oom)?;
        if let Some(v) = st.stream.values.as_mut() {
            wristemg_core::alloc::fallible(|| v.try_reserve(add)).map_err(oom)?;
        }
        *kept_values += add;
    }
    let format = info.format;
    for k in 0..n {
        let sample_at = cur.at();
        let ts_at = cur.at();
        let ts = match cur.u8("TimeStampBytes")? {
            0 => st.last_ts + dt,
            8 => cur.f64("TimeStamp")?,
            b => {
                return Err((
                    ts_at,
                    format!("TimeStampBytes is {b} (expected 0 or 8) in sample {k}"),
                ));
            }
        };
        st.last_ts = ts;
        match format.value_bytes() {
            Some(vb) => {
                let raw = cur.take(cc * vb, "the sample's values")?;
                if let Some(v) = st.stream.values.as_mut() {
                    for (c, b) in raw.chunks_exact(vb).enumerate() {
                        let x = format.decode(b);
                        if !x.is_finite() && st.stream.first_non_finite.is_none() {
                            st.stream.first_non_finite =
                                Some((sample_at, st.stream.sample_count + k, c));
                        }
                        v.push(x);
                    }
                }
            }
            None => {
                for _ in 0..cc {
                    let len = cur.varlen("a string value's length")?;
                    if len > cur.left() as u64 {
                        return Err((
                            cur.at(),
                            format!(
                                "a string value of {len} bytes, but the chunk has {} left",
                                cur.left()
                            ),
                        ));
                    }
                    cur.take(len as usize, "a string value")?;
                }
            }
        }
        if st.keep {
            st.stream.time_stamps.push(ts);
        }
    }
    st.stream.sample_count = total;
    if cur.left() > 0 {
        return Err((
            cur.at(),
            format!(
                "{} bytes after the chunk's {n} samples (the count or the chunk length is wrong)",
                cur.left()
            ),
        ));
    }
    Ok(())
}

fn is_type(info: &StreamInfo, kind: &str) -> bool {
    info.kind.trim().eq_ignore_ascii_case(kind)
}

/// Subject, session and task from a BIDS-style name (`sub-X_ses-Y_task-Z_...`).
fn bids_parts(stem: &str) -> (Option<String>, Option<String>, Option<String>) {
    let mut sub = None;
    let mut ses = None;
    let mut task = None;
    for part in stem.split('_') {
        if let Some(v) = part.strip_prefix("sub-") {
            sub = Some(v.to_string());
        } else if let Some(v) = part.strip_prefix("ses-") {
            ses = Some(v.to_string());
        } else if let Some(v) = part.strip_prefix("task-") {
            task = Some(v.to_string());
        }
    }
    (sub, ses, task)
}

/// Values of `chan` of a sample-major array with `cc` channels at times `t`, interpolated
/// linearly at the times `at` (both in time order; the nearest value is held outside `t`).
fn interpolate(t: &[f64], values: &[f64], cc: usize, chan: usize, at: &[f64]) -> Vec<f64> {
    let mut out = Vec::with_capacity(at.len());
    let mut j = 0usize;
    for &x in at {
        while j + 1 < t.len() && t[j + 1] <= x {
            j += 1;
        }
        let v0 = values[j * cc + chan];
        let y = if x <= t[0] {
            values[chan]
        } else if j + 1 >= t.len() {
            v0
        } else {
            let (t0, t1) = (t[j], t[j + 1]);
            let v1 = values[(j + 1) * cc + chan];
            if t1 > t0 {
                v0 + (v1 - v0) * (x - t0) / (t1 - t0)
            } else {
                v1
            }
        };
        out.push(y);
    }
    out
}

/// Reads one XDF file.
pub fn read(path: &Path, opts: &ReadOptions) -> Result<Recording, IoError> {
    let bytes = crate::csv_input::read_bytes(path)?;
    parse(path, &bytes, opts)
}

/// Parses the bytes of an XDF file into a recording: its EMG stream, with its force streams
/// on the EMG's timeline (see the module documentation).
pub fn parse(path: &Path, bytes: &[u8], opts: &ReadOptions) -> Result<Recording, IoError> {
    if bytes.is_empty() {
        return Err(IoError::Empty {
            path: path.to_path_buf(),
            expected: "an XDF recording",
        });
    }
    let file = read_streams(path, bytes, |i| is_type(i, "EMG") || is_type(i, "Force"))?;
    let listing = || {
        file.streams
            .iter()
            .map(|s| {
                format!(
                    "'{}' (type '{}', {} samples)",
                    clip(&s.info.name),
                    clip(&s.info.kind),
                    s.sample_count
                )
            })
            .collect::<Vec<_>>()
            .join(", ")
    };
    let emg_ix = file
        .streams
        .iter()
        .position(|s| is_type(&s.info, "EMG") && s.values.is_some() && s.sample_count > 0)
        .ok_or_else(|| IoError::Missing {
            path: path.to_path_buf(),
            what: "an EMG stream with samples".into(),
            expected: format!(
                "a numeric stream of type EMG; the file has {}",
                if file.streams.is_empty() {
                    "no streams".to_string()
                } else {
                    listing()
                }
            ),
        })?;
    let emg = &file.streams[emg_ix];
    let info = &emg.info;
    let non_finite = |s: &XdfStream| -> Result<(), IoError> {
        if let (false, Some((at, k, c))) = (opts.allow_non_finite, s.first_non_finite) {
            return Err(IoError::Xdf {
                path: path.to_path_buf(),
                context: format!("stream {} '{}'", s.info.id, clip(&s.info.name)),
                offset: at,
                message: format!(
                    "non-finite value in sample {k}, channel {} (expected a finite number; set \
                     allow_non_finite to keep it)",
                    c + 1
                ),
            });
        }
        Ok(())
    };
    non_finite(emg)?;
    let t = emg.corrected_times();
    let mut quirks = file.quirks.clone();
    let rate_hz = if info.nominal_srate > 0.0 {
        info.nominal_srate
    } else {
        let span = t.last().copied().unwrap_or(0.0) - t[0];
        let eff = if t.len() >= 2 && span > 0.0 {
            (t.len() - 1) as f64 / span
        } else {
            0.0
        };
        quirks.push(wristemg_core::Quirk {
            kind: "irregular_stream".into(),
            detail: format!(
                "the EMG stream declares no nominal rate (irregular); its effective rate \
                 {eff:.3} Hz is used"
            ),
        });
        limits::check_rate(
            path,
            eff,
            "the EMG stream's timestamps (nominal_srate is 0)",
        )?
    };
    let values = emg.values.clone().unwrap_or_default();
    let signals = Signals::new(info.channel_count, values)
        .map_err(|e| IoError::invalid(path, e.to_string()))?;
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let (sub, ses, task) = bids_parts(&stem);
    let mut meta = Meta {
        subject: sub.unwrap_or_else(|| stem.clone()),
        hand: info.hand.parse().unwrap_or(Hand::Unknown),
        session: ses.unwrap_or_default(),
        task: task.unwrap_or_default(),
        cycle: None,
        source: path.to_path_buf(),
        format: crate::Format::Xdf.name().into(),
        ..Meta::default()
    };
    let from_myo = info.manufacturer.to_ascii_lowercase().contains("thalmic")
        || info.model.eq_ignore_ascii_case("myo")
        || (!info.channels.is_empty()
            && info
                .channels
                .iter()
                .all(|c| c.unit.eq_ignore_ascii_case("counts")));
    let stored = format!("XDF {} stream", info.format.name());
    if from_myo {
        crate::set_emg_unit(&mut meta, EmgUnit::MyoCounts, &stored, "none");
    } else {
        let unit = info.channels.first().map(|c| c.unit.as_str()).unwrap_or("");
        crate::set_emg_unit(
            &mut meta,
            EmgUnit::Unknown,
            &format!("{stored}, unit '{}'", clip(unit)),
            "none",
        );
    }
    let x = &mut meta.extra;
    x.insert("xdf_version".into(), file.version.clone());
    x.insert("xdf_stream".into(), info.name.clone());
    x.insert("xdf_stream_id".into(), info.id.to_string());
    x.insert("xdf_source_id".into(), info.source_id.clone());
    x.insert("xdf_hostname".into(), info.hostname.clone());
    x.insert(
        "xdf_clock_offsets".into(),
        emg.clock_offsets.len().to_string(),
    );
    if !info.channels.is_empty() {
        let labels: Vec<&str> = info.channels.iter().map(|c| c.label.as_str()).collect();
        x.insert("emg_labels".into(), labels.join(","));
    }
    if !info.model.is_empty() || !info.manufacturer.is_empty() {
        x.insert(
            "device".into(),
            format!("{} {}", info.manufacturer, info.model)
                .trim()
                .to_string(),
        );
    }
    let mut force = Vec::new();
    let mut unused = Vec::new();
    for (i, s) in file.streams.iter().enumerate() {
        if i == emg_ix {
            continue;
        }
        let (Some(v), true, true) = (&s.values, is_type(&s.info, "Force"), s.sample_count > 0)
        else {
            unused.push(format!(
                "'{}' (type '{}', {} samples)",
                clip(&s.info.name),
                clip(&s.info.kind),
                s.sample_count
            ));
            continue;
        };
        non_finite(s)?;
        let ft = s.corrected_times();
        let cc = s.info.channel_count;
        for c in 0..cc {
            let ch = s.info.channels.get(c);
            let name = match ch.map(|c| c.label.as_str()) {
                Some(l) if !l.is_empty() => l.to_string(),
                _ if cc == 1 => "force".to_string(),
                _ => format!("force{}", c + 1),
            };
            let unit = match ch.map(|c| c.unit.as_str()) {
                Some(u) if !u.is_empty() => u.to_string(),
                _ => "unknown".to_string(),
            };
            force.push(ForceChannel {
                name,
                unit,
                values: interpolate(&ft, v, cc, c, &t),
            });
        }
        let covers = ft[0] <= t[0] && ft[ft.len() - 1] >= t[t.len() - 1];
        quirks.push(wristemg_core::Quirk {
            kind: "force_resampled".into(),
            detail: format!(
                "force stream '{}' ({} samples at {} Hz) interpolated onto the EMG's {} sample \
                 times{}",
                clip(&s.info.name),
                s.sample_count,
                s.info.nominal_srate,
                t.len(),
                if covers {
                    String::new()
                } else {
                    format!(
                        "; it spans {:.3}..{:.3} s, the EMG {:.3}..{:.3} s: the nearest value \
                         is held outside",
                        ft[0],
                        ft[ft.len() - 1],
                        t[0],
                        t[t.len() - 1]
                    )
                }
            ),
        });
    }
    if !unused.is_empty() {
        quirks.push(wristemg_core::Quirk {
            kind: "other_streams".into(),
            detail: format!(
                "not used (only the first EMG stream and Force streams are read): {}",
                unused.join(", ")
            ),
        });
    }
    let mut rec = Recording::new(meta, rate_hz, signals);
    rec.time_s = Some(t);
    rec.force = force;
    rec.quirks = quirks;
    if opts.allow_non_finite {
        let mut q = std::mem::take(&mut rec.quirks);
        crate::non_finite_quirk(&rec, &mut q);
        rec.quirks = q;
    }
    Ok(rec)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bids_names() {
        let (s, e, t) = bids_parts("sub-P001_ses-S001_task-grip_run-001_eeg");
        assert_eq!(
            (s.as_deref(), e.as_deref(), t.as_deref()),
            (Some("P001"), Some("S001"), Some("grip"))
        );
        assert_eq!(bids_parts("recording"), (None, None, None));
    }

    #[test]
    fn interpolation_holds_outside_and_is_linear_inside() {
        let t = [1.0, 2.0, 3.0];
        let v = [10.0, 0.0, 20.0, 1.0, 40.0, 2.0];
        let got = interpolate(&t, &v, 2, 0, &[0.5, 1.0, 1.5, 2.5, 3.0, 9.0]);
        assert_eq!(got, vec![10.0, 10.0, 15.0, 30.0, 40.0, 40.0]);
        assert_eq!(interpolate(&t, &v, 2, 1, &[2.5]), vec![1.5]);
    }

    #[test]
    fn clock_offsets_are_interpolated_between_measurements() {
        let s = XdfStream {
            info: stream_info(
                1,
                "<info><channel_count>1</channel_count><nominal_srate>0</nominal_srate>\
                 <channel_format>float32</channel_format></info>",
            )
            .unwrap(),
            sample_count: 3,
            time_stamps: vec![0.0, 15.0, 30.0],
            values: None,
            clock_offsets: vec![(10.0, 1.0), (20.0, 2.0)],
            has_footer: true,
            first_non_finite: None,
        };
        assert_eq!(s.corrected_times(), vec![1.0, 16.5, 32.0]);
    }
}
