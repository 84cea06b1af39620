//! [`LiveSim`]: the simulator as a sample-by-sample source for the real-time engine.

use crate::config::{SimConfig, Task};
use crate::generator::Generator;
use crate::params::{SubjectParams, draw_subject};
use crate::{CHANNELS, SimError};
use wristemg_core::{Gesture, Hand, Phase};

/// One simulated sample: the 8 EMG channels, the force and the ground-truth labels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    /// Sample number since the source started (continues across recordings in a session).
    pub index: u64,
    /// `index / rate_hz`, s.
    pub time_s: f64,
    /// EMG, raw Myo counts (integers in -128..=127, as `f64`).
    pub emg: [f64; CHANNELS],
    /// Dynamometer force, N.
    pub force_n: f64,
    /// The gesture performed.
    pub gesture: Gesture,
    /// The protocol phase.
    pub phase: Phase,
    /// The recording this sample belongs to.
    pub task: Task,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Mode {
    /// One recording, then the end.
    Single,
    /// The six recordings of one forearm, round after round, without end.
    Session { task: usize, pass: u64 },
}

/// A streaming simulator: one [`Frame`] per call, with no allocation per sample (all buffers
/// are sized in the constructor; moving to the next recording of a session reuses them).
///
/// Two modes:
/// - [`LiveSim::new`] plays one recording; its frames equal, sample for sample, the
///   [`Recording`](wristemg_core::Recording) that [`simulate_cohort`](crate::simulate_cohort)
///   returns for the same configuration, subject, hand and task. Then it ends (`None`).
/// - [`LiveSim::session`] plays a forearm's six recordings in protocol order and starts over,
///   forever. The first round equals the cohort's recordings; later rounds draw fresh timing
///   and noise (derived from the same master seed), so the stream never repeats itself.
///
/// ```
/// use wristemg_sim::{LiveSim, SimConfig, Task};
/// use wristemg_core::{Gesture, Hand};
/// let cfg = SimConfig::default();
/// let mut live = LiveSim::new(&cfg, 0, Hand::Right, Task::Mvc(Gesture::WristExtension)).unwrap();
/// let f = live.next_frame().unwrap();
/// assert_eq!(f.index, 0);
/// assert_eq!(f.gesture, Gesture::Neutral); // the recording starts at rest
/// assert!(f.emg.iter().all(|x| (-128.0..=127.0).contains(x)));
/// ```
#[derive(Debug, Clone)]
pub struct LiveSim {
    generator: Generator,
    subject: SubjectParams,
    mode: Mode,
    index: u64,
    rate_hz: f64,
}

impl LiveSim {
    /// Plays recording `task` of subject `subject` (0-based) on `hand`.
    pub fn new(cfg: &SimConfig, subject: usize, hand: Hand, task: Task) -> Result<Self, SimError> {
        Self::build(cfg, subject, hand, task, Mode::Single)
    }

    /// Plays subject `subject`'s `hand` session endlessly (see the type docs).
    pub fn session(cfg: &SimConfig, subject: usize, hand: Hand) -> Result<Self, SimError> {
        Self::build(
            cfg,
            subject,
            hand,
            Task::PROTOCOL[0],
            Mode::Session { task: 0, pass: 0 },
        )
    }

    fn build(
        cfg: &SimConfig,
        subject: usize,
        hand: Hand,
        task: Task,
        mode: Mode,
    ) -> Result<Self, SimError> {
        cfg.validate()?;
        if subject >= cfg.subjects {
            return Err(SimError::SubjectOutOfRange {
                subject,
                subjects: cfg.subjects,
            });
        }
        let params = draw_subject(cfg, subject);
        let mut generator = Generator::new(cfg);
        generator.start(&params, hand, task, 0)?;
        Ok(Self {
            generator,
            subject: params,
            mode,
            index: 0,
            rate_hz: cfg.rate_hz,
        })
    }

    /// The sampling rate, Hz.
    pub fn rate_hz(&self) -> f64 {
        self.rate_hz
    }

    /// The recording being played.
    pub fn task(&self) -> Task {
        self.generator.task
    }

    /// The simulated subject.
    pub fn subject(&self) -> &SubjectParams {
        &self.subject
    }

    /// Samples in the current recording.
    pub fn recording_len(&self) -> usize {
        self.generator.len()
    }

    /// Samples left in the current recording.
    pub fn remaining(&self) -> usize {
        self.generator.len() - self.generator.position()
    }

    /// The next frame; `None` only at the end of a single recording. Never allocates.
    pub fn next_frame(&mut self) -> Option<Frame> {
        let sample = match self.generator.next_sample() {
            Some(s) => s,
            None => match self.mode {
                Mode::Single => return None,
                Mode::Session { task, pass } => {
                    let (task, pass) = if task + 1 == Task::PROTOCOL.len() {
                        (0, pass + 1)
                    } else {
                        (task + 1, pass)
                    };
                    self.mode = Mode::Session { task, pass };
                    let hand = self.generator.hand;
                    // The task and hand were accepted at construction, so this cannot fail;
                    // should it, the stream ends rather than panicking.
                    self.generator
                        .start(&self.subject, hand, Task::PROTOCOL[task], pass)
                        .ok()?;
                    self.generator.next_sample()?
                }
            },
        };
        let frame = Frame {
            index: self.index,
            time_s: self.index as f64 / self.rate_hz,
            emg: sample.emg,
            force_n: sample.force_n,
            gesture: sample.gesture,
            phase: sample.phase,
            task: self.generator.task,
        };
        self.index += 1;
        Some(frame)
    }

    /// Capacities of the internal buffers (for the no-allocation test).
    #[cfg(test)]
    pub(crate) fn capacities(&self) -> (usize, usize) {
        (
            self.generator.segments.capacity(),
            self.generator.delay.capacity(),
        )
    }
}

impl Iterator for LiveSim {
    type Item = Frame;
    fn next(&mut self) -> Option<Frame> {
        self.next_frame()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn session_buffers_keep_their_capacity_across_recordings() {
        // Vec::push and resize within capacity never allocate, so equal capacities (and
        // pointers) before and after two full rounds mean next_frame did not allocate.
        let cfg = SimConfig {
            subjects: 1,
            ..SimConfig::default()
        };
        let mut live = LiveSim::session(&cfg, 0, Hand::Left).unwrap();
        let before = live.capacities();
        let seg_ptr = live.generator.segments.as_ptr();
        let delay_ptr = live.generator.delay.as_ptr();
        let mut tasks_seen = Vec::new();
        let mut last = None;
        for _ in 0..2 * 150 * 200 {
            let f = live.next_frame().expect("a session never ends");
            if last != Some(f.task) {
                tasks_seen.push(f.task);
                last = Some(f.task);
            }
        }
        assert!(tasks_seen.len() >= 8, "went through {tasks_seen:?}");
        assert_eq!(&tasks_seen[..6], &Task::PROTOCOL);
        assert_eq!(tasks_seen[6], Task::PROTOCOL[0]);
        assert_eq!(live.capacities(), before);
        assert_eq!(live.generator.segments.as_ptr(), seg_ptr);
        assert_eq!(live.generator.delay.as_ptr(), delay_ptr);
    }
}
