//! A simulator of the paper's acquisition protocol: 8-channel Myo-like forearm EMG with a
//! dynamometer force and ground-truth labels (Pitzalis et al., section 2.3).
//!
//! Principal types and data flow:
//! - [`SimConfig`] holds every knob (units and defaults in its field docs);
//!   [`SimConfig::validate`] checks them once.
//! - [`subject_params`] draws a subject ([`SubjectParams`]: EMG gain, dominant hand, strength,
//!   electromechanical delay) and its two forearm sessions ([`SessionParams`]: armband
//!   rotation, electrode gains, maximal forces).
//! - A private per-sample generator plays one recording ([`Task`]) of one session.
//! - [`simulate_cohort`] runs it over every subject, forearm and task into
//!   [`Recording`]s (on several threads, [`simulate_cohort_threads`]); [`simulate_recording`] produces one. [`LiveSim`] wraps the same generator
//!   as an allocation-free stream of [`Frame`]s for the real-time engine.
//!
//! ```
//! use wristemg_sim::{simulate_cohort, SimConfig};
//! let cfg = SimConfig { subjects: 1, both_hands: false, ..Default::default() };
//! let recs = simulate_cohort(&cfg).unwrap();
//! assert_eq!(recs.len(), 6); // WF, WE, WRD, WUD, HC, step force
//! assert_eq!(recs[0].meta.task, "wrist_flexion");
//! assert_eq!(wristemg_sim::file_stem(&recs[0].meta), "S01_right_wrist_flexion");
//! ```
//!
//! # The protocol (paper, section 2.3)
//! Per subject and forearm, one recording per gesture (WF, WE, WRD, WUD, HC): rest 5-6 s, hold
//! at MVC 5-6 s, relax 5-6 s, each length drawn uniformly. Labels: gesture `Neutral` with phase
//! `Rest`/`Relax`, the gesture with phase `Hold`. Then the hand-close step-force task: levels
//! 0, 10, ..., 100 N, 5-6 s each, phase `Step(level)`, gesture `HandClose` above 0 N. The
//! labels follow the protocol's cue; the muscles follow with a smooth 0.2-0.6 s transition.
//!
//! # Both forearms
//! The paper mirrors the armband on the left forearm "to ensure that the same channels read
//! signals from the same left and right muscles". The simulator therefore uses the same muscle
//! map for both forearms; the forearm is recorded in `Meta::hand`, and each forearm is its own
//! session with its own armband rotation and electrode gains. The non-dominant forearm is
//! somewhat weaker ([`SimConfig::non_dominant_force_factor`]).
//!
//! # The EMG model
//! Each electrode `c` has a source: Gaussian noise shaped by a second-order 40 Hz high-pass
//! plus a white share (the white share is drawn per electrode, so only the high-passed part
//! carries crosstalk), scaled to a standard deviation `sqrt(rest_c^2 + (d_c * active_c)^2)`
//! where `d_c` is the neural drive (0..1 of MVC) with slow fluctuations. `rest` and the full
//! drive level are the measured mean |x| per channel in `shared/data/README.md` ("What the
//! signals look like", [`REST_MEAN_ABS`], [`hold_mean_abs`]), moved around the ring by the
//! session's fractional armband rotation and scaled by the subject's and electrodes' gains.
//! Each electrode then picks up `crosstalk` of each neighbour's source, a white noise floor and
//! occasional motion artefacts (slow half-sine bumps, strongest on one electrode), and is
//! rounded and clipped to the Myo's int8 range.
//!
//! The README reports for real wrist flexion at 200 Hz the power fractions 0-5 Hz 4%,
//! 5-20 Hz 7%, 20-40 Hz 13%, 40-60 Hz 25%, 60-80 Hz 21%, 80-100 Hz 30%. The default shaping
//! gives about 1%, 4%, 8%, 28%, 29%, 31% (channel 6 of a simulated wrist-flexion hold, in
//! this crate's tests): most power in 40-100 Hz as in the real signal, less below 20 Hz (the
//! real recordings' baseline wander is only partly modelled by the artefacts).
//!
//! # The force model
//! The dynamometer reads `max * drive^force_exponent` (default exponent 1.5), with the drive
//! delayed by the electromechanical delay (default 50-100 ms per subject; delays of this order
//! between EMG onset and force are reported by Cavanagh and Komi, "Electromechanical delay in
//! human skeletal muscle under concentric and eccentric contractions", Eur. J. Appl. Physiol.
//! 42, 1979) and smoothed by a 50 ms first-order lag, plus 0.5 N sensor noise, quantised to
//! 0.1 N and clipped to `0..=max`. The EMG amplitude is linear in the drive, so force grows
//! faster than EMG. The curve's shape is not fitted to data: published surface EMG-force
//! relations range from linear to clearly curved depending on the muscle (Lawrence and De Luca,
//! J. Appl. Physiol. 54, 1983), and the exponent is a knob. In the step-force task the subject
//! aims at the drive that yields the target force; the drive fluctuation becomes tracking
//! noise. A target above a subject's maximum saturates at the maximum.
//!
//! # Determinism
//! Every random number comes from a ChaCha8 generator keyed by the master seed and a path
//! (subject; subject and forearm; subject, forearm, task and round), so a recording is the same
//! bit for bit whatever the cohort size, the order of generation or the thread count.
//!
//! # Conventions
//! - EMG in raw Myo counts: integers in -128..=127 stored as `f64`, sample-major, channels
//!   0..8 in code (1..8 in the paper's muscle map above).
//! - Time `time_s[i] = i / rate_hz` exactly; default rate 200 Hz.
//! - Force channel `force`, unit `N`, one value per EMG sample, aligned with the EMG (the
//!   electromechanical delay is part of the signal, not of the alignment).
//! - Labels are per sample and stored ([`LabelSource::Stored`]).
//! - `Meta`: subject `S01`.., session `sim`, task [`Task::name`], format `sim`, and the
//!   parameters in `extra` (see [`simulate_recording`]).
//!
//! The simulator is for testing and demonstrating the pipeline; it is not a physiological
//! model and its numbers are no substitute for the real recordings.
#![deny(missing_docs)]

mod config;
mod generator;
mod live;
mod params;

pub use config::{ForceRanges, PROTOCOL_GESTURES, SimConfig, Task};
pub use live::{Frame, LiveSim};
pub use params::{
    REST_MEAN_ABS, SessionParams, SubjectParams, hold_mean_abs, subject_id, subject_params,
};

use generator::Generator;
use params::draw_subject;
use wristemg_core::{CoreError, ForceChannel, Hand, LabelSource, Labels, Meta, Recording, Signals};

/// Number of EMG channels (the Myo's eight pods).
pub const CHANNELS: usize = 8;

/// Errors of the simulator. All are raised before any sample is generated.
#[derive(Debug, thiserror::Error, PartialEq)]
#[non_exhaustive]
pub enum SimError {
    /// A knob outside its accepted range.
    #[error("sim config: {parameter} = {value} is invalid (expected {expected})")]
    InvalidConfig {
        /// The field name.
        parameter: &'static str,
        /// The value given.
        value: String,
        /// What is accepted.
        expected: &'static str,
    },
    /// A subject index not in the cohort.
    #[error("subject index {subject} is out of range (the cohort has {subjects} subjects)")]
    SubjectOutOfRange {
        /// The index asked for.
        subject: usize,
        /// The cohort size.
        subjects: usize,
    },
    /// [`Hand::Unknown`] given where a forearm is needed.
    #[error("a forearm (left or right) is needed, not 'unknown'")]
    InvalidHand,
    /// A task that is not part of the protocol.
    #[error("task '{task}' is not part of the protocol: {reason}")]
    InvalidTask {
        /// The task's gesture name.
        task: &'static str,
        /// Why.
        reason: &'static str,
    },
    /// Assembling the recording failed (a bug: the parts should always fit).
    #[error("building the recording: {0}")]
    Core(#[from] CoreError),
}

/// A file stem for a recording: `<subject>_<hand>_<task>`, e.g. `S01_right_wrist_flexion`.
/// Characters other than ASCII letters, digits, `_` and `-` become `_`.
///
/// ```
/// let meta = wristemg_core::Meta {
///     subject: "S03".into(),
///     hand: wristemg_core::Hand::Left,
///     task: "step_force".into(),
///     ..Default::default()
/// };
/// assert_eq!(wristemg_sim::file_stem(&meta), "S03_left_step_force");
/// ```
pub fn file_stem(meta: &Meta) -> String {
    format!("{}_{}_{}", meta.subject, meta.hand.name(), meta.task)
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// Simulates the whole cohort: for each subject (`S01`..), each forearm
/// ([`SimConfig::hands`]: left then right) and each task of [`Task::PROTOCOL`], one
/// recording, in that order. Subjects are spread over the machine's cores
/// ([`simulate_cohort_threads`]); the result does not depend on the thread count.
///
/// ```
/// let cfg = wristemg_sim::SimConfig { subjects: 2, seed: 3, ..Default::default() };
/// let a = wristemg_sim::simulate_cohort(&cfg).unwrap();
/// assert_eq!(a.len(), 2 * 2 * 6);
/// assert_eq!(a, wristemg_sim::simulate_cohort(&cfg).unwrap());
/// ```
pub fn simulate_cohort(cfg: &SimConfig) -> Result<Vec<Recording>, SimError> {
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    simulate_cohort_threads(cfg, threads)
}

/// [`simulate_cohort`] on at most `threads` threads (0 or 1: on the calling thread).
/// Every recording has its own seed, so the output is identical for any thread count.
///
/// ```
/// let cfg = wristemg_sim::SimConfig { subjects: 3, ..Default::default() };
/// assert_eq!(
///     wristemg_sim::simulate_cohort_threads(&cfg, 1).unwrap(),
///     wristemg_sim::simulate_cohort_threads(&cfg, 2).unwrap()
/// );
/// ```
pub fn simulate_cohort_threads(
    cfg: &SimConfig,
    threads: usize,
) -> Result<Vec<Recording>, SimError> {
    cfg.validate()?;
    let threads = threads.clamp(1, cfg.subjects);
    let subject = |generator: &mut Generator, s: usize| -> Result<Vec<Recording>, SimError> {
        let params = draw_subject(cfg, s);
        let mut out = Vec::with_capacity(cfg.hands().len() * Task::PROTOCOL.len());
        for &hand in cfg.hands() {
            for task in Task::PROTOCOL {
                out.push(record(cfg, generator, &params, hand, task)?);
            }
        }
        Ok(out)
    };
    let mut per_subject: Vec<Vec<Recording>> = Vec::with_capacity(cfg.subjects);
    if threads == 1 {
        let mut generator = Generator::new(cfg);
        for s in 0..cfg.subjects {
            per_subject.push(subject(&mut generator, s)?);
        }
    } else {
        // Thread t takes subjects t, t + threads, ...; the results are put back in order.
        let parts = std::thread::scope(|scope| {
            let handles: Vec<_> = (0..threads)
                .map(|t| {
                    scope.spawn(move || {
                        let mut generator = Generator::new(cfg);
                        (t..cfg.subjects)
                            .step_by(threads)
                            .map(|s| subject(&mut generator, s).map(|r| (s, r)))
                            .collect::<Result<Vec<_>, SimError>>()
                    })
                })
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
                .collect::<Result<Vec<_>, SimError>>()
        })?;
        let mut slots: Vec<Option<Vec<Recording>>> = (0..cfg.subjects).map(|_| None).collect();
        for (s, recs) in parts.into_iter().flatten() {
            slots[s] = Some(recs);
        }
        per_subject.extend(slots.into_iter().flatten());
    }
    Ok(per_subject.into_iter().flatten().collect())
}

/// Simulates one recording: subject `subject` (0-based), forearm `hand`, task `task`. Equal to
/// the matching element of [`simulate_cohort`].
///
/// `Meta::extra` holds: `seed` (master), `recording_seed` (this recording's noise seed),
/// `subject_gain`, `channel_gain` (8 comma-separated values), `rotation_channels`,
/// `max_force_n` (this task's gesture), `emd_ms`, `dominant_hand`, `strength`,
/// `force_exponent`, `crosstalk` and `simulator` (crate name and version).
///
/// ```
/// use wristemg_sim::{simulate_recording, SimConfig, Task};
/// use wristemg_core::{Gesture, Hand};
/// let r = simulate_recording(&SimConfig::default(), 0, Hand::Left, Task::StepForce).unwrap();
/// assert_eq!(r.meta.task, "step_force");
/// assert_eq!(r.primary_force().unwrap().unit, "N");
/// assert!(simulate_recording(&SimConfig::default(), 0, Hand::Left,
///                            Task::Mvc(Gesture::Neutral)).is_err());
/// ```
pub fn simulate_recording(
    cfg: &SimConfig,
    subject: usize,
    hand: Hand,
    task: Task,
) -> Result<Recording, SimError> {
    cfg.validate()?;
    if subject >= cfg.subjects {
        return Err(SimError::SubjectOutOfRange {
            subject,
            subjects: cfg.subjects,
        });
    }
    let params = draw_subject(cfg, subject);
    let mut generator = Generator::new(cfg);
    record(cfg, &mut generator, &params, hand, task)
}

fn record(
    cfg: &SimConfig,
    generator: &mut Generator,
    params: &SubjectParams,
    hand: Hand,
    task: Task,
) -> Result<Recording, SimError> {
    generator.start(params, hand, task, 0)?;
    let n = generator.len();
    let mut emg = Vec::with_capacity(n * CHANNELS);
    let mut force = Vec::with_capacity(n);
    let mut gesture = Vec::with_capacity(n);
    let mut phase = Vec::with_capacity(n);
    while let Some(s) = generator.next_sample() {
        emg.extend_from_slice(&s.emg);
        force.push(s.force_n);
        gesture.push(Some(s.gesture));
        phase.push(Some(s.phase));
    }
    let session = params.session(hand)?;
    let join = |v: &[f64]| {
        v.iter()
            .map(|x| x.to_string())
            .collect::<Vec<_>>()
            .join(",")
    };
    let mut meta = Meta {
        subject: params.id.clone(),
        hand,
        session: "sim".into(),
        task: task.name().into(),
        format: "sim".into(),
        emg_unit: wristemg_core::EmgUnit::MyoCounts,
        ..Meta::default()
    };
    let extra = [
        ("seed", cfg.seed.to_string()),
        ("recording_seed", generator.sample_seed.to_string()),
        ("subject_gain", params.gain.to_string()),
        ("channel_gain", join(&session.channel_gain)),
        ("rotation_channels", session.rotation_channels.to_string()),
        ("max_force_n", generator.f_max.to_string()),
        ("emd_ms", (params.emd_s * 1000.0).to_string()),
        ("dominant_hand", params.dominant.name().to_string()),
        ("strength", params.strength.to_string()),
        ("force_exponent", cfg.force_exponent.to_string()),
        ("crosstalk", cfg.crosstalk.to_string()),
        (
            "simulator",
            concat!(env!("CARGO_PKG_NAME"), " ", env!("CARGO_PKG_VERSION")).to_string(),
        ),
    ];
    for (k, v) in extra {
        meta.extra.insert(k.to_string(), v);
    }
    let rate = cfg.rate_hz;
    let mut rec = Recording::new(meta, rate, Signals::new(CHANNELS, emg)?);
    rec.time_s = Some((0..n).map(|i| i as f64 / rate).collect());
    rec.force.push(ForceChannel {
        name: "force".into(),
        unit: "N".into(),
        values: force,
    });
    rec.labels = Labels {
        gesture: Some(gesture),
        phase: Some(phase),
        source: LabelSource::Stored,
    };
    rec.validate()?;
    Ok(rec)
}
