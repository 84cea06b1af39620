//! Protocol, signal and force checks of the simulator against the paper's protocol and the
//! measured levels in `shared/data/README.md`.

use std::sync::OnceLock;
use wristemg_core::{Gesture, Hand, LabelSource, Phase, Recording};
use wristemg_sim::{
    CHANNELS, LiveSim, SimConfig, SimError, Task, file_stem, hold_mean_abs, simulate_cohort,
    simulate_cohort_threads, simulate_recording,
};

/// The default cohort (6 subjects, both forearms), simulated once for all tests.
fn cohort() -> &'static [Recording] {
    static C: OnceLock<Vec<Recording>> = OnceLock::new();
    C.get_or_init(|| simulate_cohort(&SimConfig::default()).expect("default config is valid"))
}

fn phase_of(r: &Recording, i: usize) -> Phase {
    r.labels.phase.as_ref().unwrap()[i].unwrap()
}

/// Runs of equal phase labels: (phase, start, len).
fn runs(r: &Recording) -> Vec<(Phase, usize, usize)> {
    let mut out: Vec<(Phase, usize, usize)> = Vec::new();
    for i in 0..r.len() {
        let p = phase_of(r, i);
        match out.last_mut() {
            Some((q, _, len)) if *q == p => *len += 1,
            _ => out.push((p, i, 1)),
        }
    }
    out
}

/// Mean |x| per channel over samples `a..b`.
fn mean_abs(r: &Recording, a: usize, b: usize) -> [f64; CHANNELS] {
    let mut m = [0.0; CHANNELS];
    for i in a..b {
        for (c, v) in r.emg.row(i).iter().enumerate() {
            m[c] += v.abs();
        }
    }
    m.map(|v| v / (b - a) as f64)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Channel indices sorted by decreasing value.
fn ranking(v: &[f64; CHANNELS]) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..CHANNELS).collect();
    idx.sort_by(|&a, &b| v[b].total_cmp(&v[a]));
    idx
}

fn pearson(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len() as f64;
    let mx = x.iter().sum::<f64>() / n;
    let my = y.iter().sum::<f64>() / n;
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (a, b) in x.iter().zip(y) {
        sxy += (a - mx) * (b - my);
        sxx += (a - mx) * (a - mx);
        syy += (b - my) * (b - my);
    }
    sxy / (sxx * syy).sqrt()
}

fn extra_f64(r: &Recording, key: &str) -> f64 {
    r.meta.extra[key].parse().expect("numeric extra")
}

#[test]
fn same_seed_gives_identical_recordings_and_another_seed_differs() {
    let cfg = SimConfig {
        subjects: 2,
        seed: 42,
        ..SimConfig::default()
    };
    let a = simulate_cohort(&cfg).unwrap();
    let b = simulate_cohort(&cfg).unwrap();
    assert_eq!(a, b);
    // Independent of the thread count.
    assert_eq!(simulate_cohort_threads(&cfg, 1).unwrap(), a);
    assert_eq!(simulate_cohort_threads(&cfg, 5).unwrap(), a);
    // Bit for bit, including the float payloads.
    for (x, y) in a.iter().zip(&b) {
        assert!(
            x.emg
                .data
                .iter()
                .zip(&y.emg.data)
                .all(|(p, q)| p.to_bits() == q.to_bits())
        );
    }
    let c = simulate_cohort(&SimConfig {
        seed: 43,
        ..cfg.clone()
    })
    .unwrap();
    assert_eq!(a.len(), c.len());
    for (x, y) in a.iter().zip(&c) {
        assert_ne!(
            x.emg.data,
            y.emg.data,
            "{} did not change with the seed",
            file_stem(&x.meta)
        );
    }
    // A subject does not depend on the cohort size or on generation order.
    let big = simulate_cohort(&SimConfig {
        subjects: 3,
        ..cfg.clone()
    })
    .unwrap();
    assert_eq!(&big[..a.len()], &a[..]);
    let single = simulate_recording(&cfg, 1, Hand::Right, Task::StepForce).unwrap();
    assert_eq!(
        &single,
        a.iter()
            .find(|r| file_stem(&r.meta) == "S02_right_step_force")
            .unwrap()
    );
}

#[test]
fn cohort_layout_meta_and_timestamps() {
    let c = cohort();
    assert_eq!(c.len(), 6 * 2 * 6);
    let mut stems: Vec<String> = c.iter().map(|r| file_stem(&r.meta)).collect();
    assert_eq!(stems[0], "S01_left_wrist_flexion");
    assert_eq!(stems[71], "S06_right_step_force");
    stems.sort();
    stems.dedup();
    assert_eq!(stems.len(), c.len(), "file names must be unique");
    for r in c {
        assert!(r.validate().is_ok());
        assert_eq!(r.rate_hz, 200.0);
        assert_eq!(r.channels(), 8);
        assert_eq!(r.meta.session, "sim");
        assert_eq!(r.meta.format, "sim");
        assert_eq!(r.labels.source, LabelSource::Stored);
        assert!(
            file_stem(&r.meta)
                .chars()
                .all(|ch| ch.is_ascii_alphanumeric() || ch == '_')
        );
        for key in [
            "seed",
            "recording_seed",
            "subject_gain",
            "channel_gain",
            "rotation_channels",
            "max_force_n",
            "emd_ms",
            "dominant_hand",
        ] {
            assert!(r.meta.extra.contains_key(key), "missing extra '{key}'");
        }
        assert_eq!(r.meta.extra["channel_gain"].split(',').count(), 8);
        let t = r.time_s.as_ref().unwrap();
        assert!(t.iter().enumerate().all(|(i, &x)| x == i as f64 / 200.0));
        let f = r.primary_force().unwrap();
        assert_eq!((f.name.as_str(), f.unit.as_str()), ("force", "N"));
        assert!(
            r.emg
                .data
                .iter()
                .all(|&x| x.fract() == 0.0 && (-128.0..=127.0).contains(&x))
        );
    }
}

#[test]
fn phase_durations_follow_the_protocol() {
    let within = |len: usize, lo: f64, hi: f64| {
        let s = len as f64 / 200.0;
        s >= lo - 0.005 && s <= hi + 0.005
    };
    let mut hold_lengths = Vec::new();
    for r in cohort() {
        let runs = runs(r);
        let gestures = r.labels.gesture.as_ref().unwrap();
        if r.meta.task == "step_force" {
            assert_eq!(runs.len(), 11);
            for (k, &(p, start, len)) in runs.iter().enumerate() {
                assert_eq!(p, Phase::Step(10 * k as u16));
                assert!(
                    within(len, 5.0, 6.0),
                    "{}: step {k} lasts {len} samples",
                    r.meta.task
                );
                let want = if k == 0 {
                    Gesture::Neutral
                } else {
                    Gesture::HandClose
                };
                assert!(
                    gestures[start..start + len]
                        .iter()
                        .all(|g| *g == Some(want))
                );
            }
        } else {
            let g: Gesture = r.meta.task.parse().unwrap();
            let kinds: Vec<Phase> = runs.iter().map(|x| x.0).collect();
            assert_eq!(kinds, [Phase::Rest, Phase::Hold, Phase::Relax]);
            for &(p, start, len) in &runs {
                assert!(
                    within(len, 5.0, 6.0),
                    "{}: {p:?} lasts {len} samples",
                    r.meta.task
                );
                let want = if p == Phase::Hold {
                    g
                } else {
                    Gesture::Neutral
                };
                assert!(
                    gestures[start..start + len]
                        .iter()
                        .all(|x| *x == Some(want))
                );
            }
            hold_lengths.push(runs[1].2);
        }
    }
    // The lengths are drawn, not fixed.
    hold_lengths.sort();
    hold_lengths.dedup();
    assert!(
        hold_lengths.len() > 20,
        "only {} distinct hold lengths",
        hold_lengths.len()
    );
}

#[test]
fn clipping_is_rare() {
    let (mut clipped, mut total) = (0usize, 0usize);
    let mut worst: f64 = 0.0;
    for r in cohort() {
        let n = r
            .emg
            .data
            .iter()
            .filter(|&&x| x <= -128.0 || x >= 127.0)
            .count();
        worst = worst.max(n as f64 / r.emg.data.len() as f64);
        clipped += n;
        total += r.emg.data.len();
    }
    let frac = clipped as f64 / total as f64;
    println!(
        "clipping: {:.4}% overall, worst recording {:.3}%",
        100.0 * frac,
        100.0 * worst
    );
    assert!(frac < 0.01, "clipped fraction {frac}");
    // Real files: at most 7.8% (README); the simulator must not be worse.
    assert!(worst < 0.078, "worst recording clips {worst}");
}

/// Median over subjects and forearms of the hold-phase mean |x| per channel.
fn median_hold(g: Gesture) -> [f64; CHANNELS] {
    let holds: Vec<[f64; CHANNELS]> = cohort()
        .iter()
        .filter(|r| r.meta.task == g.name())
        .map(|r| {
            let h = runs(r)[1];
            // Skip the transition at the start of the hold.
            mean_abs(r, h.1 + 200, h.1 + h.2)
        })
        .collect();
    assert_eq!(holds.len(), 12);
    let mut m = [0.0; CHANNELS];
    for (c, v) in m.iter_mut().enumerate() {
        *v = median(holds.iter().map(|h| h[c]).collect());
    }
    m
}

#[test]
fn per_gesture_channel_ranking_matches_the_muscle_map() {
    // Channel numbers below are 0-based: ch2 of the paper is index 1.
    let we = ranking(&median_hold(Gesture::WristExtension));
    assert_eq!(
        we[0], 1,
        "WE: extensor digitorum (ch2) should lead, got {we:?}"
    );
    assert!(
        we[..3].contains(&2) && we[..3].contains(&0),
        "WE extensors, got {we:?}"
    );
    let wf = ranking(&median_hold(Gesture::WristFlexion));
    assert!(
        wf[..2].contains(&5) || wf[..2].contains(&6),
        "WF: ch6/ch7 should lead, {wf:?}"
    );
    assert!(
        wf[..4].contains(&5) && wf[..4].contains(&6),
        "WF flexors, got {wf:?}"
    );
    let wud = ranking(&median_hold(Gesture::UlnarDeviation));
    assert!(
        wud[..2].contains(&0),
        "WUD: extensor carpi ulnaris (ch1), got {wud:?}"
    );
    let wrd = ranking(&median_hold(Gesture::RadialDeviation));
    assert!(
        wrd[..2].contains(&1) && wrd[..2].contains(&2),
        "WRD: ch2 and ch3, got {wrd:?}"
    );
    let hc = ranking(&median_hold(Gesture::HandClose));
    assert!(
        !hc[..3].contains(&1),
        "HC: ch2 is weakest in the table, got {hc:?}"
    );

    // Per subject the map must still be recognisable (rotation and gains vary).
    for r in cohort().iter().filter(|r| r.meta.task == "wrist_extension") {
        let h = runs(r)[1];
        let rank = ranking(&mean_abs(r, h.1 + 200, h.1 + h.2));
        assert!(
            rank[..2].contains(&1),
            "{}: WE ranking {rank:?}",
            file_stem(&r.meta)
        );
    }
}

#[test]
fn hold_levels_match_the_measured_table_in_magnitude() {
    for g in wristemg_sim::PROTOCOL_GESTURES {
        let sim = median_hold(g);
        let real = hold_mean_abs(g).unwrap();
        println!("{g}: sim {:?}", sim.map(|v| (v * 10.0).round() / 10.0));
        for c in 0..CHANNELS {
            let ratio = sim[c] / real[c];
            assert!(
                (0.5..2.0).contains(&ratio),
                "{g} ch{}: sim {} vs real {}",
                c + 1,
                sim[c],
                real[c]
            );
        }
    }
}

#[test]
fn rest_level_is_small() {
    let mut per_channel: Vec<Vec<f64>> = vec![Vec::new(); CHANNELS];
    for r in cohort().iter().filter(|r| r.meta.task != "step_force") {
        let rest = runs(r)[0];
        let m = mean_abs(r, rest.1, rest.1 + rest.2);
        for c in 0..CHANNELS {
            per_channel[c].push(m[c]);
        }
    }
    for (c, v) in per_channel.into_iter().enumerate() {
        let m = median(v);
        assert!(
            (0.7..=3.5).contains(&m),
            "rest ch{}: median mean |x| {m}",
            c + 1
        );
    }
}

#[test]
fn force_stays_in_range_and_reaches_the_maximum_at_mvc() {
    for r in cohort() {
        let max = extra_f64(r, "max_force_n");
        let f = &r.primary_force().unwrap().values;
        assert!(
            f.iter().all(|&x| (0.0..=max).contains(&x)),
            "{}",
            file_stem(&r.meta)
        );
        if r.meta.task == "hand_close" {
            assert!((150.0 * 0.9..=400.0).contains(&max), "HC max {max}");
        }
        if r.meta.task != "step_force" {
            let runs = runs(r);
            let (_, hs, hl) = runs[1];
            let hold = f[hs + 200..hs + hl].iter().sum::<f64>() / (hl - 200) as f64;
            let (_, rs, rl) = runs[0];
            let rest = f[rs..rs + rl].iter().sum::<f64>() / rl as f64;
            assert!(
                hold > 0.85 * max && hold <= max,
                "{}: hold {hold} of {max}",
                r.meta.task
            );
            assert!(rest < 1.0, "{}: rest force {rest}", r.meta.task);
        }
    }
}

#[test]
fn step_force_tracks_the_targets_and_correlates_with_the_envelope() {
    for r in cohort().iter().filter(|r| r.meta.task == "step_force") {
        let f = &r.primary_force().unwrap().values;
        for (p, start, len) in runs(r) {
            let Phase::Step(level) = p else {
                panic!("phase {p:?}")
            };
            // Skip the transition (up to 0.6 s plus delay and lag).
            let seg = &f[start + 200..start + len];
            let mean = seg.iter().sum::<f64>() / seg.len() as f64;
            let tol = 1.0 + 0.1 * f64::from(level);
            assert!(
                (mean - f64::from(level)).abs() < tol,
                "{}: level {level} mean {mean}",
                file_stem(&r.meta)
            );
        }
        // Summed envelope: rectified EMG, all channels, 0.5 s moving average.
        let n = r.len();
        let sum: Vec<f64> = r
            .emg
            .rows()
            .map(|row| row.iter().map(|x| x.abs()).sum())
            .collect();
        let w = 100;
        let mut env = vec![0.0; n];
        let mut acc = 0.0;
        for i in 0..n {
            acc += sum[i];
            if i >= w {
                acc -= sum[i - w];
            }
            env[i] = acc / (i + 1).min(w) as f64;
        }
        let rr = pearson(&env[w..], &f[w..]);
        println!("{}: r = {rr:.3}", file_stem(&r.meta));
        assert!(rr > 0.8, "{}: r = {rr}", file_stem(&r.meta));
    }
}

#[test]
fn force_follows_the_drive_after_the_electromechanical_delay() {
    // Without noise, fluctuation or lag the first non-zero force comes exactly one delay after
    // the drive starts to rise, which it does on the first sample of the hold.
    let cfg = SimConfig {
        subjects: 1,
        drive_fluctuation: 0.0,
        channel_fluctuation: 0.0,
        force_noise_n: 0.0,
        force_resolution_n: 0.0,
        force_time_constant_s: 0.0,
        ..SimConfig::default()
    };
    let r = simulate_recording(&cfg, 0, Hand::Right, Task::Mvc(Gesture::WristFlexion)).unwrap();
    let hold_start = runs(&r)[1].1;
    let f = &r.primary_force().unwrap().values;
    let first = f.iter().position(|&x| x > 0.0).unwrap();
    let emd = extra_f64(&r, "emd_ms");
    assert!((50.0..=100.0).contains(&emd));
    assert_eq!(first - hold_start, (emd * 200.0 / 1000.0).round() as usize);
    // At full drive the force is exactly the maximum.
    let max = extra_f64(&r, "max_force_n");
    assert_eq!(f[hold_start + 600], max);
}

/// Fraction of power in each of the README's bands, from a plain DFT of 256-sample blocks.
fn band_fractions(x: &[f64]) -> [f64; 6] {
    let edges = [0.0, 5.0, 20.0, 40.0, 60.0, 80.0, 100.1];
    let n = 256;
    let mut bands = [0.0; 6];
    for block in x.chunks_exact(n) {
        let mean = block.iter().sum::<f64>() / n as f64;
        for k in 1..=n / 2 {
            let (mut re, mut im) = (0.0, 0.0);
            for (j, v) in block.iter().enumerate() {
                let a = 2.0 * std::f64::consts::PI * (k * j) as f64 / n as f64;
                re += (v - mean) * a.cos();
                im -= (v - mean) * a.sin();
            }
            let f = k as f64 * 200.0 / n as f64;
            let b = edges
                .windows(2)
                .position(|e| f >= e[0] && f < e[1])
                .unwrap();
            bands[b] += re * re + im * im;
        }
    }
    let total: f64 = bands.iter().sum();
    bands.map(|b| b / total)
}

#[test]
fn spectrum_puts_most_power_in_40_to_100_hz() {
    let r = cohort()
        .iter()
        .find(|r| r.meta.task == "wrist_flexion")
        .unwrap();
    let (_, hs, hl) = runs(r)[1];
    let ch6: Vec<f64> = r.emg.channel(5).skip(hs + 200).take(hl - 200).collect();
    let b = band_fractions(&ch6);
    println!(
        "WF ch6 band fractions: {:?}",
        b.map(|v| (v * 1000.0).round() / 10.0)
    );
    let high = b[3] + b[4] + b[5];
    assert!(high > 0.65 && high < 0.92, "40-100 Hz holds {high}");
    assert!(b[0] < 0.06, "0-5 Hz holds {}", b[0]);
    assert!(b[5] > 0.2, "80-100 Hz holds {}", b[5]);
}

#[test]
fn live_sim_reproduces_the_cohort_sample_for_sample() {
    let cfg = SimConfig::default();
    let c = cohort();
    for (s, hand, task) in [
        (0, Hand::Left, Task::Mvc(Gesture::WristFlexion)),
        (3, Hand::Right, Task::StepForce),
        (5, Hand::Left, Task::Mvc(Gesture::HandClose)),
    ] {
        let rec = simulate_recording(&cfg, s, hand, task).unwrap();
        assert!(c.contains(&rec));
        let live = LiveSim::new(&cfg, s, hand, task).unwrap();
        assert_eq!(live.recording_len(), rec.len());
        let mut n = 0;
        for (i, f) in live.enumerate() {
            assert_eq!(f.emg.as_slice(), rec.emg.row(i));
            assert_eq!(f.force_n, rec.force[0].values[i]);
            assert_eq!(Some(f.gesture), rec.gesture_at(i));
            assert_eq!(f.phase, phase_of(&rec, i));
            assert_eq!(f.time_s, rec.time_s.as_ref().unwrap()[i]);
            assert_eq!(f.task, task);
            n += 1;
        }
        assert_eq!(n, rec.len());
    }
    // A session's first round is the forearm's six cohort recordings back to back.
    let recs: Vec<&Recording> = c
        .iter()
        .filter(|r| r.meta.subject == "S02" && r.meta.hand == Hand::Right)
        .collect();
    assert_eq!(recs.len(), 6);
    let mut live = LiveSim::session(&cfg, 1, Hand::Right).unwrap();
    for r in &recs {
        for i in 0..r.len() {
            let f = live.next_frame().unwrap();
            assert_eq!(
                f.emg.as_slice(),
                r.emg.row(i),
                "{} sample {i}",
                file_stem(&r.meta)
            );
            assert_eq!(f.force_n, r.force[0].values[i]);
        }
    }
    // The second round is new material, not a replay.
    let next: Vec<[f64; 8]> = (0..recs[0].len())
        .map(|_| live.next_frame().unwrap().emg)
        .collect();
    assert_eq!(live.subject().id, "S02");
    assert!(
        next.iter()
            .enumerate()
            .any(|(i, e)| e.as_slice() != recs[0].emg.row(i))
    );
}

#[test]
fn bad_input_is_rejected_with_context() {
    let bad = |cfg: SimConfig, field: &str| match simulate_cohort(&cfg) {
        Err(SimError::InvalidConfig { parameter, .. }) => assert_eq!(parameter, field),
        other => panic!(
            "expected InvalidConfig({field}), got {:?}",
            other.map(|v| v.len())
        ),
    };
    bad(
        SimConfig {
            subjects: 0,
            ..Default::default()
        },
        "subjects",
    );
    bad(
        SimConfig {
            rate_hz: f64::NAN,
            ..Default::default()
        },
        "rate_hz",
    );
    bad(
        SimConfig {
            rest_s: [6.0, 5.0],
            ..Default::default()
        },
        "rest_s",
    );
    bad(
        SimConfig {
            ramp_s: [0.2, 7.0],
            ..Default::default()
        },
        "ramp_s",
    );
    bad(
        SimConfig {
            step_increment_n: 0,
            ..Default::default()
        },
        "step_increment_n",
    );
    bad(
        SimConfig {
            crosstalk: 0.9,
            ..Default::default()
        },
        "crosstalk",
    );
    bad(
        SimConfig {
            highpass_hz: 150.0,
            ..Default::default()
        },
        "highpass_hz",
    );
    let cfg = SimConfig::default();
    assert_eq!(
        simulate_recording(&cfg, 0, Hand::Unknown, Task::StepForce).unwrap_err(),
        SimError::InvalidHand
    );
    assert!(matches!(
        LiveSim::new(&cfg, 0, Hand::Left, Task::Mvc(Gesture::HandOpen)),
        Err(SimError::InvalidTask {
            task: "hand_open",
            ..
        })
    ));
    let e = LiveSim::session(&cfg, 6, Hand::Left).unwrap_err();
    assert_eq!(
        e,
        SimError::SubjectOutOfRange {
            subject: 6,
            subjects: 6
        }
    );
    assert!(e.to_string().contains("6 subjects"));
}
