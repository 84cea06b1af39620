//! Training one model on a whole selection, and per-sample prediction with it.

use crate::chain::OnlineChain;
use crate::config::ChainConfig;
use crate::dataset::{CalibrationSource, Selection, StudyData, calibrate_columns};
use crate::error::PipelineError;
use crate::model::{Fitted, Model, Target, Task, TrainingSummary};
use crate::steps;
use crate::study::{self, SchemeSpec, StudyOptions};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use wristemg_core::{Dataset, EmgUnit, Gesture, Recording};
use wristemg_learn::CvScheme;

/// Training settings beyond the chain's.
#[derive(Debug, Clone)]
pub struct TrainOptions {
    /// GR or FE.
    pub task: Task,
    /// Channels to use (0-based); `None` = the mRMR top `top`.
    pub channels: Option<Vec<usize>>,
    /// How many mRMR channels when `channels` is `None` (default 3, as the paper settles on).
    pub top: usize,
    /// Cross-validate the same settings on the same data and store the result in the model.
    pub cv: Option<SchemeSpec>,
    /// The data's path, for the summary.
    pub data_path: String,
}

/// Pooled normalisation constants for a model: one subject's own, or, over several
/// subjects, the percentile of all their calibration (or training) envelopes together
/// (each subject's values as [`StudyData::scales`] takes them).
fn model_scales(cfg: &ChainConfig, data: &StudyData) -> Result<(Vec<f64>, String), PipelineError> {
    let subjects = data.subjects();
    let all: Vec<usize> = (0..data.instances.len()).collect();
    if subjects.len() == 1 {
        let (s, src) = data.scales(cfg, &subjects[0], &all)?;
        return Ok((s, src.to_string()));
    }
    let c = data.channels;
    let mut cols: Vec<Vec<f64>> = vec![Vec::new(); c];
    let mut src = "training data of all subjects";
    for s in &subjects {
        let Some(cal) = data.calibration(cfg, s, &all)? else {
            return Ok((data.scales(cfg, s, &all)?.0, "none".into()));
        };
        if cal.source == CalibrationSource::Mvc {
            src = "mvc recordings of all subjects";
        }
        for (col, v) in cols.iter_mut().zip(cal.values) {
            col.extend(v);
        }
    }
    let scales = calibrate_columns(cols, cfg, "all subjects")?;
    Ok((scales, src.into()))
}

/// The one EMG unit of the recordings a model is trained on (instances and calibration);
/// recordings of different units are refused, naming one of each.
fn training_unit(ds: &Dataset, data: &StudyData) -> Result<EmgUnit, PipelineError> {
    let mut used = data
        .preps
        .iter()
        .chain(data.mvc.values().flatten())
        .filter_map(|p| ds.recordings.get(p.index));
    let Some(first) = used.next() else {
        return Ok(EmgUnit::Unknown);
    };
    let unit = first.meta.emg_unit;
    if let Some(other) = used.find(|r| r.meta.emg_unit != unit) {
        return Err(PipelineError::Data(format!(
            "{} has EMG in unit '{}' but {} in '{}': a model is trained on recordings of one \
             unit (select recordings of one unit, or convert them)",
            first.meta.source.display(),
            unit,
            other.meta.source.display(),
            other.meta.emg_unit
        )));
    }
    Ok(unit)
}

/// Trains one model on every instance of the selection.
pub fn train(
    cfg: &ChainConfig,
    ds: &Dataset,
    sel: &Selection,
    opts: &TrainOptions,
) -> Result<Model, PipelineError> {
    train_with_progress(cfg, ds, sel, opts, &study::NoProgress)
}

/// [`train()`], reporting the cross-validation's steps to `progress`
/// ([`study::run_study_with_progress`]).
pub fn train_with_progress(
    cfg: &ChainConfig,
    ds: &Dataset,
    sel: &Selection,
    opts: &TrainOptions,
    progress: &dyn study::Progress,
) -> Result<Model, PipelineError> {
    let sel = Selection {
        task: Some(opts.task),
        ..sel.clone()
    };
    cfg.validate()?;
    let data = StudyData::build(ds, cfg, &sel)?;
    let emg_unit = training_unit(ds, &data)?;
    let (scales, norm_src) = model_scales(cfg, &data)?;
    let map: BTreeMap<String, Vec<f64>> = data
        .subjects()
        .into_iter()
        .map(|s| (s, scales.clone()))
        .collect();
    let all: Vec<usize> = (0..data.instances.len()).collect();
    let (channels, choice) = match &opts.channels {
        Some(c) => {
            if let Some(&bad) = c.iter().find(|&&c| c >= data.channels) {
                return Err(PipelineError::Setting {
                    name: "channels",
                    value: (bad + 1).to_string(),
                    expected: format!("channels 1..{}", data.channels),
                });
            }
            (c.clone(), "given".to_string())
        }
        None => {
            let r = steps::rank(cfg, opts.task, &data, &all, &map)?;
            let k = opts.top.clamp(1, data.channels);
            (r.order[..k].to_vec(), format!("mrmr top {k}"))
        }
    };
    let x = steps::features(cfg, &data, &all, &channels, &map)?;
    let classes: Vec<u8>;
    let values: Vec<f64>;
    let target = match opts.task {
        Task::Gr => {
            classes = data.instances.iter().map(|i| i.class).collect();
            Target::Classes(&classes)
        }
        Task::Fe => {
            values = data.instances.iter().map(|i| i.force).collect();
            Target::Values(&values)
        }
    };
    let used_scales: Vec<f64> = channels.iter().map(|&c| scales[c]).collect();
    let mut fitted = Fitted::fit(cfg, channels.clone(), used_scales, x, target)?;
    if steps::has_rest(cfg) {
        // The rest levels follow the scales (StudyData::scales).
        fitted.offsets = channels
            .iter()
            .map(|&c| scales[data.channels + c])
            .collect();
    }
    let mut class_counts = BTreeMap::new();
    if opts.task == Task::Gr {
        for i in &data.instances {
            let name = Gesture::from_code(i.class).map_or("unknown", Gesture::name);
            *class_counts.entry(name.to_string()).or_insert(0) += 1;
        }
    }
    let mut tasks: Vec<String> = data.preps.iter().map(|p| p.task.to_string()).collect();
    tasks.sort();
    tasks.dedup();
    // The `tasks` scheme tests on tasks the model itself does not train on: its folds need
    // the test tasks' recordings too, so they get their own instances (the model's training
    // selection alone would leave every fold without a test instance).
    let cv_data;
    let cv_src = match &opts.cv {
        Some(SchemeSpec {
            scheme: CvScheme::Tasks { train, test },
            ..
        }) => {
            let mut both = train.clone();
            both.extend(test.iter().filter(|t| !train.contains(t)).cloned());
            cv_data = StudyData::build(
                ds,
                cfg,
                &Selection {
                    tasks: Some(both),
                    ..sel.clone()
                },
            )?;
            &cv_data
        }
        _ => &data,
    };
    let cv = match &opts.cv {
        Some(scheme) => {
            let r = study::run_study_with_progress(
                cfg,
                cv_src,
                &StudyOptions {
                    task: opts.task,
                    scheme: scheme.clone(),
                    counts: vec![],
                    fixed: vec![channels.clone()],
                    exhaustive: false,
                },
                progress,
            )?;
            Some(serde_json::json!({
                "cv": r.cv,
                "channels": channels.iter().map(|c| c + 1).collect::<Vec<_>>(),
                "mean": r.fixed.values().next(),
                "per_subject": r.per_subject.iter().map(|s| serde_json::json!({
                    "subject": s.subject,
                    "metric": s.by_set.values().next(),
                })).collect::<Vec<_>>(),
            }))
        }
        None => None,
    };
    let training = TrainingSummary {
        data: opts.data_path.clone(),
        subjects: data.subjects(),
        tasks,
        recordings: data.preps.len(),
        instances: data.instances.len(),
        class_counts,
        pca_components: fitted.pca.n_components(),
        channel_choice: choice,
        normalisation: norm_src,
    };
    let model = Model::new(
        opts.task,
        cfg.clone(),
        data.channels,
        data.rate_hz,
        emg_unit,
        fitted,
        training,
        cv,
    );
    // What `Model::load` would refuse is not handed out either.
    model.check().map_err(|(field, reason)| {
        PipelineError::Data(format!(
            "the trained model fails its check: field {field}: {reason}"
        ))
    })?;
    Ok(model)
}

/// One output row of `wristemg predict`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PredictionRow {
    /// Index of the input sample (at the recording's own rate).
    pub sample: usize,
    /// Its time, s.
    pub t_s: f64,
    /// GR: the gesture.
    pub gesture: Option<String>,
    /// GR: its vote share.
    pub share: Option<f64>,
    /// FE: the force estimate after the causal 1 Hz low-pass.
    pub force: Option<f64>,
    /// FE: the tree's raw output.
    pub force_raw: Option<f64>,
    /// FE: the recording's own measured force at that sample, normalised as the training
    /// targets are (minus the recording's minimum, over its 95th percentile, at the chain's
    /// rate), so that it compares with `force`. `None` without a force channel or when the
    /// recording holds no force (95th percentile at its minimum).
    pub force_measured: Option<f64>,
    /// The recording's own gesture label at that sample, if any.
    pub label: Option<String>,
}

/// Runs a model over a recording sample by sample, exactly as the real-time engine does.
pub fn predict_recording(
    model: &Model,
    rec: &Recording,
) -> Result<Vec<PredictionRow>, PipelineError> {
    model.check_recording(rec)?;
    let src = rec.meta.source.display().to_string();
    let mut chain =
        OnlineChain::new(model.clone(), rec.rate_hz, rec.channels()).map_err(|e| match e {
            crate::ChainError::Mismatch { reason, .. } => {
                PipelineError::Mismatch { path: src, reason }
            }
            other => PipelineError::Data(format!("recording {src}: {other}")),
        })?;
    let factor =
        crate::prepare::decimation_factor(rec.rate_hz, model.config.preprocess.target_rate_hz);
    let measured = match (model.task, rec.primary_force()) {
        (Task::Fe, Some(f)) => {
            let kept: Vec<f64> = f.values.iter().step_by(factor).copied().collect();
            crate::dataset::normalise_force(&kept, &rec.meta.source.display().to_string()).ok()
        }
        _ => None,
    };
    let mut out = Vec::new();
    for (i, frame) in rec.emg.rows().enumerate() {
        if let Some(bad) = frame.iter().position(|v| !v.is_finite()) {
            return Err(PipelineError::Data(format!(
                "{}: sample {i} channel {} is not finite",
                rec.meta.source.display(),
                bad + 1
            )));
        }
        let e = chain.push(frame);
        if let Some(f) = e.fault {
            return Err(PipelineError::Data(format!(
                "{}: sample {i}: the {f} check of {} failed (a non-finite or out-of-range \
                 value at that stage of the chain)",
                rec.meta.source.display(),
                model.name()
            )));
        }
        if !e.ready {
            continue;
        }
        let t_s = rec.time_s.as_ref().map_or(i as f64 / rec.rate_hz, |t| t[i]);
        out.push(PredictionRow {
            sample: i,
            t_s,
            gesture: e.class.map(|c| {
                Gesture::from_code(c).map_or_else(|| c.to_string(), |g| g.name().to_string())
            }),
            share: e.class.map(|_| e.share),
            force: e.force,
            force_raw: e.force_raw,
            force_measured: measured.as_ref().and_then(|m| m.get(i / factor).copied()),
            label: rec.gesture_at(i).map(|g| g.name().to_string()),
        });
    }
    Ok(out)
}
