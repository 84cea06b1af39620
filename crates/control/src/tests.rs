//! Unit tests of the controller state machine (test code only; over 600 lines because each
//! safety rule has its own cases).
#![allow(clippy::field_reassign_with_default)] // tests tweak one field of a default config at a time
use super::*;
use Gesture::*;
use proptest::prelude::*;
use wristemg_testkit::isclose;

const DT: f64 = 0.005;

/// A controller with no vote smoothing, no hysteresis and an effectively unlimited slew rate,
/// so each test can switch on exactly the feature it checks.
fn plain() -> ControllerConfig {
    let mut c = ControllerConfig::default();
    c.post = PostConfig {
        vote_window: 1,
        min_vote_share: 0.5,
        min_model_share: 0.0,
        hysteresis: 1,
    };
    for d in [&mut c.flexion_extension, &mut c.radial_ulnar, &mut c.grasp] {
        d.slew_rate_nm_per_s = 1e9;
    }
    c
}

struct Rig {
    c: Controller,
    t: f64,
}

impl Rig {
    fn new(cfg: ControllerConfig) -> Self {
        let mut c = Controller::new(cfg).unwrap();
        c.enable(0.0).unwrap();
        Self { c, t: 0.0 }
    }
    fn step(&mut self, i: ControlInput) -> Command {
        self.t += DT;
        self.c.step(&i, self.t)
    }
    fn g(&mut self, g: Gesture, force: f64) -> Command {
        self.step(ControlInput::gesture(g, 1.0, force))
    }
}

/// The tolerance of the torque and share checks: `|a - b| <= 1e-9 (1 + |b|)`.
const TOL: f64 = 1e-9;

#[test]
fn example_file_parses_and_equals_default() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("controller.example.toml");
    let cfg = ControllerConfig::load(&path).unwrap();
    assert_eq!(cfg, ControllerConfig::default());
}

fn example_text() -> String {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("controller.example.toml");
    std::fs::read_to_string(path).unwrap()
}

fn invalid_field(text: &str) -> String {
    match ControllerConfig::from_toml_str(text, "<test>") {
        Err(ControlError::Invalid { field, .. }) => field,
        other => panic!("expected an Invalid error, got {other:?}"),
    }
}

#[test]
fn validation_names_the_field() {
    let t = example_text();
    let at = |key: &str, from: &str, to: &str| {
        // Replace the first occurrence after the given section header.
        let start = t.find(key).unwrap();
        let rel = t[start..].find(from).unwrap() + start;
        format!("{}{}{}", &t[..rel], to, &t[rel + from.len()..])
    };
    assert_eq!(
        invalid_field(&at("[grasp]", "saturation = 0.8", "saturation = 1.5")),
        "grasp.saturation"
    );
    assert_eq!(
        invalid_field(&at(
            "[radial_ulnar]",
            "max_torque_nm = 2.0",
            "max_torque_nm = -1.0"
        )),
        "radial_ulnar.max_torque_nm"
    );
    assert_eq!(
        invalid_field(&at(
            "[flexion_extension]",
            "deadband = 0.05",
            "deadband = 1.0"
        )),
        "flexion_extension.deadband"
    );
    assert_eq!(
        invalid_field(&at(
            "[flexion_extension]",
            "slew_rate_nm_per_s = 10.0",
            "slew_rate_nm_per_s = 0.0"
        )),
        "flexion_extension.slew_rate_nm_per_s"
    );
    assert_eq!(
        invalid_field(&at(
            "watchdog_ms",
            "watchdog_ms = 100.0",
            "watchdog_ms = 2.0"
        )),
        "watchdog_ms"
    );
    assert_eq!(
        invalid_field(&at("[post", "vote_window = 15", "vote_window = 0")),
        "post_processing.vote_window"
    );
    assert_eq!(
        invalid_field(&at("[post", "hysteresis = 5", "hysteresis = 0")),
        "post_processing.hysteresis"
    );
    assert_eq!(
        invalid_field(&at("[post", "min_vote_share = 0.6", "min_vote_share = nan")),
        "post_processing.min_vote_share"
    );
    assert_eq!(
        invalid_field(&at(
            "[mapping]",
            "neutral = \"none\"",
            "neutral = \"grasp+\""
        )),
        "mapping.neutral"
    );
    assert_eq!(
        invalid_field(&at(
            "[mapping]",
            "hand_open = \"grasp-\"",
            "hand_open = \"elbow+\""
        )),
        "mapping.hand_open"
    );
    assert_eq!(
        invalid_field(&format!("{t}wiggle = \"grasp+\"\n")),
        "mapping.wiggle"
    );
}

#[test]
fn unknown_or_missing_keys_are_toml_errors() {
    let t = example_text();
    let typo = t.replace("gain = 0.5\n", "gian = 0.5\n");
    let e = ControllerConfig::from_toml_str(&typo, "cfg.toml").unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, ControlError::Toml { .. }), "{msg}");
    assert!(msg.contains("cfg.toml") && msg.contains("gian"), "{msg}");
    let missing = t.replace("sample_rate_hz = 200.0\n", "");
    assert!(matches!(
        ControllerConfig::from_toml_str(&missing, "x"),
        Err(ControlError::Toml { .. })
    ));
    let e = ControllerConfig::load(std::path::Path::new("/nonexistent/c.toml")).unwrap_err();
    assert!(e.to_string().contains("/nonexistent/c.toml"));
}

#[test]
fn paper_mapping_and_rest() {
    let m = GestureMap::paper();
    use Direction::*;
    use Dof::*;
    assert_eq!(m.get(WristFlexion), Some((FlexionExtension, Positive)));
    assert_eq!(m.get(WristExtension), Some((FlexionExtension, Negative)));
    assert_eq!(m.get(RadialDeviation), Some((RadialUlnar, Positive)));
    assert_eq!(m.get(UlnarDeviation), Some((RadialUlnar, Negative)));
    assert_eq!(m.get(HandClose), Some((Grasp, Positive)));
    assert_eq!(m.get(HandOpen), Some((Grasp, Negative)));
    assert_eq!(m.get(Neutral), None);

    // End to end: the sign of the torque follows the direction. A DoF change spends one
    // sample at zero (ramp down, then up), so each gesture is held for three samples.
    let cfg = plain();
    let mut r = Rig::new(cfg.clone());
    for g in Gesture::ALL {
        r.g(g, 0.5);
        r.g(g, 0.5);
        let cmd = r.g(g, 0.5);
        match m.get(g) {
            Some((d, dir)) => {
                assert_eq!(cmd.dof, Some(d), "{g}");
                assert_eq!(cmd.direction, Some(dir), "{g}");
                let expect = dir.sign() * 0.5 * 0.5 * cfg.dof(d).max_torque_nm;
                assert!(
                    isclose(cmd.torque_nm, expect, TOL, TOL),
                    "{g}: {}",
                    cmd.torque_nm
                );
            }
            None => {
                assert_eq!(cmd.torque_nm, 0.0, "rest gives no torque");
                assert_eq!(cmd.dof, None, "rest gives no command");
            }
        }
    }
}

#[test]
fn mapping_is_configurable() {
    let t = example_text().replace(
        "wrist_flexion = \"flexion_extension+\"",
        "wrist_flexion = \"flexion_extension-\"",
    );
    let t = t.replace("hand_open = \"grasp-\"", "hand_open = \"none\"");
    let mut cfg = ControllerConfig::from_toml_str(&t, "x").unwrap();
    assert_eq!(
        cfg.mapping.get(WristFlexion),
        Some((Dof::FlexionExtension, Direction::Negative))
    );
    assert_eq!(cfg.mapping.get(HandOpen), None);
    cfg.post = plain().post;
    cfg.flexion_extension.slew_rate_nm_per_s = 1e9;
    let mut r = Rig::new(cfg);
    assert!(r.g(WristFlexion, 0.5).torque_nm < 0.0);
    assert_eq!(r.g(HandOpen, 0.5).torque_nm, 0.0);
    assert!(
        GestureMap::paper()
            .set(Neutral, Some((Dof::Grasp, Direction::Positive)))
            .is_err()
    );
}

#[test]
fn starts_disabled_with_zero_torque() {
    let mut c = Controller::new(plain()).unwrap();
    assert_eq!(c.state(), State::Disabled);
    for i in 0..50 {
        let cmd = c.step(
            &ControlInput::gesture(WristFlexion, 1.0, 1.0),
            i as f64 * DT,
        );
        assert_eq!(cmd.torque_nm, 0.0);
        assert_eq!(cmd.state, State::Disabled);
    }
    // The post-processed gesture is still reported while disabled.
    assert_eq!(c.last_command().gesture, Some(WristFlexion));
    c.enable(1.0).unwrap();
    assert!(
        c.step(&ControlInput::gesture(WristFlexion, 1.0, 1.0), 1.0)
            .torque_nm
            > 0.0
    );
    c.disable();
    assert_eq!(
        c.step(&ControlInput::gesture(WristFlexion, 1.0, 1.0), 1.01)
            .torque_nm,
        0.0
    );
}

#[test]
fn deadband_gain_and_saturation() {
    let mut r = Rig::new(plain());
    // Below the deadband (0.05): nothing.
    assert_eq!(r.g(WristFlexion, 0.049).torque_nm, 0.0);
    assert_eq!(r.g(WristFlexion, 0.0).torque_nm, 0.0);
    assert_eq!(
        r.g(WristFlexion, -0.3).torque_nm,
        0.0,
        "negative force is no force"
    );
    // Linear region: gain * f * max = 0.5 * 0.3 * 2.
    assert!(isclose(r.g(WristFlexion, 0.3).torque_nm, 0.3, TOL, TOL));
    assert!(isclose(r.g(WristFlexion, 0.05).torque_nm, 0.05, TOL, TOL));
    // Saturation at 0.8 * max = 1.6 N·m, even far beyond MVC.
    assert!(isclose(r.g(WristFlexion, 1.6).torque_nm, 1.6, TOL, TOL));
    assert!(isclose(r.g(WristFlexion, 50.0).torque_nm, 1.6, TOL, TOL));
    assert!(isclose(r.g(WristExtension, 50.0).torque_nm, -1.6, TOL, TOL));
    // No force estimate: no torque.
    let cmd = r.step(ControlInput {
        force: None,
        ..ControlInput::gesture(WristExtension, 1.0, 0.0)
    });
    assert_eq!(cmd.torque_nm, 0.0);
}

#[test]
fn slew_rate_limits_every_step() {
    let mut cfg = plain();
    cfg.flexion_extension.slew_rate_nm_per_s = 4.0; // 0.02 N·m per 5 ms sample
    let step = 4.0 / 200.0;
    let mut r = Rig::new(cfg);
    let mut prev = 0.0;
    let mut n = 0;
    loop {
        let cmd = r.g(WristFlexion, 1.0); // target 1.0 N·m
        assert!(cmd.torque_nm - prev <= step + 1e-12);
        assert!(cmd.torque_nm >= prev);
        prev = cmd.torque_nm;
        n += 1;
        if isclose(prev, 1.0, TOL, TOL) {
            break;
        }
        assert!(n < 1000);
    }
    assert_eq!(n, 50, "1.0 N·m at 0.02 N·m per sample takes 50 samples");
    // Down again at the same rate when the force drops into the deadband.
    let cmd = r.g(WristFlexion, 0.0);
    assert!(isclose(cmd.torque_nm, 1.0 - step, TOL, TOL));
}

#[test]
fn switching_dof_ramps_through_zero() {
    let mut cfg = plain();
    for d in [&mut cfg.flexion_extension, &mut cfg.radial_ulnar] {
        d.slew_rate_nm_per_s = 20.0; // 0.1 N·m per sample
    }
    let mut r = Rig::new(cfg);
    for _ in 0..20 {
        r.g(WristFlexion, 1.0);
    }
    assert!(isclose(r.c.last_command().torque_nm, 1.0, TOL, TOL));
    let mut seen_zero = false;
    let mut prev = 1.0;
    for i in 0..40 {
        let cmd = r.g(RadialDeviation, 1.0);
        if !seen_zero {
            assert!(cmd.torque_nm <= prev && cmd.torque_nm >= 0.0);
            assert!(
                prev - cmd.torque_nm <= 0.1 + 1e-12,
                "ramp down is slew limited"
            );
            if cmd.torque_nm == 0.0 {
                seen_zero = true;
            } else {
                assert_eq!(cmd.dof, Some(Dof::FlexionExtension), "sample {i}");
            }
        } else {
            assert_eq!(cmd.dof, Some(Dof::RadialUlnar), "sample {i}");
            assert!(
                cmd.torque_nm - prev <= 0.1 + 1e-12,
                "ramp up is slew limited"
            );
        }
        prev = cmd.torque_nm;
    }
    assert!(seen_zero);
    assert!(isclose(prev, 1.0, TOL, TOL));
    // Reversal on the same DoF passes through zero at the slew rate too.
    let mut steps = 0;
    while r.c.last_command().torque_nm > -1.0 + 1e-9 {
        let before = r.c.last_command().torque_nm;
        let cmd = r.g(UlnarDeviation, 1.0);
        assert!(before - cmd.torque_nm <= 0.1 + 1e-12);
        assert_eq!(cmd.dof, Some(Dof::RadialUlnar));
        steps += 1;
        assert!(steps < 100);
    }
    assert_eq!(steps, 20);
}

#[test]
fn majority_vote_and_rejection() {
    let mut cfg = plain();
    cfg.post.vote_window = 5;
    cfg.post.min_vote_share = 0.6;
    let mut r = Rig::new(cfg);
    // The window starts empty: 1 or 2 votes out of 5 are below 0.6, no movement yet.
    assert_eq!(r.g(WristFlexion, 0.5).gesture, None);
    assert_eq!(r.g(WristFlexion, 0.5).gesture, None);
    let cmd = r.g(WristFlexion, 0.5);
    assert_eq!(cmd.gesture, Some(WristFlexion));
    assert!(isclose(cmd.vote_share, 0.6, TOL, TOL));
    // Two of five others: WF still holds 3/5.
    r.g(WristFlexion, 0.5);
    r.g(WristFlexion, 0.5);
    r.g(HandClose, 0.5);
    let cmd = r.g(WristExtension, 0.5);
    assert_eq!(cmd.gesture, Some(WristFlexion));
    assert!(cmd.torque_nm > 0.0);
    // A split window (WF WF HC WE HC: 2/5 at best) is rejected: no movement, zero torque.
    let cmd = r.g(HandClose, 0.5);
    assert_eq!(cmd.gesture, None);
    assert!(isclose(cmd.vote_share, 0.4, TOL, TOL));
    assert_eq!(cmd.torque_nm, 0.0);
    assert_eq!(cmd.dof, None);
    // WF HC WE HC HC: hand close has 3/5.
    assert_eq!(r.g(HandClose, 0.5).gesture, Some(HandClose));

    let mut c = plain();
    c.post.vote_window = 4;
    c.post.min_vote_share = 0.75;
    let mut r2 = Rig::new(c);
    for g in [
        WristFlexion,
        HandClose,
        WristFlexion,
        HandClose,
        WristFlexion,
    ] {
        let cmd = r2.g(g, 0.5);
        assert_eq!(cmd.gesture, None, "alternating never reaches 3/4");
        assert_eq!(cmd.torque_nm, 0.0);
    }
    // Window HC WF HC WF -> WF HC WF WF: 3/4.
    let cmd = r2.g(WristFlexion, 0.5);
    assert_eq!(cmd.gesture, Some(WristFlexion));
    assert!(isclose(cmd.vote_share, 0.75, TOL, TOL));
}

#[test]
fn low_model_confidence_is_a_rejection() {
    let mut cfg = plain();
    cfg.post.min_model_share = 0.7;
    let mut r = Rig::new(cfg);
    let cmd = r.step(ControlInput::gesture(WristFlexion, 0.6, 0.5));
    assert_eq!(cmd.gesture, None);
    assert_eq!(cmd.torque_nm, 0.0);
    let cmd = r.step(ControlInput::gesture(WristFlexion, 0.7, 0.5));
    assert_eq!(cmd.gesture, Some(WristFlexion));
}

#[test]
fn hysteresis_ignores_one_stray_sample() {
    let mut cfg = plain();
    cfg.post.hysteresis = 3;
    let mut r = Rig::new(cfg);
    // Needs 3 consecutive samples to engage at all.
    assert_eq!(r.g(HandClose, 0.5).gesture, None);
    assert_eq!(r.g(HandClose, 0.5).gesture, None);
    assert_eq!(r.g(HandClose, 0.5).gesture, Some(HandClose));
    // One stray sample, and two strays of different gestures, do not switch.
    assert_eq!(r.g(WristFlexion, 0.5).gesture, Some(HandClose));
    assert_eq!(r.g(HandClose, 0.5).gesture, Some(HandClose));
    assert_eq!(r.g(WristFlexion, 0.5).gesture, Some(HandClose));
    assert_eq!(r.g(WristExtension, 0.5).gesture, Some(HandClose));
    let cmd = r.g(HandClose, 0.5);
    assert_eq!(cmd.dof, Some(Dof::Grasp));
    assert!(cmd.torque_nm > 0.0);
    // A stray rejection does not drop the command either.
    assert_eq!(
        r.step(ControlInput {
            gesture: None,
            ..ControlInput::gesture(HandClose, 1.0, 0.5)
        })
        .gesture,
        Some(HandClose)
    );
    // A persistent change does switch, after exactly 3 samples.
    assert_eq!(r.g(WristFlexion, 0.5).gesture, Some(HandClose));
    assert_eq!(r.g(WristFlexion, 0.5).gesture, Some(HandClose));
    assert_eq!(r.g(WristFlexion, 0.5).gesture, Some(WristFlexion));
}

#[test]
fn rest_ramps_torque_to_zero_and_stays_there() {
    let mut cfg = plain();
    cfg.flexion_extension.slew_rate_nm_per_s = 20.0;
    let mut r = Rig::new(cfg);
    for _ in 0..20 {
        r.g(WristFlexion, 1.0);
    }
    for _ in 0..10 {
        r.g(Neutral, 1.0);
    }
    let cmd = r.g(Neutral, 1.0);
    assert_eq!(cmd.torque_nm, 0.0);
    assert_eq!(cmd.dof, None);
    assert_eq!(cmd.gesture, Some(Neutral));
}

fn active_with_torque() -> Rig {
    let mut r = Rig::new(plain());
    assert!(r.g(WristFlexion, 0.5).torque_nm > 0.0);
    r
}

fn assert_faulted(cmd: Command, reason: FaultReason) {
    assert_eq!(cmd.state, State::Fault(reason));
    assert_eq!(cmd.torque_nm, 0.0, "a fault zeroes the torque at once");
    assert_eq!(cmd.dof, None);
}

#[test]
fn nan_inputs_fault() {
    let health = EmgHealth {
        non_finite: true,
        ..EmgHealth::OK
    };
    let mut r = active_with_torque();
    let cmd = r.step(ControlInput {
        health,
        ..ControlInput::gesture(WristFlexion, 1.0, 0.5)
    });
    assert_faulted(cmd, FaultReason::NonFinite);

    let mut r = active_with_torque();
    assert_faulted(r.g(WristFlexion, f64::NAN), FaultReason::NonFinite);
    let mut r = active_with_torque();
    assert_faulted(r.g(WristFlexion, f64::INFINITY), FaultReason::NonFinite);
    let mut r = active_with_torque();
    assert_faulted(
        r.step(ControlInput::gesture(WristFlexion, f64::NAN, 0.5)),
        FaultReason::NonFinite,
    );
    let mut r = active_with_torque();
    assert_faulted(
        r.c.step(&ControlInput::gesture(WristFlexion, 1.0, 0.5), f64::NAN),
        FaultReason::NonFinite,
    );
    let mut r = active_with_torque();
    assert_faulted(r.c.tick(f64::NAN), FaultReason::NonFinite);
}

#[test]
fn saturated_emg_faults() {
    let mut r = active_with_torque();
    let cmd = r.step(ControlInput {
        health: EmgHealth {
            saturated: true,
            ..EmgHealth::OK
        },
        ..ControlInput::gesture(WristFlexion, 1.0, 0.5)
    });
    assert_faulted(cmd, FaultReason::Saturated);
}

#[test]
fn channel_mismatch_faults_and_wins_over_others() {
    let mut r = active_with_torque();
    let cmd = r.step(ControlInput {
        health: EmgHealth {
            channel_mismatch: true,
            non_finite: true,
            saturated: true,
        },
        ..ControlInput::gesture(WristFlexion, 1.0, 0.5)
    });
    assert_faulted(cmd, FaultReason::ChannelMismatch);
}

#[test]
fn faults_while_disabled_are_latched_too() {
    let mut c = Controller::new(plain()).unwrap();
    let cmd = c.step(
        &ControlInput {
            health: EmgHealth {
                saturated: true,
                ..EmgHealth::OK
            },
            ..Default::default()
        },
        0.0,
    );
    assert_faulted(cmd, FaultReason::Saturated);
    assert_eq!(
        c.enable(0.0),
        Err(ControlError::FaultLatched(FaultReason::Saturated))
    );
}

#[test]
fn watchdog_tick_stalls_and_zeroes_torque() {
    let mut r = active_with_torque(); // last sample at 5 ms, watchdog 100 ms
    let t = r.t;
    assert_eq!(
        r.c.tick(t + 0.099).state,
        State::Active,
        "within the period"
    );
    assert!(r.c.tick(t + 0.099).torque_nm > 0.0);
    assert_faulted(r.c.tick(t + 0.101), FaultReason::Stalled);
    // Samples arriving afterwards do not clear it.
    assert_faulted(r.g(WristFlexion, 0.5), FaultReason::Stalled);
}

#[test]
fn watchdog_trips_after_enable_without_samples() {
    let mut c = Controller::new(plain()).unwrap();
    c.enable(10.0).unwrap();
    assert_eq!(c.tick(10.05).state, State::Active);
    assert_faulted(c.tick(10.2), FaultReason::Stalled);
}

#[test]
fn watchdog_ignores_disabled_controller() {
    let mut c = Controller::new(plain()).unwrap();
    c.step(&ControlInput::gesture(WristFlexion, 1.0, 0.5), 0.0);
    assert_eq!(c.tick(100.0).state, State::Disabled);
}

#[test]
fn late_sample_trips_the_watchdog() {
    let mut r = active_with_torque();
    r.t += 0.2;
    assert_faulted(r.g(WristFlexion, 0.5), FaultReason::Stalled);
}

#[test]
fn disconnect_faults() {
    let mut r = active_with_torque();
    assert_faulted(
        r.c.fault(FaultReason::Disconnected),
        FaultReason::Disconnected,
    );
    // The first reason is kept.
    assert_faulted(r.c.fault(FaultReason::Stalled), FaultReason::Disconnected);
    assert_faulted(r.c.tick(r.t + 10.0), FaultReason::Disconnected);
}

#[test]
fn leaving_a_fault_needs_reset_then_enable() {
    let mut r = active_with_torque();
    r.g(WristFlexion, f64::NAN);
    for _ in 0..20 {
        assert_faulted(r.g(WristFlexion, 0.5), FaultReason::NonFinite);
    }
    assert!(matches!(
        r.c.enable(r.t),
        Err(ControlError::FaultLatched(FaultReason::NonFinite))
    ));
    r.c.reset();
    assert_eq!(r.c.state(), State::Disabled);
    let cmd = r.g(WristFlexion, 0.5);
    assert_eq!(cmd.state, State::Disabled);
    assert_eq!(cmd.torque_nm, 0.0);
    r.c.enable(r.t).unwrap();
    assert!(r.g(WristFlexion, 0.5).torque_nm > 0.0);
}

#[test]
fn reset_clears_the_vote_history() {
    let mut cfg = plain();
    cfg.post.vote_window = 4;
    cfg.post.min_vote_share = 0.5;
    let mut r = Rig::new(cfg);
    for _ in 0..4 {
        r.g(WristFlexion, 0.5);
    }
    r.c.fault(FaultReason::Disconnected);
    r.c.reset();
    r.c.enable(r.t).unwrap();
    // One vote of four is not enough after a reset: old votes were discarded.
    let cmd = r.g(WristFlexion, 0.5);
    assert_eq!(cmd.gesture, None);
    assert_eq!(cmd.torque_nm, 0.0);
}

fn arb_gesture() -> impl Strategy<Value = Option<Gesture>> {
    prop_oneof![
        1 => Just(None),
        6 => (0u8..7).prop_map(Gesture::from_code),
    ]
}

#[derive(Debug, Clone)]
enum Op {
    Step(Option<Gesture>, f64, f64, bool, f64),
    Tick(f64),
    Enable,
    Reset,
    Disable,
}

fn arb_op() -> impl Strategy<Value = Op> {
    prop_oneof![
        20 => (arb_gesture(), 0.0f64..=1.0, prop_oneof![8 => -1.0f64..5.0, 1 => Just(f64::NAN)],
               prop::bool::weighted(0.02), 0.0f64..0.02)
            .prop_map(|(g, s, f, bad, dt)| Op::Step(g, s, f, bad, dt)),
        2 => (0.0f64..0.3).prop_map(Op::Tick),
        2 => Just(Op::Enable),
        1 => Just(Op::Reset),
        1 => Just(Op::Disable),
    ]
}

fn arb_config() -> impl Strategy<Value = ControllerConfig> {
    (
        1usize..12,
        0.1f64..1.0,
        1usize..6,
        0.01f64..5.0,
        0.0f64..3.0,
        0.1f64..1.0,
        0.1f64..500.0,
    )
        .prop_map(|(m, share, h, max, gain, sat, slew)| {
            let mut c = ControllerConfig::default();
            c.post.vote_window = m;
            c.post.min_vote_share = share;
            c.post.hysteresis = h;
            for (i, d) in [&mut c.flexion_extension, &mut c.radial_ulnar, &mut c.grasp]
                .into_iter()
                .enumerate()
            {
                d.max_torque_nm = max * (1.0 + i as f64);
                d.gain = gain;
                d.saturation = sat;
                d.slew_rate_nm_per_s = slew;
            }
            c
        })
}

proptest! {
    #[test]
    fn torque_is_bounded_and_zero_unless_active(
        cfg in arb_config(),
        ops in prop::collection::vec(arb_op(), 1..300),
    ) {
        let mut c = Controller::new(cfg.clone()).unwrap();
        let mut t = 0.0;
        for op in ops {
            let cmd = match op {
                Op::Step(g, s, f, bad, dt) => {
                    t += dt;
                    let input = ControlInput {
                        gesture: g,
                        vote_share: s,
                        force: Some(f),
                        health: EmgHealth { saturated: bad, ..EmgHealth::OK },
                    };
                    c.step(&input, t)
                }
                Op::Tick(dt) => { t += dt; c.tick(t) }
                Op::Enable => { let _ = c.enable(t); c.last_command() }
                Op::Reset => { c.reset(); c.last_command() }
                Op::Disable => { c.disable(); c.last_command() }
            };
            prop_assert!(cmd.torque_nm.is_finite());
            match cmd.dof {
                Some(d) => prop_assert!(cmd.torque_nm.abs() <= cfg.dof(d).max_torque_nm),
                None => prop_assert_eq!(cmd.torque_nm, 0.0),
            }
            if cmd.state != State::Active {
                prop_assert_eq!(cmd.torque_nm, 0.0);
            }
            prop_assert_eq!(cmd.state, c.state());
            if c.state() != State::Active {
                prop_assert_eq!(c.last_command().torque_nm, 0.0);
            }
        }
    }

    #[test]
    fn deterministic(ops in prop::collection::vec(arb_op(), 1..200)) {
        let run = |ops: &[Op]| {
            let mut c = Controller::new(ControllerConfig::default()).unwrap();
            let mut t = 0.0;
            let mut out = Vec::new();
            for op in ops {
                match *op {
                    Op::Step(g, s, f, bad, dt) => {
                        t += dt;
                        let input = ControlInput {
                            gesture: g, vote_share: s, force: Some(f),
                            health: EmgHealth { saturated: bad, ..EmgHealth::OK },
                        };
                        out.push(c.step(&input, t));
                    }
                    Op::Tick(dt) => { t += dt; out.push(c.tick(t)); }
                    Op::Enable => { let _ = c.enable(t); }
                    Op::Reset => c.reset(),
                    Op::Disable => c.disable(),
                }
            }
            out
        };
        let a = run(&ops);
        let b = run(&ops);
        prop_assert_eq!(format!("{a:?}"), format!("{b:?}"));
    }
}
