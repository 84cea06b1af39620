//! The streaming extractor against direct per-window recomputation, chunking invariance and
//! the features' algebraic invariants.

use proptest::prelude::*;
use wristemg_core::Signals;
use wristemg_features::*;
use wristemg_testkit::isclose;

/// Obvious per-window formulas, written independently of the crate (AR by Gaussian
/// elimination on the Toeplitz system rather than Levinson-Durbin).
fn naive(spec: &FeatureSpec, windows: &[Vec<f64>]) -> Vec<f64> {
    let mut out = Vec::new();
    for x in windows {
        let n = x.len() as f64;
        let mean = x.iter().sum::<f64>() / n;
        let denom = match spec.variance {
            Variance::Population => n,
            Variance::Sample => n - 1.0,
        };
        let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / denom;
        for f in &spec.per_channel {
            match f {
                ChannelFeature::Mav => out.push(x.iter().map(|v| v.abs()).sum::<f64>() / n),
                ChannelFeature::Rms => out.push((x.iter().map(|v| v * v).sum::<f64>() / n).sqrt()),
                ChannelFeature::Var => out.push(var),
                ChannelFeature::Std => out.push(var.sqrt()),
                ChannelFeature::Max => out.push(x.iter().cloned().fold(f64::MIN, f64::max)),
                ChannelFeature::Min => out.push(x.iter().cloned().fold(f64::MAX, f64::min)),
                ChannelFeature::Wl => out.push((1..x.len()).map(|i| (x[i] - x[i - 1]).abs()).sum()),
                ChannelFeature::Ar => {
                    let p = spec.ar_order;
                    let y: Vec<f64> = x.iter().map(|v| v - mean).collect();
                    let r: Vec<f64> = (0..=p)
                        .map(|k| (0..y.len() - k).map(|i| y[i] * y[i + k]).sum::<f64>() / n)
                        .collect();
                    let mut m: Vec<Vec<f64>> = (0..p)
                        .map(|i| {
                            let mut row: Vec<f64> = (0..p)
                                .map(|j| r[(i as isize - j as isize).unsigned_abs()])
                                .collect();
                            row.push(r[i + 1]);
                            row
                        })
                        .collect();
                    for i in 0..p {
                        let piv = (i..p)
                            .max_by(|&a, &b| m[a][i].abs().total_cmp(&m[b][i].abs()))
                            .unwrap();
                        m.swap(i, piv);
                        let pivot_row = m[i].clone();
                        for (k, row) in m.iter_mut().enumerate() {
                            if k != i {
                                let f = row[i] / pivot_row[i];
                                for (v, pv) in row.iter_mut().zip(&pivot_row).skip(i) {
                                    *v -= f * pv;
                                }
                            }
                        }
                    }
                    out.extend((0..p).map(|i| m[i][p] / m[i][i]));
                }
                ChannelFeature::Zc => {
                    let mut c = 0.0;
                    for i in 1..x.len() {
                        let opposite =
                            (x[i] > 0.0 && x[i - 1] < 0.0) || (x[i] < 0.0 && x[i - 1] > 0.0);
                        if opposite && (x[i] - x[i - 1]).abs() >= spec.threshold {
                            c += 1.0;
                        }
                    }
                    out.push(c);
                }
                ChannelFeature::Ssc => {
                    let mut c = 0.0;
                    for i in 1..x.len().saturating_sub(1) {
                        let peak = x[i] > x[i - 1] && x[i] > x[i + 1];
                        let trough = x[i] < x[i - 1] && x[i] < x[i + 1];
                        let big = (x[i] - x[i - 1]) * (x[i] - x[i + 1]) >= spec.threshold.powi(2);
                        if (peak || trough) && big {
                            c += 1.0;
                        }
                    }
                    out.push(c);
                }
                ChannelFeature::Wamp => out.push(
                    (1..x.len())
                        .filter(|&i| (x[i] - x[i - 1]).abs() >= spec.threshold)
                        .count() as f64,
                ),
                ChannelFeature::Lscale => {
                    // Hosking's unbiased estimator from the order statistics: l2 = 2 b1 - b0.
                    let mut s = x.clone();
                    s.sort_by(f64::total_cmp);
                    let b0 = mean;
                    let b1 = s
                        .iter()
                        .enumerate()
                        .map(|(i, v)| i as f64 / (n - 1.0) * v)
                        .sum::<f64>()
                        / n;
                    out.push(2.0 * b1 - b0);
                }
                ChannelFeature::Mfl => {
                    let ss: f64 = (1..x.len()).map(|i| (x[i] - x[i - 1]).powi(2)).sum();
                    out.push(ss.sqrt().max(1e-12).log10());
                }
                ChannelFeature::Msr => out.push(x.iter().map(|v| v.abs().sqrt()).sum::<f64>() / n),
                ChannelFeature::Mean => out.push(mean),
            }
        }
    }
    if spec.spatial {
        let last: Vec<f64> = windows.iter().map(|w| *w.last().unwrap()).collect();
        let k = last.len() as f64;
        let mean = last.iter().sum::<f64>() / k;
        out.push(mean);
        out.push((last.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / k).sqrt());
        out.push(last.iter().cloned().fold(f64::MIN, f64::max));
        out.push(last.iter().cloned().fold(f64::MAX, f64::min));
    }
    out
}

fn spec_strategy() -> impl Strategy<Value = FeatureSpec> {
    (
        2usize..30,
        1usize..6,
        any::<bool>(),
        prop::sample::subsequence(
            [
                ChannelFeature::ALL.as_slice(),
                ChannelFeature::RAW_TD.as_slice(),
                [ChannelFeature::Mean].as_slice(),
            ]
            .concat(),
            1..=15,
        ),
        any::<bool>(),
        0.0f64..0.5,
    )
        .prop_map(
            |(window, p, spatial, per_channel, sample, threshold)| FeatureSpec {
                window,
                ar_order: p.min(window - 1),
                per_channel,
                spatial,
                variance: if sample {
                    Variance::Sample
                } else {
                    Variance::Population
                },
                threshold,
            },
        )
}

proptest! {
    #[test]
    fn streaming_matches_direct_recomputation(
        spec in spec_strategy(),
        k in 1usize..5,
        len in 0usize..80,
        seed in any::<u64>(),
    ) {
        // Deterministic pseudo-random envelope-like data from the seed (a 64-bit LCG).
        let mut s = seed | 1;
        let data: Vec<f64> = (0..len * k).map(|_| {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 0.5
        }).collect();
        let sig = Signals::new(k, data).unwrap();
        let mut fx = FeatureExtractor::new(spec.clone(), k).unwrap();
        let mut out = vec![0.0; spec.len(k)];
        let mut direct = vec![0.0; spec.len(k)];
        for t in 0..len {
            let ready = fx.push(sig.row(t));
            prop_assert_eq!(ready, t + 1 >= spec.window);
            if !ready { continue; }
            fx.features(&mut out);
            let windows: Vec<Vec<f64>> = (0..k)
                .map(|c| (t + 1 - spec.window..=t).map(|i| sig.row(i)[c]).collect())
                .collect();
            let want = naive(&spec, &windows);
            for (j, (g, w)) in out.iter().zip(&want).enumerate() {
                prop_assert!(isclose(*g, *w, 1e-7, 1e-9), "t {} col {}: {} vs {}", t, j, g, w);
            }
            // The public per-window function is the same code path, bit for bit.
            let refs: Vec<&[f64]> = windows.iter().map(|w| w.as_slice()).collect();
            window_features(&spec, &refs, &mut direct);
            prop_assert_eq!(&direct, &out);
        }
    }

    #[test]
    fn chunking_does_not_change_features(
        k in 1usize..4,
        x in prop::collection::vec(-1.0f64..2.0, 0..240),
        cuts in prop::collection::vec(0usize..80, 0..6),
    ) {
        let n = x.len() / k;
        let sig = Signals::new(k, x[..n * k].to_vec()).unwrap();
        let spec = FeatureSpec::paper();
        let whole = batch_features(&spec, &sig).unwrap();
        let mut bounds: Vec<usize> = cuts.into_iter().map(|c| c.min(n)).collect();
        bounds.extend([0, n]);
        bounds.sort();
        let mut fx = FeatureExtractor::new(spec, k).unwrap();
        let mut data = Vec::new();
        let mut first = None;
        for w in bounds.windows(2) {
            let m = fx.process_signals(&sig.slice(w[0], w[1])).unwrap();
            if !m.is_empty() && first.is_none() {
                first = Some(w[0] + m.first_sample);
            }
            data.extend(m.data);
        }
        prop_assert_eq!(&data, &whole.data);
        if !whole.is_empty() {
            prop_assert_eq!(first, Some(whole.first_sample));
        }
    }

    #[test]
    fn invariants_hold(x in prop::collection::vec(-3.0f64..3.0, 20..120)) {
        let sig = Signals::new(1, x).unwrap();
        let m = batch_features(&FeatureSpec::paper(), &sig).unwrap();
        for r in m.rows() {
            let (mav, rms, var, std, max, min, wl) = (r[0], r[1], r[2], r[3], r[4], r[5], r[6]);
            prop_assert!(mav >= 0.0 && rms >= mav * (1.0 - 1e-12));
            prop_assert!(var >= 0.0 && isclose(std * std, var, 1e-12, 1e-15));
            prop_assert!(min <= max && wl >= 0.0 && wl >= max - min - 1e-12);
            // K = 1: the spatial features are kept; std 0, the others the current sample.
            prop_assert_eq!(r[12], 0.0);
            prop_assert!(r[11] == r[13] && r[13] == r[14]);
        }
    }
}

#[test]
fn spatial_features_use_the_latest_frame() {
    let spec = FeatureSpec {
        window: 2,
        ..FeatureSpec::paper()
    };
    let spec = FeatureSpec {
        ar_order: 1,
        ..spec
    };
    let mut fx = FeatureExtractor::new(spec.clone(), 3).unwrap();
    fx.push(&[9.0, 9.0, 9.0]);
    assert!(fx.push(&[1.0, 2.0, 6.0]));
    let mut out = vec![0.0; spec.len(3)];
    fx.features(&mut out);
    let s = &out[out.len() - 4..];
    assert_eq!(s, [3.0, (14.0f64 / 3.0).sqrt(), 6.0, 1.0]);
    assert_eq!(fx.window(2), [9.0, 6.0]);
    fx.reset();
    assert!(!fx.is_ready());
    assert!(!fx.push(&[0.0; 3]));
}

#[test]
fn constant_window_gives_zero_ar() {
    let sig = Signals::new(1, vec![0.25; 30]).unwrap();
    let m = batch_features(&FeatureSpec::paper(), &sig).unwrap();
    for r in m.rows() {
        assert_eq!(&r[7..11], [0.0; 4]);
        assert_eq!(r[2], 0.0);
        assert_eq!(r[6], 0.0);
    }
}

#[test]
fn bad_specs_and_shapes_are_rejected() {
    let p = FeatureSpec::paper();
    for bad in [
        FeatureSpec {
            window: 0,
            ..p.clone()
        },
        FeatureSpec {
            ar_order: 0,
            ..p.clone()
        },
        FeatureSpec {
            ar_order: 20,
            ..p.clone()
        },
        FeatureSpec {
            window: 100,
            ar_order: MAX_AR_ORDER + 1,
            ..p.clone()
        },
        FeatureSpec {
            per_channel: vec![ChannelFeature::Mav, ChannelFeature::Mav],
            ..p.clone()
        },
        FeatureSpec {
            per_channel: vec![],
            spatial: false,
            ..p.clone()
        },
        FeatureSpec {
            window: 1,
            per_channel: vec![ChannelFeature::Std],
            ..p.clone()
        },
    ] {
        let e = FeatureExtractor::new(bad.clone(), 3).unwrap_err();
        assert!(
            matches!(e, FeatureError::InvalidSpec { .. }),
            "{bad:?}: {e}"
        );
    }
    let pop1 = FeatureSpec {
        window: 1,
        per_channel: vec![ChannelFeature::Var],
        variance: Variance::Population,
        ..p.clone()
    };
    assert!(FeatureExtractor::new(pop1, 1).is_ok());
    // AR order is irrelevant without AR.
    let no_ar = FeatureSpec {
        ar_order: 0,
        per_channel: vec![ChannelFeature::Rms],
        ..p.clone()
    };
    assert!(FeatureExtractor::new(no_ar, 1).is_ok());
    assert!(FeatureExtractor::new(p.clone(), 0).is_err());
    let mut fx = FeatureExtractor::new(p, 3).unwrap();
    let e = fx
        .process_signals(&Signals::new(2, vec![0.0; 4]).unwrap())
        .unwrap_err();
    assert!(matches!(
        e,
        FeatureError::ChannelMismatch {
            expected: 3,
            got: 2,
            ..
        }
    ));
    assert!(e.to_string().contains("expected 3 channels"));
}

#[test]
fn names_adapt_to_the_channel_count() {
    let p = FeatureSpec::paper();
    assert_eq!(p.len(1), 15);
    assert_eq!(p.len(8), 92);
    let n = p.names(&[7]);
    assert_eq!(n.len(), 15);
    assert_eq!(&n[7..11], ["ch8_AR1", "ch8_AR2", "ch8_AR3", "ch8_AR4"]);
    assert_eq!(&n[11..], SPATIAL_NAMES);
    let q = FeatureSpec {
        spatial: false,
        ..p
    };
    assert_eq!(q.len(2), 22);
    assert!(q.names(&[0, 1]).iter().all(|s| !s.starts_with("S_")));
}
