//! Real models and recordings for the engine tests: a GR model trained on pilot participant
//! P1's static recordings (as `wristemg train --task gr ... --subjects P1 --train-tasks
//! neutral,flexion,extension` does), an FE model trained on one simulated subject's right
//! forearm (the pilot data has no force), and P1's dynamic recording to replay.
#![allow(dead_code)]

use std::path::PathBuf;
use wristemg_core::testing::data_path;
use wristemg_core::{Dataset, Recording};
use wristemg_pipeline::{ChainConfig, Model, Selection, Task, TrainOptions};

pub fn pilot_p1_dir() -> PathBuf {
    data_path("wrist-effort-pilot/P1")
}

/// P1's dynamic recording (neutral, flexion, neutral, extension, neutral).
pub fn p1_dynamic() -> Recording {
    let dir = pilot_p1_dir();
    let path = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e} (the shared data must be present)", dir.display()))
        .map(|e| e.unwrap().path())
        .find(|p| p.to_string_lossy().contains("dynamic"))
        .expect("P1 has a dynamic recording");
    wristemg_io::read_recording(&path, &Default::default()).unwrap()
}

pub fn train_gr_p1(channels: Option<Vec<usize>>) -> Model {
    train_gr_p1_with(&ChainConfig::reference(), channels)
}

/// [`train_gr_p1`] with other settings (e.g. a raw-signal pipeline's).
pub fn train_gr_p1_with(cfg: &ChainConfig, channels: Option<Vec<usize>>) -> Model {
    let ds = wristemg_io::read_path(&pilot_p1_dir(), &Default::default()).unwrap();
    let sel = Selection {
        subjects: Some(vec!["P1".into()]),
        tasks: Some(vec!["neutral".into(), "flexion".into(), "extension".into()]),
        ..Selection::default()
    };
    let opts = TrainOptions {
        task: Task::Gr,
        channels,
        top: 3,
        cv: None,
        data_path: "P1".into(),
    };
    wristemg_pipeline::train(cfg, &ds, &sel, &opts).unwrap()
}

/// One simulated subject's right-forearm recordings (200 Hz, 8 channels, force in N).
pub fn sim_right(seed: u64) -> Vec<Recording> {
    let cfg = wristemg_sim::SimConfig {
        subjects: 1,
        both_hands: false,
        seed,
        ..wristemg_sim::SimConfig::default()
    };
    wristemg_sim::simulate_cohort(&cfg).unwrap()
}

pub fn train_fe_sim(channels: Option<Vec<usize>>) -> Model {
    train_fe_sim_with(&ChainConfig::reference(), channels)
}

/// [`train_fe_sim`] with other settings (e.g. a force pipeline's).
pub fn train_fe_sim_with(cfg: &ChainConfig, channels: Option<Vec<usize>>) -> Model {
    let ds = Dataset {
        format: "sim".into(),
        recordings: sim_right(1),
        ..Dataset::default()
    };
    let opts = TrainOptions {
        task: Task::Fe,
        channels,
        top: 3,
        cv: None,
        data_path: "sim".into(),
    };
    wristemg_pipeline::train(cfg, &ds, &Selection::default(), &opts).unwrap()
}
