//! Which recordings and samples enter a study or a training run, and their normalisation.

use crate::config::{ChainConfig, NormSource};
use crate::error::PipelineError;
use crate::model::Task;
use crate::prepare::{Prepared, prepare};
use rayon::prelude::*;
use std::collections::BTreeMap;
use wristemg_core::{Dataset, Gesture};
use wristemg_dsp::percentile_in_place;
use wristemg_learn::InstanceInfo;

/// What to take from a data set.
#[derive(Debug, Clone, Default)]
pub struct Selection {
    /// GR or FE.
    pub task: Option<Task>,
    /// Keep every gesture class (the Myo data set's hand open too); by default only the
    /// paper's five gestures and rest.
    pub all_gestures: bool,
    /// Keep every S-th instance (features are still computed on the full stream). `None`:
    /// 2 for 200 Hz Myo data-set recordings (as the reference), 1 otherwise.
    pub instance_stride: Option<usize>,
    /// Only these subjects: names or glob patterns (`Male*`), matched case-sensitively;
    /// each must match a subject of the data set ([`Selection::recordings`]).
    pub subjects: Option<Vec<String>>,
    /// Only these tasks (union of train and test tasks for the `tasks` scheme).
    pub tasks: Option<Vec<String>>,
    /// Only these sessions: names or glob patterns, each must match a session of the data set.
    pub sessions: Option<Vec<String>>,
    /// Leave out the recordings that one of these names or glob patterns matches: a pattern
    /// matches a recording when it matches its subject, its file name or its path. Each
    /// pattern must match at least one recording.
    pub exclude: Vec<String>,
}

/// Glob patterns compiled from a selection list; `field` names the list in errors.
fn patterns(field: &'static str, list: &[String]) -> Result<Vec<glob::Pattern>, PipelineError> {
    list.iter()
        .map(|p| {
            glob::Pattern::new(p).map_err(|e| PipelineError::Selection {
                field,
                reason: format!("'{p}' is not a valid name or glob pattern ({e})"),
            })
        })
        .collect()
}

/// `names` joined for a message, at most 30 of them (then how many more).
fn listing(names: &[&str]) -> String {
    const SHOWN: usize = 30;
    let mut s = names
        .iter()
        .take(SHOWN)
        .copied()
        .collect::<Vec<_>>()
        .join(", ");
    if names.len() > SHOWN {
        s += &format!(", ... ({} in all)", names.len());
    }
    s
}

/// Checks that every pattern of `list` matches one of `known` (sorted, distinct): the error
/// names the first that does not, suggests a name differing only in case, and lists `known`.
fn check_known(
    field: &'static str,
    what: &str,
    list: &[String],
    pats: &[glob::Pattern],
    known: &[&str],
) -> Result<(), PipelineError> {
    for (text, pat) in list.iter().zip(pats) {
        if known.iter().any(|k| pat.matches(k)) {
            continue;
        }
        let nocase = glob::MatchOptions {
            case_sensitive: false,
            ..glob::MatchOptions::new()
        };
        let near: Vec<&str> = known
            .iter()
            .copied()
            .filter(|k| pat.matches_with(k, nocase))
            .collect();
        let hint = if near.is_empty() {
            String::new()
        } else {
            format!(
                " (names are case-sensitive: did you mean {}?)",
                near.iter()
                    .map(|n| format!("'{n}'"))
                    .collect::<Vec<_>>()
                    .join(" or ")
            )
        };
        let exists = if known.is_empty() {
            format!("the data set has no {what} names")
        } else {
            format!("the data set's {what}s are {}", listing(known))
        };
        return Err(PipelineError::Selection {
            field,
            reason: format!("no {what} '{text}' in the data set{hint}; {exists}"),
        });
    }
    Ok(())
}

impl Selection {
    /// Indices of the recordings of `ds` that the name filters keep (`subjects`, `sessions`,
    /// `exclude`; not the task or label filters, which depend on the study), in order.
    ///
    /// A subject or session pattern that matches nothing, an exclusion that matches no
    /// recording, or a malformed pattern is a [`PipelineError::Selection`] naming it and
    /// listing what the data set holds.
    ///
    /// ```
    /// use wristemg_core::{Dataset, Meta, Recording, Signals};
    /// use wristemg_pipeline::{PipelineError, Selection};
    /// let mut ds = Dataset::default();
    /// for s in ["P1", "P2"] {
    ///     let meta = Meta { subject: s.into(), ..Meta::default() };
    ///     let emg = Signals::new(1, vec![0.0; 4]).unwrap();
    ///     ds.recordings.push(Recording::new(meta, 100.0, emg));
    /// }
    /// let sel = Selection { exclude: vec!["P1".into()], ..Selection::default() };
    /// assert_eq!(sel.recordings(&ds).unwrap(), vec![1]);
    /// let sel = Selection { subjects: Some(vec!["p1".into()]), ..Selection::default() };
    /// let e = sel.recordings(&ds).unwrap_err();
    /// assert!(matches!(e, PipelineError::Selection { field: "subjects", .. }));
    /// assert!(e.to_string().contains("did you mean 'P1'"), "{e}");
    /// ```
    pub fn recordings(&self, ds: &Dataset) -> Result<Vec<usize>, PipelineError> {
        let distinct = |f: fn(&wristemg_core::Recording) -> &str| {
            let mut v: Vec<&str> = ds.recordings.iter().map(f).collect();
            v.sort_unstable();
            v.dedup();
            v
        };
        let subjects = distinct(|r| r.meta.subject.as_str());
        let sessions: Vec<&str> = distinct(|r| r.meta.session.as_str())
            .into_iter()
            .filter(|s| !s.is_empty())
            .collect();
        let subject_pats = match &self.subjects {
            Some(l) => {
                let p = patterns("subjects", l)?;
                check_known("subjects", "subject", l, &p, &subjects)?;
                Some(p)
            }
            None => None,
        };
        let session_pats = match &self.sessions {
            Some(l) => {
                let p = patterns("sessions", l)?;
                check_known("sessions", "session", l, &p, &sessions)?;
                Some(p)
            }
            None => None,
        };
        let exclude = patterns("exclude", &self.exclude)?;
        let excludes = |p: &glob::Pattern, r: &wristemg_core::Recording| {
            let src = &r.meta.source;
            p.matches(&r.meta.subject)
                || src
                    .file_name()
                    .is_some_and(|n| p.matches(&n.to_string_lossy()))
                || p.matches_path(src)
        };
        for (text, p) in self.exclude.iter().zip(&exclude) {
            if !ds.recordings.iter().any(|r| excludes(p, r)) {
                return Err(PipelineError::Selection {
                    field: "exclude",
                    reason: format!(
                        "'{text}' matches no recording (by subject, file name or path); the \
                         data set's subjects are {}",
                        listing(&subjects)
                    ),
                });
            }
        }
        let any = |pats: &Option<Vec<glob::Pattern>>, v: &str| {
            pats.as_ref().is_none_or(|l| l.iter().any(|p| p.matches(v)))
        };
        Ok(ds
            .recordings
            .iter()
            .enumerate()
            .filter(|(_, r)| {
                any(&subject_pats, &r.meta.subject)
                    && any(&session_pats, &r.meta.session)
                    && !exclude.iter().any(|p| excludes(p, r))
            })
            .map(|(i, _)| i)
            .collect())
    }

    /// The data set with only the recordings [`Selection::recordings`] keeps (`inspect`).
    pub fn apply(&self, mut ds: Dataset) -> Result<Dataset, PipelineError> {
        let keep = self.recordings(&ds)?;
        let mut i = 0;
        ds.recordings.retain(|_| {
            let k = keep.binary_search(&i).is_ok();
            i += 1;
            k
        });
        Ok(ds)
    }
}

/// One instance: a window's last sample in one prepared recording.
#[derive(Debug, Clone)]
pub struct Instance {
    /// Index into [`Prepared`] list of the [`StudyData`].
    pub prep: usize,
    /// Sample index at the chain's rate.
    pub pos: usize,
    /// Class code (GR).
    pub class: u8,
    /// Normalised force (FE): minus the recording's minimum, divided by the 95th percentile
    /// of that.
    pub force: f64,
}

/// Prepared recordings and their instances.
#[derive(Debug, Clone)]
pub struct StudyData {
    /// Recordings that provide instances, prepared.
    pub preps: Vec<Prepared>,
    /// Calibration-only recordings (MVC), prepared, by subject.
    pub mvc: BTreeMap<String, Vec<Prepared>>,
    /// Every instance, ordered by recording then position. Their descriptors for the CV
    /// schemes come from [`StudyData::info`] (made when asked for: a copy held for every
    /// instance was a tenth of a study's peak memory on the pilot data).
    pub instances: Vec<Instance>,
    /// Channels of the recordings.
    pub channels: usize,
    /// Nominal rate of the recordings, Hz.
    pub rate_hz: f64,
    /// The instance stride used (of the first recording, when they differ: see `strides`).
    pub stride: usize,
    /// The instance stride of each prepared recording: the selection's, or by default 2
    /// for the Myo data set's 200 Hz files and 1 for the others (which differ only when a
    /// study merges two data sets, as the transfer scheme does).
    pub strides: Vec<usize>,
    /// The feature window, samples at the chain's rate (an instance at `pos` reads the
    /// samples `pos + 1 - window ..= pos`).
    pub window: usize,
}

fn is_mvc(task: &str) -> bool {
    task.to_ascii_lowercase().starts_with("mvc")
}

/// Normalises a force series: minus its minimum, divided by the 95th percentile of that
/// (the paper's "subtracting the minimum value and dividing by the 95% percentile").
pub fn normalise_force(f: &[f64], what: &str) -> Result<Vec<f64>, PipelineError> {
    let min = f.iter().copied().fold(f64::INFINITY, f64::min);
    let shifted: Vec<f64> = f.iter().map(|v| v - min).collect();
    let mut tmp = shifted.clone();
    let p95 = percentile_in_place(&mut tmp, 95.0).map_err(|e| PipelineError::dsp(what, e))?;
    if !(p95 > 0.0 && p95.is_finite()) {
        return Err(PipelineError::Data(format!(
            "{what}: the force's 95th percentile above its minimum is {p95}: no force was exerted"
        )));
    }
    Ok(shifted.into_iter().map(|v| v / p95).collect())
}

impl StudyData {
    /// Prepares the selected recordings of a data set.
    pub fn build(ds: &Dataset, cfg: &ChainConfig, sel: &Selection) -> Result<Self, PipelineError> {
        let task = sel.task.unwrap_or(Task::Gr);
        if ds.recordings.is_empty() {
            return Err(PipelineError::Data("the data set has no recordings".into()));
        }
        let channels = ds.recordings[0].channels();
        if let Some(r) = ds.recordings.iter().find(|r| r.channels() != channels) {
            return Err(PipelineError::Data(format!(
                "{} has {} channels, {} has {channels}",
                r.meta.source.display(),
                r.channels(),
                ds.recordings[0].meta.source.display()
            )));
        }
        let kept = sel.recordings(ds)?;
        if kept.is_empty() {
            return Err(PipelineError::Data(format!(
                "the selection (subjects, sessions, exclusions) leaves none of the {} recordings",
                ds.recordings.len()
            )));
        }
        let mut use_idx = Vec::new();
        let mut mvc_idx = Vec::new();
        for &i in &kept {
            let r = &ds.recordings[i];
            let mvc = is_mvc(&r.meta.task);
            if mvc && task == Task::Gr && cfg.preprocess.norm_source != NormSource::Train {
                mvc_idx.push(i);
                continue;
            }
            if mvc && task == Task::Fe && r.primary_force().is_none() {
                mvc_idx.push(i);
                continue;
            }
            if let Some(t) = &sel.tasks
                && !t.iter().any(|x| x == &r.meta.task)
            {
                continue;
            }
            match task {
                Task::Gr if r.labels.gesture.is_none() => continue,
                Task::Fe if r.primary_force().is_none() => continue,
                _ => {}
            }
            use_idx.push(i);
        }
        if use_idx.is_empty() {
            return Err(PipelineError::Data(match task {
                Task::Gr => "no recording with gesture labels was selected".into(),
                Task::Fe => {
                    "no recording with a force channel was selected (FE needs force)".into()
                }
            }));
        }
        let pre = &cfg.preprocess;
        let preps: Vec<Prepared> = use_idx
            .par_iter()
            .map(|&i| prepare(i, &ds.recordings[i], pre))
            .collect::<Result<_, _>>()?;
        let mut mvc: BTreeMap<String, Vec<Prepared>> = BTreeMap::new();
        for &i in &mvc_idx {
            let p = prepare(i, &ds.recordings[i], pre)?;
            mvc.entry(p.subject.to_string()).or_default().push(p);
        }
        let rate_hz = ds.recordings[use_idx[0]].rate_hz;
        let default_stride = |p: &Prepared| {
            if ds.recordings[p.index].meta.format == "myo-dat" {
                2
            } else {
                1
            }
        };
        let strides: Vec<usize> = preps
            .iter()
            .map(|p| sel.instance_stride.unwrap_or_else(|| default_stride(p)))
            .collect();
        let stride = strides[0];
        if stride == 0 {
            return Err(PipelineError::Setting {
                name: "instance_stride",
                value: "0".into(),
                expected: "1 or more".into(),
            });
        }
        let first = cfg.features.window.saturating_sub(1);
        let mut instances = Vec::new();
        for (pi, p) in preps.iter().enumerate() {
            let force = match (task, &p.force) {
                (Task::Fe, Some(f)) => Some(normalise_force(
                    f,
                    &ds.recordings[p.index].meta.source.display().to_string(),
                )?),
                _ => None,
            };
            for pos in (first..p.len()).step_by(strides[pi]) {
                let class = match task {
                    Task::Gr => match p.gesture[pos] {
                        Some(c) if sel.all_gestures || c <= Gesture::HandClose.code() => c,
                        _ => continue,
                    },
                    Task::Fe => p.gesture[pos].unwrap_or(0),
                };
                instances.push(Instance {
                    prep: pi,
                    pos,
                    class,
                    force: force.as_ref().map_or(0.0, |f| f[pos]),
                });
            }
        }
        if instances.is_empty() {
            return Err(PipelineError::Data(format!(
                "no instance: recordings shorter than the {}-sample window, or no usable label",
                cfg.features.window
            )));
        }
        // Cut to the instances: their count is not known ahead, and growing by doubling left
        // up to half the buffer unused for the whole study (0.9 MB of its peak on the pilot
        // data, docs/PERFORMANCE.md). A refused cut keeps the buffer as it is.
        let _ = wristemg_core::alloc::try_shrink(&mut instances);
        Ok(Self {
            preps,
            mvc,
            instances,
            channels,
            rate_hz,
            stride,
            strides,
            window: cfg.features.window,
        })
    }

    /// The descriptors, for the CV schemes, of the instances `idx` (in their order): the
    /// recording (`group`), position, subject, session, cycle and task of each.
    ///
    /// # Panics
    /// If an index is past the instances.
    pub fn info(&self, idx: impl IntoIterator<Item = usize>) -> Vec<InstanceInfo> {
        idx.into_iter()
            .map(|i| {
                let inst = &self.instances[i];
                let p = &self.preps[inst.prep];
                InstanceInfo {
                    group: inst.prep,
                    pos: inst.pos,
                    subject: p.subject.clone(),
                    session: p.session.clone(),
                    cycle: p.cycle,
                    task: p.task.clone(),
                }
            })
            .collect()
    }

    /// The distinct subjects, sorted.
    pub fn subjects(&self) -> Vec<String> {
        let mut s: Vec<String> = self.preps.iter().map(|p| p.subject.to_string()).collect();
        s.sort();
        s.dedup();
        s
    }

    /// Per-channel normalisation constants of one subject, and where they came from.
    ///
    /// With MVC recordings (and `Auto` or `Mvc`): the 95th percentile of their concatenated
    /// envelopes. Otherwise of the envelope samples at the given training instances of the
    /// subject; when the subject has none (it is the left-out subject of `loso`), at all its
    /// instances, as a new user's own calibration would be. With `None`: all ones.
    ///
    /// With a rest level (`preprocess.rest_percentile` above 0) the vector holds 2 values
    /// per channel: first each channel's scale, the distance from its rest level to its
    /// `norm_percentile`, then each channel's rest level (`calibrate_columns`).
    pub fn scales(
        &self,
        cfg: &ChainConfig,
        subject: &str,
        train: &[usize],
    ) -> Result<(Vec<f64>, &'static str), PipelineError> {
        match self.calibration(cfg, subject, train)? {
            None => {
                let mut v = vec![1.0; self.channels];
                if cfg.preprocess.rest_percentile > 0.0 {
                    v.extend(std::iter::repeat_n(0.0, self.channels));
                }
                Ok((v, "none"))
            }
            Some(cal) => {
                let scales = calibrate_columns(cal.values, cfg, &format!("subject {subject}"))?;
                Ok((scales, cal.source.describe()))
            }
        }
    }

    /// The envelope values, per channel, that one subject's normalisation constants are
    /// the percentile of ([`StudyData::scales`]); `None` when the settings ask for no
    /// normalisation. Training pools these over subjects ([`crate::train()`]).
    pub(crate) fn calibration(
        &self,
        cfg: &ChainConfig,
        subject: &str,
        train: &[usize],
    ) -> Result<Option<Calibration>, PipelineError> {
        if cfg.preprocess.norm_source == NormSource::None {
            return Ok(None);
        }
        let mvc = self.mvc.get(subject).filter(|m| !m.is_empty());
        let use_mvc = matches!(
            cfg.preprocess.norm_source,
            NormSource::Auto | NormSource::Mvc
        ) && mvc.is_some();
        if cfg.preprocess.norm_source == NormSource::Mvc && mvc.is_none() {
            return Err(PipelineError::Data(format!(
                "subject {subject} has no MVC recording (task mvc*) to normalise with"
            )));
        }
        let mut cols: Vec<Vec<f64>> = vec![Vec::new(); self.channels];
        let source;
        if use_mvc {
            for p in mvc.into_iter().flatten() {
                for row in p.envelope.rows() {
                    for (col, &v) in cols.iter_mut().zip(row) {
                        col.push(v);
                    }
                }
            }
            source = CalibrationSource::Mvc;
        } else {
            let mut pick = |i: usize| {
                let inst = &self.instances[i];
                let row = self.preps[inst.prep].envelope.row(inst.pos);
                for (col, &v) in cols.iter_mut().zip(row) {
                    col.push(v);
                }
            };
            let mut any = false;
            for &i in train {
                if &*self.preps[self.instances[i].prep].subject == subject {
                    pick(i);
                    any = true;
                }
            }
            if !any {
                for i in 0..self.instances.len() {
                    if &*self.preps[self.instances[i].prep].subject == subject {
                        pick(i);
                    }
                }
                source = CalibrationSource::OwnLeftOut;
            } else {
                source = CalibrationSource::Training;
            }
        }
        Ok(Some(Calibration {
            values: cols,
            source,
        }))
    }
}

/// Where a subject's calibration values came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum CalibrationSource {
    /// Its MVC recordings.
    Mvc,
    /// The training instances.
    Training,
    /// All its instances (it had no training instance: the left-out subject).
    OwnLeftOut,
}

impl CalibrationSource {
    /// As the study and the model file report it.
    pub(crate) fn describe(self) -> &'static str {
        match self {
            CalibrationSource::Mvc => "mvc recordings",
            CalibrationSource::Training => "training data",
            CalibrationSource::OwnLeftOut => "the subject's own data (left out)",
        }
    }
}

/// One subject's calibration values, per channel, and their source.
#[derive(Debug, Clone)]
pub(crate) struct Calibration {
    /// Envelope values of each channel.
    pub values: Vec<Vec<f64>>,
    /// Where they came from.
    pub source: CalibrationSource,
}

/// The normalisation constants of calibration values (`cols[c]` per channel) under the
/// settings: the `norm_percentile` of each channel ([`column_scales`]); with a
/// `rest_percentile`, each channel's distance from that rest level to the `norm_percentile`,
/// followed by the rest levels (2 values per channel). A channel whose high percentile is
/// not above its rest level is refused: it is flat or disconnected.
pub(crate) fn calibrate_columns(
    cols: Vec<Vec<f64>>,
    cfg: &ChainConfig,
    who: &str,
) -> Result<Vec<f64>, PipelineError> {
    let rest = cfg.preprocess.rest_percentile;
    if rest <= 0.0 {
        return column_scales(cols, cfg.preprocess.norm_percentile, who);
    }
    let mut lows = Vec::with_capacity(cols.len());
    for (ch, col) in cols.iter().enumerate() {
        let mut tmp = col.clone();
        let lo = percentile_in_place(&mut tmp, rest)
            .map_err(|e| PipelineError::dsp(format!("{who} channel {}", ch + 1), e))?;
        lows.push(lo);
    }
    let mut highs = column_scales(cols, cfg.preprocess.norm_percentile, who)?;
    for (ch, (h, &lo)) in highs.iter_mut().zip(&lows).enumerate() {
        let d = *h - lo;
        if !(d > 0.0 && d.is_finite() && lo.is_finite()) {
            return Err(PipelineError::Data(format!(
                "{who}: channel {} has its {}th-percentile envelope ({h}) not above its rest \
                 level, the {rest}th percentile ({lo}): it is flat or disconnected",
                ch + 1,
                cfg.preprocess.norm_percentile
            )));
        }
        *h = d;
    }
    highs.extend(lows);
    Ok(highs)
}

/// The `q`th percentile of each channel's calibration values (`cols[c]`), refusing a zero or
/// non-finite constant: such a channel is flat or disconnected. `who` names the subject(s) in
/// the error.
pub(crate) fn column_scales(
    cols: Vec<Vec<f64>>,
    q: f64,
    who: &str,
) -> Result<Vec<f64>, PipelineError> {
    let mut scales = Vec::with_capacity(cols.len());
    for (ch, mut col) in cols.into_iter().enumerate() {
        let s = percentile_in_place(&mut col, q)
            .map_err(|e| PipelineError::dsp(format!("{who} channel {}", ch + 1), e))?;
        if !(s > 0.0 && s.is_finite()) {
            return Err(PipelineError::Data(format!(
                "{who}: channel {} has a {q}th-percentile envelope of {s}: it is flat or \
                 disconnected, and cannot be normalised",
                ch + 1
            )));
        }
        scales.push(s);
    }
    Ok(scales)
}
