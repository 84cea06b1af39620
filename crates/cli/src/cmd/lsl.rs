//! Lab Streaming Layer for `wristemg run` and `wristemg record`: the `lsl:` source, the
//! `run --lsl-out` and `record --lsl` outlets.
//!
//! Everything that links liblsl is behind the cli's cargo feature `lsl` (liblsl builds from
//! source with cmake). Without it the same flags parse, and using them fails with
//! [`NO_LSL`], which names the rebuild command.
//!
//! The outlets never hold up the engine or the recorder: each is a
//! `wristemg_lsl::OutletWorker` (a thread of its own behind a bounded queue; a full queue
//! drops the sample and counts it). Their counts are printed on stderr at the end.

#[cfg(feature = "lsl")]
pub use live::*;

/// What `--source lsl:...`, `--lsl-out` and `--lsl` say in a build without the feature.
#[cfg_attr(feature = "lsl", allow(dead_code))]
pub const NO_LSL: &str = "this wristemg was built without Lab Streaming Layer support; rebuild \
                          it with `cargo build --release --features lsl` (liblsl is built from \
                          source: it needs cmake and a C++ compiler, see the README, \"Lab \
                          Streaming Layer\")";

/// The default stream name of `run --lsl-out` without a name.
pub const DEFAULT_RUN_OUTLET: &str = "wristemg";
/// The default stream name of `record --lsl` without a name.
pub const DEFAULT_RECORD_OUTLET: &str = "wristemg-record";

/// Checks a stream name given to `--lsl-out` / `--lsl` (it goes into the stream's info and
/// other programs' queries): 1..=200 bytes without quotes or control characters.
pub fn parse_outlet_name(s: &str) -> Result<String, String> {
    match wristemg_stream::spec::LslStream::parse(s) {
        Ok(wristemg_stream::spec::LslStream::Name(n)) if n == s => Ok(n),
        Ok(_) => Err(format!(
            "'{s}': expected a plain stream name (not name=... or type=...)"
        )),
        Err(e) => Err(format!("'{s}': expected {e}")),
    }
}

#[cfg(feature = "lsl")]
mod live {
    use anyhow::{Context, Result};
    use std::sync::{Arc, Mutex};
    use std::time::Duration;
    use wristemg_core::Hand;
    use wristemg_lsl::{ChannelDesc, LslOutlet, LslSource, OutletWorker, StreamDesc, ValueFormat};
    use wristemg_stream::Sample;
    use wristemg_stream::source::{SampleTap, Source};
    use wristemg_stream::spec::LslStream;

    /// Queue of each outlet, samples: 10 s at 200 Hz.
    const QUEUE: usize = 2048;

    /// The `lsl:` source of `wristemg run`: the stream found within `timeout_s`, which ends
    /// (an error of the source: the run ends with exit code 4) after `timeout_s` without a
    /// sample. Returns it with its rate, channel count and a description.
    pub fn source(
        stream: &LslStream,
        timeout_s: f64,
    ) -> Result<(Box<dyn Source>, f64, usize, String)> {
        let src = LslSource::find(stream, timeout_s)
            .with_context(|| format!("--source lsl:{stream}"))?
            .with_silence_limit(Duration::from_secs_f64(timeout_s));
        let s = src.stream().clone();
        let what = format!(
            "LSL stream '{}' (type {}, {} channels, {} Hz, source_id '{}', host {})",
            s.name, s.kind, s.channels, s.rate_hz, s.source_id, s.hostname
        );
        Ok((Box::new(src), s.rate_hz, s.channels, what))
    }

    /// What one outlet did, for the end-of-run line.
    #[derive(Debug, Clone, Default)]
    struct Count {
        name: String,
        sent: u64,
        dropped: u64,
        error: Option<String>,
    }

    fn close(w: OutletWorker, name: &str) -> Count {
        let (sent, dropped, r) = w.close_counted();
        Count {
            name: name.into(),
            sent,
            dropped,
            error: r.err().map(|e| e.to_string()),
        }
    }

    /// The end-of-run counts of a set of outlets, shared with the thread that closes them.
    #[derive(Debug, Clone, Default)]
    pub struct OutletCounts(Arc<Mutex<Option<Vec<Count>>>>);

    impl OutletCounts {
        fn set(&self, v: Vec<Count>) {
            if let Ok(mut g) = self.0.lock() {
                *g = Some(v);
            }
        }

        /// Prints one line per outlet on stderr (`who` names the command). Returns the
        /// total of samples dropped.
        pub fn report(&self, who: &str) -> u64 {
            let got = self.0.lock().ok().and_then(|g| g.clone());
            let Some(v) = got else {
                eprintln!(
                    "{who}: LSL outlets: not closed (the thread feeding them did not finish); \
                     their counts are unknown"
                );
                return 0;
            };
            let mut dropped = 0;
            for c in v {
                dropped += c.dropped;
                eprintln!(
                    "{who}: LSL outlet '{}': {} samples sent, {} dropped{}",
                    c.name,
                    c.sent,
                    c.dropped,
                    c.error
                        .map(|e| format!(", failed: {e}"))
                        .unwrap_or_default()
                );
            }
            dropped
        }
    }

    fn spawn(desc: StreamDesc) -> Result<OutletWorker> {
        let name = desc.name.clone();
        OutletWorker::spawn(&name, QUEUE, move || LslOutlet::new(&desc))
            .with_context(|| format!("opening the LSL outlet '{name}'"))
    }

    /// The stream of a run's EMG: `channels` float32 values at `rate_hz`.
    fn run_emg_desc(
        name: &str,
        channels: usize,
        rate_hz: f64,
        unit: &str,
        what: &str,
    ) -> StreamDesc {
        StreamDesc {
            name: name.into(),
            kind: "EMG".into(),
            rate_hz,
            format: ValueFormat::Float32,
            source_id: format!("wristemg-run/{name}"),
            channels: (1..=channels)
                .map(|k| ChannelDesc {
                    label: format!("EMG{k}"),
                    unit: unit.into(),
                    kind: "EMG".into(),
                })
                .collect(),
            manufacturer: "wristemg".into(),
            model: what.into(),
            hand: String::new(),
            filtering: "as received by wristemg run".into(),
        }
    }

    /// `run --lsl-out`: the EMG every sample carries, and its force when the source has
    /// one, as the source offers them to the engine.
    pub struct RunOutlets {
        emg: Option<(String, OutletWorker)>,
        force: Option<(String, OutletWorker)>,
        counts: OutletCounts,
    }

    impl std::fmt::Debug for RunOutlets {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.debug_struct("RunOutlets").finish_non_exhaustive()
        }
    }

    impl RunOutlets {
        /// Opens the EMG outlet `name` and, when `force` gives its unit, the force outlet
        /// `name-force`.
        pub fn open(
            name: &str,
            channels: usize,
            rate_hz: f64,
            emg_unit: &str,
            force: Option<&str>,
            what: &str,
        ) -> Result<(Self, OutletCounts)> {
            let emg = spawn(run_emg_desc(name, channels, rate_hz, emg_unit, what))?;
            let force = match force {
                Some(unit) => {
                    let fname = format!("{name}-force");
                    let mut d = StreamDesc::force(&format!("wristemg-run/{fname}"), rate_hz);
                    d.name = fname.clone();
                    d.channels[0].unit = unit.into();
                    d.manufacturer = "wristemg".into();
                    d.model = what.into();
                    Some((fname, spawn(d)?))
                }
                None => None,
            };
            let counts = OutletCounts::default();
            Ok((
                RunOutlets {
                    emg: Some((name.into(), emg)),
                    force,
                    counts: counts.clone(),
                },
                counts,
            ))
        }
    }

    impl SampleTap for RunOutlets {
        fn offer(&mut self, s: &Sample) {
            if let Some((_, w)) = self.emg.as_mut() {
                w.push(s.t_s, &s.emg[..s.channels as usize]);
            }
            if let (Some((_, w)), Some(f)) = (self.force.as_mut(), s.force) {
                w.push(s.t_s, &[f]);
            }
        }

        fn finish(&mut self) {
            let v = self
                .emg
                .take()
                .into_iter()
                .chain(self.force.take())
                .map(|(n, w)| close(w, &n))
                .collect();
            self.counts.set(v);
        }
    }

    impl Drop for RunOutlets {
        fn drop(&mut self) {
            if self.emg.is_some() || self.force.is_some() {
                self.finish();
            }
        }
    }

    /// `record --lsl`: each forearm's recorded EMG (int8 counts, 200 Hz) and the force at
    /// those samples.
    pub struct RecordOutlets {
        emg: Vec<(Hand, String, OutletWorker)>,
        force: Option<(Hand, String, OutletWorker)>,
        counts: OutletCounts,
    }

    impl std::fmt::Debug for RecordOutlets {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.debug_struct("RecordOutlets").finish_non_exhaustive()
        }
    }

    impl RecordOutlets {
        /// One EMG outlet per forearm (`name`, or `name-left` and `name-right` for two), and
        /// `name-force` with the force at the first forearm's samples when `force`.
        pub fn open(
            name: &str,
            subject: &str,
            hands: &[Hand],
            force: bool,
        ) -> Result<(Self, OutletCounts)> {
            let mut emg = Vec::new();
            for &h in hands {
                let mut d =
                    StreamDesc::myo_emg(&format!("wristemg-record/{subject}/{h}"), &h.to_string());
                d.name = if hands.len() > 1 {
                    format!("{name}-{h}")
                } else {
                    name.to_string()
                };
                emg.push((h, d.name.clone(), spawn(d)?));
            }
            let force = match (force, hands.first()) {
                (true, Some(&h)) => {
                    let fname = format!("{name}-force");
                    let mut d = StreamDesc::force(
                        &format!("wristemg-record/{subject}/force"),
                        wristemg_acquire::MYO_EMG_RATE_HZ,
                    );
                    d.name = fname.clone();
                    Some((h, fname, spawn(d)?))
                }
                _ => None,
            };
            let counts = OutletCounts::default();
            Ok((
                RecordOutlets {
                    emg,
                    force,
                    counts: counts.clone(),
                },
                counts,
            ))
        }

        /// Sends what is queued and closes every outlet (also done when dropped).
        pub fn finish(&mut self) {
            if self.emg.is_empty() && self.force.is_none() {
                return;
            }
            let v = self
                .emg
                .drain(..)
                .chain(self.force.take())
                .map(|(_, n, w)| close(w, &n))
                .collect();
            self.counts.set(v);
        }
    }

    impl wristemg_record::RowTap for RecordOutlets {
        fn row(&mut self, hand: Hand, t_s: f64, emg: &[f64], force: Option<f64>) {
            if let Some((_, _, w)) = self.emg.iter_mut().find(|(h, _, _)| *h == hand) {
                w.push(t_s, emg);
            }
            if let (Some((h, _, w)), Some(f)) = (self.force.as_mut(), force)
                && *h == hand
            {
                w.push(t_s, &[f]);
            }
        }
    }

    impl Drop for RecordOutlets {
        fn drop(&mut self) {
            self.finish();
        }
    }
}
