//! Labels from onset detection: better than the protocol's equal fifths and thirds for the
//! pilot logger's `dynamic` and `mvc*` recordings, whose real durations differ from the
//! protocol's (the data README: `dynamic` files last 27.5-35.9 s, not 25 s).
//!
//! The envelope (|x|, then the chain's envelope low-pass from its [`PreprocessConfig`],
//! 4th-order 5 Hz in the reference settings, run forward-backward at the recording's own
//! rate so that boundaries are not delayed: [`zero_phase_envelope`]) goes to [`wristemg_dsp::detect_active_segments`]. A
//! `dynamic` recording must show exactly two active segments (flexion, then extension); an
//! `mvc*` recording exactly one (the hold). Anything else keeps the protocol labels and adds
//! a quirk saying why, so no recording is silently relabelled wrongly.

use crate::config::PreprocessConfig;
use crate::error::PipelineError;
use crate::prepare::zero_phase_envelope;
use wristemg_core::{Gesture, LabelSource, Phase, Quirk, Recording};
use wristemg_dsp::{OnsetParams, Segment, detect_active_segments};

/// What the protocol expects: the gesture of each active segment, in order.
fn expected(rec: &Recording) -> Option<Vec<Gesture>> {
    let t = rec.meta.task.to_ascii_lowercase();
    match t.as_str() {
        "dynamic" => Some(vec![Gesture::WristFlexion, Gesture::WristExtension]),
        "mvcflex" => Some(vec![Gesture::WristFlexion]),
        "mvcext" => Some(vec![Gesture::WristExtension]),
        _ => None,
    }
}

/// Relabels a protocol recording from onset detection. Returns true when relabelled; false
/// (with a quirk) when the segments do not fit the protocol, or when the task has no
/// protocol timing (static holds keep their whole-file label). The envelope uses `cfg`'s
/// low-pass.
pub fn relabel_onset(rec: &mut Recording, cfg: &PreprocessConfig) -> Result<bool, PipelineError> {
    let Some(gestures) = expected(rec) else {
        return Ok(false);
    };
    let src = rec.meta.source.display().to_string();
    let env = zero_phase_envelope(&rec.emg, rec.rate_hz, cfg, &src)?;
    let segs: Vec<Segment> = detect_active_segments(&env, &OnsetParams::default())
        .map_err(|e| PipelineError::dsp(rec.meta.source.display().to_string(), e))?;
    if segs.len() != gestures.len() {
        rec.quirks.push(Quirk {
            kind: "onset_mismatch".into(),
            detail: format!(
                "onset detection found {} active segments where the {} protocol has {}; kept \
                 the protocol-timing labels",
                segs.len(),
                rec.meta.task,
                gestures.len()
            ),
        });
        return Ok(false);
    }
    let n = rec.len();
    let mut g = vec![Some(Gesture::Neutral); n];
    let mut p = vec![Some(Phase::Rest); n];
    for (s, &gest) in segs.iter().zip(&gestures) {
        for i in s.start..s.end.min(n) {
            g[i] = Some(gest);
            p[i] = Some(Phase::Hold);
        }
        for slot in p.iter_mut().skip(s.end.min(n)) {
            *slot = Some(Phase::Relax);
        }
    }
    rec.labels.gesture = Some(g);
    rec.labels.phase = Some(p);
    rec.labels.source = LabelSource::Onset;
    Ok(true)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ChainConfig;
    use wristemg_core::testing::data_path;

    fn p1_dynamic() -> Recording {
        let dir = data_path("wrist-effort-pilot/P1");
        let path = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .find(|p| p.to_string_lossy().contains("dynamic"))
            .unwrap();
        wristemg_io::read_recording(&path, &wristemg_io::ReadOptions::default()).unwrap()
    }

    /// The onset envelope is the chain's: its low-pass comes from the config (it was a
    /// hard-coded 4th-order 5 Hz filter), so another cut-off moves the segment boundaries.
    #[test]
    fn onset_envelope_follows_the_configured_low_pass() {
        let reference = ChainConfig::reference().preprocess;
        let mut a = p1_dynamic();
        assert!(relabel_onset(&mut a, &reference).unwrap());
        assert_eq!(a.labels.source, LabelSource::Onset);
        let mut slow = reference.clone();
        slow.envelope_cutoff_hz = 0.5;
        let mut b = p1_dynamic();
        let relabelled = relabel_onset(&mut b, &slow).unwrap();
        assert!(
            !relabelled || a.labels.gesture != b.labels.gesture,
            "a 0.5 Hz envelope gave the 5 Hz envelope's labels"
        );
    }
}
