//! Inputs found by the fuzzers (`fuzz/`, `.ci/fuzz run`) that crashed this crate, kept as
//! tests. Inputs are built here (a model trained on a real subset, then edited as the fuzzer
//! edited it); nothing from the shared data is stored in the repository.

use wristemg_core::testing::data_path;
use wristemg_pipeline::{ChainConfig, Model, OnlineChain, Selection, Task, TrainOptions, train};

/// An FE model on the grip-force v2 recording, channel 4 only (as the fuzzer's seed).
fn fe_model() -> Model {
    let p = data_path("grip-force/recording_force_v2.mat");
    let ds = wristemg_io::read_path(&p, &wristemg_io::ReadOptions::default())
        .unwrap_or_else(|e| panic!("reading {}: {e}", p.display()));
    let opts = TrainOptions {
        task: Task::Fe,
        channels: Some(vec![3]),
        top: 3,
        cv: None,
        data_path: "test".into(),
    };
    train(&ChainConfig::reference(), &ds, &Selection::default(), &opts).unwrap()
}

/// The `model_load` fuzzer changed a model file's feature settings (`ar_order` 4 -> 2,
/// `window` 20 -> 10) and left the fitted steps alone: the file loaded, the chain was built,
/// and the first full window panicked copying 13 features into the standardiser's 15. A model
/// whose steps do not fit together must be refused before it runs.
#[test]
fn model_whose_feature_count_disagrees_with_its_standardiser_is_refused() {
    let model = fe_model();
    let mut v = serde_json::to_value(&model).unwrap();
    v["config"]["features"]["ar_order"] = 2.into();
    v["config"]["features"]["window"] = 10.into();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("edited.json");
    std::fs::write(&path, serde_json::to_string(&v).unwrap()).unwrap();
    // Refused by the loader or when the chain is built: either way before a sample is pushed.
    let refused = match Model::load(&path) {
        Err(e) => e.to_string(),
        Ok(m) => match OnlineChain::new(m, 200.0, model.input_channels) {
            Err(e) => e.to_string(),
            Ok(_) => panic!("a model with 13 features for a 15-wide standardiser was accepted"),
        },
    };
    assert!(
        refused.contains("15") && refused.contains("13"),
        "unclear error: {refused}"
    );
    // The unedited model still builds and runs.
    let mut chain = OnlineChain::new(model.clone(), 200.0, model.input_channels).unwrap();
    let frame = vec![3.0; model.input_channels];
    assert!((0..200).any(|_| chain.push(&frame).ready));
}

/// The `model_load` fuzzer set a normalisation constant to 0: every feature of that channel
/// became infinite or NaN, and the KNN vote indexed its "no neighbour" sentinel (a panic at
/// `knn.rs`, index 4294967295). A model with a zero, negative or non-finite scale is refused.
#[test]
fn model_with_a_zero_normalisation_constant_is_refused() {
    let model = fe_model();
    for bad in [0.0, -1.0] {
        let mut m = model.clone();
        m.fitted.scales[0] = bad;
        let refused = match OnlineChain::new(m, 200.0, model.input_channels) {
            Err(e) => e.to_string(),
            Ok(_) => panic!("a model with a normalisation constant of {bad} was accepted"),
        };
        assert!(
            refused.contains("fitted.scales[0]") && refused.contains("normalisation constant"),
            "unclear error: {refused}"
        );
    }
}
