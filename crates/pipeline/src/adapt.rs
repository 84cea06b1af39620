//! Models that a short per-user calibration adapts, and the calibration itself: the
//! deployable side of the calibrated `loso` scheme ([`crate::study::calibrated`]), with the
//! same steps and the same code.
//!
//! - [`train_adaptable`] trains as [`crate::train()`] does, then refits the model as the
//!   calibrated study does on its training subjects: each subject's channels aligned to the
//!   reference profile (with `align`), its features standardised with the statistics of
//!   its own calibration part (with `norm`), the LDA's statistics kept and the adaptation
//!   weight chosen on the subjects (with `adapt`). The model's [`Adaptation`] says what it
//!   carries.
//! - [`user_adaptation`] computes a wearer's [`UserAdaptation`] from calibration
//!   recordings (their first seconds, labelled gestures): the channel shift, the feature
//!   statistics and the class means in the model's PCA space. `wristemg calibrate` writes
//!   it into the calibration file, and [`wristemg_chain::calibration::Calibration::apply`]
//!   rewrites the model's channels, standardiser and LDA with it, so the per-sample chain
//!   runs unchanged.
//! - [`wearer_constants`] computes a wearer's normalisation constants from calibration
//!   recordings as training computes a subject's ([`crate::StudyData::scales`]): for the
//!   force pipelines (`preprocess.rest_percentile` above 0) the rest level of each channel
//!   and its distance to the high percentile. `wristemg calibrate` writes them;
//!   [`predict_with_constants`] is the offline force estimate with them, the study's way.

use crate::config::{ChainConfig, Classifier, NormSource, PreprocessConfig};
use crate::dataset::{Selection, StudyData};
use crate::error::PipelineError;
use crate::model::{Adaptation, Fitted, Model, ModelHead, Target, Task};
use crate::study::calibrated::{
    AdaptWeight, UserCalibration, best_shift, calibration_split, class_means, inner_weight,
    pick_rows, profile, reference_profile, renormalise_training, shifted_rows, subject_of,
};
use crate::study::{self, FeatureCache};
use crate::train::TrainOptions;
use std::collections::BTreeMap;
use wristemg_chain::calibration::{ClassMean, UserAdaptation};
use wristemg_core::{Dataset, Gesture, Recording};
use wristemg_learn::Standardiser;

fn ones(data: &StudyData) -> BTreeMap<String, Vec<f64>> {
    data.subjects()
        .into_iter()
        .map(|s| (s, vec![1.0; data.channels]))
        .collect()
}

/// Trains a model that [`user_adaptation`] can adapt (module docs). GR with an LDA
/// pipeline and no normalisation constants (the raw-signal pipelines) only.
pub fn train_adaptable(
    cfg: &crate::config::ChainConfig,
    ds: &Dataset,
    sel: &Selection,
    opts: &TrainOptions,
    uc: &UserCalibration,
    progress: &dyn study::Progress,
) -> Result<Model, PipelineError> {
    if opts.task != Task::Gr
        || cfg.model.classifier != Classifier::Lda
        || cfg.preprocess.norm_source != NormSource::None
    {
        return Err(PipelineError::Setting {
            name: "calibration",
            value: cfg.pipeline.name().into(),
            expected: "gesture recognition with an LDA pipeline without normalisation \
                       constants (e.g. --pipeline best)"
                .into(),
        });
    }
    let base = crate::train::train_with_progress(cfg, ds, sel, opts, progress)?;
    let data = StudyData::build(
        ds,
        cfg,
        &Selection {
            task: Some(Task::Gr),
            ..sel.clone()
        },
    )?;
    let cache = FeatureCache::build(cfg, &data)?;
    let scales = ones(&data);
    let all: Vec<usize> = (0..data.instances.len()).collect();
    let mut by_subject: BTreeMap<String, Vec<usize>> = BTreeMap::new();
    for &i in &all {
        by_subject
            .entry(subject_of(&data, i).to_string())
            .or_default()
            .push(i);
    }
    let mut parts = BTreeMap::new();
    for (s, idx) in &by_subject {
        parts.insert(s.clone(), calibration_split(&data, idx, uc.seconds)?);
    }
    let (reference, shifts) = reference_profile(&data, &by_subject, uc.align_training);
    let channels = base.fitted.channels.clone();
    let mut x = shifted_rows(&data, &cache, &all, &channels, &scales, &shifts)?;
    // The subjects' mean statistics, for the model used without a calibration.
    let mut typical: Option<Standardiser> = None;
    if uc.renormalise {
        let mut mean = vec![0.0; x.cols];
        let mut scale = vec![0.0; x.cols];
        for (cal, _) in parts.values() {
            let pos: Vec<usize> = cal
                .iter()
                .filter_map(|i| all.binary_search(i).ok())
                .collect();
            let st = Standardiser::fit(&pick_rows(&x, &pos))
                .map_err(|e| PipelineError::learn("a subject's statistics", e))?;
            for (m, v) in mean.iter_mut().zip(st.mean()) {
                *m += v / parts.len() as f64;
            }
            for (m, v) in scale.iter_mut().zip(st.scale()) {
                *m += v / parts.len() as f64;
            }
        }
        typical = Some(
            Standardiser::from_parts(mean, scale)
                .map_err(|e| PipelineError::learn("the subjects' mean statistics", e))?,
        );
        renormalise_training(&data, &mut x, &all, &parts)?;
    }
    let y: Vec<u8> = data.instances.iter().map(|i| i.class).collect();
    let weight = match uc.adapt {
        AdaptWeight::Off => 0.0,
        AdaptWeight::Fixed(w) => w,
        AdaptWeight::Inner => inner_weight(cfg, &data, &x, &all, &y, &parts, &channels)?,
    };
    let (mut fitted, stats) = Fitted::fit_with_stats(
        cfg,
        channels.clone(),
        vec![1.0; channels.len()],
        x,
        Target::Classes(&y),
    )?;
    let inner_standardiser = match typical {
        Some(t) => {
            let inner = fitted.standardiser.clone();
            fitted.standardiser = Standardiser::composed(&t, &inner)
                .map_err(|e| PipelineError::learn("standardiser", e))?;
            Some(inner)
        }
        None => None,
    };
    let (profile_classes, profile) = if uc.rotate {
        (
            reference.keys().copied().collect(),
            reference.values().flatten().copied().collect(),
        )
    } else {
        (vec![], vec![])
    };
    fitted.adaptation = Some(Adaptation {
        seconds: uc.seconds,
        profile_classes,
        profile,
        inner_standardiser,
        lda: if uc.adapt == AdaptWeight::Off {
            None
        } else {
            stats
        },
        weight,
    });
    let mut training = base.training.clone();
    training.channel_choice = format!("{}; calibration{}", training.channel_choice, uc.describe());
    let model = Model::new(
        base.task,
        base.config.clone(),
        base.input_channels,
        base.input_rate_hz,
        base.emg_unit,
        fitted,
        training,
        base.cv.clone(),
    );
    model.check().map_err(|(field, reason)| {
        PipelineError::Data(format!(
            "the trained model fails its check: field {field}: {reason}"
        ))
    })?;
    Ok(model)
}

/// A wearer's adaptation of `model` (trained by [`train_adaptable`]) from the
/// calibration recordings of `ds` (labelled gestures; the first `seconds` of each are used,
/// the model's own seconds when `None`).
pub fn user_adaptation(
    model: &Model,
    ds: &Dataset,
    seconds: Option<f64>,
) -> Result<UserAdaptation, PipelineError> {
    let Some(a) = &model.fitted.adaptation else {
        return Err(PipelineError::Data(format!(
            "{} was trained without a calibration (wristemg train --calibration-s): it has \
             nothing to adapt",
            model.name()
        )));
    };
    if model.calibration.is_some() {
        return Err(PipelineError::Data(format!(
            "{} carries a calibration already: calibrate the trained model",
            model.name()
        )));
    }
    let seconds = seconds.unwrap_or(a.seconds);
    let classes: Vec<u8> = match &model.fitted.head {
        ModelHead::Lda { lda } => lda.classes().to_vec(),
        _ => {
            return Err(PipelineError::Data(
                "an adaptable model has an LDA head".into(),
            ));
        }
    };
    let cfg = &model.config;
    let data = StudyData::build(
        ds,
        cfg,
        &Selection {
            task: Some(Task::Gr),
            all_gestures: classes.iter().any(|&c| c > Gesture::HandClose.code()),
            ..Selection::default()
        },
    )?;
    if data.channels != model.input_channels {
        return Err(PipelineError::Data(format!(
            "the calibration recordings have {} channels, {} takes {}",
            data.channels,
            model.name(),
            model.input_channels
        )));
    }
    let cal: Vec<usize> = (0..data.instances.len())
        .filter(|&i| {
            let inst = &data.instances[i];
            classes.binary_search(&inst.class).is_ok()
                && (inst.pos as f64) < seconds * data.preps[inst.prep].rate_hz
        })
        .collect();
    if cal.is_empty() {
        return Err(PipelineError::Data(format!(
            "the first {seconds} s of the calibration recordings hold no window of the \
             model's classes (windows are {} samples)",
            cfg.features.window
        )));
    }
    let n = model.input_channels;
    let channel_shift = if a.profile_classes.is_empty() {
        0
    } else {
        let reference: BTreeMap<u8, Vec<f64>> = a
            .profile_classes
            .iter()
            .zip(a.profile.chunks(n))
            .map(|(c, p)| (*c, p.to_vec()))
            .collect();
        best_shift(&reference, &profile(&data, &cal))
    };
    let cache = FeatureCache::build(cfg, &data)?;
    let shifts: BTreeMap<String, usize> = data
        .subjects()
        .into_iter()
        .map(|s| (s, channel_shift))
        .collect();
    let mut x = shifted_rows(
        &data,
        &cache,
        &cal,
        &model.fitted.channels,
        &ones(&data),
        &shifts,
    )?;
    let (feature_mean, feature_scale, then) = match &a.inner_standardiser {
        Some(inner) => {
            let st = Standardiser::fit(&x)
                .map_err(|e| PipelineError::learn("the wearer's feature statistics", e))?;
            st.transform(&mut x);
            (
                Some(st.mean().to_vec()),
                Some(st.scale().to_vec()),
                inner.clone(),
            )
        }
        None => (None, None, model.fitted.standardiser.clone()),
    };
    let class_means = if a.lda.is_some() {
        then.transform(&mut x);
        let y: Vec<u8> = cal.iter().map(|&i| data.instances[i].class).collect();
        class_means(&model.fitted.pca.transform(&x), &y)
            .into_iter()
            .map(|(class, mean)| ClassMean { class, mean })
            .collect()
    } else {
        vec![]
    };
    let ua = UserAdaptation {
        model_checksum: model.checksum().to_string(),
        seconds,
        channel_shift,
        feature_mean,
        feature_scale,
        class_means,
        weight: a.weight,
    };
    ua.check(n)
        .map_err(|(f, r)| PipelineError::Data(format!("the wearer's adaptation: {f}: {r}")))?;
    Ok(ua)
}

/// Offline predictions of `model` (as trained) adapted by `ua`, computed the calibrated
/// study's way: the wearer's channels shifted, the window features standardised with the
/// wearer's statistics and then by the model's inner standardiser, the PCA, and the LDA
/// with adapted class means. One `(recording index in ds, sample at the chain's rate,
/// class)` per labelled sample with a full window. The real-time chain with the same
/// calibration applied ([`wristemg_chain::calibration::Calibration::apply`]) gives the same
/// classes (tests/calibrated.rs).
pub fn predict_adapted(
    model: &Model,
    ua: &UserAdaptation,
    ds: &Dataset,
) -> Result<Vec<(usize, usize, u8)>, PipelineError> {
    let Some(a) = &model.fitted.adaptation else {
        return Err(PipelineError::Data(format!(
            "{} was trained without a calibration",
            model.name()
        )));
    };
    let cfg = &model.config;
    let data = StudyData::build(
        ds,
        cfg,
        &Selection {
            task: Some(Task::Gr),
            all_gestures: true,
            instance_stride: Some(1),
            ..Selection::default()
        },
    )?;
    let cache = FeatureCache::build(cfg, &data)?;
    let shifts: BTreeMap<String, usize> = data
        .subjects()
        .into_iter()
        .map(|s| (s, ua.channel_shift))
        .collect();
    let all: Vec<usize> = (0..data.instances.len()).collect();
    let mut x = shifted_rows(
        &data,
        &cache,
        &all,
        &model.fitted.channels,
        &ones(&data),
        &shifts,
    )?;
    let then = match (&a.inner_standardiser, &ua.feature_mean, &ua.feature_scale) {
        (Some(inner), Some(m), Some(s)) => {
            Standardiser::from_parts(m.clone(), s.clone())
                .map_err(|e| PipelineError::learn("the wearer's feature statistics", e))?
                .transform(&mut x);
            inner
        }
        (None, None, _) => &model.fitted.standardiser,
        _ => {
            return Err(PipelineError::Data(
                "the adaptation's feature statistics do not fit the model".into(),
            ));
        }
    };
    then.transform(&mut x);
    let p = model.fitted.pca.transform(&x);
    let ModelHead::Lda { lda } = &model.fitted.head else {
        return Err(PipelineError::Data(
            "an adaptable model has an LDA head".into(),
        ));
    };
    let lda = match (&a.lda, ua.class_means.is_empty()) {
        (Some(stats), false) => {
            let means: Vec<(u8, Vec<f64>)> = ua
                .class_means
                .iter()
                .map(|c| (c.class, c.mean.clone()))
                .collect();
            stats
                .adapted(&means, ua.weight)
                .map_err(|e| PipelineError::learn("lda adaptation", e))?
        }
        _ => lda.clone(),
    };
    lda.predict_batch(&p)
        .into_iter()
        .zip(&data.instances)
        .map(|(c, inst)| {
            let c = c.ok_or_else(|| {
                PipelineError::Data("the LDA gave no class (a non-finite feature)".into())
            })?;
            Ok((data.preps[inst.prep].index, inst.pos, c))
        })
        .collect()
}

/// A wearer's normalisation constants ([`wearer_constants`]), one per input channel.
#[derive(Debug, Clone, PartialEq)]
pub struct WearerConstants {
    /// What each channel is divided by: its `norm_percentile`, or with a rest level the
    /// distance from the rest level to it; all 1 for settings without normalisation.
    pub scales: Vec<f64>,
    /// With a `rest_percentile` above 0: each channel's rest level (that percentile);
    /// `None` otherwise.
    pub rest: Option<Vec<f64>>,
}

/// The normalisation constants of a new wearer under the pre-processing `pre`, from the
/// envelopes of `recs` (the chain's down-sampling and envelope, [`crate::prepare::prepare`]):
/// the samples of the first `seconds` of each recording (all of it with `None`), pooled,
/// and their percentiles taken as training takes a subject's (the same
/// `calibrate_columns`). The recordings should span rest and the strongest effort the
/// wearer will make, e.g. a grip recording's squeezes up to the maximum with the rest
/// between them, or rest and MVC recordings.
pub fn wearer_constants(
    pre: &PreprocessConfig,
    recs: &[Recording],
    seconds: Option<f64>,
) -> Result<WearerConstants, PipelineError> {
    if let Some(s) = seconds
        && !(s.is_finite() && s > 0.0)
    {
        return Err(PipelineError::Setting {
            name: "calibration seconds",
            value: s.to_string(),
            expected: "a positive number of seconds".into(),
        });
    }
    let Some(first) = recs.first() else {
        return Err(PipelineError::Data("no calibration recording".into()));
    };
    let k = first.channels();
    let rest = pre.rest_percentile > 0.0;
    if pre.norm_source == NormSource::None {
        return Ok(WearerConstants {
            scales: vec![1.0; k],
            rest: rest.then(|| vec![0.0; k]),
        });
    }
    let mut cols: Vec<Vec<f64>> = vec![Vec::new(); k];
    for (i, rec) in recs.iter().enumerate() {
        if rec.channels() != k {
            return Err(PipelineError::Data(format!(
                "{} has {} channels, {} has {k}",
                rec.meta.source.display(),
                rec.channels(),
                first.meta.source.display()
            )));
        }
        let prep = crate::prepare::prepare(i, rec, pre)?;
        let n = match seconds {
            Some(s) => ((s * prep.rate_hz).floor() as usize).min(prep.len()),
            None => prep.len(),
        };
        for row in prep.envelope.rows().take(n) {
            for (col, &v) in cols.iter_mut().zip(row) {
                col.push(v);
            }
        }
    }
    if cols[0].is_empty() {
        return Err(PipelineError::Data(
            "the calibration recordings hold no envelope sample".into(),
        ));
    }
    let cfg = ChainConfig {
        preprocess: pre.clone(),
        ..ChainConfig::default()
    };
    let mut scales = crate::dataset::calibrate_columns(cols, &cfg, "the calibration recordings")?;
    let levels = rest.then(|| scales.split_off(k));
    Ok(WearerConstants {
        scales,
        rest: levels,
    })
}

/// Offline force estimates of the force `model` (a rest-level pipeline with a ridge head,
/// as trained) with a wearer's constants `wc` ([`wearer_constants`]), computed as the
/// study computes a fold's predictions: the recordings of `ds` prepared, each channel's
/// envelope mapped by the wearer's rest level and distance, the window features of every
/// sample with a full window ([`crate::steps::features`]), the model's standardiser, PCA and
/// ridge. One `(recording index in ds, sample at the chain's rate, estimate before the
/// output low-pass)` per sample. The real-time chain of the model with the calibration
/// applied ([`wristemg_chain::calibration::Calibration::apply`]) gives the same estimates
/// (tests/calibrated_force.rs).
pub fn predict_with_constants(
    model: &Model,
    wc: &WearerConstants,
    ds: &Dataset,
) -> Result<Vec<(usize, usize, f64)>, PipelineError> {
    let cfg = &model.config;
    let Some(rest) = &wc.rest else {
        return Err(PipelineError::Data(
            "the wearer's constants hold no rest levels".into(),
        ));
    };
    if !crate::steps::has_rest(cfg) {
        return Err(PipelineError::Data(format!(
            "{} subtracts no rest level (preprocess.rest_percentile 0)",
            model.name()
        )));
    }
    let ModelHead::Ridge { ridge } = &model.fitted.head else {
        return Err(PipelineError::Data(format!(
            "{} has no ridge head",
            model.name()
        )));
    };
    if wc.scales.len() != model.input_channels || rest.len() != model.input_channels {
        return Err(PipelineError::Data(format!(
            "{} scales and {} rest levels, {} takes {} channels",
            wc.scales.len(),
            rest.len(),
            model.name(),
            model.input_channels
        )));
    }
    let data = StudyData::build(
        ds,
        cfg,
        &Selection {
            task: Some(Task::Fe),
            instance_stride: Some(1),
            ..Selection::default()
        },
    )?;
    let both: Vec<f64> = wc.scales.iter().chain(rest).copied().collect();
    let map: BTreeMap<String, Vec<f64>> = data
        .subjects()
        .into_iter()
        .map(|s| (s, both.clone()))
        .collect();
    let all: Vec<usize> = (0..data.instances.len()).collect();
    let mut x = crate::steps::features(cfg, &data, &all, &model.fitted.channels, &map)?;
    model.fitted.standardiser.transform(&mut x);
    let p = model.fitted.pca.transform(&x);
    Ok(ridge
        .predict(&p)
        .into_iter()
        .zip(&data.instances)
        .map(|(f, inst)| (data.preps[inst.prep].index, inst.pos, f))
        .collect())
}
