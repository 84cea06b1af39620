//! One timeline for several devices.
//!
//! Every event is stamped on arrival with the session's one `AcqClock`. From there:
//! - [`EmgTimeline`] gives each EMG sample a time from its place in the notification order:
//!   the armband samples at a fixed 200 Hz and sends two samples per notification
//!   (devices.md §1.5), so sample k of a connected segment is at `t0 + k / 200`, where `t0`
//!   comes from the segment's first notification's arrival. After a disconnect a new segment
//!   starts at its own arrival: the gap is marked (a `gap` quirk), never filled.
//! - [`ForceTrack`] does the same for the dynamometer's samples (its period) and gives the
//!   force at any EMG sample time by linear interpolation between the two neighbouring force
//!   samples, so force is resampled onto the EMG timeline.
//! - [`to_pipeline_rate`] takes a 200 Hz recording to the 100 Hz the chain runs at, with the
//!   project's decimation (`wristemg_dsp::decimate_recording`).

use std::collections::VecDeque;
use wristemg_acquire::{EmgBatch, ForceBatch, MYO_CHANNELS, MYO_EMG_RATE_HZ};
use wristemg_core::{Quirk, Recording};

/// One EMG sample on the session's timeline.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimedEmg {
    /// Time on the clock, s.
    pub t_s: f64,
    /// Raw counts per pod.
    pub emg: [i8; MYO_CHANNELS],
}

/// Sample times of one armband's EMG, reconstructed from the notification order.
#[derive(Debug, Clone)]
pub struct EmgTimeline {
    rate_hz: f64,
    t0: Option<f64>,
    k: u64,
    last_t: Option<f64>,
    lost_at: Option<f64>,
    /// Set when the current segment was restarted because notifications stopped coming
    /// without a disconnect event (the time the last one was expected).
    silent_since: Option<f64>,
    late_limit_s: f64,
    gaps: Vec<Quirk>,
}

/// How much later than the notification order says a notification may arrive before the
/// samples in between are taken as lost (a silent gap, no disconnect event), s. The Myo
/// sends a notification every 10 ms (devices.md §1.5, §5.1: 100 EMG notifications/s); BLE
/// delivery jitter is tens of ms, and the armband's clock drifts from the host's by well
/// under 0.1 s per hour.
pub const LATE_LIMIT_S: f64 = 0.5;

impl Default for EmgTimeline {
    fn default() -> Self {
        Self::new(MYO_EMG_RATE_HZ)
    }
}

impl EmgTimeline {
    /// A timeline for a stream at `rate_hz`.
    pub fn new(rate_hz: f64) -> Self {
        EmgTimeline {
            rate_hz,
            t0: None,
            k: 0,
            last_t: None,
            lost_at: None,
            silent_since: None,
            late_limit_s: LATE_LIMIT_S,
            gaps: Vec::new(),
        }
    }

    /// Sets the lateness beyond which samples are taken as lost ([`LATE_LIMIT_S`] by
    /// default).
    pub fn with_late_limit(mut self, limit_s: f64) -> Self {
        if limit_s.is_finite() && limit_s > 0.0 {
            self.late_limit_s = limit_s;
        }
        self
    }

    /// The samples of a notification with their times.
    ///
    /// A notification that arrives more than the late limit after the time its samples
    /// should have (the stream went silent without a disconnect event: notifications lost
    /// on the air) starts a new segment at its arrival, and the gap is marked like a
    /// disconnect's, never filled.
    pub fn push(&mut self, b: &EmgBatch, out: &mut Vec<TimedEmg>) {
        let dt = 1.0 / self.rate_hz;
        if let Some(t0) = self.t0 {
            let n = b.samples.len().saturating_sub(1) as f64;
            let expected_newest = t0 + (self.k as f64 + n) * dt;
            if b.arrival_s - expected_newest > self.late_limit_s {
                self.t0 = None;
                self.silent_since = Some(t0 + self.k as f64 * dt);
            }
        }
        let t0 = match self.t0 {
            Some(t) => t,
            None => {
                // The newest sample of the notification is the one that just arrived.
                let mut t = b.arrival_s - (b.samples.len().saturating_sub(1)) as f64 * dt;
                if let Some(last) = self.last_t {
                    // A new segment never goes back in time.
                    t = t.max(last + dt);
                    let why = match (self.lost_at.take(), self.silent_since.take()) {
                        (Some(l), _) => format!("EMG link lost at {l:.3} s"),
                        (None, Some(_)) => "EMG notifications stopped without a disconnect \
                                            (lost on the air)"
                            .to_string(),
                        (None, None) => "EMG link lost".to_string(),
                    };
                    self.gaps.push(Quirk {
                        kind: "gap".into(),
                        detail: format!(
                            "{why}: no samples from {last:.3} s to {t:.3} s ({:.0} samples \
                             missing, not filled)",
                            ((t - last) * self.rate_hz - 1.0).round().max(0.0)
                        ),
                    });
                }
                self.t0 = Some(t);
                self.k = 0;
                t
            }
        };
        for s in &b.samples {
            let t = t0 + self.k as f64 * dt;
            self.k += 1;
            self.last_t = Some(t);
            out.push(TimedEmg { t_s: t, emg: *s });
        }
    }

    /// The link was lost at `at_s`: the next notification starts a new segment.
    pub fn disconnected(&mut self, at_s: f64) {
        self.t0 = None;
        self.lost_at = Some(at_s);
    }

    /// The gaps marked so far (and forgets them).
    pub fn take_gaps(&mut self) -> Vec<Quirk> {
        std::mem::take(&mut self.gaps)
    }
}

/// The dynamometer's samples on the timeline, for interpolation at EMG sample times.
#[derive(Debug, Clone, Default)]
pub struct ForceTrack {
    t0: Option<f64>,
    k: u64,
    samples: VecDeque<(f64, f64)>,
}

/// The force at a time, or why there is none yet.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ForceAt {
    /// Interpolated between two samples, N.
    Value(f64),
    /// Before the first force sample: the first value, N.
    BeforeFirst(f64),
    /// Later than the newest force sample: wait for more (or hold this last value, N).
    Pending(Option<f64>),
}

impl ForceTrack {
    /// An empty track.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a measurement frame's samples: the newest arrived at `arrival_s`, the others one
    /// period apart before it; later frames continue the count.
    pub fn push(&mut self, b: &ForceBatch) {
        let n = b.newtons.len();
        if n == 0 {
            return;
        }
        let t0 = *self
            .t0
            .get_or_insert(b.arrival_s - (n - 1) as f64 * b.period_s);
        for &v in &b.newtons {
            self.samples
                .push_back((t0 + self.k as f64 * b.period_s, v as f64));
            self.k += 1;
        }
    }

    /// The force at `t_s`.
    pub fn at(&self, t_s: f64) -> ForceAt {
        let Some(&(tf, vf)) = self.samples.front() else {
            return ForceAt::Pending(None);
        };
        if t_s <= tf {
            return ForceAt::BeforeFirst(vf);
        }
        let &(tl, vl) = self.samples.back().unwrap_or(&(tf, vf));
        if t_s > tl {
            return ForceAt::Pending(Some(vl));
        }
        // The first sample at or after t (samples are in time order).
        let i = self.samples.partition_point(|&(t, _)| t < t_s);
        let (t1, v1) = self.samples[i];
        if i == 0 || t1 == t_s {
            return ForceAt::Value(v1);
        }
        let (ta, va) = self.samples[i - 1];
        ForceAt::Value(va + (v1 - va) * (t_s - ta) / (t1 - ta))
    }

    /// Forgets samples no longer needed for times at or after `t_s` (keeps one before it).
    pub fn prune(&mut self, t_s: f64) {
        while self.samples.len() > 2 && self.samples[1].0 <= t_s {
            self.samples.pop_front();
        }
    }

    /// Time of the newest sample.
    pub fn newest_s(&self) -> Option<f64> {
        self.samples.back().map(|s| s.0)
    }
}

/// A 200 Hz recording at the 100 Hz the pipeline runs at (every 2nd sample, the project's
/// decimation `wristemg_dsp::decimate_recording`; labels, force and times follow).
pub fn to_pipeline_rate(rec: &Recording) -> Result<Recording, wristemg_dsp::DspError> {
    let factor = (rec.rate_hz / 100.0).round().max(1.0) as usize;
    wristemg_dsp::decimate_recording(rec, factor)
}

#[cfg(test)]
mod tests {
    use super::*;
    use wristemg_core::{Meta, Signals};

    fn batch(arrival_s: f64, a: i8, b: i8) -> EmgBatch {
        EmgBatch {
            arrival_s,
            characteristic: 0,
            samples: vec![[a; 8], [b; 8]],
        }
    }

    #[test]
    fn emg_times_come_from_the_notification_order_not_the_jittery_arrivals() {
        let mut tl = EmgTimeline::default();
        let mut out = Vec::new();
        // Notifications every 10 ms, arrivals jittered by up to 4 ms, one burst of two.
        let arrivals = [1.005, 1.019, 1.024, 1.036, 1.047, 1.047, 1.069];
        for (i, &a) in arrivals.iter().enumerate() {
            tl.push(&batch(a, 2 * i as i8, 2 * i as i8 + 1), &mut out);
        }
        assert_eq!(out.len(), 14);
        for (k, s) in out.iter().enumerate() {
            // Anchored on the first arrival (its newest sample at 1.005).
            let want = 1.0 + k as f64 * 0.005;
            assert!((s.t_s - want).abs() < 1e-12, "{k}: {} vs {want}", s.t_s);
            assert_eq!(s.emg[0], k as i8);
        }
        assert!(tl.take_gaps().is_empty());
    }

    #[test]
    fn a_silent_stretch_without_a_disconnect_is_a_marked_gap() {
        let mut tl = EmgTimeline::default();
        let mut out = Vec::new();
        for i in 0..10 {
            tl.push(&batch(0.005 + i as f64 * 0.01, 0, 1), &mut out);
        }
        // 0.3 s late: jitter, not loss (the order still gives the times).
        tl.push(&batch(0.405, 2, 3), &mut out);
        assert!(tl.take_gaps().is_empty());
        assert!((out[21].t_s - 0.105).abs() < 1e-12, "{}", out[21].t_s);
        // Then nothing for 1 s, with no disconnect event: the next notification starts a
        // new segment at its arrival, and the gap is marked.
        tl.push(&batch(1.415, 4, 5), &mut out);
        let gaps = tl.take_gaps();
        assert_eq!(gaps.len(), 1, "{gaps:?}");
        assert!(
            gaps[0].detail.contains("without a disconnect"),
            "{}",
            gaps[0].detail
        );
        assert!(gaps[0].detail.contains("not filled"), "{}", gaps[0].detail);
        assert_eq!(out.len(), 24, "nothing is filled in");
        assert!((out[22].t_s - 1.41).abs() < 1e-12, "{}", out[22].t_s);
        assert!((out[23].t_s - 1.415).abs() < 1e-12);
        // And the stream goes on from there, by the order again.
        tl.push(&batch(1.425, 6, 7), &mut out);
        assert!((out[25].t_s - 1.425).abs() < 1e-12);
        assert!(tl.take_gaps().is_empty());
    }

    #[test]
    fn a_disconnect_starts_a_new_segment_and_marks_the_gap() {
        let mut tl = EmgTimeline::default();
        let mut out = Vec::new();
        tl.push(&batch(0.005, 0, 1), &mut out);
        tl.push(&batch(0.015, 2, 3), &mut out);
        tl.disconnected(0.02);
        tl.push(&batch(0.505, 4, 5), &mut out);
        let t: Vec<f64> = out.iter().map(|s| s.t_s).collect();
        assert_eq!(out.len(), 6, "nothing is filled in");
        assert!((t[3] - 0.015).abs() < 1e-12);
        assert!((t[4] - 0.5).abs() < 1e-12 && (t[5] - 0.505).abs() < 1e-12);
        let gaps = tl.take_gaps();
        assert_eq!(gaps.len(), 1);
        assert_eq!(gaps[0].kind, "gap");
        // 0.015 -> 0.5: 96 samples of 5 ms missing.
        assert!(
            gaps[0].detail.contains("(96 samples missing"),
            "{}",
            gaps[0].detail
        );
    }

    #[test]
    fn force_is_interpolated_onto_emg_times() {
        // A ramp f(t) = 100 t sampled every 10 ms in frames of 2, the newest at arrival.
        let mut ft = ForceTrack::new();
        for j in 0..50 {
            let t_new = 0.01 * (2 * j + 1) as f64;
            ft.push(&ForceBatch {
                arrival_s: t_new,
                newtons: vec![(100.0 * (t_new - 0.01)) as f32, (100.0 * t_new) as f32],
                period_s: 0.01,
            });
        }
        // EMG times 5 ms apart fall between force samples: the ramp is reproduced.
        for k in 1..190 {
            let t = 0.005 * k as f64;
            let ForceAt::Value(v) = ft.at(t) else {
                panic!("no value at {t}");
            };
            assert!((v - 100.0 * t).abs() < 1e-4, "{t}: {v}");
        }
        assert_eq!(ft.at(-1.0), ForceAt::BeforeFirst(0.0));
        assert!(matches!(ft.at(2.0), ForceAt::Pending(Some(v)) if (v - 99.0).abs() < 1e-4));
        ft.prune(0.5);
        assert!(matches!(ft.at(0.505), ForceAt::Value(v) if (v - 50.5).abs() < 1e-4));
    }

    #[test]
    fn the_200_hz_stream_goes_to_100_hz_through_the_dsp_decimation() {
        let rows: Vec<f64> = (0..10).map(|i| i as f64).collect();
        let mut r = Recording::new(Meta::default(), 200.0, Signals::new(1, rows).unwrap());
        r.time_s = Some((0..10).map(|i| i as f64 * 0.005).collect());
        let d = to_pipeline_rate(&r).unwrap();
        assert_eq!(d.rate_hz, 100.0);
        assert_eq!(d.emg.data, vec![0.0, 2.0, 4.0, 6.0, 8.0]);
        assert_eq!(d.time_s.unwrap()[1], 0.01);
    }
}
