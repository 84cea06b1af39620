//! The parts that link liblsl (feature `lsl`): the outlet behind [`crate::OutletWorker`],
//! stream resolution, and the inlet as a source of the engine.

use crate::{Frame, FrameSink, LslError, StreamDesc, ValueFormat};
use lsl::{ExPushable, Pullable};
use wristemg_stream::source::{Feed, Source};
use wristemg_stream::{Sample, StreamError};

fn lsl_err(what: &str, e: lsl::Error) -> LslError {
    LslError::Lsl {
        what: what.into(),
        detail: format!("{e:?}"),
    }
}

/// An LSL outlet (made on, and used from, one thread: see [`crate::OutletWorker`]).
pub struct LslOutlet {
    outlet: lsl::StreamOutlet,
    format: ValueFormat,
    i8s: Vec<i8>,
    f32s: Vec<f32>,
    /// `local_clock() - t_s` at the first frame.
    offset: Option<f64>,
}

impl std::fmt::Debug for LslOutlet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LslOutlet")
            .field("format", &self.format)
            .finish_non_exhaustive()
    }
}

impl LslOutlet {
    /// Declares the stream (core fields and `desc`) and opens its outlet.
    pub fn new(d: &StreamDesc) -> Result<Self, LslError> {
        d.check()?;
        let fmt = match d.format {
            ValueFormat::Int8 => lsl::ChannelFormat::Int8,
            ValueFormat::Float32 => lsl::ChannelFormat::Float32,
        };
        let mut info = lsl::StreamInfo::new(
            &d.name,
            &d.kind,
            d.channels.len() as u32,
            d.rate_hz,
            fmt,
            &d.source_id,
        )
        .map_err(|e| lsl_err("declaring the stream", e))?;
        let mut desc = info.desc();
        let mut chans = desc.append_child("channels");
        for c in &d.channels {
            chans
                .append_child("channel")
                .append_child_value("label", &c.label)
                .append_child_value("unit", &c.unit)
                .append_child_value("type", &c.kind);
        }
        let mut acq = desc.append_child("acquisition");
        acq.append_child_value("manufacturer", &d.manufacturer);
        acq.append_child_value("model", &d.model);
        if !d.hand.is_empty() {
            acq.append_child_value("hand", &d.hand);
        }
        if !d.filtering.is_empty() {
            desc.append_child_value("filtering", &d.filtering);
        }
        // Chunks of one sample (the lowest latency); LSL buffers 360 s for late consumers.
        let outlet = lsl::StreamOutlet::new(&info, 1, 360)
            .map_err(|e| lsl_err(&format!("opening the outlet of '{}'", d.name), e))?;
        let n = d.channels.len();
        Ok(LslOutlet {
            outlet,
            format: d.format,
            i8s: vec![0; n],
            f32s: vec![0.0; n],
            offset: None,
        })
    }

    /// True once an inlet is connected.
    pub fn has_consumers(&self) -> bool {
        self.outlet.have_consumers()
    }
}

impl FrameSink for LslOutlet {
    fn send(&mut self, f: &Frame) -> Result<(), LslError> {
        let off = *self
            .offset
            .get_or_insert_with(|| lsl::local_clock() - f.t_s);
        let ts = f.t_s + off;
        let r = match self.format {
            ValueFormat::Int8 => {
                for (d, &v) in self.i8s.iter_mut().zip(f.values()) {
                    *d = v.round().clamp(-128.0, 127.0) as i8;
                }
                self.outlet.push_sample_ex(&self.i8s, ts, true)
            }
            ValueFormat::Float32 => {
                for (d, &v) in self.f32s.iter_mut().zip(f.values()) {
                    *d = v as f32;
                }
                self.outlet.push_sample_ex(&self.f32s, ts, true)
            }
        };
        r.map_err(|e| lsl_err("pushing a sample", e))
    }
}

/// What a resolution found: the plain facts of a stream (liblsl's own info handle is not
/// `Send`, so it stays inside [`resolve`]).
#[derive(Debug, Clone, PartialEq)]
pub struct ResolvedStream {
    /// `name`.
    pub name: String,
    /// `type`.
    pub kind: String,
    /// `channel_count`.
    pub channels: usize,
    /// `nominal_srate`, Hz.
    pub rate_hz: f64,
    /// `source_id`.
    pub source_id: String,
    /// `hostname`.
    pub hostname: String,
}

fn find(query: &str, timeout_s: f64) -> Result<Vec<lsl::StreamInfo>, LslError> {
    let q = query.replace('\'', "");
    let pred = format!("type='{q}' or name='{q}'");
    lsl::resolve_bypred(&pred, 1, timeout_s).map_err(|e| lsl_err("resolving streams", e))
}

/// Looks for a stream whose type or name is `query` for at most `timeout_s` seconds; the
/// first found is taken.
pub fn resolve(query: &str, timeout_s: f64) -> Result<ResolvedStream, LslError> {
    if query.is_empty() || query.contains('\0') {
        return Err(LslError::Invalid(format!(
            "stream query '{query}': expected a type or name"
        )));
    }
    let found = find(query, timeout_s)?;
    let info = found.first().ok_or_else(|| LslError::NotFound {
        query: query.into(),
        waited_s: timeout_s,
    })?;
    Ok(ResolvedStream {
        name: info.stream_name(),
        kind: info.stream_type(),
        channels: usize::try_from(info.channel_count()).unwrap_or(0),
        rate_hz: info.nominal_srate(),
        source_id: info.source_id(),
        hostname: info.hostname(),
    })
}

/// An LSL stream as a source of the engine: 1..=8 channels at a nominal rate, each sample
/// stamped with its LSL timestamp mapped onto this machine's clock (the inlet's time
/// correction, measured once at open).
#[derive(Debug)]
pub struct LslSource {
    stream: ResolvedStream,
    query: String,
    timeout_s: f64,
}

/// How long one pull waits before the stop flag is looked at again, s.
const PULL_WAIT_S: f64 = 0.05;

impl LslSource {
    /// Resolves the stream (type or name `query`, waiting at most `timeout_s`) and checks
    /// that the engine can take it.
    pub fn resolve(query: &str, timeout_s: f64) -> Result<Self, LslError> {
        let stream = resolve(query, timeout_s)?;
        if !(1..=wristemg_stream::MAX_CHANNELS).contains(&stream.channels) {
            return Err(LslError::Unusable {
                stream: stream.name,
                message: format!(
                    "{} channels (the engine takes 1..={})",
                    stream.channels,
                    wristemg_stream::MAX_CHANNELS
                ),
            });
        }
        if !(stream.rate_hz.is_finite() && stream.rate_hz > 0.0) {
            return Err(LslError::Unusable {
                stream: stream.name,
                message: format!(
                    "nominal rate {} Hz: an irregular stream cannot drive the controller",
                    stream.rate_hz
                ),
            });
        }
        Ok(LslSource {
            stream,
            query: query.into(),
            timeout_s,
        })
    }

    /// What was found.
    pub fn stream(&self) -> &ResolvedStream {
        &self.stream
    }

    fn open(&self) -> Result<lsl::StreamInlet, LslError> {
        // Found again here, on the source's thread (liblsl's handles are not `Send`): the
        // same stream by its source id when it has one.
        let infos = find(&self.query, self.timeout_s)?;
        let info = infos
            .iter()
            .find(|i| self.stream.source_id.is_empty() || i.source_id() == self.stream.source_id)
            .ok_or_else(|| LslError::NotFound {
                query: self.query.clone(),
                waited_s: self.timeout_s,
            })?;
        // A real-time inlet: 1 s of buffer, samples as they come, recovery of a restarted
        // outlet with the same source id.
        let inlet =
            lsl::StreamInlet::new(info, 1, 1, true).map_err(|e| lsl_err("opening the inlet", e))?;
        inlet
            .open_stream(self.timeout_s)
            .map_err(|e| lsl_err("opening the stream", e))?;
        Ok(inlet)
    }
}

fn io_err(what: &str, e: LslError) -> StreamError {
    StreamError::Io {
        what: what.into(),
        source: std::io::Error::other(e.to_string()),
    }
}

impl Source for LslSource {
    fn run(&mut self, feed: &mut Feed) -> Result<(), StreamError> {
        let what = format!("LSL stream '{}'", self.stream.name);
        let inlet = self.open().map_err(|e| io_err(&what, e))?;
        let correction = inlet.time_correction(self.timeout_s).unwrap_or(0.0);
        let mut buf: Vec<f64> = Vec::with_capacity(self.stream.channels);
        let mut seq = 0u64;
        while !feed.stopped() {
            let ts = inlet
                .pull_sample_buf(&mut buf, PULL_WAIT_S)
                .map_err(|e| io_err(&what, lsl_err("pulling a sample", e)))?;
            if ts == 0.0 {
                // Nothing within the wait: the engine's stall detection judges silence.
                continue;
            }
            match Sample::new(ts + correction, seq, &buf, None) {
                Ok(s) => {
                    feed.push(s);
                }
                Err(_) => feed.count_bad(),
            }
            seq += 1;
        }
        Ok(())
    }
}
