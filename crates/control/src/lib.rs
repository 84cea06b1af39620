//! High-level exoskeleton control: recognised gesture + force estimate -> torque command.
//!
//! (Over 600 lines on purpose: the state machine, its vocabulary and its safety rules are read
//! and reviewed together; the configuration is in `config.rs`, the tests in `tests.rs`.)
//!
//! The paper's control idea (Pitzalis et al., section 2.1): "the classified movement determines
//! the direction of the force/torque and, thus, which motor to activate, while EMG signal
//! amplitude determines the output force/torque intensity". This crate turns that into a
//! deterministic, allocation-free state machine.
//!
//! Principal types: [`ControllerConfig`] (loaded from TOML, validated), [`Controller`] (the state
//! machine), [`ControlInput`] (one sample's model outputs and EMG health), [`Command`] (what the
//! actuators get), [`Dof`], [`Direction`], [`GestureMap`], [`State`], [`FaultReason`].
//!
//! Data flow per sample, in [`Controller::step`]:
//! `ControlInput` -> health checks (fault?) -> majority vote over the last M predictions ->
//! rejection below the vote-share threshold -> hysteresis -> gesture map (DoF, direction) ->
//! torque from the force estimate (deadband, gain, saturation) -> slew-rate limit -> `Command`.
//! [`Controller::tick`] runs the watchdog between samples.
//!
//! Safety rules: the controller starts [`State::Disabled`] with zero torque; only
//! [`Controller::enable`] makes it [`State::Active`]. Any fault (non-finite values, clipped EMG,
//! a channel mismatch, a stalled or disconnected source) zeroes the torque at once (no ramp) and
//! latches [`State::Fault`]; only [`Controller::reset`] leaves it, to `Disabled`, and `enable`
//! is needed again. Outside `Active` the torque is always exactly 0.
//!
//! # Conventions
//! - Torque in N·m, signed: positive is the [`Direction::Positive`] end of the DoF (flexion,
//!   radial deviation, closing the hand). It always lies in `[-max_torque_nm, max_torque_nm]`.
//! - Force estimates are normalised to the subject's MVC (1.0 = maximum voluntary contraction).
//! - Times (`now_s`) are seconds in one clock chosen by the caller (the stream engine uses the
//!   samples' timestamps); only differences are used.
//! - Vote shares are fractions in `[0, 1]`.
//! - Nothing here allocates after [`Controller::new`] or performs I/O except
//!   [`ControllerConfig::load`].
//!
//! ```
//! use wristemg_control::{Controller, ControllerConfig, ControlInput, Dof, State};
//! use wristemg_core::Gesture;
//! let mut c = Controller::new(ControllerConfig::default()).unwrap();
//! assert_eq!(c.step(&ControlInput::gesture(Gesture::WristFlexion, 1.0, 0.5), 0.0).torque_nm, 0.0);
//! c.enable(0.0).unwrap();
//! let mut t = 0.0;
//! let mut last = None;
//! for _ in 0..200 {
//!     t += 0.005;
//!     last = Some(c.step(&ControlInput::gesture(Gesture::WristFlexion, 1.0, 0.5), t));
//! }
//! let cmd = last.unwrap();
//! assert_eq!(cmd.state, State::Active);
//! assert_eq!(cmd.dof, Some(Dof::FlexionExtension));
//! assert!((cmd.torque_nm - 0.5 * 0.5 * 2.0).abs() < 1e-12); // gain * force * max
//! ```
#![deny(missing_docs)]

mod config;

pub use config::{ControllerConfig, DofConfig, GestureMap, PostConfig};

use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::PathBuf;
use wristemg_core::Gesture;

/// Errors of this crate.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum ControlError {
    /// The configuration file could not be read.
    #[error("cannot read controller config {path}: {message}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        message: String,
    },
    /// The configuration is not valid TOML or has missing/unknown keys.
    #[error("controller config {origin}: {message}")]
    Toml {
        /// The file or `<string>`.
        origin: String,
        /// The parser's message (it names the line and key).
        message: String,
    },
    /// A field out of range.
    #[error("controller config field `{field}` = {value}: expected {expected}")]
    Invalid {
        /// The field, as a TOML path (e.g. `grasp.saturation`).
        field: String,
        /// The value given.
        value: String,
        /// What is accepted.
        expected: String,
    },
    /// `enable` was called while a fault is latched.
    #[error("cannot enable: fault '{0}' is latched; call reset() first")]
    FaultLatched(FaultReason),
}

/// The exoskeleton's three degrees of freedom (paper, section 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Dof {
    /// Wrist flexion (+) / extension (-).
    FlexionExtension,
    /// Radial (+) / ulnar (-) deviation.
    RadialUlnar,
    /// Hand close (+) / open (-).
    Grasp,
}

impl Dof {
    /// All three, in a fixed order.
    pub const ALL: [Dof; 3] = [Dof::FlexionExtension, Dof::RadialUlnar, Dof::Grasp];

    /// Snake-case name used in files and JSON.
    pub fn name(self) -> &'static str {
        match self {
            Dof::FlexionExtension => "flexion_extension",
            Dof::RadialUlnar => "radial_ulnar",
            Dof::Grasp => "grasp",
        }
    }
}

impl fmt::Display for Dof {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Which way along a DoF the torque acts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Direction {
    /// Flexion, radial deviation, closing.
    Positive,
    /// Extension, ulnar deviation, opening.
    Negative,
}

impl Direction {
    /// +1.0 or -1.0.
    pub fn sign(self) -> f64 {
        match self {
            Direction::Positive => 1.0,
            Direction::Negative => -1.0,
        }
    }

    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Direction::Positive => "positive",
            Direction::Negative => "negative",
        }
    }
}

/// Why the controller faulted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum FaultReason {
    /// NaN or infinity in the EMG, the timestamps or the model outputs.
    NonFinite,
    /// Clipped (saturated) EMG.
    Saturated,
    /// The sample's channel count differs from the model's.
    ChannelMismatch,
    /// No sample within the watchdog period.
    Stalled,
    /// The source reported a disconnect or an unreadable stream.
    Disconnected,
    /// An EMG value outside what the device can produce (e.g. |x| > 128 from an int8
    /// armband).
    OutOfRange,
    /// Too many non-monotonic, frozen, absurd or jumping timestamps, or reordered sequence
    /// numbers.
    BadTimestamps,
    /// A model stage produced a non-finite or out-of-range value (features, PCA scores,
    /// the model's output).
    ModelFault,
    /// The computation of one sample missed its deadline (a slow, stalled or looping model).
    Overrun,
    /// A sink (the actuator link, a log) failed, closed or stopped accepting records.
    SinkFailed,
    /// The program ran out of memory and is ending (the last record of every sink).
    OutOfMemory,
}

impl FaultReason {
    /// Snake-case name used in files and JSON.
    pub fn name(self) -> &'static str {
        match self {
            FaultReason::NonFinite => "non_finite",
            FaultReason::Saturated => "saturated",
            FaultReason::ChannelMismatch => "channel_mismatch",
            FaultReason::Stalled => "stalled",
            FaultReason::Disconnected => "disconnected",
            FaultReason::OutOfRange => "out_of_range",
            FaultReason::BadTimestamps => "bad_timestamps",
            FaultReason::ModelFault => "model_fault",
            FaultReason::Overrun => "overrun",
            FaultReason::SinkFailed => "sink_failed",
            FaultReason::OutOfMemory => "out_of_memory",
        }
    }
}

impl FaultReason {
    /// Every reason, in a fixed order (codes 1.. in [`FaultReason::code`]).
    pub const ALL: [FaultReason; 11] = [
        FaultReason::NonFinite,
        FaultReason::Saturated,
        FaultReason::ChannelMismatch,
        FaultReason::Stalled,
        FaultReason::Disconnected,
        FaultReason::OutOfRange,
        FaultReason::BadTimestamps,
        FaultReason::ModelFault,
        FaultReason::Overrun,
        FaultReason::SinkFailed,
        FaultReason::OutOfMemory,
    ];

    /// A small non-zero code (1-based position in [`FaultReason::ALL`]), for lock-free flags.
    pub fn code(self) -> u8 {
        Self::ALL
            .iter()
            .position(|&r| r == self)
            .map_or(u8::MAX, |i| i as u8 + 1)
    }

    /// The reason with this [`FaultReason::code`]; `None` for 0 or an unknown code.
    pub fn from_code(code: u8) -> Option<Self> {
        Self::ALL.get(usize::from(code).checked_sub(1)?).copied()
    }
}

impl fmt::Display for FaultReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The controller's state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum State {
    /// Safe state, zero torque: the initial state and the state after `reset`.
    Disabled,
    /// Torque is commanded.
    Active,
    /// Latched fault, zero torque, until `reset`.
    Fault(FaultReason),
}

impl State {
    /// `disabled`, `active` or `fault`.
    pub fn name(self) -> &'static str {
        match self {
            State::Disabled => "disabled",
            State::Active => "active",
            State::Fault(_) => "fault",
        }
    }

    /// The fault reason, if faulted.
    pub fn fault(self) -> Option<FaultReason> {
        match self {
            State::Fault(r) => Some(r),
            _ => None,
        }
    }
}

/// What the signal chain found wrong with a sample's EMG (all false = healthy).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct EmgHealth {
    /// A NaN or infinite value was seen.
    pub non_finite: bool,
    /// The EMG was clipped at the converter's limits.
    pub saturated: bool,
    /// The sample's channel count differs from what the model was fitted on.
    pub channel_mismatch: bool,
}

impl EmgHealth {
    /// Healthy.
    pub const OK: EmgHealth = EmgHealth {
        non_finite: false,
        saturated: false,
        channel_mismatch: false,
    };

    /// True when nothing is wrong.
    pub fn is_ok(&self) -> bool {
        !(self.non_finite || self.saturated || self.channel_mismatch)
    }

    /// The fault to raise, the most fundamental first: a channel mismatch makes the other
    /// checks meaningless, a non-finite value makes clipping meaningless.
    pub fn fault(&self) -> Option<FaultReason> {
        if self.channel_mismatch {
            Some(FaultReason::ChannelMismatch)
        } else if self.non_finite {
            Some(FaultReason::NonFinite)
        } else if self.saturated {
            Some(FaultReason::Saturated)
        } else {
            None
        }
    }
}

/// One sample's worth of model output.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ControlInput {
    /// The classifier's prediction for this sample; `None` when it has none (window not full).
    pub gesture: Option<Gesture>,
    /// The classifier's own confidence in it, `[0, 1]` (e.g. KNN neighbour share).
    pub vote_share: f64,
    /// Force estimate normalised to MVC; `None` = no estimate (no torque).
    pub force: Option<f64>,
    /// The EMG checks.
    pub health: EmgHealth,
}

impl ControlInput {
    /// A healthy input with a prediction and a force estimate.
    pub fn gesture(g: Gesture, vote_share: f64, force: f64) -> Self {
        Self {
            gesture: Some(g),
            vote_share,
            force: Some(force),
            health: EmgHealth::OK,
        }
    }
}

/// The actuator command for one step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Command {
    /// The post-processed gesture (after vote, rejection and hysteresis); `None` = rejected or
    /// not enough votes yet, i.e. no movement.
    pub gesture: Option<Gesture>,
    /// The voted gesture's share of the vote window, `[0, 1]` (before hysteresis).
    pub vote_share: f64,
    /// The DoF whose actuator is driven (or would be, at zero torque); `None` = no command.
    pub dof: Option<Dof>,
    /// The direction along `dof`.
    pub direction: Option<Direction>,
    /// Signed torque, N·m (see the crate conventions). 0 unless `state` is `Active`.
    pub torque_nm: f64,
    /// The controller state after this step.
    pub state: State,
}

impl Command {
    /// No movement, zero torque, in the given state.
    pub const fn idle(state: State) -> Self {
        Self {
            gesture: None,
            vote_share: 0.0,
            dof: None,
            direction: None,
            torque_nm: 0.0,
            state,
        }
    }
}

/// Slot value for "no vote" in the ring (rejected or no prediction).
const NO_VOTE: u8 = 7;

/// The controller state machine. See the crate docs for the rules.
#[derive(Debug, Clone)]
pub struct Controller {
    cfg: ControllerConfig,
    state: State,
    /// Ring of the last M votes (gesture codes, [`NO_VOTE`]); allocated once in `new`.
    votes: Vec<u8>,
    pos: usize,
    /// Number of each code in `votes` (index [`NO_VOTE`] counts rejections).
    counts: [u32; 8],
    /// The gesture the actuator acts on (after hysteresis).
    accepted: Option<Gesture>,
    candidate: Option<Gesture>,
    candidate_run: usize,
    last_share: f64,
    /// Signed torque currently commanded, and the DoF it acts on.
    torque: f64,
    torque_dof: Option<Dof>,
    last_sample_s: Option<f64>,
    last_activity_s: Option<f64>,
    last: Command,
}

impl Controller {
    /// Validates the configuration and builds a controller in [`State::Disabled`].
    pub fn new(cfg: ControllerConfig) -> Result<Self, ControlError> {
        cfg.validate()?;
        let m = cfg.post.vote_window;
        let mut counts = [0u32; 8];
        counts[NO_VOTE as usize] = m as u32;
        Ok(Self {
            cfg,
            state: State::Disabled,
            votes: vec![NO_VOTE; m],
            pos: 0,
            counts,
            accepted: None,
            candidate: None,
            candidate_run: 0,
            last_share: 0.0,
            torque: 0.0,
            torque_dof: None,
            last_sample_s: None,
            last_activity_s: None,
            last: Command::idle(State::Disabled),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &ControllerConfig {
        &self.cfg
    }

    /// The current state.
    pub fn state(&self) -> State {
        self.state
    }

    /// The last command returned by `step` or `tick` (zero-torque idle before any).
    pub fn last_command(&self) -> Command {
        self.last
    }

    /// Disabled -> Active. `now_s` arms the watchdog for [`Controller::tick`] (same clock as
    /// `tick`); the gap check of `step` starts at the next sample. Enabling an
    /// active controller does nothing; a latched fault refuses with
    /// [`ControlError::FaultLatched`].
    pub fn enable(&mut self, now_s: f64) -> Result<(), ControlError> {
        match self.state {
            State::Fault(r) => Err(ControlError::FaultLatched(r)),
            State::Active => Ok(()),
            State::Disabled => {
                self.state = State::Active;
                self.last_activity_s = Some(now_s);
                // The gap check in `step` restarts from the first sample after enabling, so
                // `now_s` may come from another clock than the samples' timestamps until then.
                self.last_sample_s = None;
                self.last.state = self.state;
                Ok(())
            }
        }
    }

    /// Active -> Disabled, zero torque at once (no ramp). A latched fault stays latched.
    pub fn disable(&mut self) {
        if self.state == State::Active {
            self.state = State::Disabled;
        }
        self.zero_torque();
        self.last = Command {
            dof: None,
            direction: None,
            torque_nm: 0.0,
            state: self.state,
            ..self.last
        };
    }

    /// Leaves a fault (or any state) for [`State::Disabled`] and clears the vote history, so
    /// nothing from before the fault can command a movement afterwards.
    pub fn reset(&mut self) {
        self.state = State::Disabled;
        self.votes.fill(NO_VOTE);
        self.counts = [0; 8];
        self.counts[NO_VOTE as usize] = self.votes.len() as u32;
        self.pos = 0;
        self.accepted = None;
        self.candidate = None;
        self.candidate_run = 0;
        self.last_share = 0.0;
        self.last_sample_s = None;
        self.last_activity_s = None;
        self.zero_torque();
        self.last = Command::idle(State::Disabled);
    }

    /// Latches a fault from outside (e.g. the source disconnected): zero torque at once.
    /// An already latched fault keeps its first reason. Returns the resulting command.
    pub fn fault(&mut self, reason: FaultReason) -> Command {
        if self.state.fault().is_none() {
            self.state = State::Fault(reason);
        }
        self.zero_torque();
        self.last = Command {
            dof: None,
            direction: None,
            torque_nm: 0.0,
            state: self.state,
            ..self.last
        };
        self.last
    }

    /// The watchdog, to call between samples: while active, if more than `watchdog_ms` passed
    /// since the last sample (or since `enable`), the torque goes to zero and the controller
    /// latches [`FaultReason::Stalled`]. A non-finite `now_s` faults with
    /// [`FaultReason::NonFinite`]. Returns the current command.
    pub fn tick(&mut self, now_s: f64) -> Command {
        if !now_s.is_finite() {
            return self.fault(FaultReason::NonFinite);
        }
        let late = self
            .last_activity_s
            .is_some_and(|t| (now_s - t) * 1000.0 > self.cfg.watchdog_ms);
        if self.state == State::Active && late {
            return self.fault(FaultReason::Stalled);
        }
        self.last
    }

    /// One sample: health checks, post-processing, torque. Never allocates.
    ///
    /// A sample stamped more than `watchdog_ms` after the previous sample also trips the
    /// watchdog (the gap was a stall even if the caller never ticked during it).
    pub fn step(&mut self, input: &ControlInput, now_s: f64) -> Command {
        let mut health = input.health;
        if !now_s.is_finite()
            || !input.vote_share.is_finite()
            || input.force.is_some_and(|f| !f.is_finite())
        {
            health.non_finite = true;
        }
        let late = self
            .last_sample_s
            .is_some_and(|t| (now_s - t) * 1000.0 > self.cfg.watchdog_ms);
        if self.state == State::Active && late {
            self.fault(FaultReason::Stalled);
        }
        if let Some(r) = health.fault() {
            self.fault(r);
        }
        if now_s.is_finite() {
            self.last_sample_s = Some(now_s);
            self.last_activity_s = Some(now_s);
        }

        // Post-processing runs in every state so that the reported gesture stays meaningful.
        let vote = match input.gesture {
            Some(g) if health.is_ok() && input.vote_share >= self.cfg.post.min_model_share => {
                g as u8
            }
            _ => NO_VOTE,
        };
        let (voted, share) = self.vote(vote);
        self.last_share = share;
        self.hysteresis(voted);

        let target = self.target(input.force);
        self.slew(target);

        let (dof, direction) = if self.state != State::Active {
            (None, None)
        } else if self.torque != 0.0 {
            let dir = if self.torque > 0.0 {
                Direction::Positive
            } else {
                Direction::Negative
            };
            (self.torque_dof, Some(dir))
        } else {
            match target {
                Some((d, dir, _)) => (Some(d), Some(dir)),
                None => (None, None),
            }
        };
        self.last = Command {
            gesture: self.accepted,
            vote_share: share,
            dof,
            direction,
            torque_nm: self.torque,
            state: self.state,
        };
        self.last
    }

    fn zero_torque(&mut self) {
        self.torque = 0.0;
        self.torque_dof = None;
    }

    /// Pushes a vote into the ring; returns the majority gesture (None if rejected) and its
    /// share of the window.
    fn vote(&mut self, code: u8) -> (Option<Gesture>, f64) {
        let old = self.votes[self.pos];
        self.counts[old as usize] -= 1;
        self.votes[self.pos] = code;
        self.counts[code as usize] += 1;
        self.pos = (self.pos + 1) % self.votes.len();

        // Ties go to the gesture already accepted (no switch on a tie), then to the lowest code
        // (Neutral first: the safe side).
        let mut best: Option<(u8, u32)> = None;
        for c in 0..NO_VOTE {
            let n = self.counts[c as usize];
            if n == 0 {
                continue;
            }
            let better = match best {
                None => true,
                Some((bc, bn)) => {
                    n > bn || (n == bn && self.accepted.map(|g| g as u8) == Some(c) && bc != c)
                }
            };
            if better {
                best = Some((c, n));
            }
        }
        match best {
            None => (None, 0.0),
            Some((c, n)) => {
                let share = n as f64 / self.votes.len() as f64;
                if share < self.cfg.post.min_vote_share {
                    (None, share)
                } else {
                    (Gesture::from_code(c), share)
                }
            }
        }
    }

    fn hysteresis(&mut self, voted: Option<Gesture>) {
        if voted == self.accepted {
            self.candidate_run = 0;
            return;
        }
        if voted == self.candidate && self.candidate_run > 0 {
            self.candidate_run += 1;
        } else {
            self.candidate = voted;
            self.candidate_run = 1;
        }
        if self.candidate_run >= self.cfg.post.hysteresis {
            self.accepted = voted;
            self.candidate_run = 0;
        }
    }

    /// The torque target: (dof, direction, signed torque), or None for no command.
    fn target(&self, force: Option<f64>) -> Option<(Dof, Direction, f64)> {
        let (dof, dir) = self.cfg.mapping.get(self.accepted?)?;
        let mag = match (self.state, force) {
            (State::Active, Some(f)) => self.cfg.dof(dof).torque_for(f),
            _ => 0.0,
        };
        Some((dof, dir, dir.sign() * mag))
    }

    fn slew(&mut self, target: Option<(Dof, Direction, f64)>) {
        if self.state != State::Active {
            self.zero_torque();
            return;
        }
        let (tdof, tval) = match target {
            Some((d, _, v)) => (Some(d), v),
            None => (None, 0.0),
        };
        if self.torque == 0.0 {
            self.torque_dof = tdof;
        }
        // Driving another DoF than the target's: ramp it to zero first (through zero, under
        // the old actuator's own slew limit), then switch.
        let goal = if self.torque_dof == tdof { tval } else { 0.0 };
        let Some(d) = self.torque_dof else {
            self.torque = 0.0;
            return;
        };
        let dc = self.cfg.dof(d);
        let step = dc.slew_rate_nm_per_s / self.cfg.sample_rate_hz;
        let delta = goal - self.torque;
        self.torque = if delta.abs() <= step {
            goal
        } else {
            self.torque + step.copysign(delta)
        };
        self.torque = self.torque.clamp(-dc.max_torque_nm, dc.max_torque_nm);
        if self.torque == 0.0 {
            self.torque_dof = tdof;
        }
    }
}

#[cfg(test)]
mod tests;
