//! The muscle map, per-subject and per-session parameters, and seed derivation.

use crate::config::{PROTOCOL_GESTURES, SimConfig};
use crate::{CHANNELS, SimError};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use wristemg_core::{Gesture, Hand};

/// Mean |x| per channel at rest, raw Myo counts: the "Myo data set, neutral" row of the
/// measured table in `shared/data/README.md` ("What the signals look like", median over the
/// 22 subjects of Côté-Allard et al., 2019). It includes the electrode noise floor.
pub const REST_MEAN_ABS: [f64; CHANNELS] = [1.3, 1.7, 2.3, 2.8, 2.2, 1.4, 1.2, 1.2];

/// Mean |x| per channel while a gesture is held, raw Myo counts, from the same measured table
/// (Myo data set rows). Channel `c` sits over the muscle the paper (section 2.3) names for it:
/// 1 extensor carpi ulnaris, 2 extensor digitorum, 3 extensor carpi radialis, 4 brachioradialis,
/// 5 flexor carpi radialis, 6 palmaris longus, 7 flexor digitorum superficialis, 8 flexor carpi
/// ulnaris; the rows agree with that map (extension drives 1-3, flexion 5-8, ulnar deviation the
/// two ulnar muscles 1 and 8, radial deviation the radial ones 2, 3 and 5).
///
/// The Myo data set's gestures are natural rather than maximal; the pilot's MVC files are
/// consistent with these levels (pilot `mvcext`, channel 2, whole file 15.0 = about a third of
/// 39.3 plus two thirds of rest), so they serve as the MVC hold level.
///
/// Returns `None` for [`Gesture::Neutral`] (use [`REST_MEAN_ABS`]).
///
/// ```
/// let we = wristemg_sim::hold_mean_abs(wristemg_core::Gesture::WristExtension).unwrap();
/// assert_eq!(we[1], 39.3);
/// ```
pub fn hold_mean_abs(g: Gesture) -> Option<[f64; CHANNELS]> {
    Some(match g {
        Gesture::Neutral => return None,
        Gesture::RadialDeviation => [5.1, 15.8, 15.3, 7.4, 9.5, 9.1, 3.0, 2.7],
        Gesture::WristFlexion => [5.4, 8.8, 4.8, 4.6, 10.2, 13.6, 12.8, 10.1],
        Gesture::UlnarDeviation => [23.0, 21.8, 6.4, 3.6, 3.3, 4.1, 11.6, 12.0],
        Gesture::WristExtension => [17.6, 39.3, 25.3, 7.8, 4.3, 3.2, 3.5, 5.3],
        Gesture::HandClose => [9.7, 7.0, 11.2, 8.4, 5.8, 11.9, 7.7, 9.6],
        Gesture::HandOpen => [12.7, 23.9, 15.5, 5.7, 4.4, 4.6, 9.3, 8.7],
    })
}

/// The parameters of one forearm's session: armband placement and strength.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SessionParams {
    /// The forearm.
    pub hand: Hand,
    /// Armband rotation, in channels: electrode `c` reads the muscle map at position
    /// `c + rotation` (linear interpolation around the ring).
    pub rotation_channels: f64,
    /// Gain of each electrode (contact, local fat), multiplies the subject's gain.
    pub channel_gain: [f64; CHANNELS],
    /// Maximal force per gesture in [`PROTOCOL_GESTURES`] order, N.
    pub max_force_n: [f64; 5],
}

impl SessionParams {
    /// The maximal force for a gesture of the protocol, N (`None` for other gestures).
    pub fn max_force_for(&self, g: Gesture) -> Option<f64> {
        PROTOCOL_GESTURES
            .iter()
            .position(|&p| p == g)
            .map(|i| self.max_force_n[i])
    }
}

/// One simulated subject. Drawn from the master seed and the subject's index only, so a
/// subject is the same whatever the size of the cohort.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SubjectParams {
    /// Subject index, from 0.
    pub index: usize,
    /// Subject id, `S01`, `S02`, ...
    pub id: String,
    /// Overall EMG gain (log-normal around 1).
    pub gain: f64,
    /// Dominant hand.
    pub dominant: Hand,
    /// Relative strength, 0..1: where the subject's maximal forces sit in the configured ranges.
    pub strength: f64,
    /// Electromechanical delay, s.
    pub emd_s: f64,
    /// Left forearm session.
    pub left: SessionParams,
    /// Right forearm session.
    pub right: SessionParams,
}

impl SubjectParams {
    /// The session of one forearm.
    pub fn session(&self, hand: Hand) -> Result<&SessionParams, SimError> {
        match hand {
            Hand::Left => Ok(&self.left),
            Hand::Right => Ok(&self.right),
            Hand::Unknown => Err(SimError::InvalidHand),
        }
    }
}

/// The subject id for an index: `S01` for 0.
///
/// ```
/// assert_eq!(wristemg_sim::subject_id(0), "S01");
/// assert_eq!(wristemg_sim::subject_id(11), "S12");
/// ```
pub fn subject_id(index: usize) -> String {
    format!("S{:02}", index + 1)
}

/// Draws the parameters of subject `index` (0-based) from `cfg.seed`.
///
/// ```
/// let cfg = wristemg_sim::SimConfig::default();
/// let a = wristemg_sim::subject_params(&cfg, 0).unwrap();
/// let b = wristemg_sim::subject_params(&cfg, 0).unwrap();
/// assert_eq!(a, b);
/// assert!(a.left.max_force_n[4] >= 150.0 * 0.9 && a.right.max_force_n[4] <= 400.0);
/// ```
pub fn subject_params(cfg: &SimConfig, index: usize) -> Result<SubjectParams, SimError> {
    cfg.validate()?;
    if index >= cfg.subjects {
        return Err(SimError::SubjectOutOfRange {
            subject: index,
            subjects: cfg.subjects,
        });
    }
    Ok(draw_subject(cfg, index))
}

/// [`subject_params`] without validation (the caller has validated `cfg`).
pub(crate) fn draw_subject(cfg: &SimConfig, index: usize) -> SubjectParams {
    let mut rng = rng_for(cfg.seed, &[TAG_SUBJECT, index as u64]);
    let gain = (cfg.subject_gain_sd * gauss_pair(&mut rng).0).exp();
    let dominant = if uniform(&mut rng) < cfg.left_handed_probability {
        Hand::Left
    } else {
        Hand::Right
    };
    let strength = uniform(&mut rng);
    let emd_s = lerp(cfg.emd_s, uniform(&mut rng));
    let mut jitter = [0.0; 5];
    for j in &mut jitter {
        *j = 0.15 * gauss_pair(&mut rng).0;
    }
    let ranges = cfg.max_force_n.in_protocol_order();
    let session = |hand: Hand| {
        let mut rng = rng_for(cfg.seed, &[TAG_SESSION, index as u64, hand_id(hand)]);
        let rotation_channels = cfg.rotation_max_channels * (2.0 * uniform(&mut rng) - 1.0);
        let mut channel_gain = [1.0; CHANNELS];
        for g in &mut channel_gain {
            *g = (cfg.channel_gain_sd * gauss_pair(&mut rng).0).exp();
        }
        let factor = if hand == dominant {
            1.0
        } else {
            cfg.non_dominant_force_factor
        };
        let mut max_force_n = [0.0; 5];
        for (k, f) in max_force_n.iter_mut().enumerate() {
            let pos = (strength + jitter[k]).clamp(0.0, 1.0);
            *f = factor * lerp(ranges[k], pos);
        }
        SessionParams {
            hand,
            rotation_channels,
            channel_gain,
            max_force_n,
        }
    };
    SubjectParams {
        index,
        id: subject_id(index),
        gain,
        dominant,
        strength,
        emd_s,
        left: session(Hand::Left),
        right: session(Hand::Right),
    }
}

/// The rest and active standard deviations of each electrode's EMG source for one session and
/// gesture, after rotation and gains (before crosstalk), in counts.
///
/// Amplitudes are combined as variances: a source at drive `d` has standard deviation
/// `sqrt(rest^2 + (d * active)^2)`, so at full drive its mean |x| equals the table's value.
pub(crate) fn source_sigmas(
    cfg: &SimConfig,
    subject: &SubjectParams,
    session: &SessionParams,
    gesture: Gesture,
) -> ([f64; CHANNELS], [f64; CHANNELS]) {
    // mean |x| of a zero-mean Gaussian is sigma * sqrt(2 / pi).
    let to_sigma = (std::f64::consts::PI / 2.0).sqrt();
    let hold = hold_mean_abs(gesture).unwrap_or(REST_MEAN_ABS);
    let hold = rotate(&hold, session.rotation_channels);
    let rest = rotate(&REST_MEAN_ABS, session.rotation_channels);
    let floor = cfg.noise_floor_counts;
    let mut rest_sigma = [0.0; CHANNELS];
    let mut active_sigma = [0.0; CHANNELS];
    for c in 0..CHANNELS {
        let g = cfg.amplitude_scale * subject.gain * session.channel_gain[c];
        // The table's rest level contains the noise floor, which is added separately.
        let tone = (rest[c] * rest[c] - floor * floor)
            .max(0.25 * rest[c] * rest[c])
            .sqrt();
        let active = (hold[c] * hold[c] - rest[c] * rest[c]).max(0.0).sqrt();
        rest_sigma[c] = g * tone * to_sigma;
        active_sigma[c] = g * active * to_sigma;
    }
    (rest_sigma, active_sigma)
}

/// Rotates a per-channel pattern around the ring by a fractional number of channels:
/// `out[c] = pattern(c + r)`, linearly interpolated.
pub(crate) fn rotate(pattern: &[f64; CHANNELS], r: f64) -> [f64; CHANNELS] {
    let n = CHANNELS as f64;
    let mut out = [0.0; CHANNELS];
    for (c, o) in out.iter_mut().enumerate() {
        let pos = (c as f64 + r).rem_euclid(n);
        let i = pos.floor() as usize % CHANNELS;
        let f = pos - pos.floor();
        *o = (1.0 - f) * pattern[i] + f * pattern[(i + 1) % CHANNELS];
    }
    out
}

// ---- seeds and random numbers -------------------------------------------------------------

pub(crate) const TAG_SUBJECT: u64 = 0x5u64;
pub(crate) const TAG_SESSION: u64 = 0x5e55;
pub(crate) const TAG_PLAN: u64 = 0x91a4;
pub(crate) const TAG_SAMPLES: u64 = 0x5a3b1e;

pub(crate) fn hand_id(hand: Hand) -> u64 {
    match hand {
        Hand::Left => 1,
        Hand::Right => 2,
        Hand::Unknown => 3,
    }
}

/// SplitMix64 finaliser (Steele, Lea and Flood, 2014): a bijective mixer, good enough to
/// turn a tuple of small integers into unrelated seeds.
fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// A 64-bit seed derived from the master seed and a path of identifiers.
pub(crate) fn derive_seed(master: u64, path: &[u64]) -> u64 {
    let mut h = splitmix(master);
    for &p in path {
        h = splitmix(h ^ splitmix(p.wrapping_add(0x632b_e59b_d9b4_e019)));
    }
    h
}

/// A ChaCha8 generator keyed by the derived seed (expanded to 32 bytes with SplitMix64, so
/// the stream depends on this crate's code only, not on `seed_from_u64`'s expansion).
pub(crate) fn rng_from_seed(seed: u64) -> ChaCha8Rng {
    let mut key = [0u8; 32];
    let mut s = seed;
    for chunk in key.chunks_exact_mut(8) {
        s = splitmix(s);
        chunk.copy_from_slice(&s.to_le_bytes());
    }
    ChaCha8Rng::from_seed(key)
}

pub(crate) fn rng_for(master: u64, path: &[u64]) -> ChaCha8Rng {
    rng_from_seed(derive_seed(master, path))
}

/// Uniform in [0, 1) with 53 bits.
#[inline]
pub(crate) fn uniform(rng: &mut ChaCha8Rng) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// Two independent standard normal values (Marsaglia's polar method: no trigonometry).
#[inline]
pub(crate) fn gauss_pair(rng: &mut ChaCha8Rng) -> (f64, f64) {
    loop {
        let u = 2.0 * uniform(rng) - 1.0;
        let v = 2.0 * uniform(rng) - 1.0;
        let s = u * u + v * v;
        if s > 0.0 && s < 1.0 {
            let m = (-2.0 * s.ln() / s).sqrt();
            return (u * m, v * m);
        }
    }
}

pub(crate) fn lerp(r: [f64; 2], t: f64) -> f64 {
    r[0] + (r[1] - r[0]) * t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotation_by_whole_channels_shifts_and_fraction_interpolates() {
        let p = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0];
        assert_eq!(rotate(&p, 1.0), [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 0.0]);
        assert_eq!(rotate(&p, -1.0)[0], 7.0);
        let h = rotate(&p, 0.5);
        assert!((h[0] - 0.5).abs() < 1e-12 && (h[7] - 3.5).abs() < 1e-12);
    }

    #[test]
    fn derived_seeds_differ_by_path_and_master() {
        let a = derive_seed(1, &[TAG_PLAN, 0, 1, 2]);
        assert_ne!(a, derive_seed(1, &[TAG_PLAN, 0, 2, 1]));
        assert_ne!(a, derive_seed(2, &[TAG_PLAN, 0, 1, 2]));
        assert_eq!(a, derive_seed(1, &[TAG_PLAN, 0, 1, 2]));
    }

    #[test]
    fn gaussian_has_unit_variance() {
        let mut rng = rng_from_seed(9);
        let n = 20_000;
        let (mut s, mut s2) = (0.0, 0.0);
        for _ in 0..n / 2 {
            let (a, b) = gauss_pair(&mut rng);
            s += a + b;
            s2 += a * a + b * b;
        }
        let mean = s / n as f64;
        let var = s2 / n as f64 - mean * mean;
        assert!(mean.abs() < 0.03, "mean {mean}");
        assert!((var - 1.0).abs() < 0.05, "var {var}");
    }

    #[test]
    fn subject_does_not_depend_on_cohort_size() {
        let small = SimConfig {
            subjects: 2,
            ..SimConfig::default()
        };
        let big = SimConfig {
            subjects: 9,
            ..SimConfig::default()
        };
        assert_eq!(
            subject_params(&small, 1).unwrap(),
            subject_params(&big, 1).unwrap()
        );
        assert!(matches!(
            subject_params(&small, 2),
            Err(SimError::SubjectOutOfRange { subject: 2, .. })
        ));
    }
}
