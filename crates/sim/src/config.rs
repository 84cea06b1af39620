//! The simulator's knobs ([`SimConfig`]) and the protocol's tasks ([`Task`]).

use crate::SimError;
use serde::{Deserialize, Serialize};
use wristemg_core::Gesture;

/// The five gestures of the paper's protocol, in the order they are recorded
/// (paper, section 2.3: WF, WE, WRD, WUD, HC).
pub const PROTOCOL_GESTURES: [Gesture; 5] = [
    Gesture::WristFlexion,
    Gesture::WristExtension,
    Gesture::RadialDeviation,
    Gesture::UlnarDeviation,
    Gesture::HandClose,
];

/// One recording of the protocol.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Task {
    /// Rest, hold at maximum voluntary contraction (MVC), relax, for one of the five gestures.
    /// [`Gesture::Neutral`] and [`Gesture::HandOpen`] are not part of the protocol and are
    /// rejected with [`SimError::InvalidTask`].
    Mvc(Gesture),
    /// The hand-close step-force task: 0 N to the top level in equal steps.
    StepForce,
}

impl Task {
    /// The six recordings of one hand, in recording order: the five MVC tasks, then step force.
    pub const PROTOCOL: [Task; 6] = [
        Task::Mvc(Gesture::WristFlexion),
        Task::Mvc(Gesture::WristExtension),
        Task::Mvc(Gesture::RadialDeviation),
        Task::Mvc(Gesture::UlnarDeviation),
        Task::Mvc(Gesture::HandClose),
        Task::StepForce,
    ];

    /// The name used for `Meta::task` and file names: the gesture's snake-case name
    /// (`wrist_flexion`, ...) or `step_force`. Always filename-safe (`[a-z_]`).
    ///
    /// ```
    /// use wristemg_sim::Task;
    /// use wristemg_core::Gesture;
    /// assert_eq!(Task::Mvc(Gesture::WristFlexion).name(), "wrist_flexion");
    /// assert_eq!(Task::StepForce.name(), "step_force");
    /// ```
    pub fn name(self) -> &'static str {
        match self {
            Task::Mvc(g) => g.name(),
            Task::StepForce => "step_force",
        }
    }

    /// The gesture that is active while the subject contracts (hand close for step force).
    pub fn gesture(self) -> Gesture {
        match self {
            Task::Mvc(g) => g,
            Task::StepForce => Gesture::HandClose,
        }
    }

    /// Position of the task's gesture in [`PROTOCOL_GESTURES`], or an error for a gesture that
    /// is not in the protocol.
    pub(crate) fn gesture_index(self) -> Result<usize, SimError> {
        let g = self.gesture();
        PROTOCOL_GESTURES
            .iter()
            .position(|&p| p == g)
            .ok_or(SimError::InvalidTask {
                task: g.name(),
                reason: "only WF, WE, WRD, WUD and HC are recorded in the protocol",
            })
    }

    /// A stable number used to derive the task's random seed (independent of list order).
    pub(crate) fn seed_id(self) -> u64 {
        match self {
            Task::Mvc(g) => u64::from(g.code()),
            Task::StepForce => 100,
        }
    }
}

/// Ranges `[min, max]` of the subjects' maximal dynamometer force per gesture, in newtons.
///
/// The paper reports no force values; these defaults are plausible isometric values for adult
/// men pushing on a hand-held dynamometer: a strong grip (hand close) of 150-400 N and weaker
/// wrist pushes. A subject's "strength" (one draw in 0..1) places him at the same relative spot
/// in every range, with a little per-gesture jitter, so strong subjects are strong at every task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ForceRanges {
    /// Wrist flexion, N.
    pub wrist_flexion: [f64; 2],
    /// Wrist extension, N.
    pub wrist_extension: [f64; 2],
    /// Radial deviation, N.
    pub radial_deviation: [f64; 2],
    /// Ulnar deviation, N.
    pub ulnar_deviation: [f64; 2],
    /// Hand close (grip), N.
    pub hand_close: [f64; 2],
}

impl Default for ForceRanges {
    fn default() -> Self {
        Self {
            wrist_flexion: [80.0, 160.0],
            wrist_extension: [50.0, 110.0],
            radial_deviation: [60.0, 130.0],
            ulnar_deviation: [50.0, 120.0],
            hand_close: [150.0, 400.0],
        }
    }
}

impl ForceRanges {
    /// The ranges in [`PROTOCOL_GESTURES`] order.
    pub(crate) fn in_protocol_order(&self) -> [[f64; 2]; 5] {
        [
            self.wrist_flexion,
            self.wrist_extension,
            self.radial_deviation,
            self.ulnar_deviation,
            self.hand_close,
        ]
    }
}

/// Every knob of the simulator. Times are in seconds, rates in Hz, EMG amplitudes in raw Myo
/// counts (mean absolute value), forces in newtons. Ranges are `[min, max]`, drawn uniformly.
///
/// ```
/// let cfg = wristemg_sim::SimConfig { subjects: 2, seed: 7, ..Default::default() };
/// assert!(cfg.validate().is_ok());
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SimConfig {
    /// Number of subjects (`S01`, `S02`, ...). Default 6, as in the paper.
    pub subjects: usize,
    /// Master seed; every subject, session and recording derives its own seed from it.
    /// Default 1.
    pub seed: u64,
    /// Sampling rate, Hz. Default 200 (the Myo's raw EMG rate). The spectrum shape is tuned
    /// for 200 Hz.
    pub rate_hz: f64,
    /// Record both forearms (left, then right). When false only the right forearm is recorded.
    /// Default true (the paper's subjects wore an armband on each forearm).
    pub both_hands: bool,

    /// Rest before the contraction, s. Default `[5, 6]` (paper, section 2.3).
    pub rest_s: [f64; 2],
    /// Hold at MVC, s. Default `[5, 6]`.
    pub hold_s: [f64; 2],
    /// Relax after the contraction, s. Default `[5, 6]`.
    pub relax_s: [f64; 2],
    /// Duration of each level of the step-force task, s. Default `[5, 6]`.
    pub step_s: [f64; 2],
    /// Top level of the step-force task, N. Default 100.
    pub step_max_n: u16,
    /// Increment between step-force levels, N. Default 10 (levels 0, 10, ..., 100).
    pub step_increment_n: u16,
    /// Duration of the smooth (raised-cosine) transition of the neural drive at each phase
    /// change, s. Default `[0.2, 0.6]`. Must be shorter than every phase.
    pub ramp_s: [f64; 2],

    /// Multiplies every EMG amplitude of the muscle map (1 = the measured table). Default 1.
    pub amplitude_scale: f64,
    /// Standard deviation of the natural log of a subject's overall EMG gain (skin, fat,
    /// electrode contact). Default 0.2 (gains of about 0.67-1.5 at two standard deviations).
    pub subject_gain_sd: f64,
    /// Standard deviation of the natural log of each channel's gain within a session.
    /// Default 0.15.
    pub channel_gain_sd: f64,
    /// Largest armband rotation, in channels (1 channel = 45 degrees); each session draws a
    /// rotation uniformly in `[-max, max]`. Default 0.3: the LED-on-channel-4 placement
    /// limits, but does not remove, the rotation.
    pub rotation_max_channels: f64,
    /// Crosstalk weight of each neighbouring channel's source (the armband is a ring, so
    /// channel 8 neighbours channel 1). Default 0.2. Must be below 0.7.
    pub crosstalk: f64,
    /// Electrode and amplifier noise floor, mean |x| in counts (white, always present).
    /// Default 1.0.
    pub noise_floor_counts: f64,
    /// Corner of the second-order high-pass that shapes the EMG sources, Hz. Default 40.
    pub highpass_hz: f64,
    /// Fraction of each source's power that is white rather than high-passed, 0..1.
    /// Default 0.2. With the 40 Hz high-pass this puts about 80% of the power in 40-100 Hz
    /// at 200 Hz, close to the real recordings (see the crate docs).
    pub white_fraction: f64,
    /// Standard deviation of the slow fluctuation of the neural drive (shared by all
    /// channels, relative to the drive). Default 0.06.
    pub drive_fluctuation: f64,
    /// Standard deviation of each channel's own slow amplitude fluctuation (relative).
    /// Default 0.08.
    pub channel_fluctuation: f64,
    /// Bandwidth of the fluctuations (one-pole low-pass of white noise), Hz. Default 1.5.
    pub fluctuation_hz: f64,
    /// Mean rate of motion artefacts, per second (Poisson). Default 0.03.
    pub artefact_rate_hz: f64,
    /// Peak of a motion artefact on its centre channel, counts. Default `[10, 30]`.
    pub artefact_amplitude: [f64; 2],
    /// Duration of a motion artefact (a half-sine bump), s. Default `[0.1, 0.4]`.
    pub artefact_duration_s: [f64; 2],

    /// Maximal force per gesture, N.
    pub max_force_n: ForceRanges,
    /// Maximal force of the non-dominant forearm relative to the dominant one. Default 0.9.
    pub non_dominant_force_factor: f64,
    /// Probability that a subject is left-handed. Default 1/6 (one of the paper's six).
    pub left_handed_probability: f64,
    /// Exponent of the activation-to-force curve, `force = max * drive^exponent`, with the
    /// EMG amplitude linear in the drive. Default 1.5 (not fitted to data; see the crate docs).
    pub force_exponent: f64,
    /// Electromechanical delay between EMG and force, s; one draw per subject.
    /// Default `[0.05, 0.1]` (see the crate docs).
    pub emd_s: [f64; 2],
    /// Time constant of the force's rise and fall after the delay (muscle twitch and
    /// dynamometer dynamics), s. Default 0.05.
    pub force_time_constant_s: f64,
    /// Standard deviation of the dynamometer's noise, N. Default 0.5.
    pub force_noise_n: f64,
    /// Resolution of the dynamometer readout, N (0 = none). Default 0.1.
    pub force_resolution_n: f64,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            subjects: 6,
            seed: 1,
            rate_hz: 200.0,
            both_hands: true,
            rest_s: [5.0, 6.0],
            hold_s: [5.0, 6.0],
            relax_s: [5.0, 6.0],
            step_s: [5.0, 6.0],
            step_max_n: 100,
            step_increment_n: 10,
            ramp_s: [0.2, 0.6],
            amplitude_scale: 1.0,
            subject_gain_sd: 0.2,
            channel_gain_sd: 0.15,
            rotation_max_channels: 0.3,
            crosstalk: 0.2,
            noise_floor_counts: 1.0,
            highpass_hz: 40.0,
            white_fraction: 0.2,
            drive_fluctuation: 0.06,
            channel_fluctuation: 0.08,
            fluctuation_hz: 1.5,
            artefact_rate_hz: 0.03,
            artefact_amplitude: [10.0, 30.0],
            artefact_duration_s: [0.1, 0.4],
            max_force_n: ForceRanges::default(),
            non_dominant_force_factor: 0.9,
            left_handed_probability: 1.0 / 6.0,
            force_exponent: 1.5,
            emd_s: [0.05, 0.1],
            force_time_constant_s: 0.05,
            force_noise_n: 0.5,
            force_resolution_n: 0.1,
        }
    }
}

fn bad(parameter: &'static str, value: impl std::fmt::Debug, expected: &'static str) -> SimError {
    SimError::InvalidConfig {
        parameter,
        value: format!("{value:?}"),
        expected,
    }
}

fn check_range(
    parameter: &'static str,
    r: [f64; 2],
    lo: f64,
    hi: f64,
    expected: &'static str,
) -> Result<(), SimError> {
    if r.iter().all(|v| v.is_finite()) && r[0] <= r[1] && r[0] >= lo && r[1] <= hi {
        Ok(())
    } else {
        Err(bad(parameter, r, expected))
    }
}

fn check_value(
    parameter: &'static str,
    v: f64,
    lo: f64,
    hi: f64,
    expected: &'static str,
) -> Result<(), SimError> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(())
    } else {
        Err(bad(parameter, v, expected))
    }
}

impl SimConfig {
    /// Checks every knob; the simulator calls this before it starts, so after it succeeds
    /// generation cannot fail.
    ///
    /// ```
    /// let cfg = wristemg_sim::SimConfig { rate_hz: 0.0, ..Default::default() };
    /// assert!(cfg.validate().is_err());
    /// ```
    pub fn validate(&self) -> Result<(), SimError> {
        if self.subjects == 0 || self.subjects > 999 {
            return Err(bad("subjects", self.subjects, "1..=999"));
        }
        check_value("rate_hz", self.rate_hz, 50.0, 10_000.0, "50..=10000 Hz")?;
        let phase = "[min, max] with 0.5 <= min <= max <= 600 s";
        check_range("rest_s", self.rest_s, 0.5, 600.0, phase)?;
        check_range("hold_s", self.hold_s, 0.5, 600.0, phase)?;
        check_range("relax_s", self.relax_s, 0.5, 600.0, phase)?;
        check_range("step_s", self.step_s, 0.5, 600.0, phase)?;
        if self.step_increment_n == 0 || self.step_max_n < self.step_increment_n {
            return Err(bad(
                "step_increment_n",
                (self.step_increment_n, self.step_max_n),
                "0 < step_increment_n <= step_max_n",
            ));
        }
        if self.step_max_n / self.step_increment_n > 1000 {
            return Err(bad(
                "step_increment_n",
                (self.step_increment_n, self.step_max_n),
                "at most 1000 steps",
            ));
        }
        let shortest = self.rest_s[0]
            .min(self.hold_s[0])
            .min(self.relax_s[0])
            .min(self.step_s[0]);
        check_range(
            "ramp_s",
            self.ramp_s,
            0.0,
            shortest,
            "[min, max] with 0 <= min <= max <= the shortest phase",
        )?;
        check_value("amplitude_scale", self.amplitude_scale, 0.0, 10.0, "0..=10")?;
        check_value("subject_gain_sd", self.subject_gain_sd, 0.0, 1.0, "0..=1")?;
        check_value("channel_gain_sd", self.channel_gain_sd, 0.0, 1.0, "0..=1")?;
        check_value(
            "rotation_max_channels",
            self.rotation_max_channels,
            0.0,
            4.0,
            "0..=4 channels",
        )?;
        check_value("crosstalk", self.crosstalk, 0.0, 0.7, "0..=0.7")?;
        check_value(
            "noise_floor_counts",
            self.noise_floor_counts,
            0.0,
            50.0,
            "0..=50 counts",
        )?;
        check_value(
            "highpass_hz",
            self.highpass_hz,
            1.0,
            0.45 * self.rate_hz,
            "1 Hz ..= 0.45 * rate_hz",
        )?;
        check_value("white_fraction", self.white_fraction, 0.0, 1.0, "0..=1")?;
        check_value(
            "drive_fluctuation",
            self.drive_fluctuation,
            0.0,
            1.0,
            "0..=1",
        )?;
        check_value(
            "channel_fluctuation",
            self.channel_fluctuation,
            0.0,
            1.0,
            "0..=1",
        )?;
        check_value(
            "fluctuation_hz",
            self.fluctuation_hz,
            0.01,
            0.45 * self.rate_hz,
            "0.01 Hz ..= 0.45 * rate_hz",
        )?;
        check_value(
            "artefact_rate_hz",
            self.artefact_rate_hz,
            0.0,
            10.0,
            "0..=10 per second",
        )?;
        check_range(
            "artefact_amplitude",
            self.artefact_amplitude,
            0.0,
            1000.0,
            "[min, max] in 0..=1000 counts",
        )?;
        check_range(
            "artefact_duration_s",
            self.artefact_duration_s,
            1.0 / self.rate_hz,
            10.0,
            "[min, max] from one sample to 10 s",
        )?;
        let force = "[min, max] with 0 < min <= max <= 10000 N";
        for (name, r) in [
            ("max_force_n.wrist_flexion", self.max_force_n.wrist_flexion),
            (
                "max_force_n.wrist_extension",
                self.max_force_n.wrist_extension,
            ),
            (
                "max_force_n.radial_deviation",
                self.max_force_n.radial_deviation,
            ),
            (
                "max_force_n.ulnar_deviation",
                self.max_force_n.ulnar_deviation,
            ),
            ("max_force_n.hand_close", self.max_force_n.hand_close),
        ] {
            check_range(name, r, 1e-3, 10_000.0, force)?;
        }
        check_value(
            "non_dominant_force_factor",
            self.non_dominant_force_factor,
            0.1,
            1.0,
            "0.1..=1",
        )?;
        check_value(
            "left_handed_probability",
            self.left_handed_probability,
            0.0,
            1.0,
            "0..=1",
        )?;
        check_value("force_exponent", self.force_exponent, 0.2, 5.0, "0.2..=5")?;
        check_range("emd_s", self.emd_s, 0.0, 1.0, "[min, max] in 0..=1 s")?;
        check_value(
            "force_time_constant_s",
            self.force_time_constant_s,
            0.0,
            5.0,
            "0..=5 s",
        )?;
        check_value("force_noise_n", self.force_noise_n, 0.0, 100.0, "0..=100 N")?;
        check_value(
            "force_resolution_n",
            self.force_resolution_n,
            0.0,
            100.0,
            "0..=100 N",
        )?;
        Ok(())
    }

    /// The forearms recorded, in recording order.
    pub fn hands(&self) -> &'static [wristemg_core::Hand] {
        use wristemg_core::Hand;
        if self.both_hands {
            &[Hand::Left, Hand::Right]
        } else {
            &[Hand::Right]
        }
    }

    /// The step-force levels, N: `0, inc, 2 inc, ...` up to `step_max_n`.
    pub fn step_levels(&self) -> impl Iterator<Item = u16> + '_ {
        let inc = self.step_increment_n.max(1);
        (0..=self.step_max_n / inc).map(move |k| k * inc)
    }
}
