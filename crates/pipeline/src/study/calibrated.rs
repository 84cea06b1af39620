//! `loso` (and `transfer`) with a short per-user calibration: for each held-out subject, the
//! first seconds of each of its calibration recordings (the recordings of its first cycle,
//! one per gesture) calibrate the pooled model, and the test is every instance of its other
//! recordings. No test instance, and no sample of a test instance's window, lies in a
//! calibration recording, so the scheme is leakage-free. A subject whose recordings have no
//! cycle (the pilot's) is calibrated by the first seconds of each static hold and tested on
//! the rest of them, past a gap of one window, and on its other recordings
//! ([`calibration_split`]).
//!
//! What the calibration does, each step separately switchable ([`UserCalibration`]):
//! - `rotate`: armband rotation correction. Each subject's activity profile (mean |x| per
//!   channel and gesture; for the envelope chain the mean envelope) is compared with the
//!   model's reference profile (the training subjects' profiles, each scaled by its own
//!   mean, averaged); the circular channel shift that maximises the summed per-gesture
//!   correlation is applied to the new user's channels (model channel `c` reads the user's
//!   channel `(c + shift) mod n`). Estimated from the calibration part only.
//! - `norm`: per-subject re-normalisation of the features. Every training subject's
//!   features are standardised with the mean and standard deviation of its own calibration
//!   part (the same first seconds of its first cycle), the model is trained on those, and
//!   the new user's features are standardised with its calibration statistics.
//! - `adapt`: the pooled LDA's class means (in the PCA space) are moved towards the new
//!   user's calibration means, `(1 - w) trained + w user`, covariance and priors kept
//!   ([`wristemg_learn::LdaStats::adapted`]). The weight `w` is either given or chosen in
//!   each fold on the training subjects only (an inner split of them into three groups:
//!   train on two, calibrate and test each subject of the third, the weight of the best
//!   mean accuracy over a grid).

use super::cache::FeatureCache;
use crate::config::ChainConfig;
use crate::dataset::StudyData;
use crate::error::PipelineError;
use crate::model::{Fitted, ModelHead, Target};
use std::collections::BTreeMap;
use wristemg_learn::{LdaStats, Matrix, Standardiser};

/// How the LDA's class means adapt to the new user.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AdaptWeight {
    /// No adaptation.
    Off,
    /// This weight of the user's calibration means, in [0, 1].
    Fixed(f64),
    /// The weight chosen on the training subjects of each fold (inner split).
    Inner,
}

/// The per-user calibration of the `loso` scheme.
#[derive(Debug, Clone, PartialEq)]
pub struct UserCalibration {
    /// Seconds taken from the start of each calibration recording.
    pub seconds: f64,
    /// Armband rotation correction.
    pub rotate: bool,
    /// Also align each training subject's channels to the reference before training.
    pub align_training: bool,
    /// Per-subject re-normalisation of the features.
    pub renormalise: bool,
    /// LDA class-mean adaptation.
    pub adapt: AdaptWeight,
}

/// The weights the inner split tries.
pub const WEIGHT_GRID: [f64; 11] = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0];

impl UserCalibration {
    /// Parses the steps list: `none` or a comma separated subset of `rotate`, `align`
    /// (rotate the training subjects too), `norm`, `adapt` (weight chosen on the training
    /// subjects) or `adapt=W`.
    pub fn parse(seconds: f64, steps: &str) -> Result<Self, PipelineError> {
        if !(seconds > 0.0 && seconds.is_finite()) {
            return Err(PipelineError::Setting {
                name: "calibration seconds",
                value: seconds.to_string(),
                expected: "a positive number of seconds".into(),
            });
        }
        let mut c = UserCalibration {
            seconds,
            rotate: false,
            align_training: false,
            renormalise: false,
            adapt: AdaptWeight::Off,
        };
        for s in steps.split(',').map(str::trim).filter(|s| !s.is_empty()) {
            let bad = || PipelineError::Setting {
                name: "calibration steps",
                value: s.to_string(),
                expected: "none, or a list of rotate, align, norm, adapt, adapt=W (W in [0, 1])"
                    .into(),
            };
            match s {
                "none" => {}
                "rotate" => c.rotate = true,
                "align" => {
                    c.rotate = true;
                    c.align_training = true;
                }
                "norm" => c.renormalise = true,
                "adapt" => c.adapt = AdaptWeight::Inner,
                _ => match s.strip_prefix("adapt=").map(str::parse::<f64>) {
                    Some(Ok(w)) if (0.0..=1.0).contains(&w) => c.adapt = AdaptWeight::Fixed(w),
                    _ => return Err(bad()),
                },
            }
        }
        Ok(c)
    }

    /// A short description for the scheme's name (`loso+cal2s[rotate,norm,adapt]`).
    pub fn describe(&self) -> String {
        let mut steps = Vec::new();
        if self.align_training {
            steps.push("align".to_string());
        } else if self.rotate {
            steps.push("rotate".into());
        }
        if self.renormalise {
            steps.push("norm".into());
        }
        match self.adapt {
            AdaptWeight::Off => {}
            AdaptWeight::Inner => steps.push("adapt".into()),
            AdaptWeight::Fixed(w) => steps.push(format!("adapt={w}")),
        }
        if steps.is_empty() {
            steps.push("none".into());
        }
        format!("+cal{}s[{}]", self.seconds, steps.join(","))
    }
}

pub(crate) fn subject_of(data: &StudyData, i: usize) -> &str {
    &data.preps[data.instances[i].prep].subject
}

/// Splits one subject's instances `idx` into its calibration part and its test part.
///
/// Recordings with cycles (the Myo data set): the calibration part is the instances of the
/// recordings of the subject's lowest cycle whose window ends within the first `seconds`
/// (so the whole window lies in them); the rest is the instances of its other recordings.
/// The rest of the calibration recordings is used for neither.
///
/// Recordings without cycles (the pilot logger's): the static holds, the recordings whose
/// instances in `idx` all have one class, give the calibration part, the instances whose
/// window ends within the first `seconds` of each; their instances whose window starts at
/// or after `seconds` are test instances, those whose window straddles that time are used
/// for neither. Recordings of more than one class (the `dynamic` task) are test only.
pub fn calibration_split(
    data: &StudyData,
    idx: &[usize],
    seconds: f64,
) -> Result<(Vec<usize>, Vec<usize>), PipelineError> {
    let Some(&first) = idx.first() else {
        return Ok((vec![], vec![]));
    };
    let cycles: Vec<Option<u32>> = idx
        .iter()
        .map(|&i| data.preps[data.instances[i].prep].cycle)
        .collect();
    let Some(low) = cycles.iter().flatten().min().copied() else {
        return static_hold_split(data, idx, seconds);
    };
    let mut cal = Vec::new();
    let mut rest = Vec::new();
    for (&i, cy) in idx.iter().zip(&cycles) {
        let inst = &data.instances[i];
        if *cy == Some(low) {
            let rate = data.preps[inst.prep].rate_hz;
            if (inst.pos as f64) < seconds * rate {
                cal.push(i);
            }
        } else {
            rest.push(i);
        }
    }
    if cal.is_empty() {
        return Err(PipelineError::Data(format!(
            "subject {}: {seconds} s of calibration holds no instance (the feature window is \
             longer): give more seconds",
            subject_of(data, first)
        )));
    }
    Ok((cal, rest))
}

/// [`calibration_split`] of a subject whose recordings have no cycle.
fn static_hold_split(
    data: &StudyData,
    idx: &[usize],
    seconds: f64,
) -> Result<(Vec<usize>, Vec<usize>), PipelineError> {
    let mut classes: BTreeMap<usize, std::collections::BTreeSet<u8>> = BTreeMap::new();
    for &i in idx {
        let inst = &data.instances[i];
        classes.entry(inst.prep).or_default().insert(inst.class);
    }
    let mut cal = Vec::new();
    let mut rest = Vec::new();
    let window = data.window.max(1);
    for &i in idx {
        let inst = &data.instances[i];
        if classes[&inst.prep].len() > 1 {
            rest.push(i);
            continue;
        }
        let edge = seconds * data.preps[inst.prep].rate_hz;
        if (inst.pos as f64) < edge {
            cal.push(i);
        } else if ((inst.pos + 1 - window.min(inst.pos + 1)) as f64) >= edge {
            rest.push(i);
        }
    }
    if cal.is_empty() {
        let subject = idx.first().map_or("?", |&i| subject_of(data, i));
        return Err(PipelineError::Data(format!(
            "subject {subject}: its recordings have no cycle, so the calibration comes from \
             the first {seconds} s of its static holds (recordings of one class), and it has \
             none, or {seconds} s hold no whole feature window ({window} samples): give more \
             seconds"
        )));
    }
    Ok((cal, rest))
}

/// The activity profile of instances `idx`: per class (sorted), the mean |value| of each
/// channel at the instances' samples, all divided by their overall mean.
pub(crate) fn profile(data: &StudyData, idx: &[usize]) -> BTreeMap<u8, Vec<f64>> {
    let c = data.channels;
    let mut sums: BTreeMap<u8, (Vec<f64>, usize)> = BTreeMap::new();
    for &i in idx {
        let inst = &data.instances[i];
        let row = data.preps[inst.prep].envelope.row(inst.pos);
        let e = sums.entry(inst.class).or_insert_with(|| (vec![0.0; c], 0));
        for (s, v) in e.0.iter_mut().zip(row) {
            *s += v.abs();
        }
        e.1 += 1;
    }
    let mut out: BTreeMap<u8, Vec<f64>> = sums
        .into_iter()
        .map(|(k, (s, n))| (k, s.into_iter().map(|v| v / n as f64).collect()))
        .collect();
    let total: f64 = out.values().flatten().sum::<f64>();
    let count = out.values().map(Vec::len).sum::<usize>();
    let mean = total / count.max(1) as f64;
    if mean > 0.0 {
        out.values_mut().flatten().for_each(|v| *v /= mean);
    }
    out
}

/// Centred, unit-norm copy of `v` (zeros when constant).
fn unit(v: &[f64]) -> Vec<f64> {
    let m = v.iter().sum::<f64>() / v.len().max(1) as f64;
    let d: Vec<f64> = v.iter().map(|x| x - m).collect();
    let n = d.iter().map(|x| x * x).sum::<f64>().sqrt();
    if n > 0.0 {
        d.into_iter().map(|x| x / n).collect()
    } else {
        d
    }
}

/// The circular shift `s` (0..n) that best aligns `user` to `reference`: model channel `c`
/// then reads the user's channel `(c + s) mod n`. The score is the sum over the gestures
/// both hold of the correlation between the reference profile and the shifted user
/// profile; ties go to the smaller shift.
pub fn best_shift(reference: &BTreeMap<u8, Vec<f64>>, user: &BTreeMap<u8, Vec<f64>>) -> usize {
    let n = reference.values().next().map_or(0, Vec::len);
    let mut best = (0, f64::NEG_INFINITY);
    for s in 0..n {
        let mut score = 0.0;
        for (k, r) in reference {
            let Some(u) = user.get(k) else { continue };
            if u.len() != n {
                continue;
            }
            let shifted: Vec<f64> = (0..n).map(|c| u[(c + s) % n]).collect();
            score += unit(r)
                .iter()
                .zip(unit(&shifted))
                .map(|(a, b)| a * b)
                .sum::<f64>();
        }
        if score > best.1 {
            best = (s, score);
        }
    }
    best.0
}

/// The mean of several profiles (each already scaled by its own mean).
pub(crate) fn mean_profile(
    profiles: &[&BTreeMap<u8, Vec<f64>>],
    shifts: &[usize],
) -> BTreeMap<u8, Vec<f64>> {
    let mut sum: BTreeMap<u8, (Vec<f64>, usize)> = BTreeMap::new();
    for (p, &s) in profiles.iter().zip(shifts) {
        for (k, v) in p.iter() {
            let n = v.len();
            let e = sum.entry(*k).or_insert_with(|| (vec![0.0; n], 0));
            for (c, acc) in e.0.iter_mut().enumerate() {
                *acc += v[(c + s) % n];
            }
            e.1 += 1;
        }
    }
    sum.into_iter()
        .map(|(k, (v, n))| (k, v.into_iter().map(|x| x / n as f64).collect()))
        .collect()
}

/// The reference activity profile of the subjects `by_subject` (their instances), and
/// each subject's channel shift: 0, or with `align` the shift aligning it to the
/// reference, re-estimated three times with the reference of the aligned profiles.
pub(crate) fn reference_profile(
    data: &StudyData,
    by_subject: &BTreeMap<String, Vec<usize>>,
    align: bool,
) -> (BTreeMap<u8, Vec<f64>>, BTreeMap<String, usize>) {
    let profiles: Vec<BTreeMap<u8, Vec<f64>>> =
        by_subject.values().map(|idx| profile(data, idx)).collect();
    let refs: Vec<&BTreeMap<u8, Vec<f64>>> = profiles.iter().collect();
    let mut sh = vec![0usize; refs.len()];
    let mut reference = mean_profile(&refs, &sh);
    if align {
        for _ in 0..3 {
            for (j, p) in refs.iter().enumerate() {
                sh[j] = best_shift(&reference, p);
            }
            reference = mean_profile(&refs, &sh);
        }
    }
    let shifts = by_subject.keys().cloned().zip(sh).collect();
    (reference, shifts)
}

/// Everything a fold's calibration needs that does not depend on the channel set.
#[derive(Debug)]
pub(crate) struct FoldCalibration {
    /// The held-out subject.
    pub subject: String,
    /// Its calibration instances.
    pub cal: Vec<usize>,
    /// Its test instances.
    pub test: Vec<usize>,
    /// Channel shift of every subject (training subjects: 0 unless aligned).
    pub shifts: BTreeMap<String, usize>,
    /// Each training subject's calibration and test parts (for its statistics and the
    /// inner split).
    pub parts: BTreeMap<String, (Vec<usize>, Vec<usize>)>,
}

/// Splits the held-out subject's instances, estimates the shifts.
pub(crate) fn prepare_fold(
    data: &StudyData,
    uc: &UserCalibration,
    train: &[usize],
    test: &[usize],
) -> Result<FoldCalibration, PipelineError> {
    let Some(&t0) = test.first() else {
        return Err(PipelineError::Data(
            "a loso fold without a test subject".into(),
        ));
    };
    let subject = subject_of(data, t0).to_string();
    if let Some(&o) = test.iter().find(|&&i| subject_of(data, i) != subject) {
        return Err(PipelineError::Data(format!(
            "the calibrated scheme holds out one subject per fold, this fold holds {subject} \
             and {}",
            subject_of(data, o)
        )));
    }
    let (cal, rest) = calibration_split(data, test, uc.seconds)?;
    let mut by_subject: BTreeMap<String, Vec<usize>> = BTreeMap::new();
    for &i in train {
        by_subject
            .entry(subject_of(data, i).to_string())
            .or_default()
            .push(i);
    }
    let mut parts = BTreeMap::new();
    for (s, idx) in &by_subject {
        parts.insert(s.clone(), calibration_split(data, idx, uc.seconds)?);
    }
    let (reference, mut shifts) = reference_profile(data, &by_subject, uc.align_training);
    shifts.insert(subject.clone(), 0);
    if uc.rotate {
        shifts.insert(
            subject.clone(),
            best_shift(&reference, &profile(data, &cal)),
        );
    }
    Ok(FoldCalibration {
        subject,
        cal,
        test: rest,
        shifts,
        parts,
    })
}

/// Feature rows of `idx` (sorted by recording) on `channels`, each subject's channels
/// shifted by its shift.
pub(crate) fn shifted_rows(
    data: &StudyData,
    cache: &FeatureCache,
    idx: &[usize],
    channels: &[usize],
    scales: &BTreeMap<String, Vec<f64>>,
    shifts: &BTreeMap<String, usize>,
) -> Result<Matrix, PipelineError> {
    let n = data.channels;
    let mut out: Vec<f64> = Vec::new();
    let mut cols = 0;
    let mut j = 0;
    while j < idx.len() {
        let s = subject_of(data, idx[j]);
        let mut k = j;
        while k < idx.len() && subject_of(data, idx[k]) == s {
            k += 1;
        }
        let shift = shifts.get(s).copied().unwrap_or(0);
        let mapped: Vec<usize> = channels.iter().map(|&c| (c + shift) % n).collect();
        let m = cache.rows(data, &idx[j..k], &mapped, scales)?;
        cols = m.cols;
        out.extend_from_slice(&m.data);
        j = k;
    }
    Matrix::new(idx.len(), cols, out).map_err(|e| PipelineError::learn("features", e))
}

/// The rows of `m` at positions `pos`.
pub(crate) fn pick_rows(m: &Matrix, pos: &[usize]) -> Matrix {
    let mut d = Vec::with_capacity(pos.len() * m.cols);
    for &p in pos {
        d.extend_from_slice(m.row(p));
    }
    Matrix {
        rows: pos.len(),
        cols: m.cols,
        data: d,
    }
}

/// Per-class means of the rows of `x` with labels `y`.
pub(crate) fn class_means(x: &Matrix, y: &[u8]) -> Vec<(u8, Vec<f64>)> {
    let mut sums: BTreeMap<u8, (Vec<f64>, usize)> = BTreeMap::new();
    for (r, &c) in x.iter_rows().zip(y) {
        let e = sums.entry(c).or_insert_with(|| (vec![0.0; x.cols], 0));
        for (s, v) in e.0.iter_mut().zip(r) {
            *s += v;
        }
        e.1 += 1;
    }
    sums.into_iter()
        .map(|(c, (s, n))| (c, s.into_iter().map(|v| v / n as f64).collect()))
        .collect()
}

/// The user's calibration rows, already through the user's statistics, in the model's
/// PCA space, and their per-class means.
fn user_means(fitted: &Fitted, x_cal: &Matrix, y_cal: &[u8]) -> Vec<(u8, Vec<f64>)> {
    let mut x = x_cal.clone();
    fitted.standardiser.transform(&mut x);
    class_means(&fitted.pca.transform(&x), y_cal)
}

/// Classes of `rows` predicted by `lda` on already standardised rows.
fn lda_predict(
    fitted: &Fitted,
    lda: &wristemg_learn::Lda,
    x: &Matrix,
) -> Result<Vec<u8>, PipelineError> {
    let mut z = x.clone();
    fitted.standardiser.transform(&mut z);
    let p = fitted.pca.transform(&z);
    lda.predict_batch(&p)
        .into_iter()
        .map(|c| {
            c.ok_or_else(|| {
                PipelineError::Data(
                    "the LDA gave no class for a test instance (a non-finite feature)".into(),
                )
            })
        })
        .collect()
}

fn accuracy(pred: &[u8], truth: &[u8]) -> f64 {
    let right = pred.iter().zip(truth).filter(|(a, b)| a == b).count();
    right as f64 / truth.len().max(1) as f64
}

/// Standardises, subject by subject, the rows of `x` (instances `idx`) with the statistics
/// of that subject's calibration rows.
pub(crate) fn renormalise_training(
    data: &StudyData,
    x: &mut Matrix,
    idx: &[usize],
    parts: &BTreeMap<String, (Vec<usize>, Vec<usize>)>,
) -> Result<(), PipelineError> {
    for (s, (cal, _)) in parts {
        let pos: Vec<usize> = cal
            .iter()
            .filter_map(|i| idx.binary_search(i).ok())
            .collect();
        let st = Standardiser::fit(&pick_rows(x, &pos))
            .map_err(|e| PipelineError::learn(format!("subject {s}'s statistics"), e))?;
        for (r, &i) in idx.iter().enumerate() {
            if subject_of(data, i) == s {
                st.transform_row(x.row_mut(r));
            }
        }
    }
    Ok(())
}

/// The adaptation weight chosen on the training subjects (module docs).
pub(crate) fn inner_weight(
    cfg: &ChainConfig,
    data: &StudyData,
    x: &Matrix,
    idx: &[usize],
    y: &[u8],
    parts: &BTreeMap<String, (Vec<usize>, Vec<usize>)>,
    channels: &[usize],
) -> Result<f64, PipelineError> {
    const GROUPS: usize = 3;
    let names: Vec<&String> = parts.keys().collect();
    let mut score = [0.0; WEIGHT_GRID.len()];
    let mut subjects = 0usize;
    for g in 0..GROUPS.min(names.len()) {
        let held: Vec<&String> = names.iter().skip(g).step_by(GROUPS).copied().collect();
        let tr: Vec<usize> = (0..idx.len())
            .filter(|&r| !held.iter().any(|h| subject_of(data, idx[r]) == h.as_str()))
            .collect();
        if tr.is_empty() {
            continue;
        }
        let ytr: Vec<u8> = tr.iter().map(|&r| y[r]).collect();
        let (fitted, stats) = Fitted::fit_with_stats(
            cfg,
            channels.to_vec(),
            vec![1.0; channels.len()],
            pick_rows(x, &tr),
            Target::Classes(&ytr),
        )?;
        let Some(stats) = stats else {
            return Err(PipelineError::Data(
                "class-mean adaptation needs an LDA head (a raw-signal pipeline)".into(),
            ));
        };
        for h in &held {
            let (cal, test) = &parts[h.as_str()];
            let pos = |v: &[usize]| -> Vec<usize> {
                v.iter().filter_map(|i| idx.binary_search(i).ok()).collect()
            };
            let (pc, pt) = (pos(cal), pos(test));
            if pc.is_empty() || pt.is_empty() {
                continue;
            }
            let yc: Vec<u8> = pc.iter().map(|&r| y[r]).collect();
            let yt: Vec<u8> = pt.iter().map(|&r| y[r]).collect();
            let um = user_means(&fitted, &pick_rows(x, &pc), &yc);
            let xt = pick_rows(x, &pt);
            for (k, &w) in WEIGHT_GRID.iter().enumerate() {
                let lda = adapted(&stats, &um, w)?;
                score[k] += accuracy(&lda_predict(&fitted, &lda, &xt)?, &yt);
            }
            subjects += 1;
        }
    }
    if subjects == 0 {
        return Ok(0.0);
    }
    let mut best = 0;
    for k in 1..WEIGHT_GRID.len() {
        if score[k] > score[best] {
            best = k;
        }
    }
    Ok(WEIGHT_GRID[best])
}

fn adapted(
    stats: &LdaStats,
    um: &[(u8, Vec<f64>)],
    w: f64,
) -> Result<wristemg_learn::Lda, PipelineError> {
    stats
        .adapted(um, w)
        .map_err(|e| PipelineError::learn("lda adaptation", e))
}

/// One calibrated fold on one channel set: the classes predicted for `fc.test`, the PCA
/// components kept and the adaptation weight used.
#[allow(clippy::too_many_arguments)]
pub(crate) fn fit_predict(
    cfg: &ChainConfig,
    data: &StudyData,
    cache: &FeatureCache,
    uc: &UserCalibration,
    fc: &FoldCalibration,
    train: &[usize],
    channels: &[usize],
    scales: &BTreeMap<String, Vec<f64>>,
) -> Result<(Vec<u8>, usize, f64), PipelineError> {
    let mut x = shifted_rows(data, cache, train, channels, scales, &fc.shifts)?;
    if uc.renormalise {
        renormalise_training(data, &mut x, train, &fc.parts)?;
    }
    let y: Vec<u8> = train.iter().map(|&i| data.instances[i].class).collect();
    let weight = match uc.adapt {
        AdaptWeight::Off => 0.0,
        AdaptWeight::Fixed(w) => w,
        AdaptWeight::Inner => inner_weight(cfg, data, &x, train, &y, &fc.parts, channels)?,
    };
    let (fitted, stats) = Fitted::fit_with_stats(
        cfg,
        channels.to_vec(),
        vec![1.0; channels.len()],
        x,
        Target::Classes(&y),
    )?;
    let mut x_cal = shifted_rows(data, cache, &fc.cal, channels, scales, &fc.shifts)?;
    let mut x_test = shifted_rows(data, cache, &fc.test, channels, scales, &fc.shifts)?;
    if uc.renormalise {
        let st = Standardiser::fit(&x_cal)
            .map_err(|e| PipelineError::learn(format!("subject {}'s statistics", fc.subject), e))?;
        st.transform(&mut x_cal);
        st.transform(&mut x_test);
    }
    let comps = fitted.pca.n_components();
    let pred = match (&fitted.head, stats) {
        (ModelHead::Lda { lda }, Some(stats)) => {
            if weight > 0.0 {
                let y_cal: Vec<u8> = fc.cal.iter().map(|&i| data.instances[i].class).collect();
                let um = user_means(&fitted, &x_cal, &y_cal);
                lda_predict(&fitted, &adapted(&stats, &um, weight)?, &x_test)?
            } else {
                lda_predict(&fitted, lda, &x_test)?
            }
        }
        (ModelHead::Gr { knn, .. }, _) => {
            if weight > 0.0 {
                return Err(PipelineError::Data(
                    "class-mean adaptation needs an LDA head (a raw-signal pipeline)".into(),
                ));
            }
            fitted.standardiser.transform(&mut x_test);
            let p = fitted.pca.transform(&x_test);
            knn.predict_batch(&p).into_iter().map(|q| q.class).collect()
        }
        _ => {
            return Err(PipelineError::Data(
                "the calibrated loso scheme is for gesture recognition".into(),
            ));
        }
    };
    Ok((pred, comps, weight))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shift_is_found_and_steps_parse() {
        let mut reference = BTreeMap::new();
        reference.insert(2u8, vec![1.0, 5.0, 2.0, 1.0, 1.0, 0.5, 0.5, 3.0]);
        reference.insert(4u8, vec![4.0, 1.0, 1.0, 0.5, 2.0, 6.0, 1.0, 1.0]);
        for s in 0..8 {
            // The user's channel (c + s) mod 8 carries the model's channel c.
            let user: BTreeMap<u8, Vec<f64>> = reference
                .iter()
                .map(|(k, v)| {
                    let mut u = vec![0.0; 8];
                    for c in 0..8 {
                        u[(c + s) % 8] = 2.0 * v[c];
                    }
                    (*k, u)
                })
                .collect();
            assert_eq!(best_shift(&reference, &user), s);
        }
        let c = UserCalibration::parse(2.0, "rotate,norm,adapt=0.5").unwrap();
        assert!(c.rotate && c.renormalise && !c.align_training);
        assert_eq!(c.adapt, AdaptWeight::Fixed(0.5));
        assert_eq!(c.describe(), "+cal2s[rotate,norm,adapt=0.5]");
        let n = UserCalibration::parse(1.0, "none").unwrap();
        assert_eq!(n.describe(), "+cal1s[none]");
        for bad in ["spin", "adapt=2"] {
            let e = UserCalibration::parse(1.0, bad).unwrap_err().to_string();
            assert!(e.contains(bad), "{e}");
        }
        assert!(UserCalibration::parse(0.0, "none").is_err());
    }
}
