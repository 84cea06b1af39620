//! `wristemg run --view`: pilot P1's dynamic recording replayed at 10x or 4x real time (2.9 s
//! or 7.2 s) with the live view on an ephemeral loopback port, read by a plain TCP client and by
//! headless Chromium. Both must see at least 20 updates a second, and every update must
//! match the JSON line of the same sample (gesture, torque, state): the view shows what the
//! controller did, not an approximation of it. A third run, from stdin, latches a fault
//! mid-way: the page must show the fault banner, which the first run's page must not.

mod common;
use common::{bin, succeeds};

use serde_json::Value;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant};
use wristemg_testkit::data::{p1_gr_train, p1_recording};

/// The runs of this file, one at a time: a browser starting beside a second run on a loaded
/// 2-core machine could miss most of a run.
static ONE_RUN: Mutex<()> = Mutex::new(());

/// P1's GR model, a simulated subject's FE model (the pilot data has no force) and a
/// controller configuration, made once for both tests of this file. The configuration is the
/// example's at P1's 100 Hz with a 2 s watchdog: these tests are about the view, and a replay
/// thread starved for 100 ms on a loaded machine would otherwise latch `stalled` (the safety
/// tests check the watchdog itself).
fn models() -> &'static (tempfile::TempDir, PathBuf, PathBuf, PathBuf) {
    static MODELS: OnceLock<(tempfile::TempDir, PathBuf, PathBuf, PathBuf)> = OnceLock::new();
    MODELS.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let example =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../control/controller.example.toml");
        let toml = std::fs::read_to_string(&example).unwrap();
        assert!(toml.contains("sample_rate_hz = 200.0") && toml.contains("watchdog_ms = 100.0"));
        let toml = toml
            .replace("sample_rate_hz = 200.0", "sample_rate_hz = 100.0")
            .replace("watchdog_ms = 100.0", "watchdog_ms = 2000.0");
        let config = dir.path().join("controller.toml");
        std::fs::write(&config, toml).unwrap();
        let gr = dir.path().join("gr.json");
        succeeds(&mut p1_gr_train(&bin(), &gr));
        let fe = common::sim_fe_model(dir.path());
        (dir, gr, fe, config)
    })
}

/// A running `wristemg run --view 127.0.0.1:0` with its JSON lines going to `lines`.
struct Run {
    child: Child,
    addr: String,
    stderr: std::thread::JoinHandle<String>,
}

/// `speed`: the replay's pace (10 = about 2.9 s of run).
fn start(lines: &Path, speed: &str) -> Run {
    let (_, gr, fe, config) = models();
    let mut cmd = Command::new(bin());
    cmd.args(["run", "--gr-model"])
        .arg(gr)
        .arg("--fe-model")
        .arg(fe)
        .arg("--source")
        .arg(format!("replay:{}", p1_recording("dynamic").display()))
        .arg("--config")
        .arg(config)
        .args(["--speed", speed, "--enable", "--deadline-ms", "1000"])
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(lines).unwrap());
    viewed(cmd)
}

/// Starts `cmd` (a `wristemg run`) with `--view 127.0.0.1:0` and waits for its view's URL.
fn viewed(mut cmd: Command) -> Run {
    let mut child = cmd
        .args(["--view", "127.0.0.1:0"])
        .stderr(Stdio::piped())
        .spawn()
        .expect("starting wristemg run");
    // The URL is on stderr; the rest of stderr is kept for failure messages.
    let mut err = BufReader::new(child.stderr.take().unwrap());
    let mut seen = String::new();
    let addr = loop {
        let mut l = String::new();
        if err.read_line(&mut l).unwrap() == 0 {
            panic!("wristemg run printed no view URL:\n{seen}");
        }
        seen.push_str(&l);
        if let Some(rest) = l.split("live view at http://").nth(1) {
            break rest.trim().trim_end_matches('/').to_string();
        }
    };
    let stderr = std::thread::spawn(move || {
        let mut rest = String::new();
        let _ = err.read_to_string(&mut rest);
        seen + &rest
    });
    Run {
        child,
        addr,
        stderr,
    }
}

/// Headless Chromium's DOM of `url` once the page is idle (the run over), and its log.
fn chromium_dom(browser: &Path, url: &str) -> (String, String) {
    common::headless_chromium(browser, &["--dump-dom", "--virtual-time-budget=30000"], url)
}

/// The page's fault banner: its text when shown, `None` when hidden.
fn fault_banner(dom: &str) -> Option<String> {
    let div = dom.split("<div id=\"fault\"").nth(1)?;
    if !div.starts_with(" style=\"display: block;\">") {
        return None;
    }
    let text = div.split('>').nth(1)?.split('<').next()?;
    Some(text.to_string())
}

impl Run {
    /// Waits for the run to end; returns its stderr and JSON lines.
    fn finish(self, lines: &Path) -> (String, Vec<Value>) {
        self.finish_with(lines, 0)
    }

    /// As [`Run::finish`], for a run that must exit with `code`.
    fn finish_with(mut self, lines: &Path, code: i32) -> (String, Vec<Value>) {
        let status = self.child.wait().unwrap();
        let err = self.stderr.join().unwrap();
        assert_eq!(status.code(), Some(code), "wristemg run ({status}):\n{err}");
        let recs = std::fs::read_to_string(lines)
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
            .collect();
        (err, recs)
    }
}

/// The JSON line of each sample, by seq.
fn by_seq(recs: &[Value]) -> std::collections::HashMap<u64, &Value> {
    recs.iter()
        .filter(|r| r["event"] == "sample")
        .map(|r| (r["seq"].as_u64().unwrap(), r))
        .collect()
}

#[test]
fn sse_updates_arrive_at_20_per_second_and_match_the_json_lines() {
    let d = tempfile::tempdir().unwrap();
    let lines = d.path().join("run.jsonl");
    let _one = ONE_RUN.lock().unwrap_or_else(|e| e.into_inner());
    let run = start(&lines, "10");
    // Two clients that never read: one asked for the events, one never sends its request.
    // Neither may slow the run or the other client.
    let mut stuck = TcpStream::connect(&run.addr).unwrap();
    write!(stuck, "GET /events HTTP/1.1\r\nHost: {}\r\n\r\n", run.addr).unwrap();
    let silent = TcpStream::connect(&run.addr).unwrap();
    let mut s = TcpStream::connect(&run.addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    write!(s, "GET /events HTTP/1.1\r\nHost: {}\r\n\r\n", run.addr).unwrap();
    let mut r = BufReader::new(s);
    let mut status = String::new();
    r.read_line(&mut status).unwrap();
    assert!(status.starts_with("HTTP/1.1 200"), "{status}");
    // (arrival time, event name, data) until the server closes the stream.
    let mut events: Vec<(Instant, String, Value)> = Vec::new();
    let mut name = "message".to_string();
    for l in r.lines() {
        let l = l.unwrap();
        if let Some(n) = l.strip_prefix("event: ") {
            name = n.to_string();
        } else if let Some(data) = l.strip_prefix("data: ") {
            let v = serde_json::from_str(data).unwrap_or_else(|e| panic!("{e}: {data}"));
            events.push((
                Instant::now(),
                std::mem::replace(&mut name, "message".into()),
                v,
            ));
        }
    }
    let (err, recs) = run.finish(&lines);
    drop((stuck, silent));
    let lines = by_seq(&recs);
    assert_eq!(lines.len(), 2560, "every sample of the file");
    assert!(err.contains("sink drops [0]"), "{err}");

    // The final event is the run's end record.
    let (_, last_name, last) = events.last().expect("no event");
    assert_eq!(last_name, "end", "{err}");
    assert_eq!(last["event"], "end");
    assert_eq!(last["state"], "disabled");
    assert_eq!(last["seq"], recs.last().unwrap()["seq"]);

    // Rate while the replay ran: events between the first and the last sample event.
    let samples: Vec<&(Instant, String, Value)> =
        events.iter().filter(|e| e.2["event"] == "sample").collect();
    let span = samples.last().unwrap().0 - samples[0].0;
    let rate = (samples.len() - 1) as f64 / span.as_secs_f64();
    println!(
        "{} sample events over {span:?}: {rate:.1} per second",
        samples.len()
    );
    assert!(span > Duration::from_secs(1), "the replay lasted {span:?}");
    assert!(rate >= 20.0, "{rate:.1} updates per second");

    let (mut torque, mut env_max) = (0, f64::MIN);
    let mut used_channels: Option<Vec<bool>> = None;
    for (_, _, e) in &samples {
        let seq = e["seq"].as_u64().unwrap();
        let line = lines[&seq];
        for key in [
            "gesture",
            "torque_nm",
            "state",
            "cmd_gesture",
            "force_est",
            "t_s",
        ] {
            assert_eq!(e[key], line[key], "{key} of seq {seq}");
        }
        let env = e["envelopes"].as_array().unwrap();
        assert_eq!(env.len(), 8, "one envelope per channel");
        // A low-passed rectified signal: finite, near zero or above (the filter may
        // undershoot a little after a burst).
        // `null` marks a channel the model does not use: always the same ones.
        let used: Vec<bool> = env.iter().map(|x| !x.is_null()).collect();
        assert_eq!(
            used,
            *used_channels.get_or_insert(used.clone()),
            "seq {seq}"
        );
        for x in env.iter().filter_map(|x| x.as_f64()) {
            assert!(x > -5.0, "envelope {x} of seq {seq}");
            env_max = env_max.max(x);
        }
        torque += (e["torque_nm"].as_f64().unwrap() != 0.0) as usize;
    }
    let used = used_channels.unwrap();
    println!("channels with an envelope: {used:?}");
    assert!(used.contains(&true), "no envelope at all");
    assert!(env_max > 5.0, "the envelopes moved (max {env_max} counts)");
    assert!(
        torque > 0,
        "the controller commanded torque during the view"
    );
}

#[test]
fn chromium_shows_20_updates_per_second_with_the_runs_gesture_and_torque() {
    let Some(browser) = common::chromium_or_skip() else {
        return;
    };
    let d = tempfile::tempdir().unwrap();
    let lines = d.path().join("run.jsonl");
    // Slower (about 7 s), so that a browser slow to start on a loaded machine still watches
    // most of the run.
    let _one = ONE_RUN.lock().unwrap_or_else(|e| e.into_inner());
    let run = start(&lines, "4");
    let (dom, log) = chromium_dom(&browser, &format!("http://{}/", run.addr));
    let (_, recs) = run.finish(&lines);
    let lines = by_seq(&recs);

    let body_attr = |name: &str| {
        dom.split("<body")
            .nth(1)
            .and_then(|b| b.split(&format!("{name}=\"")).nth(1))
            .and_then(|r| r.split('"').next())
            .unwrap_or_else(|| panic!("{name} not on the body; chromium:\n{log}\n{dom}"))
            .to_string()
    };
    assert_eq!(body_attr("data-ended"), "yes", "the page saw the end");
    let updates: usize = body_attr("data-updates").parse().unwrap();
    let rate: f64 = body_attr("data-rate").parse().unwrap();
    println!("the page counted {updates} updates at {rate:.1} per second");
    assert!(updates >= 40, "{updates} updates");
    assert!(rate >= 20.0, "{rate:.1} updates per second in the browser");
    let console: Vec<&str> = log
        .lines()
        .filter(|l| l.contains("CONSOLE") || l.contains("Uncaught"))
        .collect();
    assert!(console.is_empty(), "console messages: {console:?}");
    assert_eq!(
        fault_banner(&dom),
        None,
        "a fault banner on a run without a fault"
    );

    // Each row of the page's log: what it showed for one update.
    let mut rows = 0;
    for tr in dom.split("<tr ").skip(1) {
        let attr = |name: &str| {
            tr.split(&format!("data-{name}=\""))
                .nth(1)
                .and_then(|r| r.split('"').next())
                .unwrap_or_else(|| panic!("data-{name} missing in <tr {tr}"))
        };
        if attr("event") != "sample" {
            continue;
        }
        let seq: u64 = attr("seq").parse().unwrap();
        let line = lines[&seq];
        assert_eq!(
            attr("gesture"),
            line["gesture"].as_str().unwrap_or(""),
            "seq {seq}"
        );
        let torque: f64 = attr("torque").parse().unwrap();
        assert_eq!(torque, line["torque_nm"].as_f64().unwrap(), "seq {seq}");
        assert_eq!(attr("state"), line["state"].as_str().unwrap(), "seq {seq}");
        rows += 1;
    }
    assert!(rows >= 40, "{rows} sample rows compared");
}

#[test]
fn chromium_shows_the_fault_banner_once_a_fault_is_latched() {
    let Some(browser) = common::chromium_or_skip() else {
        return;
    };
    let (_, gr, _, _) = models();
    let d = tempfile::tempdir().unwrap();
    let lines = d.path().join("run.jsonl");
    let _one = ONE_RUN.lock().unwrap_or_else(|e| e.into_inner());
    let mut cmd = Command::new(bin());
    cmd.args(["run", "--gr-model"])
        .arg(gr)
        .args(["--source", "stdin", "--rate", "100", "--enable"])
        .stdin(Stdio::piped())
        .stdout(std::fs::File::create(&lines).unwrap());
    let mut run = viewed(cmd);
    // 300 ordinary samples, one far out of range (a latched `out_of_range` fault), 50 more.
    let row = |i: usize, t: f64| {
        let v: Vec<String> = (0..8)
            .map(|c| (((i * 7 + c * 13) % 41) as i32 - 20).to_string())
            .collect();
        format!("{t},{}\n", v.join(","))
    };
    let mut input: String = (0..300).map(|i| row(i, i as f64 / 100.0)).collect();
    input += &format!("3.0,{}\n", ["1e160"; 8].join(","));
    input.extend((0..50).map(|i| row(i, 3.01 + i as f64 / 100.0)));
    let mut stdin = run.child.stdin.take().unwrap();
    stdin.write_all(input.as_bytes()).unwrap();
    // The source stays open while the browser starts and connects; the fault is latched, so
    // every event it sees carries it. Then the end of input ends the run.
    let closer = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_secs(10));
        drop(stdin);
    });
    let (dom, log) = chromium_dom(&browser, &format!("http://{}/", run.addr));
    closer.join().unwrap();
    let (_, recs) = run.finish_with(&lines, 3);
    let last = recs.last().expect("no records");
    assert_eq!(last["fault"], "out_of_range", "{last}");
    assert_eq!(last["torque_nm"], 0.0, "{last}");
    assert_eq!(
        fault_banner(&dom).as_deref(),
        Some("FAULT: out of range (zero torque, latched)"),
        "chromium:\n{log}\n{dom}"
    );
}
