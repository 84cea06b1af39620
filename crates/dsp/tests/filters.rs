//! Filter design and the streaming stages, checked against specifications and simple oracles.

use proptest::prelude::*;
use wristemg_core::{Gesture, LabelSource, Meta, Recording, Signals};
use wristemg_dsp::*;
use wristemg_testkit::isclose;

/// The digital Butterworth magnitude after the bilinear transform:
/// `|H(f)|^2 = 1 / (1 + (tan(pi f / fs) / tan(pi fc / fs))^(2N))`.
fn butterworth_gain(order: usize, fc: f64, fs: f64, f: f64) -> f64 {
    let r = (std::f64::consts::PI * f / fs).tan() / (std::f64::consts::PI * fc / fs).tan();
    1.0 / (1.0 + r.powi(2 * order as i32)).sqrt()
}

#[test]
fn butterworth_frequency_response_meets_its_specification() {
    for order in 1..=8 {
        for (fc, fs) in [(5.0, 100.0), (1.0, 100.0), (20.0, 200.0), (40.0, 100.0)] {
            let sos = butterworth_lowpass(order, fc, fs).unwrap();
            assert_eq!(sos.len(), order.div_ceil(2));
            assert!(
                isclose(sos.gain_at(0.0, fs), 1.0, 0.0, 1e-12),
                "DC, order {order}"
            );
            let at_fc = sos.gain_db(fc, fs);
            assert!(
                (at_fc + 3.010_299_956_6).abs() < 1e-8,
                "order {order} fc {fc}: {at_fc} dB"
            );
            for frac in [0.05, 0.3, 0.7, 1.3, 1.9] {
                let f = (fc * frac).min(0.49 * fs);
                let want = butterworth_gain(order, fc, fs, f);
                let got = sos.gain_at(f, fs);
                assert!(
                    isclose(got, want, 1e-9, 1e-14),
                    "order {order} fc {fc} fs {fs} f {f}: {got} vs {want}"
                );
            }
            // Roll-off: one octave above the cut-off (well below Nyquist) loses about
            // 6 dB per order.
            if 2.0 * fc < 0.1 * fs {
                let drop = sos.gain_db(fc, fs) - sos.gain_db(2.0 * fc, fs);
                assert!(
                    drop > 6.0 * order as f64 - 3.5 && drop < 6.03 * order as f64,
                    "order {order}: {drop} dB per octave"
                );
            }
            // All zeros at z = -1: nothing passes at Nyquist.
            assert!(sos.gain_at(fs / 2.0, fs) < 1e-9);
        }
    }
}

#[test]
fn odd_order_follows_scipy_section_layout() {
    // scipy.signal.butter(3, 0.1, output='sos')[0]: the real pole (paired with the origin)
    // comes first and carries the gain; the complex pair follows with zeros [1, 1, 0]. The
    // complex pair's placement is covered by the frequency-response test above.
    let want0 = [
        0.002898194633721,
        0.005796389267443,
        0.002898194633721,
        1.0,
        -0.726542528005361,
        0.0,
    ];
    let got = butterworth_lowpass(3, 5.0, 100.0).unwrap().rows();
    for (g, w) in got[0].iter().zip(&want0) {
        assert!(isclose(*g, *w, 1e-9, 1e-12), "{got:?}");
    }
    assert_eq!(got[1][..4], [1.0, 1.0, 0.0, 1.0], "{got:?}");
    assert!(got[1][5] > 0.0 && got[1][5] < 1.0, "{got:?}");
}

#[test]
fn butterworth_rejects_bad_parameters() {
    assert!(matches!(
        butterworth_lowpass(0, 5.0, 100.0),
        Err(DspError::InvalidParameter { name: "order", .. })
    ));
    for fc in [50.0, 60.0, 0.0, -1.0, f64::NAN] {
        assert!(matches!(
            butterworth_lowpass(4, fc, 100.0),
            Err(DspError::CutoffOutOfRange { .. })
        ));
    }
    assert!(butterworth_lowpass(4, 5.0, f64::INFINITY).is_err());
    assert!(butterworth_lowpass(4, 5.0, 0.0).is_err());
    let msg = butterworth_lowpass(4, 50.0, 100.0).unwrap_err().to_string();
    assert!(msg.contains("Nyquist") && msg.contains("50"), "{msg}");
}

#[test]
fn sos_rows_are_validated_and_normalised() {
    assert!(Sos::from_rows(&[]).is_err());
    assert!(matches!(
        Sos::from_rows(&[[1.0, 0.0, 0.0, 0.0, 0.0, 0.0]]),
        Err(DspError::BadSection { section: 0, .. })
    ));
    assert!(
        Sos::from_rows(&[
            [1.0, 0.0, 0.0, 1.0, 0.0, 0.0],
            [f64::NAN, 0.0, 0.0, 1.0, 0.0, 0.0]
        ])
        .is_err()
    );
    let s = Sos::from_rows(&[[2.0, 4.0, 2.0, 2.0, 1.0, 0.5]]).unwrap();
    assert_eq!(s.rows(), vec![[1.0, 2.0, 1.0, 1.0, 0.5, 0.25]]);
    assert!(SosFilter::new(s, 0).is_err());
}

/// Direct-form I on the expanded transfer function: an independent oracle for the cascade.
fn direct_form(sos: &Sos, x: &[f64]) -> Vec<f64> {
    let mut b = vec![1.0];
    let mut a = vec![1.0];
    let conv = |p: &[f64], q: &[f64]| {
        let mut r = vec![0.0; p.len() + q.len() - 1];
        for (i, pi) in p.iter().enumerate() {
            for (j, qj) in q.iter().enumerate() {
                r[i + j] += pi * qj;
            }
        }
        r
    };
    for s in sos.sections() {
        b = conv(&b, &s.b);
        a = conv(&a, &[1.0, s.a[0], s.a[1]]);
    }
    let mut y = vec![0.0; x.len()];
    for n in 0..x.len() {
        let mut acc = 0.0;
        for (k, bk) in b.iter().enumerate() {
            if n >= k {
                acc += bk * x[n - k];
            }
        }
        for (k, ak) in a.iter().enumerate().skip(1) {
            if n >= k {
                acc -= ak * y[n - k];
            }
        }
        y[n] = acc;
    }
    y
}

#[test]
fn cascade_matches_direct_form_and_channels_are_independent() {
    let sos = butterworth_lowpass(4, 5.0, 100.0).unwrap();
    let x: Vec<f64> = (0..300).map(|i| ((i * 37) % 23) as f64 - 11.0).collect();
    let want = direct_form(&sos, &x);
    let mut f = SosFilter::new(sos.clone(), 1).unwrap();
    let got: Vec<f64> = x.iter().map(|&v| f.process(v)).collect();
    for (i, (g, w)) in got.iter().zip(&want).enumerate() {
        assert!(isclose(*g, *w, 1e-9, 1e-9), "sample {i}: {g} vs {w}");
    }
    // Three channels: channel 1 carries x, the others something else; channel 1 must not care.
    let mut m = SosFilter::new(sos.clone(), 3).unwrap();
    let mut out = [0.0; 3];
    for (i, &v) in x.iter().enumerate() {
        m.process_frame(&[100.0, v, -(i as f64)], &mut out);
        assert_eq!(out[1], got[i]);
    }
    // reset = a fresh filter; block = per-sample.
    m.reset();
    f.reset();
    let mut ys = vec![0.0; x.len()];
    f.process_block(&x, &mut ys);
    assert_eq!(ys, got);
    assert_eq!(m.process_channel(1, x[0]), got[0]);
}

#[test]
fn filtfilt_has_zero_phase_and_keeps_constants() {
    let sos = butterworth_lowpass(4, 5.0, 100.0).unwrap();
    assert_eq!(filtfilt_padlen(&sos), 15);
    assert_eq!(
        filtfilt_padlen(&butterworth_lowpass(3, 5.0, 100.0).unwrap()),
        12
    );
    let c = filtfilt(&sos, &[-3.5; 40]).unwrap();
    assert!(c.iter().all(|v| isclose(*v, -3.5, 0.0, 1e-9)), "{c:?}");
    // A 1 Hz sine is passed with gain |H|^2 and no delay (a causal pass would lag it).
    let x: Vec<f64> = (0..1000)
        .map(|i| (2.0 * std::f64::consts::PI * i as f64 / 100.0).sin())
        .collect();
    let g2 = sos.gain_at(1.0, 100.0).powi(2);
    let y = filtfilt(&sos, &x).unwrap();
    for i in 200..800 {
        assert!(
            (y[i] - g2 * x[i]).abs() < 1e-4,
            "sample {i}: {} vs {}",
            y[i],
            x[i]
        );
    }
    let mut causal = SosFilter::new(sos.clone(), 1).unwrap();
    let yc: Vec<f64> = x.iter().map(|&v| causal.process(v)).collect();
    assert!(
        (200..800).any(|i| (yc[i] - x[i]).abs() > 0.1),
        "the causal pass lags"
    );
    assert!(matches!(
        filtfilt(&sos, &[1.0; 15]),
        Err(DspError::TooShort {
            len: 15,
            needed: 15,
            ..
        })
    ));
    assert!(matches!(
        filtfilt(&sos, &[1.0, f64::NAN].repeat(20)),
        Err(DspError::NonFinite { index: 1, .. })
    ));
    let two = Signals::new(2, x.iter().flat_map(|&v| [v, 2.0 * v]).collect()).unwrap();
    let yy = filtfilt_signals(&sos, &two).unwrap();
    assert_eq!(yy.channel_vec(0), y);
}

#[test]
fn envelope_rectifies_then_filters() {
    let sos = butterworth_lowpass(2, 1.0, 100.0).unwrap();
    let x = Signals::new(2, vec![-1.0, 2.0, 3.0, -4.0, -5.0, 6.0]).unwrap();
    let env = envelope(&sos, &x).unwrap();
    let mut f = SosFilter::new(sos.clone(), 2).unwrap();
    let mut out = [0.0; 2];
    for (i, r) in x.rows().enumerate() {
        let mut abs = [0.0; 2];
        rectify_frame(r, &mut abs);
        f.process_frame(&abs, &mut out);
        assert_eq!(env.row(i), out);
    }
    let mut e = Envelope::new(sos, 3).unwrap();
    assert!(matches!(
        e.process_signals(&x),
        Err(DspError::ChannelMismatch {
            expected: 3,
            got: 2,
            ..
        })
    ));
    assert_eq!(
        e.process(-2.0),
        e.sos().gain_at(0.0, 1.0) * 0.0 + {
            let mut g = SosFilter::new(e.sos().clone(), 1).unwrap();
            g.process(2.0)
        }
    );
}

#[test]
fn decimator_keeps_every_factor_th_sample_and_carries_labels() {
    assert!(Decimator::new(0).is_err());
    let mut d = Decimator::new(3).unwrap();
    let kept: Vec<usize> = (0..10).filter(|_| d.keep()).collect();
    assert_eq!(kept, [0, 3, 6, 9]);
    let emg = Signals::new(1, (0..7).map(f64::from).collect()).unwrap();
    let mut rec = Recording::new(Meta::default(), 200.0, emg);
    rec.time_s = Some((0..7).map(|i| i as f64 / 200.0).collect());
    rec.label_all(Gesture::WristFlexion, LabelSource::FileName);
    let r = decimate_recording(&rec, 2).unwrap();
    assert_eq!(r.emg.data, vec![0.0, 2.0, 4.0, 6.0]);
    assert_eq!(r.rate_hz, 100.0);
    assert_eq!(r.time_s.as_ref().unwrap().len(), 4);
    assert!(r.validate().is_ok());
}

#[test]
fn percentile_follows_numpy_linear() {
    // numpy.percentile([3, 1, 4, 1, 5, 9, 2, 6], q) for q = 0, 10, 50, 95, 100.
    let v = [3.0, 1.0, 4.0, 1.0, 5.0, 9.0, 2.0, 6.0];
    for (q, want) in [
        (0.0, 1.0),
        (10.0, 1.0),
        (50.0, 3.5),
        (95.0, 7.95),
        (100.0, 9.0),
    ] {
        let got = percentile(&v, q).unwrap();
        assert!(isclose(got, want, 1e-12, 1e-12), "q {q}: {got}");
    }
    assert!(percentile(&[], 50.0).is_err());
    assert!(percentile(&[1.0], 101.0).is_err());
    assert!(matches!(
        percentile(&[1.0, f64::INFINITY], 50.0),
        Err(DspError::NonFinite { index: 1, .. })
    ));
}

#[test]
fn normaliser_names_a_bad_channel() {
    let e = Normaliser::from_scales(vec![1.0, f64::NAN, 2.0]).unwrap_err();
    assert!(matches!(e, DspError::BadScale { channel: 1, .. }));
    assert!(e.to_string().contains("channel 1"), "{e}");
    // A silent channel in the calibration data.
    let cal = Signals::new(2, vec![1.0, 0.0, 2.0, 0.0, 3.0, 0.0]).unwrap();
    assert!(matches!(
        Normaliser::from_calibration(&[&cal], 95.0),
        Err(DspError::BadScale {
            channel: 1,
            value: 0.0
        })
    ));
    let n = Normaliser::from_scales(vec![2.0, 4.0, 8.0]).unwrap();
    assert_eq!(n.select(&[2, 0]).unwrap().scales(), [8.0, 2.0]);
    assert!(n.select(&[3]).is_err());
}

fn steps(n: usize, on: &[(usize, usize, usize, f64)], k: usize) -> Signals {
    // Low rest noise on every channel plus rectangular activity (start, end, channel, level).
    let mut data = vec![0.0; n * k];
    for t in 0..n {
        for c in 0..k {
            data[t * k + c] = 0.05 + 0.02 * (((t * 13 + c * 7) % 17) as f64 / 17.0);
        }
    }
    for &(s, e, c, lvl) in on {
        for t in s..e {
            data[t * k + c] += lvl;
        }
    }
    Signals::new(k, data).unwrap()
}

#[test]
fn onsets_of_synthetic_steps() {
    let p = OnsetParams::default();
    // Two activities on different channels with different amplitudes.
    let env = steps(2500, &[(500, 1000, 0, 3.0), (1500, 2000, 2, 0.8)], 3);
    let seg = detect_active_segments(&env, &p).unwrap();
    assert_eq!(
        seg,
        vec![
            Segment {
                start: 500,
                end: 1000
            },
            Segment {
                start: 1500,
                end: 2000
            }
        ]
    );
    // A 0.3 s blip is dropped; a 0.2 s dip inside an activity is closed.
    let env = steps(
        2500,
        &[
            (300, 330, 1, 2.0),
            (800, 1100, 1, 2.0),
            (1120, 1400, 1, 2.0),
        ],
        2,
    );
    let seg = detect_active_segments(&env, &p).unwrap();
    assert_eq!(
        seg,
        vec![Segment {
            start: 800,
            end: 1400
        }]
    );
    // Chatter between the two thresholds does not split a segment (hysteresis).
    let mut data: Vec<f64> = (0..1000)
        .map(|t| if (300..700).contains(&t) { 1.0 } else { 0.05 })
        .collect();
    for t in (400..600).step_by(2) {
        data[t] = 0.45; // below on (0.5 of the way) but above off (0.3)
    }
    let seg = detect_active_segments(&Signals::new(1, data).unwrap(), &p).unwrap();
    assert_eq!(
        seg,
        vec![Segment {
            start: 300,
            end: 700
        }]
    );
    // No contrast, no segments.
    let flat = steps(1000, &[], 2);
    assert!(detect_active_segments(&flat, &p).unwrap().is_empty());
    let bad = OnsetParams {
        off_fraction: 0.8,
        ..OnsetParams::default()
    };
    assert!(detect_active_segments(&flat, &bad).is_err());
    assert!(detect_active_segments(&Signals::new(2, vec![]).unwrap(), &p).is_err());
}

proptest! {
    #[test]
    fn chunked_envelope_equals_whole(
        x in prop::collection::vec(-128.0f64..128.0, 2..400),
        cuts in prop::collection::vec(0usize..200, 0..6),
    ) {
        let k = 2;
        let n = x.len() / k;
        let sig = Signals::new(k, x[..n * k].to_vec()).unwrap();
        let whole = envelope(&butterworth_lowpass(4, 5.0, 100.0).unwrap(), &sig).unwrap();
        let mut env = Envelope::butterworth(4, 5.0, 100.0, k).unwrap();
        let mut bounds: Vec<usize> = cuts.into_iter().map(|c| c.min(n)).collect();
        bounds.push(0);
        bounds.push(n);
        bounds.sort();
        let mut got = Vec::new();
        for w in bounds.windows(2) {
            got.extend(env.process_signals(&sig.slice(w[0], w[1])).unwrap().data);
        }
        prop_assert_eq!(got, whole.data);
    }

    #[test]
    fn percentile_is_monotone_and_bounded(
        v in prop::collection::vec(-1e6f64..1e6, 1..100), q1 in 0.0f64..100.0, q2 in 0.0f64..100.0,
    ) {
        let (lo, hi) = if q1 <= q2 { (q1, q2) } else { (q2, q1) };
        let a = percentile(&v, lo).unwrap();
        let b = percentile(&v, hi).unwrap();
        prop_assert!(a <= b);
        let min = v.iter().copied().fold(f64::INFINITY, f64::min);
        let max = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        prop_assert!(min <= a && b <= max);
        prop_assert_eq!(percentile(&v, 0.0).unwrap(), min);
        prop_assert_eq!(percentile(&v, 100.0).unwrap(), max);
    }

    #[test]
    fn normalised_calibration_has_unit_scale(
        v in prop::collection::vec(0.1f64..100.0, 3..90),
    ) {
        let n = v.len() / 3;
        let sig = Signals::new(3, v[..n * 3].to_vec()).unwrap();
        let norm = Normaliser::from_calibration(&[&sig], 95.0).unwrap();
        let z = norm.process_signals(&sig).unwrap();
        let again = Normaliser::from_calibration(&[&z], 95.0).unwrap();
        for s in again.scales() {
            prop_assert!(isclose(*s, 1.0, 1e-12, 0.0));
        }
    }
}
