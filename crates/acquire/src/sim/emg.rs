//! A simulated Myo Armband worn by a simulated participant who follows the protocol's cues.
//!
//! The participant ([`Participant`]) is shared between the recorder, which sets the cue of the
//! current step (gesture, effort, grip force), and the simulated devices, which read it: the
//! EMG device ([`SimEmg`]) draws each channel's samples with the amplitude of the cued gesture,
//! and the simulated dynamometer (`super::godirect`) reads the cued grip force. The participant
//! follows a new cue with a first-order lag of [`Participant::TAU_S`], as a person reacts.
//!
//! Amplitudes: per-channel mean |x| at rest and at a full hold are the measured values that
//! `wristemg-sim` uses (`REST_MEAN_ABS`, `hold_mean_abs`, from shared/data/README.md); the
//! samples are Gaussian with that mean magnitude, rounded and clipped to the Myo's int8 range.
//! Notifications carry two samples and come at 100 per second of the [`AcqClock`] (200 Hz EMG,
//! devices.md §1.5), rotating over the four EMG characteristics.

use crate::{
    AcqClock, AcquireError, Device, DeviceEvent, DeviceId, DeviceKind, EmgBatch, MYO_CHANNELS,
    MYO_EMG_RATE_HZ,
};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use wristemg_core::{Gesture, Hand};

/// What the participant is asked to do.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cue {
    /// The gesture to perform (`Neutral` at rest).
    pub gesture: Gesture,
    /// Effort as a fraction of maximal contraction, 0..=1.
    pub effort: f64,
    /// Grip force on the dynamometer, N.
    pub force_n: f64,
}

impl Default for Cue {
    fn default() -> Self {
        Cue {
            gesture: Gesture::Neutral,
            effort: 0.0,
            force_n: 0.0,
        }
    }
}

/// A simulated participant, shared (cheap clone) between the recorder and the simulators.
///
/// It holds a plan: cues with their start times. At time `t` it performs the latest cue that
/// started at or before `t`, reached from the previous cue with the lag [`Participant::TAU_S`].
#[derive(Debug, Clone, Default)]
pub struct Participant {
    plan: Arc<Mutex<Vec<(f64, Cue)>>>,
}

fn lag(from: f64, to: f64, dt: f64) -> f64 {
    to + (from - to) * (-dt.max(0.0) / Participant::TAU_S).exp()
}

impl Participant {
    /// Reaction time constant, s.
    pub const TAU_S: f64 = 0.25;

    /// A participant at rest.
    pub fn new() -> Self {
        Self::default()
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Vec<(f64, Cue)>> {
        // A poisoned lock only means another thread panicked mid-update of plain numbers.
        self.plan.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Gives a new cue from clock time `at_s` on (later planned cues are dropped).
    pub fn set_cue(&self, at_s: f64, cue: Cue) {
        let mut p = self.lock();
        p.retain(|(t, _)| *t < at_s);
        p.push((at_s, cue));
    }

    /// Replaces the plan: cues with their start times, in time order.
    pub fn set_plan(&self, plan: Vec<(f64, Cue)>) {
        *self.lock() = plan;
    }

    fn eval(plan: &[(f64, Cue)], t: f64) -> (f64, f64, Gesture) {
        let i = plan.partition_point(|(s, _)| *s <= t);
        if i == 0 {
            return (0.0, 0.0, Gesture::Neutral);
        }
        let (start, cue) = plan[i - 1];
        let prev = if i >= 2 {
            plan[i - 2].1
        } else {
            Cue::default()
        };
        let dt = t - start;
        let e = lag(prev.effort, cue.effort, dt);
        let f = lag(prev.force_n, cue.force_n, dt);
        // The muscles of the old gesture relax while the new one builds up; the pattern
        // switches once the new gesture dominates (after about one time constant).
        let g = if dt < Self::TAU_S && prev.gesture != Gesture::Neutral {
            prev.gesture
        } else {
            cue.gesture
        };
        (e, f, g)
    }

    /// Effort (0..1) and the gesture whose muscle pattern is active, at time `t_s`.
    pub fn effort_at(&self, t_s: f64) -> (f64, Gesture) {
        let (e, _, g) = Self::eval(&self.lock(), t_s);
        (e, g)
    }

    /// Grip force at time `t_s`, N.
    pub fn force_at(&self, t_s: f64) -> f64 {
        Self::eval(&self.lock(), t_s).1
    }
}

/// Fault knobs of the simulated armband.
#[derive(Debug, Clone, Default)]
pub struct EmgFaults {
    /// Lose the link at this clock time for this many seconds: a `Disconnected` event, no
    /// notifications meanwhile, then `Reconnected`.
    pub disconnect: Option<(f64, f64)>,
    /// Go silent at this clock time for this many seconds without any event (notifications
    /// lost on the air, the link still up); the notifications of the silence are lost.
    pub silence: Option<(f64, f64)>,
}

/// A simulated Myo Armband (EMG only) following a [`Participant`].
#[derive(Debug)]
pub struct SimEmg {
    id: DeviceId,
    clock: AcqClock,
    who: Participant,
    rng: ChaCha8Rng,
    t0: f64,
    sent: u64,
    faults: EmgFaults,
    link_down: bool,
    stopped: bool,
}

impl SimEmg {
    /// Notifications per second (two samples each).
    pub const NOTIFY_HZ: f64 = MYO_EMG_RATE_HZ / 2.0;

    /// A simulated armband on `hand`, starting now on `clock`, with a fixed `seed`.
    pub fn new(clock: AcqClock, hand: Hand, who: Participant, seed: u64) -> Self {
        SimEmg {
            id: DeviceId {
                kind: DeviceKind::Myo,
                hand,
                name: format!("simulated Myo ({hand})"),
            },
            clock,
            who,
            rng: ChaCha8Rng::seed_from_u64(seed),
            t0: clock.now_s(),
            sent: 0,
            faults: EmgFaults::default(),
            link_down: false,
            stopped: false,
        }
    }

    /// With fault knobs.
    pub fn with_faults(mut self, faults: EmgFaults) -> Self {
        self.faults = faults;
        self
    }

    fn gauss(&mut self) -> f64 {
        // Box-Muller on two uniforms in (0, 1].
        let u1 = 1.0 - self.rng.random::<f64>();
        let u2 = self.rng.random::<f64>();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }

    fn sample(&mut self, t: f64) -> [i8; MYO_CHANNELS] {
        let (effort, g) = self.who.effort_at(t);
        let rest = wristemg_sim::REST_MEAN_ABS;
        let hold = wristemg_sim::hold_mean_abs(g).unwrap_or(rest);
        let mut out = [0i8; MYO_CHANNELS];
        for (c, o) in out.iter_mut().enumerate() {
            let mean_abs = (rest[c].powi(2) + (effort * hold[c]).powi(2)).sqrt();
            // A zero-mean Gaussian with mean |x| = m has sigma = m sqrt(pi / 2).
            let sigma = mean_abs * (std::f64::consts::PI / 2.0).sqrt();
            *o = (sigma * self.gauss()).round().clamp(-128.0, 127.0) as i8;
        }
        out
    }
}

impl Device for SimEmg {
    fn id(&self) -> &DeviceId {
        &self.id
    }

    fn next_event(&mut self, timeout: Duration) -> Result<Option<DeviceEvent>, AcquireError> {
        if self.stopped {
            return Err(AcquireError::Disconnected {
                what: self.id.name.clone(),
                reason: "stopped".into(),
            });
        }
        let deadline = Instant::now() + timeout;
        loop {
            let now = self.clock.now_s();
            if let Some((at, dur)) = self.faults.disconnect {
                if !self.link_down && now >= at && now < at + dur {
                    self.link_down = true;
                    return Ok(Some(DeviceEvent::Disconnected {
                        at_s: now,
                        reason: "simulated link loss".into(),
                    }));
                }
                if self.link_down {
                    if now < at + dur {
                        let wait = self.clock.real_duration(at + dur - now);
                        let left = deadline.saturating_duration_since(Instant::now());
                        std::thread::sleep(wait.min(left));
                        if Instant::now() >= deadline {
                            return Ok(None);
                        }
                        continue;
                    }
                    self.link_down = false;
                    self.faults.disconnect = None;
                    // Notifications resume at the rate's schedule: the ones of the gap are lost.
                    self.sent = ((now - self.t0) * Self::NOTIFY_HZ).floor() as u64;
                    return Ok(Some(DeviceEvent::Reconnected { at_s: now }));
                }
            }
            if let Some((at, dur)) = self.faults.silence
                && now >= at
            {
                if now < at + dur {
                    let wait = self.clock.real_duration(at + dur - now);
                    let left = deadline.saturating_duration_since(Instant::now());
                    std::thread::sleep(wait.min(left));
                    if Instant::now() >= deadline {
                        return Ok(None);
                    }
                    continue;
                }
                self.faults.silence = None;
                self.sent = ((now - self.t0) * Self::NOTIFY_HZ).floor() as u64;
            }
            let due_at = self.t0 + (self.sent + 1) as f64 / Self::NOTIFY_HZ;
            if now >= due_at {
                let k = self.sent;
                self.sent += 1;
                let t_first = self.t0 + (2 * k) as f64 / MYO_EMG_RATE_HZ;
                let samples = vec![
                    self.sample(t_first),
                    self.sample(t_first + 1.0 / MYO_EMG_RATE_HZ),
                ];
                return Ok(Some(DeviceEvent::Emg(EmgBatch {
                    arrival_s: now,
                    characteristic: (k % 4) as u8,
                    samples,
                })));
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            std::thread::sleep(self.clock.real_duration(due_at - now).min(left));
        }
    }

    fn stop(&mut self) -> Result<(), AcquireError> {
        self.stopped = true;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_200_hz_in_pairs_and_follows_the_cue() {
        let clock = AcqClock::scaled(50.0);
        let who = Participant::new();
        let mut d = SimEmg::new(clock, Hand::Right, who.clone(), 1);
        let mut rest = Vec::new();
        let mut hold = Vec::new();
        let mut switched = false;
        let mut n = 0;
        while n < 400 {
            let Some(DeviceEvent::Emg(b)) = d.next_event(Duration::from_secs(1)).unwrap() else {
                panic!("expected EMG");
            };
            assert_eq!(b.samples.len(), 2);
            assert_eq!(b.characteristic as usize, n % 4);
            n += 1;
            if n == 200 && !switched {
                who.set_cue(
                    b.arrival_s,
                    Cue {
                        gesture: Gesture::WristExtension,
                        effort: 1.0,
                        force_n: 0.0,
                    },
                );
                switched = true;
            }
            let ch2: f64 = b.samples.iter().map(|s| (s[1] as f64).abs()).sum();
            if n < 200 {
                rest.push(ch2);
            } else if n > 260 {
                hold.push(ch2);
            }
        }
        // 400 notifications = 4 s of the clock.
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64 / 2.0;
        let (r, h) = (mean(&rest), mean(&hold));
        // Channel 2 mean |x|: 1.7 at rest, about 39 in a full wrist extension.
        assert!((1.0..3.0).contains(&r), "rest {r}");
        assert!((30.0..50.0).contains(&h), "hold {h}");
    }

    #[test]
    fn a_disconnect_is_reported_and_its_notifications_are_lost() {
        let clock = AcqClock::scaled(50.0);
        let mut d = SimEmg::new(clock, Hand::Left, Participant::new(), 2).with_faults(EmgFaults {
            disconnect: Some((1.0, 0.5)),
            ..EmgFaults::default()
        });
        let mut seen = Vec::new();
        let mut count = 0u64;
        while seen.len() < 2 {
            match d.next_event(Duration::from_secs(1)).unwrap() {
                Some(DeviceEvent::Emg(_)) => count += 1,
                Some(e) => seen.push((e, count)),
                None => panic!("silence"),
            }
        }
        assert!(matches!(seen[0].0, DeviceEvent::Disconnected { .. }));
        assert!(matches!(seen[1].0, DeviceEvent::Reconnected { at_s } if at_s >= 1.5));
        // About 100 notifications before the loss (1 s), none during it.
        assert!((95..=101).contains(&seen[1].1), "{}", seen[1].1);
    }
}
