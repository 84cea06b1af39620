//! The parts that link liblsl (feature `lsl`): the outlet behind [`crate::OutletWorker`],
//! stream resolution, and the inlet as a source of the engine.

use crate::{Frame, FrameSink, LslError, StreamDesc, ValueFormat};
use lsl::{ExPushable, Pullable};
use std::time::{Duration, Instant};
use wristemg_stream::source::{Feed, Source};
use wristemg_stream::spec::LslStream;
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

/// What a resolution looks for: a type or name (the first stream with either), or an exact
/// [`LslStream`] (by name or by type).
#[derive(Debug, Clone, PartialEq, Eq)]
enum Query {
    Either(String),
    Exact(LslStream),
}

impl Query {
    fn predicate(&self) -> String {
        match self {
            Query::Either(q) => {
                let q = q.replace('\'', "");
                format!("type='{q}' or name='{q}'")
            }
            Query::Exact(s) => s.predicate(),
        }
    }

    fn text(&self) -> String {
        match self {
            Query::Either(q) => q.clone(),
            Query::Exact(s) => s.to_string(),
        }
    }
}

fn check_timeout(timeout_s: f64) -> Result<(), LslError> {
    if timeout_s.is_finite() && (0.0..=3600.0).contains(&timeout_s) {
        Ok(())
    } else {
        Err(LslError::Invalid(format!(
            "timeout {timeout_s} s: expected 0..=3600 s"
        )))
    }
}

fn find(query: &Query, timeout_s: f64) -> Result<Vec<lsl::StreamInfo>, LslError> {
    check_timeout(timeout_s)?;
    lsl::resolve_bypred(&query.predicate(), 1, timeout_s)
        .map_err(|e| lsl_err("resolving streams", e))
}

/// Looks for a stream whose type or name is `query` for at most `timeout_s` seconds; the
/// first found is taken.
pub fn resolve(query: &str, timeout_s: f64) -> Result<ResolvedStream, LslError> {
    if query.is_empty() || query.contains('\0') {
        return Err(LslError::Invalid(format!(
            "stream query '{query}': expected a type or name"
        )));
    }
    resolve_query(&Query::Either(query.into()), timeout_s)
}

fn resolve_query(query: &Query, timeout_s: f64) -> Result<ResolvedStream, LslError> {
    let found = find(query, timeout_s)?;
    let info = found.first().ok_or_else(|| LslError::NotFound {
        query: query.text(),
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
    query: Query,
    timeout_s: f64,
    silence: Option<Duration>,
}

/// How long one pull waits before the stop flag is looked at again, s.
const PULL_WAIT_S: f64 = 0.05;

impl LslSource {
    /// Resolves the stream (type or name `query`, waiting at most `timeout_s`) and checks
    /// that the engine can take it.
    pub fn resolve(query: &str, timeout_s: f64) -> Result<Self, LslError> {
        if query.is_empty() || query.contains('\0') {
            return Err(LslError::Invalid(format!(
                "stream query '{query}': expected a type or name"
            )));
        }
        Self::with_query(Query::Either(query.into()), timeout_s)
    }

    /// Resolves the stream `stream` names (by name or by type, `wristemg run --source
    /// lsl:...`), waiting at most `timeout_s`, and checks that the engine can take it.
    pub fn find(stream: &LslStream, timeout_s: f64) -> Result<Self, LslError> {
        Self::with_query(Query::Exact(stream.clone()), timeout_s)
    }

    /// Ends the source with an error once no sample has come for `limit` (from the moment
    /// the inlet is open, then from the last sample): the outlet has gone for good. Without
    /// it the source waits for the outlet to come back until the run is stopped. Either way
    /// the engine's watchdog faults an active controller (zero torque, latched) long before.
    pub fn with_silence_limit(mut self, limit: Duration) -> Self {
        self.silence = Some(limit);
        self
    }

    fn with_query(query: Query, timeout_s: f64) -> Result<Self, LslError> {
        let stream = resolve_query(&query, timeout_s)?;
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
            query,
            timeout_s,
            silence: None,
        })
    }

    /// What was found.
    pub fn stream(&self) -> &ResolvedStream {
        &self.stream
    }

    fn open(&self) -> Result<lsl::StreamInlet, LslError> {
        open_inlet(&self.query, &self.stream, self.timeout_s)
    }
}

/// Finds the stream again (on the calling thread: liblsl's handles are not `Send`), the
/// same one by its source id when it has one, and opens a real-time inlet on it: 1 s of
/// buffer, samples as they come, recovery of a restarted outlet with the same source id.
fn open_inlet(
    query: &Query,
    stream: &ResolvedStream,
    timeout_s: f64,
) -> Result<lsl::StreamInlet, LslError> {
    let infos = find(query, timeout_s)?;
    let info = infos
        .iter()
        .find(|i| stream.source_id.is_empty() || i.source_id() == stream.source_id)
        .ok_or_else(|| LslError::NotFound {
            query: query.text(),
            waited_s: timeout_s,
        })?;
    let inlet =
        lsl::StreamInlet::new(info, 1, 1, true).map_err(|e| lsl_err("opening the inlet", e))?;
    inlet
        .open_stream(timeout_s)
        .map_err(|e| lsl_err("opening the stream", e))?;
    Ok(inlet)
}

/// The most samples [`pull_samples`] collects in one call.
pub const MAX_PULL: usize = 1 << 20;

/// Reads up to `n` samples (LSL timestamp, values) of the stream `stream` names, for checks
/// and tools: resolves it within `find_s` seconds, then pulls until `n` samples have come or
/// none has come for `silence_s` seconds. Only samples pushed after the inlet connected
/// arrive.
pub fn pull_samples(
    stream: &LslStream,
    n: usize,
    find_s: f64,
    silence_s: f64,
) -> Result<Vec<(f64, Vec<f64>)>, LslError> {
    if n > MAX_PULL {
        return Err(LslError::Invalid(format!(
            "{n} samples asked: expected at most {MAX_PULL}"
        )));
    }
    check_timeout(silence_s)?;
    let query = Query::Exact(stream.clone());
    let found = resolve_query(&query, find_s)?;
    let inlet = open_inlet(&query, &found, find_s)?;
    let mut out = Vec::with_capacity(n);
    let mut buf: Vec<f64> = Vec::with_capacity(found.channels.min(4096));
    let mut last = Instant::now();
    let wait = Duration::from_secs_f64(silence_s);
    while out.len() < n && last.elapsed() < wait {
        let ts = inlet
            .pull_sample_buf(&mut buf, PULL_WAIT_S)
            .map_err(|e| lsl_err("pulling a sample", e))?;
        if ts != 0.0 {
            out.push((ts, buf.clone()));
            last = Instant::now();
        }
    }
    Ok(out)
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
        let mut last = Instant::now();
        while !feed.stopped() {
            let ts = inlet
                .pull_sample_buf(&mut buf, PULL_WAIT_S)
                .map_err(|e| io_err(&what, lsl_err("pulling a sample", e)))?;
            if ts == 0.0 {
                // Nothing within the wait: the engine's watchdog judges short silences; a
                // long one ends the source (when a limit is set).
                if let Some(limit) = self.silence
                    && last.elapsed() >= limit
                {
                    return Err(StreamError::Io {
                        what: what.clone(),
                        source: std::io::Error::new(
                            std::io::ErrorKind::TimedOut,
                            format!(
                                "no sample for {:.1} s: its outlet has stopped or is \
                                 unreachable",
                                limit.as_secs_f64()
                            ),
                        ),
                    });
                }
                continue;
            }
            last = Instant::now();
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
