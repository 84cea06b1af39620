//! Sample sources. Each runs on its own thread ([`spawn_source`]) and pushes [`SourceMsg`]s
//! into a bounded SPSC queue; when the queue is full the sample is dropped and counted, never
//! waited for, so a slow engine cannot make a device driver back up. The final
//! [`SourceMsg::End`] / [`SourceMsg::Disconnected`] is the one message that is retried until it
//! fits (or the engine has gone), so the engine always learns how the stream ended.

use crate::frame::{Frame, HEADER_LEN, MAX_FRAME_LEN, decode_frame, frame_len};
use crate::{MAX_CHANNELS, Sample, SourceMsg, StreamError};
use rtrb::Producer;
use std::io::BufRead;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use wristemg_core::Recording;

mod udp;
pub use udp::UdpSource;

/// A producer of samples, run on its own thread by [`spawn_source`].
pub trait Source: Send + 'static {
    /// Pushes samples into `feed` until the stream ends (`Ok`) or fails (`Err`, reported to
    /// the engine as a disconnect). Should return soon after [`Feed::stopped`] turns true.
    fn run(&mut self, feed: &mut Feed) -> Result<(), StreamError>;
}

/// Counters shared between a source thread and its handle.
#[derive(Debug, Default)]
pub struct SourceStats {
    pushed: AtomicU64,
    dropped: AtomicU64,
    bad: AtomicU64,
    rejected: AtomicU64,
}

/// A snapshot of [`SourceStats`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SourceCounts {
    /// Samples handed to the engine's queue.
    pub pushed: u64,
    /// Samples dropped because the queue was full.
    pub dropped: u64,
    /// Malformed inputs skipped (UDP datagrams).
    pub bad: u64,
    /// Datagrams from senders outside the allowed list, ignored (UDP).
    pub rejected: u64,
}

impl SourceStats {
    fn snapshot(&self) -> SourceCounts {
        SourceCounts {
            pushed: self.pushed.load(Ordering::Relaxed),
            dropped: self.dropped.load(Ordering::Relaxed),
            bad: self.bad.load(Ordering::Relaxed),
            rejected: self.rejected.load(Ordering::Relaxed),
        }
    }
}

/// Something that sees every sample a source offers, before it is queued for the engine
/// (e.g. an outlet copying the received stream elsewhere). It runs on the source thread, so
/// [`SampleTap::offer`] must return at once: queue the sample or drop and count it, never
/// wait.
pub trait SampleTap: Send + 'static {
    /// One sample, in the order the source offers them (including those the engine's queue
    /// then drops).
    fn offer(&mut self, s: &Sample);
    /// The source has ended (called once, on the source thread, after its last sample).
    fn finish(&mut self) {}
}

/// The source thread's side of the queue.
pub struct Feed {
    prod: Producer<SourceMsg>,
    stats: Arc<SourceStats>,
    stop: Arc<AtomicBool>,
    tap: Option<Box<dyn SampleTap>>,
}

impl Feed {
    /// Pushes a sample; on a full queue counts a drop and returns false (never waits).
    pub fn push(&mut self, s: Sample) -> bool {
        if let Some(t) = self.tap.as_mut() {
            t.offer(&s);
        }
        match self.prod.push(SourceMsg::Sample(s)) {
            Ok(()) => {
                self.stats.pushed.fetch_add(1, Ordering::Relaxed);
                true
            }
            Err(_) => {
                self.stats.dropped.fetch_add(1, Ordering::Relaxed);
                false
            }
        }
    }

    /// Pushes a sample, waiting (in this thread) for room in the queue instead of dropping:
    /// for offline sources (a replay, the simulator at full speed), whose every sample should
    /// arrive. Returns false if the run was stopped meanwhile (the sample is not pushed).
    pub fn push_wait(&mut self, s: Sample) -> bool {
        while self.prod.is_full() {
            if self.stopped() {
                return false;
            }
            std::thread::sleep(Duration::from_micros(20));
        }
        self.push(s)
    }

    /// Puts a tap on the feed (replacing any): it sees every sample pushed from now on.
    pub fn set_tap(&mut self, tap: Box<dyn SampleTap>) {
        self.tap = Some(tap);
    }

    /// Takes the tap off the feed.
    pub fn take_tap(&mut self) -> Option<Box<dyn SampleTap>> {
        self.tap.take()
    }

    /// Counts a malformed input that was skipped.
    pub fn count_bad(&mut self) {
        self.stats.bad.fetch_add(1, Ordering::Relaxed);
    }

    /// Counts an input from a sender that is not allowed.
    pub fn count_rejected(&mut self) {
        self.stats.rejected.fetch_add(1, Ordering::Relaxed);
    }

    /// True once a stop was requested or the engine has dropped its end of the queue.
    pub fn stopped(&self) -> bool {
        self.stop.load(Ordering::Relaxed) || self.prod.is_abandoned()
    }

    /// Sleeps until `deadline`, in short steps so that a stop request is seen promptly.
    /// Returns false if stopped meanwhile.
    pub fn sleep_until(&self, deadline: Instant) -> bool {
        loop {
            if self.stopped() {
                return false;
            }
            let now = Instant::now();
            if now >= deadline {
                return true;
            }
            std::thread::sleep((deadline - now).min(Duration::from_millis(20)));
        }
    }
}

/// A running source thread.
pub struct SourceHandle {
    join: JoinHandle<Result<(), StreamError>>,
    stats: Arc<SourceStats>,
    stop: Arc<AtomicBool>,
}

impl SourceHandle {
    /// Asks the source to stop (it then sends [`SourceMsg::End`]).
    pub fn stop(&self) {
        self.stop.store(true, Ordering::Relaxed);
    }

    /// The counters so far.
    pub fn counts(&self) -> SourceCounts {
        self.stats.snapshot()
    }

    /// The stop flag, to share with other parts that may end the stream.
    pub fn stop_flag(&self) -> Arc<AtomicBool> {
        self.stop.clone()
    }

    /// Waits at most `wait` for the thread (a source blocked in a read may never return);
    /// a thread still running then is left behind and reported as an error.
    pub fn join_within(self, wait: Duration) -> (SourceCounts, Result<(), StreamError>) {
        if !crate::wait_finished(&self.join, wait) {
            return (
                self.stats.snapshot(),
                Err(StreamError::Stuck {
                    what: "source",
                    waited: wait,
                }),
            );
        }
        self.join()
    }

    /// Waits for the thread; returns the counters and the source's own result.
    pub fn join(self) -> (SourceCounts, Result<(), StreamError>) {
        let r = self
            .join
            .join()
            .unwrap_or(Err(StreamError::Panicked("source")));
        (self.stats.snapshot(), r)
    }
}

/// Runs `source` on a new thread feeding `prod`.
pub fn spawn_source(
    mut source: Box<dyn Source>,
    prod: Producer<SourceMsg>,
) -> Result<SourceHandle, StreamError> {
    let stats = Arc::new(SourceStats::default());
    let stop = Arc::new(AtomicBool::new(false));
    let mut feed = Feed {
        prod,
        stats: stats.clone(),
        stop: stop.clone(),
        tap: None,
    };
    let join = std::thread::Builder::new()
        .name("wristemg-source".into())
        .spawn(move || {
            let r = source.run(&mut feed);
            let mut last = match r {
                Ok(()) => SourceMsg::End,
                Err(_) => SourceMsg::Disconnected,
            };
            // The end message must arrive: retry (this is the source thread, it may wait).
            loop {
                match feed.prod.push(last) {
                    Ok(()) => break,
                    Err(rtrb::PushError::Full(m)) => {
                        if feed.prod.is_abandoned() {
                            break;
                        }
                        last = m;
                        std::thread::sleep(Duration::from_micros(200));
                    }
                }
            }
            r
        })
        .map_err(|e| StreamError::io("spawning the source thread", e))?;
    Ok(SourceHandle { join, stats, stop })
}

/// A source whose samples a [`SampleTap`] sees as they are pushed (`wristemg run
/// --lsl-out`: the received EMG republished). The tap is finished when the inner source
/// returns, whatever its result.
pub struct TappedSource {
    inner: Box<dyn Source>,
    tap: Option<Box<dyn SampleTap>>,
}

impl TappedSource {
    /// `inner`'s samples, also offered to `tap`.
    pub fn new(inner: Box<dyn Source>, tap: Box<dyn SampleTap>) -> Self {
        Self {
            inner,
            tap: Some(tap),
        }
    }
}

impl Source for TappedSource {
    fn run(&mut self, feed: &mut Feed) -> Result<(), StreamError> {
        if let Some(t) = self.tap.take() {
            feed.set_tap(t);
        }
        let r = self.inner.run(feed);
        if let Some(mut t) = feed.take_tap() {
            t.finish();
        }
        r
    }
}

/// Paces samples to their timestamps: sample `t` is released at `start + (t - t0) / speed`.
#[derive(Debug, Clone, Copy)]
struct Pacer {
    speed: Option<f64>,
    origin: Option<(Instant, f64)>,
}

impl Pacer {
    fn new(speed: Option<f64>) -> Self {
        Self {
            speed: speed.filter(|s| s.is_finite() && *s > 0.0),
            origin: None,
        }
    }

    /// Waits until `t_s` is due; false if stopped meanwhile.
    fn wait(&mut self, t_s: f64, feed: &Feed) -> bool {
        let Some(speed) = self.speed else {
            return !feed.stopped();
        };
        if !t_s.is_finite() {
            return !feed.stopped();
        }
        let (start, t0) = *self.origin.get_or_insert((Instant::now(), t_s));
        let ahead = ((t_s - t0) / speed).max(0.0);
        feed.sleep_until(start + Duration::from_secs_f64(ahead))
    }
}

/// Replays prepared frames (e.g. a [`Recording`]'s samples and timestamps).
#[derive(Debug, Clone)]
pub struct ReplaySource {
    samples: Vec<Sample>,
    speed: Option<f64>,
}

impl ReplaySource {
    /// From ready-made samples. `speed`: `None` = as fast as the engine takes them, lossless:
    /// the source thread waits for room in the queue (the one exception to "drop on full",
    /// because an offline replay should be complete and reproducible); `Some(1.0)` = real
    /// time, `Some(2.0)` = twice as fast, with drops on a full queue like a live device.
    /// Pacing sleeps in the source thread, never in the engine.
    pub fn new(samples: Vec<Sample>, speed: Option<f64>) -> Self {
        Self { samples, speed }
    }

    /// From a flat sample-major buffer, one timestamp per sample and an optional force.
    pub fn from_frames(
        channels: usize,
        data: &[f64],
        times_s: &[f64],
        force: Option<&[f64]>,
        speed: Option<f64>,
    ) -> Result<Self, StreamError> {
        if channels == 0 || channels > MAX_CHANNELS {
            return Err(StreamError::Channels {
                what: "replay".into(),
                channels,
            });
        }
        let n = times_s.len();
        if data.len() != n * channels || force.is_some_and(|f| f.len() != n) {
            return Err(StreamError::Setup(format!(
                "replay: {} timestamps, {} values ({channels} channels), {} force values",
                n,
                data.len(),
                force.map_or(0, |f| f.len())
            )));
        }
        let samples = data
            .chunks_exact(channels)
            .enumerate()
            .map(|(i, row)| Sample::new(times_s[i], i as u64, row, force.map(|f| f[i])))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self::new(samples, speed))
    }

    /// From a recording: its timestamps (or `i / rate_hz`) and its first force channel.
    pub fn from_recording(rec: &Recording, speed: Option<f64>) -> Result<Self, StreamError> {
        let times: Vec<f64> = match &rec.time_s {
            Some(t) => t.clone(),
            None => (0..rec.len()).map(|i| i as f64 / rec.rate_hz).collect(),
        };
        let force = rec.primary_force().map(|f| f.values.as_slice());
        Self::from_frames(rec.channels(), &rec.emg.data, &times, force, speed)
    }

    /// The samples.
    pub fn samples(&self) -> &[Sample] {
        &self.samples
    }
}

impl Source for ReplaySource {
    fn run(&mut self, feed: &mut Feed) -> Result<(), StreamError> {
        let mut pacer = Pacer::new(self.speed);
        for s in &self.samples {
            if !pacer.wait(s.t_s, feed) {
                break;
            }
            if self.speed.is_none() {
                // As fast as possible, but without flooding the queue: wait (in this thread)
                // for room rather than drop, so a fast replay is lossless and deterministic.
                if !feed.push_wait(*s) {
                    return Ok(());
                }
            } else {
                feed.push(*s);
            }
        }
        Ok(())
    }
}

/// A closure-driven source (e.g. the simulator): the closure returns the next sample, or
/// `None` at the end of the stream. At full speed (`speed = None`) it is lossless like
/// [`ReplaySource`]: it waits for room in the queue.
pub struct FnSource {
    next: Box<dyn FnMut() -> Option<Sample> + Send>,
    speed: Option<f64>,
}

impl FnSource {
    /// `speed` as for [`ReplaySource::new`], applied to the samples' timestamps.
    pub fn new(next: impl FnMut() -> Option<Sample> + Send + 'static, speed: Option<f64>) -> Self {
        Self {
            next: Box::new(next),
            speed,
        }
    }
}

impl Source for FnSource {
    fn run(&mut self, feed: &mut Feed) -> Result<(), StreamError> {
        let mut pacer = Pacer::new(self.speed);
        while let Some(s) = (self.next)() {
            if !pacer.wait(s.t_s, feed) {
                break;
            }
            if self.speed.is_none() {
                if !feed.push_wait(s) {
                    break;
                }
            } else {
                feed.push(s);
            }
        }
        Ok(())
    }
}

/// The byte-stream formats a [`ReaderSource`] reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StreamFormat {
    /// Text lines `t,emg1,...,emgK[,force]` with K = `channels`. Blank lines and lines
    /// starting with `#` are skipped, and so is a first line whose first field is not a number
    /// (a header). A line with another number of fields is passed on with its own channel
    /// count (so the engine reports a channel mismatch) when that count is 1..=8, and is an
    /// error otherwise.
    Csv {
        /// K, the expected EMG channels.
        channels: usize,
    },
    /// Back-to-back binary frames ([`crate::frame`], `PROTOCOL.md`) until an end frame or EOF.
    Binary,
}

/// The longest CSV line a [`ReaderSource`] accepts, bytes (a line of 10 numbers needs about
/// 250).
pub const MAX_LINE_LEN: usize = 4096;

/// Reads samples from any byte stream (stdin, a file, a pipe).
///
/// A read error or malformed input ends the stream with [`SourceMsg::Disconnected`] and the
/// error (with its line number for CSV) is returned by [`SourceHandle::join`].
pub struct ReaderSource<R> {
    reader: R,
    format: StreamFormat,
    origin: String,
    speed: Option<f64>,
}

impl<R: BufRead + Send + 'static> ReaderSource<R> {
    /// `origin` names the stream in errors (e.g. `stdin`); `speed` as for
    /// [`ReplaySource::new`] (`None` for live input).
    pub fn new(reader: R, format: StreamFormat, origin: &str, speed: Option<f64>) -> Self {
        Self {
            reader,
            format,
            origin: origin.into(),
            speed,
        }
    }

    fn run_csv(&mut self, channels: usize, feed: &mut Feed) -> Result<(), StreamError> {
        let mut pacer = Pacer::new(self.speed);
        let mut raw = Vec::with_capacity(MAX_LINE_LEN + 1);
        let mut lineno = 0u64;
        let mut seq = 0u64;
        let mut vals = [0.0f64; MAX_CHANNELS + 2];
        loop {
            if feed.stopped() {
                return Ok(());
            }
            raw.clear();
            let n = <&mut R as std::io::Read>::take(&mut self.reader, MAX_LINE_LEN as u64 + 1)
                .read_until(b'\n', &mut raw)
                .map_err(|e| StreamError::io(format!("reading {}", self.origin), e))?;
            if n == 0 {
                return Ok(());
            }
            lineno += 1;
            if raw.len() > MAX_LINE_LEN {
                return Err(StreamError::Csv {
                    origin: self.origin.clone(),
                    line: lineno,
                    message: format!(
                        "longer than {MAX_LINE_LEN} bytes (a sample line is t, up to \
                         {MAX_CHANNELS} EMG values and a force)"
                    ),
                });
            }
            let Ok(line) = std::str::from_utf8(&raw) else {
                return Err(StreamError::Csv {
                    origin: self.origin.clone(),
                    line: lineno,
                    message: "not UTF-8 text".into(),
                });
            };
            let l = line.trim();
            if l.is_empty() || l.starts_with('#') {
                continue;
            }
            let err = |message: String| StreamError::Csv {
                origin: self.origin.clone(),
                line: lineno,
                message,
            };
            let mut count = 0;
            let mut header = false;
            for (i, field) in l.split(',').enumerate() {
                if i >= vals.len() {
                    return Err(err(format!(
                        "more than {} fields (t, up to {MAX_CHANNELS} EMG channels, force)",
                        vals.len()
                    )));
                }
                match field.trim().parse::<f64>() {
                    Ok(v) => vals[i] = v,
                    Err(_) if i == 0 && seq == 0 && lineno == 1 => {
                        header = true;
                        break;
                    }
                    Err(_) => {
                        return Err(err(format!(
                            "field {} ('{}') is not a number",
                            i + 1,
                            crate::clip_text(field.trim(), 40)
                        )));
                    }
                }
                count += 1;
            }
            if header {
                continue;
            }
            let (k, force) = if count == channels + 1 {
                (channels, None)
            } else if count == channels + 2 {
                (channels, Some(vals[channels + 1]))
            } else if (2..=MAX_CHANNELS + 1).contains(&count) {
                (count - 1, None)
            } else {
                return Err(err(format!(
                    "{count} fields; expected t and {channels} EMG values, optionally a force"
                )));
            };
            let s = Sample::new(vals[0], seq, &vals[1..=k], force)?;
            seq += 1;
            if !pacer.wait(s.t_s, feed) {
                return Ok(());
            }
            feed.push(s);
        }
    }

    fn run_binary(&mut self, feed: &mut Feed) -> Result<(), StreamError> {
        let mut pacer = Pacer::new(self.speed);
        let mut buf = [0u8; MAX_FRAME_LEN];
        loop {
            if feed.stopped() {
                return Ok(());
            }
            // EOF exactly at a frame boundary is a normal end; anywhere else it is an error.
            let mut got = 0;
            while got < HEADER_LEN {
                let n = self
                    .reader
                    .read(&mut buf[got..HEADER_LEN])
                    .map_err(|e| StreamError::io(format!("reading {}", self.origin), e))?;
                if n == 0 {
                    if got == 0 {
                        return Ok(());
                    }
                    return Err(StreamError::Frame {
                        message: format!("{}: EOF inside a frame header", self.origin),
                    });
                }
                got += n;
            }
            let len = frame_len(&buf[..HEADER_LEN])?;
            self.reader
                .read_exact(&mut buf[HEADER_LEN..len])
                .map_err(|e| StreamError::io(format!("reading a frame from {}", self.origin), e))?;
            match decode_frame(&buf[..len])?.0 {
                Frame::End => return Ok(()),
                Frame::Sample(s) => {
                    if !pacer.wait(s.t_s, feed) {
                        return Ok(());
                    }
                    feed.push(s);
                }
            }
        }
    }
}

impl<R: BufRead + Send + 'static> Source for ReaderSource<R> {
    fn run(&mut self, feed: &mut Feed) -> Result<(), StreamError> {
        match self.format {
            StreamFormat::Csv { channels } => self.run_csv(channels, feed),
            StreamFormat::Binary => self.run_binary(feed),
        }
    }
}

impl std::fmt::Debug for Feed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Feed")
            .field("counts", &self.stats.snapshot())
            .field("stopped", &self.stopped())
            .finish()
    }
}

impl std::fmt::Debug for TappedSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TappedSource")
            .field("tapped", &self.tap.is_some())
            .finish_non_exhaustive()
    }
}

impl std::fmt::Debug for SourceHandle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SourceHandle")
            .field("counts", &self.stats.snapshot())
            .field("finished", &self.join.is_finished())
            .finish()
    }
}

impl std::fmt::Debug for FnSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FnSource")
            .field("speed", &self.speed)
            .finish_non_exhaustive()
    }
}

impl<R> std::fmt::Debug for ReaderSource<R> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ReaderSource")
            .field("origin", &self.origin)
            .field("format", &self.format)
            .finish_non_exhaustive()
    }
}

#[cfg(test)]
mod tap_tests {
    use super::*;
    use std::sync::Mutex;

    #[derive(Default)]
    struct Seen {
        seqs: Vec<u64>,
        finished: u32,
    }

    struct Tap(Arc<Mutex<Seen>>);

    impl SampleTap for Tap {
        fn offer(&mut self, s: &Sample) {
            self.0.lock().unwrap().seqs.push(s.seq);
        }
        fn finish(&mut self) {
            self.0.lock().unwrap().finished += 1;
        }
    }

    #[test]
    fn a_tap_sees_every_sample_offered_also_those_the_queue_drops() {
        let samples: Vec<Sample> = (0..50)
            .map(|k| Sample::new(k as f64 * 0.005, k, &[k as f64, 1.0], None).unwrap())
            .collect();
        let seen = Arc::new(Mutex::new(Seen::default()));
        // Real-time pace at 100x, into a queue of 8 that nobody reads: most samples are
        // dropped by the queue, none is missed by the tap.
        let inner = Box::new(ReplaySource::new(samples, Some(100.0)));
        let src = TappedSource::new(inner, Box::new(Tap(seen.clone())));
        let (prod, cons) = rtrb::RingBuffer::new(8);
        let h = spawn_source(Box::new(src), prod).unwrap();
        let deadline = Instant::now() + Duration::from_secs(10);
        while seen.lock().unwrap().finished == 0 {
            assert!(Instant::now() < deadline, "the tapped replay did not end");
            std::thread::sleep(Duration::from_millis(5));
        }
        drop(cons);
        let (counts, r) = h.join_within(Duration::from_secs(5));
        r.unwrap();
        let s = seen.lock().unwrap();
        assert_eq!(s.seqs, (0..50).collect::<Vec<u64>>());
        assert_eq!(s.finished, 1);
        assert_eq!(counts.pushed, 8);
        assert_eq!(counts.dropped, 42);
    }
}
