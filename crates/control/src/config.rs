//! The controller's configuration: units, TOML layout and validation.

use crate::{ControlError, Direction, Dof};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::Path;
use wristemg_core::Gesture;

/// Per-degree-of-freedom assistance settings.
///
/// The commanded torque magnitude before slew limiting is
/// `min(gain * force_norm * max_torque_nm, saturation * max_torque_nm)` when
/// `force_norm >= deadband`, and 0 below the deadband. `force_norm` is the force estimate
/// normalised to the subject's maximum voluntary contraction (1.0 = MVC).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DofConfig {
    /// The actuator's maximum torque, N·m (> 0). Every command on this DoF stays within
    /// `[-max_torque_nm, max_torque_nm]`.
    pub max_torque_nm: f64,
    /// Assistance gain, dimensionless: fraction of `max_torque_nm` commanded per unit of
    /// normalised force (so `gain = 0.5` gives half the maximum torque at MVC). `>= 0`.
    pub gain: f64,
    /// Normalised force (fraction of MVC) below which the torque is 0, in `[0, 1)`.
    pub deadband: f64,
    /// Upper limit of the torque magnitude as a fraction of `max_torque_nm`, in `(0, 1]`.
    pub saturation: f64,
    /// Largest change of the commanded torque, N·m per second (> 0). Applied per sample as
    /// `slew_rate_nm_per_s / sample_rate_hz`.
    pub slew_rate_nm_per_s: f64,
}

impl DofConfig {
    /// The torque magnitude (N·m, before slew limiting) for a normalised force.
    pub fn torque_for(&self, force_norm: f64) -> f64 {
        let f = if force_norm.is_finite() {
            force_norm.max(0.0)
        } else {
            0.0
        };
        if f < self.deadband {
            return 0.0;
        }
        (self.gain * f * self.max_torque_nm).min(self.saturation * self.max_torque_nm)
    }

    fn validate(&self, dof: &str) -> Result<(), ControlError> {
        let field = |name: &str| format!("{dof}.{name}");
        check(
            &field("max_torque_nm"),
            self.max_torque_nm,
            |v| v > 0.0,
            "a finite torque > 0 N·m",
        )?;
        check(
            &field("gain"),
            self.gain,
            |v| v >= 0.0,
            "a finite gain >= 0",
        )?;
        check(
            &field("deadband"),
            self.deadband,
            |v| (0.0..1.0).contains(&v),
            "a normalised force in [0, 1)",
        )?;
        check(
            &field("saturation"),
            self.saturation,
            |v| v > 0.0 && v <= 1.0,
            "a fraction of the maximum torque in (0, 1]",
        )?;
        check(
            &field("slew_rate_nm_per_s"),
            self.slew_rate_nm_per_s,
            |v| v > 0.0,
            "a finite rate > 0 N·m/s",
        )
    }
}

impl Default for DofConfig {
    fn default() -> Self {
        Self {
            max_torque_nm: 2.0,
            gain: 0.5,
            deadband: 0.05,
            saturation: 0.8,
            slew_rate_nm_per_s: 10.0,
        }
    }
}

fn check(
    field: &str,
    v: f64,
    ok: impl Fn(f64) -> bool,
    expected: &str,
) -> Result<(), ControlError> {
    if v.is_finite() && ok(v) {
        Ok(())
    } else {
        Err(ControlError::Invalid {
            field: field.to_string(),
            value: v.to_string(),
            expected: expected.to_string(),
        })
    }
}

/// Post-processing of the per-sample gesture predictions.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PostConfig {
    /// M: the number of most recent predictions the majority vote is taken over, samples (>= 1).
    pub vote_window: usize,
    /// The majority gesture's share of the M-sample window (count / M, in `(0, 1]`) below which
    /// the vote is rejected, which means "no movement". Slots not yet filled after a start or
    /// reset count as non-votes, so no command is given before the window has filled enough.
    pub min_vote_share: f64,
    /// The model's own confidence (e.g. the KNN neighbour share, in `[0, 1]`) below which a
    /// single prediction enters the window as a rejection instead of a vote. 0 disables it.
    #[serde(default)]
    pub min_model_share: f64,
    /// Samples (>= 1) a new voted gesture (or a rejection) must persist, consecutively, before the
    /// actuator switches to it. 1 switches at once; 2 or more means one stray sample never
    /// switches. A switch of DoF ramps the old DoF's torque to zero under its slew limit first.
    pub hysteresis: usize,
}

impl Default for PostConfig {
    fn default() -> Self {
        Self {
            vote_window: 15,
            min_vote_share: 0.6,
            min_model_share: 0.0,
            hysteresis: 5,
        }
    }
}

/// What the gestures command: gesture -> (DoF, direction), or no command.
///
/// The default is the paper's three degrees of freedom (section 2.1): flexion is the positive
/// direction of flexion/extension, radial deviation the positive direction of radial/ulnar
/// deviation, hand close the positive direction of grasp; rest ([`Gesture::Neutral`]) never
/// commands anything, and validation refuses a map that would make it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GestureMap {
    map: [Option<(Dof, Direction)>; 7],
}

impl Default for GestureMap {
    fn default() -> Self {
        Self::paper()
    }
}

impl GestureMap {
    /// The paper's mapping (see the type docs).
    pub fn paper() -> Self {
        use Direction::*;
        use Dof::*;
        let mut map = [None; 7];
        map[Gesture::WristFlexion as usize] = Some((FlexionExtension, Positive));
        map[Gesture::WristExtension as usize] = Some((FlexionExtension, Negative));
        map[Gesture::RadialDeviation as usize] = Some((RadialUlnar, Positive));
        map[Gesture::UlnarDeviation as usize] = Some((RadialUlnar, Negative));
        map[Gesture::HandClose as usize] = Some((Grasp, Positive));
        map[Gesture::HandOpen as usize] = Some((Grasp, Negative));
        Self { map }
    }

    /// What `g` commands.
    pub fn get(&self, g: Gesture) -> Option<(Dof, Direction)> {
        self.map[g as usize]
    }

    /// Changes what `g` commands. Refuses to map [`Gesture::Neutral`] to a DoF.
    pub fn set(&mut self, g: Gesture, to: Option<(Dof, Direction)>) -> Result<(), ControlError> {
        if g == Gesture::Neutral && to.is_some() {
            return Err(ControlError::Invalid {
                field: "mapping.neutral".into(),
                value: format_entry(to),
                expected: "\"none\": rest never commands a movement".into(),
            });
        }
        self.map[g as usize] = to;
        Ok(())
    }

    /// Parses one map entry: `"none"` or `"<dof><sign>"`, e.g. `"flexion_extension+"`.
    pub fn parse_entry(s: &str) -> Option<Option<(Dof, Direction)>> {
        let s = s.trim();
        if s.eq_ignore_ascii_case("none") {
            return Some(None);
        }
        let (name, dir) = if let Some(n) = s.strip_suffix('+') {
            (n, Direction::Positive)
        } else if let Some(n) = s.strip_suffix('-') {
            (n, Direction::Negative)
        } else {
            return None;
        };
        let dof = Dof::ALL.into_iter().find(|d| d.name() == name.trim())?;
        Some(Some((dof, dir)))
    }
}

fn format_entry(e: Option<(Dof, Direction)>) -> String {
    match e {
        None => "none".into(),
        Some((d, Direction::Positive)) => format!("{}+", d.name()),
        Some((d, Direction::Negative)) => format!("{}-", d.name()),
    }
}

/// The whole controller configuration. Load it with [`ControllerConfig::load`] or
/// [`ControllerConfig::from_toml_str`]; both validate. `crates/control/controller.example.toml`
/// shows the layout with every field.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerConfig {
    /// The EMG sample rate, Hz (> 0): the controller is stepped once per sample, and the slew
    /// limit per step is `slew_rate_nm_per_s / sample_rate_hz`. The Myo Armband streams at
    /// 200 Hz (paper, section 2.2).
    pub sample_rate_hz: f64,
    /// Watchdog period, milliseconds: with no sample for longer than this while active, the
    /// torque goes to zero and the controller faults with [`crate::FaultReason::Stalled`].
    /// Must exceed one sample period.
    pub watchdog_ms: f64,
    /// Vote, rejection and hysteresis settings.
    pub post: PostConfig,
    /// Wrist flexion/extension actuator.
    pub flexion_extension: DofConfig,
    /// Radial/ulnar deviation actuator.
    pub radial_ulnar: DofConfig,
    /// Grasp actuator.
    pub grasp: DofConfig,
    /// Gesture -> (DoF, direction).
    pub mapping: GestureMap,
}

impl Default for ControllerConfig {
    /// The same values as `controller.example.toml`.
    fn default() -> Self {
        Self {
            sample_rate_hz: 200.0,
            watchdog_ms: 100.0,
            post: PostConfig::default(),
            flexion_extension: DofConfig::default(),
            radial_ulnar: DofConfig::default(),
            grasp: DofConfig {
                max_torque_nm: 1.0,
                ..DofConfig::default()
            },
            mapping: GestureMap::paper(),
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawConfig {
    sample_rate_hz: f64,
    watchdog_ms: f64,
    post_processing: PostConfig,
    flexion_extension: DofConfig,
    radial_ulnar: DofConfig,
    grasp: DofConfig,
    #[serde(default)]
    mapping: BTreeMap<String, String>,
}

impl ControllerConfig {
    /// The settings of one DoF.
    pub fn dof(&self, d: Dof) -> &DofConfig {
        match d {
            Dof::FlexionExtension => &self.flexion_extension,
            Dof::RadialUlnar => &self.radial_ulnar,
            Dof::Grasp => &self.grasp,
        }
    }

    /// Reads and validates a TOML file.
    pub fn load(path: &Path) -> Result<Self, ControlError> {
        let text = std::fs::read_to_string(path).map_err(|e| ControlError::Io {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// Parses and validates TOML text; `origin` names it in errors (a path or `"<string>"`).
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ControlError> {
        let raw: RawConfig = toml::from_str(text).map_err(|e| ControlError::Toml {
            origin: origin.to_string(),
            message: e.to_string(),
        })?;
        let mut mapping = GestureMap::paper();
        for (k, v) in &raw.mapping {
            let g: Gesture = k.parse().map_err(|_| ControlError::Invalid {
                field: format!("mapping.{k}"),
                value: k.clone(),
                expected: "a gesture name (neutral, wrist_flexion, wrist_extension, \
                           radial_deviation, ulnar_deviation, hand_close, hand_open)"
                    .into(),
            })?;
            let e = GestureMap::parse_entry(v).ok_or_else(|| ControlError::Invalid {
                field: format!("mapping.{k}"),
                value: v.clone(),
                expected: "\"none\" or a DoF name followed by + or -, e.g. \
                           \"flexion_extension+\", \"radial_ulnar-\", \"grasp+\""
                    .into(),
            })?;
            mapping.set(g, e)?;
        }
        let cfg = Self {
            sample_rate_hz: raw.sample_rate_hz,
            watchdog_ms: raw.watchdog_ms,
            post: raw.post_processing,
            flexion_extension: raw.flexion_extension,
            radial_ulnar: raw.radial_ulnar,
            grasp: raw.grasp,
            mapping,
        };
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks every field's range; the error names the first offending field.
    pub fn validate(&self) -> Result<(), ControlError> {
        check(
            "sample_rate_hz",
            self.sample_rate_hz,
            |v| v > 0.0,
            "a finite rate > 0 Hz",
        )?;
        let period_ms = 1000.0 / self.sample_rate_hz;
        check(
            "watchdog_ms",
            self.watchdog_ms,
            |v| v > period_ms,
            "a period in ms longer than one sample period (1000 / sample_rate_hz)",
        )?;
        let p = &self.post;
        if p.vote_window == 0 || p.vote_window > u16::MAX as usize {
            return Err(ControlError::Invalid {
                field: "post_processing.vote_window".into(),
                value: p.vote_window.to_string(),
                expected: "a window of 1..=65535 samples".into(),
            });
        }
        check(
            "post_processing.min_vote_share",
            p.min_vote_share,
            |v| v > 0.0 && v <= 1.0,
            "a share in (0, 1]",
        )?;
        check(
            "post_processing.min_model_share",
            p.min_model_share,
            |v| (0.0..=1.0).contains(&v),
            "a share in [0, 1]",
        )?;
        if p.hysteresis == 0 {
            return Err(ControlError::Invalid {
                field: "post_processing.hysteresis".into(),
                value: "0".into(),
                expected: "at least 1 sample (1 = switch at once)".into(),
            });
        }
        self.flexion_extension.validate("flexion_extension")?;
        self.radial_ulnar.validate("radial_ulnar")?;
        self.grasp.validate("grasp")?;
        if self.mapping.get(Gesture::Neutral).is_some() {
            return Err(ControlError::Invalid {
                field: "mapping.neutral".into(),
                value: format_entry(self.mapping.get(Gesture::Neutral)),
                expected: "\"none\": rest never commands a movement".into(),
            });
        }
        Ok(())
    }
}
