//! Running out of memory in a study or a fit is the project's error naming what was being
//! allocated and how big, never an abort. A test allocator refuses the allocations whose size
//! falls in a band (as an address-space limit would refuse the one that crosses it), so each
//! large buffer can be refused on its own and the error it gives checked.
//!
//! A test binary of its own (Cargo.toml): the allocator is the whole process's.

use std::collections::BTreeMap;
use std::sync::{Mutex, MutexGuard, OnceLock};
use wristemg_core::alloc::RefusingAlloc;
use wristemg_pipeline::model::{Fitted, Target};
use wristemg_pipeline::steps::features;
use wristemg_pipeline::study::STREAM_ABOVE;
use wristemg_pipeline::{
    ChainConfig, FeatureCache, NoProgress, PipelineError, SchemeSpec, Selection, StudyData,
    StudyOptions, Task, run_study, run_study_with_cache,
};
use wristemg_testkit::data::read_dataset;

#[global_allocator]
static ALLOC: RefusingAlloc = RefusingAlloc::new();

/// The tests of this file take turns as a whole: while one refuses a band, what another
/// allocates outside its own band (reading the data, sizing a row) must not fall in it.
fn one_at_a_time() -> MutexGuard<'static, ()> {
    static SERIAL: Mutex<()> = Mutex::new(());
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// Runs `f` with allocations of `lo..hi` bytes refused; also returns how many were.
fn refusing<R>(lo: usize, hi: usize, f: impl FnOnce() -> R) -> (R, usize) {
    ALLOC.refusing(lo, hi, f)
}

/// P1 of the pilot, prepared for GR (read once).
fn p1_gr() -> &'static StudyData {
    static D: OnceLock<StudyData> = OnceLock::new();
    D.get_or_init(|| {
        let sel = Selection {
            task: Some(Task::Gr),
            ..Selection::default()
        };
        let ds = read_dataset("wrist-effort-pilot/P1");
        StudyData::build(&ds, &ChainConfig::reference(), &sel).unwrap()
    })
}

fn study(
    cfg: &ChainConfig,
    data: &StudyData,
) -> Result<wristemg_pipeline::StudyResult, PipelineError> {
    study_on(cfg, data, vec![1, 3])
}

/// [`study`] on the given channel counts.
fn study_on(
    cfg: &ChainConfig,
    data: &StudyData,
    counts: Vec<usize>,
) -> Result<wristemg_pipeline::StudyResult, PipelineError> {
    let opts = StudyOptions {
        task: Task::Gr,
        scheme: SchemeSpec::parse("shuffled5", cfg, 0, &[], &[]).unwrap(),
        counts,
        fixed: vec![],
        exhaustive: false,
    };
    run_study(cfg, data, &opts)
}

/// Unit scales for P1 (the width of a feature row does not depend on them).
fn unit_scales(data: &StudyData) -> BTreeMap<String, Vec<f64>> {
    data.subjects()
        .into_iter()
        .map(|s| (s, vec![1.0; data.channels]))
        .collect()
}

/// Columns of a feature row on `k` channels.
fn width(cfg: &ChainConfig, data: &StudyData, k: usize) -> usize {
    let chans: Vec<usize> = (0..k).collect();
    features(cfg, data, &[0], &chans, &unit_scales(data))
        .unwrap()
        .cols
}

#[test]
fn a_study_that_cannot_hold_its_feature_matrix_names_it_and_its_size() {
    let _turn = one_at_a_time();
    let cfg = ChainConfig::reference();
    let data = p1_gr();
    let n = data.instances.len();
    let w = width(&cfg, data, data.channels);
    let bytes = n * w * 8;
    let (r, refused) = refusing(bytes, bytes + 1, || study(&cfg, data));
    assert!(refused >= 1, "the matrix of {n} x {w} was never asked for");
    match r {
        Err(e @ PipelineError::OutOfMemory { .. }) => {
            let PipelineError::OutOfMemory { what, bytes: b } = &e else {
                unreachable!()
            };
            assert_eq!(*b, bytes as u128);
            assert!(
                what.contains("feature matrix") && what.contains(&n.to_string()),
                "{what}"
            );
            let msg = e.to_string();
            let mb = format!("{:.1} MB", bytes as f64 / 1e6);
            assert!(
                msg.starts_with("out of memory: could not allocate") && msg.contains(&mb),
                "{msg}"
            );
        }
        other => panic!("expected the feature matrix to be refused, got {other:?}"),
    }
    // With nothing refused the same study runs.
    assert!(study(&cfg, data).is_ok());
}

#[test]
fn a_study_that_cannot_hold_a_folds_training_matrix_names_it() {
    let _turn = one_at_a_time();
    let cfg = ChainConfig::reference();
    let data = p1_gr();
    let n = data.instances.len();
    // Shuffled folds of one subject: a training part holds about 4/5 of the instances. The
    // band holds the 1-channel training matrices of every fold (small enough to be copied
    // out of the feature cache, under 1 MiB) and nothing else the study allocates (the full
    // matrix and the cache are wider, a 1-channel projection narrower).
    let w1 = width(&cfg, data, 1);
    let lo = n * 3 / 4 * w1 * 8;
    let hi = n * 17 / 20 * w1 * 8;
    assert!(
        hi < 1 << 20,
        "{hi} bytes: a fold this large is read from the cache in blocks"
    );
    let (r, refused) = refusing(lo, hi, || study_on(&cfg, data, vec![1]));
    assert!(refused >= 1);
    match r {
        Err(PipelineError::OutOfMemory { what, bytes }) => {
            assert!(what.contains("a fold's feature matrix"), "{what}");
            assert!((lo as u128..hi as u128).contains(&bytes), "{bytes}");
        }
        other => panic!("expected a fold's matrix to be refused, got {other:?}"),
    }
}

#[test]
fn a_study_reading_a_folds_rows_in_blocks_that_cannot_hold_a_block_names_it() {
    let _turn = one_at_a_time();
    let cfg = ChainConfig::reference();
    let data = p1_gr();
    let n = data.instances.len();
    // On all 8 channels a fold's training matrix would be over 1 MiB, so the fold reads its
    // rows from the cache 256 at a time: the first buffer of exactly that block's size is
    // the fold's block (the standardised rows' block, the same size, comes after it).
    let w8 = width(&cfg, data, data.channels);
    assert!(n * 3 / 4 * w8 * 8 > 1 << 20, "{n} x {w8}");
    let block = 256 * w8 * 8;
    // Built outside the refused band, streaming as `study --low-memory` does.
    let cache = FeatureCache::build(&cfg, data)
        .unwrap()
        .streaming_folds_above(STREAM_ABOVE);
    let opts = StudyOptions {
        task: Task::Gr,
        scheme: SchemeSpec::parse("shuffled5", &cfg, 0, &[], &[]).unwrap(),
        counts: vec![8],
        fixed: vec![],
        exhaustive: false,
    };
    let run = || run_study_with_cache(&cfg, data, &cache, &opts, &NoProgress);
    let (r, refused) = refusing(block, block + 1, run);
    assert!(refused >= 1);
    match r {
        Err(PipelineError::OutOfMemory { what, bytes }) => {
            assert!(what.contains("a block of a fold's rows"), "{what}");
            assert_eq!(bytes, block as u128);
        }
        other => panic!("expected a block of a fold's rows to be refused, got {other:?}"),
    }
    assert!(run().is_ok());
}

#[test]
fn a_fit_that_cannot_hold_its_pca_projection_names_it() {
    let _turn = one_at_a_time();
    let cfg = ChainConfig::reference();
    let data = p1_gr();
    let all: Vec<usize> = (0..data.instances.len()).collect();
    let chans = vec![0, 1, 2];
    let x = features(&cfg, data, &all, &chans, &unit_scales(data)).unwrap();
    let y: Vec<u8> = data.instances.iter().map(|i| i.class).collect();
    let fit = |x| Fitted::fit(&cfg, chans.clone(), vec![1.0; 3], x, Target::Classes(&y));
    let k = fit(x.clone()).unwrap().pca.n_components();
    let bytes = x.rows * k * 8;
    let (r, refused) = refusing(bytes, bytes + 1, || fit(x.clone()));
    assert!(refused >= 1);
    let e = r.expect_err("the projection was refused");
    let msg = e.to_string();
    assert!(
        msg.contains("out of memory")
            && msg.contains("PCA projection of the training set")
            && msg.contains(&format!("{} x {k}", x.rows)),
        "{msg}"
    );
}
