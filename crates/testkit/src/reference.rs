//! An envelope written independently of `wristemg-dsp`, for tests that check the crates
//! against the golden vectors without trusting the code under test: every 2nd raw sample,
//! `|x|`, then the golden second-order sections run causally from a zero state (direct form II
//! transposed, each section normalised by its `a0`).

use wristemg_core::Signals;

/// `x` through the sections `sos` (rows `[b0, b1, b2, a0, a1, a2]`) in turn, causally from a
/// zero state.
pub fn causal_sos(x: &[f64], sos: &[[f64; 6]]) -> Vec<f64> {
    let mut y = x.to_vec();
    for s in sos {
        let (b0, b1, b2, a1, a2) = (
            s[0] / s[3],
            s[1] / s[3],
            s[2] / s[3],
            s[4] / s[3],
            s[5] / s[3],
        );
        let (mut z1, mut z2) = (0.0, 0.0);
        for v in y.iter_mut() {
            let xin = *v;
            let out = b0 * xin + z1;
            z1 = b1 * xin - a1 * out + z2;
            z2 = b2 * xin - a2 * out;
            *v = out;
        }
    }
    y
}

/// The envelope of one channel: `|x|` through [`causal_sos`].
pub fn envelope(x: &[f64], sos: &[[f64; 6]]) -> Vec<f64> {
    let rectified: Vec<f64> = x.iter().map(|v| v.abs()).collect();
    causal_sos(&rectified, sos)
}

/// The envelopes of a 200 Hz recording at 100 Hz (samples `0, 2, 4, ...` kept), one vector per
/// channel.
pub fn envelopes_at_half_rate(raw: &Signals, sos: &[[f64; 6]]) -> Vec<Vec<f64>> {
    (0..raw.channels)
        .map(|c| {
            let x: Vec<f64> = raw.channel(c).step_by(2).collect();
            envelope(&x, sos)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pass_through_section_changes_nothing_and_a_gain_scales() {
        let x = [1.0, -2.0, 3.5];
        assert_eq!(causal_sos(&x, &[[1.0, 0.0, 0.0, 1.0, 0.0, 0.0]]), x);
        assert_eq!(
            causal_sos(&x, &[[4.0, 0.0, 0.0, 2.0, 0.0, 0.0]]),
            [2.0, -4.0, 7.0]
        );
        assert_eq!(
            envelope(&x, &[[1.0, 0.0, 0.0, 1.0, 0.0, 0.0]]),
            [1.0, 2.0, 3.5]
        );
    }

    #[test]
    fn a_one_pole_section_follows_its_recursion() {
        // y[n] = x[n] + 0.5 y[n-1]
        let y = causal_sos(&[1.0, 0.0, 0.0, 2.0], &[[1.0, 0.0, 0.0, 1.0, -0.5, 0.0]]);
        assert_eq!(y, [1.0, 0.5, 0.25, 2.125]);
    }

    #[test]
    fn half_rate_keeps_even_samples_per_channel() {
        let raw = Signals::new(2, vec![-1.0, 10.0, 5.0, 20.0, -3.0, 30.0]).unwrap();
        let id = [[1.0, 0.0, 0.0, 1.0, 0.0, 0.0]];
        assert_eq!(
            envelopes_at_half_rate(&raw, &id),
            vec![vec![1.0, 3.0], vec![10.0, 30.0]]
        );
    }
}
