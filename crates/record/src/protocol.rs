//! Recording protocols: what the participant does, step by step, and the labels each step's
//! samples get.
//!
//! A [`Protocol`] is a list of [`Task`]s (one recording file each, named after the task), each
//! a list of [`Step`]s with an instruction, a duration, the gesture and phase labels of its
//! samples, an optional vibration cue and what a simulated participant does (effort, grip
//! force). Built in: [`Protocol::paper`] and [`Protocol::pilot`]; any other comes from a TOML
//! file ([`Protocol::from_toml`], format in the crate README section of `wristemg record
//! --help` and below).
//!
//! ```toml
//! name = "short"
//! [[task]]
//! name = "wrist_flexion"          # file name part and Meta::task; [a-z0-9_-]
//! [[task.step]]
//! instruction = "Rest, hand relaxed on the table"
//! duration_s = 5.0                 # 0.1 ..= 600
//! gesture = "neutral"              # a gesture name (neutral, wrist_flexion, ...), optional
//! phase = "rest"                   # rest, hold, relax, step<N>; optional
//! cue = "short"                    # none (default), short, medium, long: vibration at the start
//! effort = 0.0                     # 0..=1 of maximal contraction (simulated participant)
//! force_n = 0.0                    # grip force target, N (shown; simulated participant)
//! ```

use serde::Deserialize;
use std::path::Path;
use wristemg_acquire::Vibration;
use wristemg_core::{Gesture, Phase};

/// Largest protocol file read, bytes.
pub const MAX_FILE_BYTES: u64 = 1 << 20;
/// Most tasks in a protocol.
pub const MAX_TASKS: usize = 200;
/// Most steps in a task.
pub const MAX_STEPS: usize = 1000;
/// Accepted step durations, s.
pub const DURATION_RANGE_S: (f64, f64) = (0.1, 600.0);

/// One step of a task.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// What to do, for the participant.
    pub instruction: String,
    /// How long, s.
    pub duration_s: f64,
    /// The gesture label of the step's samples.
    pub gesture: Option<Gesture>,
    /// The phase label of the step's samples.
    pub phase: Option<Phase>,
    /// Vibration at the step's start (with `--vibrate`).
    pub cue: Option<Vibration>,
    /// Effort of a simulated participant, 0..=1 of maximal contraction.
    pub effort: f64,
    /// Grip force target, N (shown to the participant; followed by a simulated one).
    pub force_n: Option<f64>,
}

/// One task: one recording file.
#[derive(Debug, Clone, PartialEq)]
pub struct Task {
    /// Name: `Meta::task` and part of the file name.
    pub name: String,
    /// The steps, in order.
    pub steps: Vec<Step>,
}

impl Task {
    /// Total duration, s.
    pub fn duration_s(&self) -> f64 {
        self.steps.iter().map(|s| s.duration_s).sum()
    }
}

/// A whole protocol.
#[derive(Debug, Clone, PartialEq)]
pub struct Protocol {
    /// Name (`paper`, `pilot`, or the file's).
    pub name: String,
    /// The tasks, in order.
    pub tasks: Vec<Task>,
}

/// Errors reading a protocol file: each names the file and what is wrong.
#[derive(Debug, thiserror::Error)]
pub enum ProtocolError {
    /// The file cannot be read.
    #[error("protocol file {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The error.
        #[source]
        source: std::io::Error,
    },
    /// The file's content is wrong.
    #[error("protocol file {path}: {message}")]
    Invalid {
        /// The file.
        path: String,
        /// What, with the line or field.
        message: String,
    },
}

fn step(instruction: &str, d: f64, g: Gesture, p: Phase, effort: f64) -> Step {
    Step {
        instruction: instruction.to_string(),
        duration_s: d,
        gesture: Some(g),
        phase: Some(p),
        cue: Some(Vibration::Short),
        effort,
        force_n: None,
    }
}

fn describe(g: Gesture) -> &'static str {
    match g {
        Gesture::Neutral => "rest",
        Gesture::RadialDeviation => "radial deviation (bend the wrist toward the thumb)",
        Gesture::WristFlexion => "wrist flexion (bend the palm toward the forearm)",
        Gesture::UlnarDeviation => "ulnar deviation (bend the wrist toward the little finger)",
        Gesture::WristExtension => "wrist extension (bend the back of the hand up)",
        Gesture::HandClose => "hand close (squeeze the dynamometer)",
        Gesture::HandOpen => "hand open",
    }
}

impl Protocol {
    /// Step length of the paper's protocol, s: the paper gives 5-6 s for every phase and
    /// force level (paper.md §2, "Data collection"); the middle is used.
    pub const PAPER_STEP_S: f64 = 5.5;

    /// The paper's protocol (Pitzalis et al., paper.md §2): for each of WF, WE, WRD, WUD and HC
    /// one recording of rest, hold at maximal contraction and relax (5-6 s each), then the
    /// hand-close step-force task from 0 to 100 N in 10 N increments (5-6 s each).
    pub fn paper() -> Protocol {
        let d = Self::PAPER_STEP_S;
        let mut tasks: Vec<Task> = [
            Gesture::WristFlexion,
            Gesture::WristExtension,
            Gesture::RadialDeviation,
            Gesture::UlnarDeviation,
            Gesture::HandClose,
        ]
        .into_iter()
        .map(|g| Task {
            name: g.name().to_string(),
            steps: vec![
                step(
                    "Rest: wrist relaxed on the table",
                    d,
                    Gesture::Neutral,
                    Phase::Rest,
                    0.0,
                ),
                Step {
                    force_n: Some(if g == Gesture::HandClose {
                        300.0
                    } else {
                        150.0
                    }),
                    ..step(
                        &format!("{} at MAXIMAL effort on the dynamometer, hold", describe(g)),
                        d,
                        g,
                        Phase::Hold,
                        1.0,
                    )
                },
                step("Relax", d, Gesture::Neutral, Phase::Relax, 0.0),
            ],
        })
        .collect();
        tasks.push(Task {
            name: "step_force".into(),
            steps: (0..=10u16)
                .map(|k| {
                    let n = 10 * k;
                    let g = if n == 0 {
                        Gesture::Neutral
                    } else {
                        Gesture::HandClose
                    };
                    Step {
                        force_n: Some(n as f64),
                        ..step(
                            &format!("Squeeze the dynamometer at {n} N"),
                            d,
                            g,
                            Phase::Step(n),
                            // The paper's levels stay at most about 1/3 of the maximum.
                            n as f64 / 300.0,
                        )
                    }
                })
                .collect(),
        });
        Protocol {
            name: "paper".into(),
            tasks,
        }
    }

    /// The pilot's protocol (shared/data/README.md, "wrist-effort-pilot"): `mvcflex` and
    /// `mvcext` (5 s relaxed, 5 s maximal press, 5 s relaxed), the static postures `neutral`,
    /// `flexion`, `extension` held about 10 s with a natural pushing effort, and `dynamic`
    /// (neutral, flexion, neutral, extension, neutral, 5 s each).
    pub fn pilot() -> Protocol {
        let mvc = |name: &str, g: Gesture, how: &str| Task {
            name: name.into(),
            steps: vec![
                step(
                    "Relax, arm horizontal",
                    5.0,
                    Gesture::Neutral,
                    Phase::Rest,
                    0.0,
                ),
                step(how, 5.0, g, Phase::Hold, 1.0),
                step("Relax", 5.0, Gesture::Neutral, Phase::Relax, 0.0),
            ],
        };
        let posture = |name: &str, g: Gesture, how: &str| Task {
            name: name.into(),
            steps: vec![step(
                how,
                10.0,
                g,
                if g == Gesture::Neutral {
                    Phase::Rest
                } else {
                    Phase::Hold
                },
                if g == Gesture::Neutral { 0.0 } else { 0.5 },
            )],
        };
        let flex = "Flexion: press the palm against the box";
        let ext = "Extension: press the back of the hand against the box";
        let neutral = "Neutral: hold the wrist straight, relaxed";
        Protocol {
            name: "pilot".into(),
            tasks: vec![
                mvc(
                    "mvcflex",
                    Gesture::WristFlexion,
                    "Press the palm against the box as hard as you can",
                ),
                mvc(
                    "mvcext",
                    Gesture::WristExtension,
                    "Press the back of the hand against the box as hard as you can",
                ),
                posture("neutral", Gesture::Neutral, neutral),
                posture("flexion", Gesture::WristFlexion, flex),
                posture("extension", Gesture::WristExtension, ext),
                Task {
                    name: "dynamic".into(),
                    steps: [
                        (Gesture::Neutral, neutral),
                        (Gesture::WristFlexion, flex),
                        (Gesture::Neutral, neutral),
                        (Gesture::WristExtension, ext),
                        (Gesture::Neutral, neutral),
                    ]
                    .into_iter()
                    .map(|(g, how)| {
                        let p = if g == Gesture::Neutral {
                            Phase::Rest
                        } else {
                            Phase::Hold
                        };
                        step(
                            how,
                            5.0,
                            g,
                            p,
                            if g == Gesture::Neutral { 0.0 } else { 0.5 },
                        )
                    })
                    .collect(),
                },
            ],
        }
    }

    /// `paper`, `pilot`, or a protocol file.
    pub fn resolve(spec: &str) -> Result<Protocol, ProtocolError> {
        match spec {
            "paper" => Ok(Self::paper()),
            "pilot" => Ok(Self::pilot()),
            path => Self::from_file(Path::new(path)),
        }
    }

    /// Reads a protocol file (TOML, format in the module documentation).
    pub fn from_file(path: &Path) -> Result<Protocol, ProtocolError> {
        let p = path.display().to_string();
        let io = |source| ProtocolError::Io {
            path: p.clone(),
            source,
        };
        let md = std::fs::metadata(path).map_err(io)?;
        if !md.is_file() {
            return Err(ProtocolError::Invalid {
                path: p,
                message: "not a regular file (expected a TOML protocol, or paper / pilot)".into(),
            });
        }
        if md.len() > MAX_FILE_BYTES {
            return Err(ProtocolError::Invalid {
                path: p,
                message: format!("{} bytes, at most {MAX_FILE_BYTES} accepted", md.len()),
            });
        }
        let text = std::fs::read_to_string(path).map_err(io)?;
        Self::from_toml(&text).map_err(|message| ProtocolError::Invalid { path: p, message })
    }

    /// Parses and checks a protocol's TOML text; the error names the line or field.
    pub fn from_toml(text: &str) -> Result<Protocol, String> {
        let f: FileProtocol = toml::from_str(text).map_err(|e| e.to_string())?;
        if f.task.is_empty() || f.task.len() > MAX_TASKS {
            return Err(format!(
                "{} [[task]] tables, expected 1..={MAX_TASKS}",
                f.task.len()
            ));
        }
        let mut tasks = Vec::with_capacity(f.task.len());
        for (ti, t) in f.task.into_iter().enumerate() {
            let at = format!("task {} ('{}')", ti + 1, t.name);
            if t.name.is_empty()
                || t.name.len() > 64
                || !t
                    .name
                    .bytes()
                    .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
            {
                return Err(format!(
                    "{at}: field 'name' must be 1..=64 characters of a-z, 0-9, _ and -"
                ));
            }
            if t.step.is_empty() || t.step.len() > MAX_STEPS {
                return Err(format!(
                    "{at}: {} [[task.step]] tables, expected 1..={MAX_STEPS}",
                    t.step.len()
                ));
            }
            let mut steps = Vec::with_capacity(t.step.len());
            for (si, s) in t.step.into_iter().enumerate() {
                let at = format!("{at}, step {}", si + 1);
                let (lo, hi) = DURATION_RANGE_S;
                if !(s.duration_s.is_finite() && (lo..=hi).contains(&s.duration_s)) {
                    return Err(format!(
                        "{at}: field 'duration_s' is {}, expected {lo}..={hi} s",
                        s.duration_s
                    ));
                }
                let gesture = s
                    .gesture
                    .map(|g| g.parse::<Gesture>())
                    .transpose()
                    .map_err(|e| format!("{at}: field 'gesture': {e}"))?;
                let phase = s
                    .phase
                    .map(|g| g.parse::<Phase>())
                    .transpose()
                    .map_err(|e| format!("{at}: field 'phase': {e}"))?;
                let cue = match s.cue.as_deref().unwrap_or("none") {
                    "none" => None,
                    "short" => Some(Vibration::Short),
                    "medium" => Some(Vibration::Medium),
                    "long" => Some(Vibration::Long),
                    other => {
                        return Err(format!(
                            "{at}: field 'cue' is '{other}', expected none, short, medium or long"
                        ));
                    }
                };
                let effort = s.effort.unwrap_or(0.0);
                if !(0.0..=1.0).contains(&effort) {
                    return Err(format!("{at}: field 'effort' is {effort}, expected 0..=1"));
                }
                if let Some(fz) = s.force_n {
                    if !(0.0..=1000.0).contains(&fz) {
                        return Err(format!(
                            "{at}: field 'force_n' is {fz}, expected 0..=1000 N"
                        ));
                    }
                }
                steps.push(Step {
                    instruction: s.instruction,
                    duration_s: s.duration_s,
                    gesture,
                    phase,
                    cue,
                    effort,
                    force_n: s.force_n,
                });
            }
            tasks.push(Task {
                name: t.name,
                steps,
            });
        }
        Ok(Protocol {
            name: f.name.unwrap_or_else(|| "file".into()),
            tasks,
        })
    }

    /// Total duration, s.
    pub fn duration_s(&self) -> f64 {
        self.tasks.iter().map(Task::duration_s).sum()
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FileProtocol {
    name: Option<String>,
    #[serde(default)]
    task: Vec<FileTask>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FileTask {
    name: String,
    #[serde(default)]
    step: Vec<FileStep>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FileStep {
    instruction: String,
    duration_s: f64,
    gesture: Option<String>,
    phase: Option<String>,
    cue: Option<String>,
    effort: Option<f64>,
    force_n: Option<f64>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_protocol_follows_the_paper() {
        let p = Protocol::paper();
        assert_eq!(p.tasks.len(), 6);
        for t in &p.tasks[..5] {
            let phases: Vec<_> = t.steps.iter().map(|s| s.phase).collect();
            assert_eq!(
                phases,
                [Some(Phase::Rest), Some(Phase::Hold), Some(Phase::Relax)]
            );
            assert_eq!(t.steps[0].gesture, Some(Gesture::Neutral));
        }
        assert_eq!(p.tasks[1].steps[1].gesture, Some(Gesture::WristExtension));
        let sf = &p.tasks[5];
        assert_eq!(sf.steps.len(), 11);
        assert_eq!(sf.steps[10].phase, Some(Phase::Step(100)));
        assert_eq!(sf.steps[3].force_n, Some(30.0));
        // 5 x 3 + 11 steps of 5.5 s.
        assert!((p.duration_s() - 26.0 * 5.5).abs() < 1e-9);
    }

    #[test]
    fn pilot_protocol_has_its_tasks() {
        let p = Protocol::pilot();
        let names: Vec<_> = p.tasks.iter().map(|t| t.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "mvcflex",
                "mvcext",
                "neutral",
                "flexion",
                "extension",
                "dynamic"
            ]
        );
        assert_eq!(p.tasks[5].duration_s(), 25.0);
        assert_eq!(p.tasks[5].steps[3].gesture, Some(Gesture::WristExtension));
    }

    #[test]
    fn a_protocol_file_is_read_and_bad_fields_are_named() {
        let ok = r#"
name = "two"
[[task]]
name = "grip"
[[task.step]]
instruction = "rest"
duration_s = 1.5
gesture = "neutral"
phase = "rest"
[[task.step]]
instruction = "squeeze"
duration_s = 2
gesture = "hc"
phase = "step40"
cue = "long"
force_n = 40
"#;
        let p = Protocol::from_toml(ok).unwrap();
        assert_eq!(p.tasks[0].steps[1].phase, Some(Phase::Step(40)));
        assert_eq!(p.tasks[0].steps[1].gesture, Some(Gesture::HandClose));
        assert_eq!(p.tasks[0].steps[1].cue, Some(Vibration::Long));
        assert_eq!(p.tasks[0].duration_s(), 3.5);
        let e = Protocol::from_toml(&ok.replace("duration_s = 2", "duration_s = 0")).unwrap_err();
        assert!(
            e.contains("task 1 ('grip'), step 2: field 'duration_s' is 0"),
            "{e}"
        );
        let e = Protocol::from_toml(&ok.replace("\"hc\"", "\"wave\"")).unwrap_err();
        assert!(e.contains("step 2: field 'gesture'"), "{e}");
        let e = Protocol::from_toml(&ok.replace("cue = \"long\"", "cue = \"loud\"")).unwrap_err();
        assert!(e.contains("field 'cue' is 'loud'"), "{e}");
        let e = Protocol::from_toml(&ok.replace("force_n = 40", "forse_n = 40")).unwrap_err();
        assert!(e.contains("forse_n") && e.contains("line"), "{e}");
        let e = Protocol::from_toml(&ok.replace("\"grip\"", "\"../x\"")).unwrap_err();
        assert!(e.contains("field 'name'"), "{e}");
    }
}
