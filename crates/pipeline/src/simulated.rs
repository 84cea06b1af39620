//! Models trained on a simulated subject, for benchmarks and tests that need real models but
//! no data set: `wristemg bench` when no model file is given, and the engine's benches.

use crate::{ChainConfig, Model, PipelineError, Selection, Task, TrainOptions};
use wristemg_core::{Dataset, Hand, Recording};

/// Real GR and FE models trained, with [`ChainConfig::reference`], on one simulated subject
/// (seed `seed`, both forearms, the simulator's 200 Hz and 8 channels), plus fresh recordings
/// of that subject to replay: its right forearm's six protocol recordings drawn from seed
/// `seed + 1` (other timing and noise). `channels`: how many channels the models use (the
/// mRMR top `channels` of the 8, as `wristemg train` picks them), so 3 gives the paper's
/// set-up and 8 the whole armband.
///
/// Errors: a simulator failure ([`PipelineError::Data`], naming the step) or a training
/// failure (naming the model), e.g. `channels` outside 1 to 8.
pub fn sim_models(
    channels: usize,
    seed: u64,
) -> Result<(Model, Model, Vec<Recording>), PipelineError> {
    let sim = wristemg_sim::SimConfig {
        subjects: 1,
        seed,
        ..wristemg_sim::SimConfig::default()
    };
    let recordings = wristemg_sim::simulate_cohort(&sim)
        .map_err(|e| PipelineError::Data(format!("simulating: {e}")))?;
    let ds = Dataset {
        format: "sim".into(),
        recordings,
        ..Dataset::default()
    };
    let cfg = ChainConfig::reference();
    let train = |task: Task| {
        let opts = TrainOptions {
            task,
            channels: None,
            top: channels,
            cv: None,
            data_path: "simulated".into(),
        };
        crate::train(&cfg, &ds, &Selection::default(), &opts)
            .map_err(|e| PipelineError::Data(format!("training the {} model: {e}", task.name())))
    };
    let gr = train(Task::Gr)?;
    let fe = train(Task::Fe)?;
    let replay_cfg = wristemg_sim::SimConfig {
        seed: seed.wrapping_add(1),
        ..sim
    };
    let replay = wristemg_sim::Task::PROTOCOL
        .iter()
        .map(|&t| wristemg_sim::simulate_recording(&replay_cfg, 0, Hand::Right, t))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| PipelineError::Data(format!("simulating the replay: {e}")))?;
    Ok((gr, fe, replay))
}
