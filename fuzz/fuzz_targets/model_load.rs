//! The model loader (`wristemg_pipeline::Model::load`), then what `wristemg run` does with a
//! model it accepted: the engine's chain (`wristemg_stream::ChainModel`) built for a 200 Hz
//! source and fed 400 samples of a fixed EMG-like signal. A model file may be refused, but
//! one that loads must run without a panic or a hang.
#![no_main]
use libfuzzer_sys::fuzz_target;
use wristemg_pipeline::Model;
use wristemg_stream::{ChainModel, Estimate, SampleModel};

fuzz_target!(|data: &[u8]| {
    let path = wristemg_fuzz::input_file("model.json", data);
    let Ok(model) = Model::load(&path) else {
        return;
    };
    let Ok(mut chain) = ChainModel::new(model, 200.0) else {
        return;
    };
    let k = chain.channels();
    let mut emg = vec![0.0; k];
    let mut out = Estimate::default();
    for i in 0..400u32 {
        for (c, v) in emg.iter_mut().enumerate() {
            // A deterministic signal in the Myo's range, different per channel.
            *v = (((i * 37 + c as u32 * 101) % 61) as f64 - 30.0) * (1.0 + c as f64 * 0.5);
        }
        chain.process(&emg, &mut out);
    }
});
