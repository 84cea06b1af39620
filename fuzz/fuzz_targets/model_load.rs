//! The model loader (`wristemg_pipeline::Model::load`), then what `wristemg run` does with a
//! model it accepted: the engine's chain (`wristemg_stream::ChainModel`) built for a 200 Hz
//! source and fed 400 samples of a fixed EMG-like signal. A model file may be refused, but
//! one that loads must run without a panic or a hang.
//!
//! A model file ends with a SHA-256 checksum of its content, so nearly every mutation would be
//! refused there and the checks behind it never reached. The target therefore re-seals each
//! input the way `Model::save` does: any trailing `,"checksum":"<64 hex>"}` is cut off, the
//! SHA-256 of the rest (ending in `}`) is computed, and the trailer written again. What is
//! fuzzed is then the loader's parsing and validation of a consistent file; the checksum's
//! own refusals are tested in crates/pipeline/tests/safety.rs.
#![no_main]
use libfuzzer_sys::fuzz_target;
use sha2::{Digest, Sha256};
use wristemg_pipeline::Model;
use wristemg_stream::{ChainModel, ModelOutput, SampleModel};

const TRAILER_HEAD: &[u8] = b",\"checksum\":\"";
const TRAILER_LEN: usize = TRAILER_HEAD.len() + 64 + 2;

/// `data` with a fresh checksum trailer (see the module docs).
fn sealed(data: &[u8]) -> Vec<u8> {
    let body = match data.len().checked_sub(TRAILER_LEN) {
        Some(n) if data[n..].starts_with(TRAILER_HEAD) && data.ends_with(b"\"}") => &data[..n],
        _ => data.strip_suffix(b"}").unwrap_or(data),
    };
    let mut h = Sha256::new();
    h.update(body);
    h.update(b"}");
    let hex: String = h.finalize().iter().map(|b| format!("{b:02x}")).collect();
    let mut out = Vec::with_capacity(body.len() + TRAILER_LEN);
    out.extend_from_slice(body);
    out.extend_from_slice(TRAILER_HEAD);
    out.extend_from_slice(hex.as_bytes());
    out.extend_from_slice(b"\"}");
    out
}

fuzz_target!(|data: &[u8]| {
    let path = wristemg_fuzz::input_file("model.json", &sealed(data));
    let Ok(model) = Model::load(&path) else {
        return;
    };
    let Ok(mut chain) = ChainModel::new(model, 200.0) else {
        return;
    };
    let k = chain.channels();
    let mut emg = vec![0.0; k];
    let mut out = ModelOutput::default();
    for i in 0..400u32 {
        for (c, v) in emg.iter_mut().enumerate() {
            // A deterministic signal in the Myo's range, different per channel.
            *v = (((i * 37 + c as u32 * 101) % 61) as f64 - 30.0) * (1.0 + c as f64 * 0.5);
        }
        chain.process(&emg, &mut out);
    }
});
