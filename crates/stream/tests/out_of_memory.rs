//! Running out of memory in the middle of a run: before the program ends, every sink writes
//! a zero-torque record (fault `out_of_memory`), flushed, so that the actuator's last command
//! is zero and not whatever the engine sent last (module `oom`).
//!
//! A test binary of its own: it installs the command-line program's reporting allocator,
//! whose failure path ends the process. The test therefore runs itself again as a child
//! process (the same binary, this one test, `WRISTEMG_OOM_CHILD` set), in which a source makes
//! an allocation no machine can satisfy (2^62 bytes) once the controller is driving torque,
//! and checks the child's exit code, message and sink files from outside.

use std::io::BufWriter;
use std::process::Command;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use wristemg_control::ControllerConfig;
use wristemg_stream::sink::JsonLinesSink;
use wristemg_stream::source::FnSource;
use wristemg_stream::testing::{mock_engine, synthetic};
use wristemg_stream::{EngineConfig, RunOptions, run_threads};

#[global_allocator]
static ALLOC: wristemg_core::alloc::ReportingAlloc =
    wristemg_core::alloc::ReportingAlloc::new("oom-test: error: ");

const CHILD: &str = "WRISTEMG_OOM_CHILD";
const TEST: &str = "a_run_that_runs_out_of_memory_sends_zero_torque_to_every_sink_before_it_ends";
/// The sample at which the source's allocation fails (the mock model drives torque from
/// about sample 150 of the synthetic stream).
const FAIL_AT: usize = 1500;

/// The child: a run with two buffered JSON-lines file sinks whose source fails to allocate.
fn child(dir: &std::path::Path) -> ! {
    let engine = mock_engine(ControllerConfig::default(), EngineConfig::default(), 3, 20);
    let samples = synthetic(4000, 3, 200.0, 100);
    let mut i = 0;
    let source = FnSource::new(
        move || {
            if i == FAIL_AT {
                // 2^62 bytes: past any address space, so the allocation fails on every
                // machine, whatever its overcommit setting.
                let v: Vec<u8> = Vec::with_capacity(1 << 62);
                std::hint::black_box(&v);
            }
            i += 1;
            samples.get(i - 1).cloned()
        },
        // Four times real time: the sinks keep up, so torque reaches the files first.
        Some(4.0),
    );
    let sinks: Vec<Box<dyn wristemg_stream::sink::RecordSink>> = ["a.jsonl", "b.jsonl"]
        .iter()
        .map(|n| {
            let f = std::fs::File::create(dir.join(n)).unwrap();
            Box::new(JsonLinesSink::new(BufWriter::new(f))) as _
        })
        .collect();
    let opts = RunOptions {
        input_capacity: 8192,
        output_capacity: 8192,
        enable: true,
    };
    let r = run_threads(
        engine,
        Box::new(source),
        sinks,
        opts,
        Arc::new(AtomicBool::new(false)),
    );
    // Reaching here means the allocation did not end the process.
    eprintln!(
        "the run ended without running out of memory: {:?}",
        r.map(|r| r.0.stop)
    );
    std::process::exit(9);
}

/// A command that runs this test binary again: through cargo's runner for this target when
/// one is set (`CARGO_TARGET_<TRIPLE>_RUNNER`, e.g. `qemu-aarch64 -L <sysroot>` in
/// `.ci/aarch64`, where the host cannot start an aarch64 binary by itself), else directly.
fn self_command() -> Command {
    let exe = std::env::current_exe().unwrap();
    let arch = std::env::consts::ARCH.to_uppercase();
    let runner = std::env::vars().find(|(k, _)| {
        k.starts_with("CARGO_TARGET_") && k.ends_with("_RUNNER") && k.contains(&arch)
    });
    match runner {
        Some((_, r)) if !r.trim().is_empty() => {
            let mut words = r.split_whitespace();
            let mut c = Command::new(words.next().unwrap());
            c.args(words).arg(exe);
            c
        }
        _ => Command::new(exe),
    }
}

#[test]
fn a_run_that_runs_out_of_memory_sends_zero_torque_to_every_sink_before_it_ends() {
    if let Some(dir) = std::env::var_os(CHILD) {
        child(std::path::Path::new(&dir));
    }
    let dir = tempfile::tempdir().unwrap();
    let out = self_command()
        .args([TEST, "--exact", "--nocapture", "--test-threads", "1"])
        .env(CHILD, dir.path())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    let msg = err
        .lines()
        .find(|l| l.starts_with("oom-test: error: "))
        .unwrap_or_else(|| panic!("no message: {err}"));
    assert!(
        msg.contains("out of memory: could not allocate")
            && msg.contains("faulted (out_of_memory) and zero torque was sent to 2 of 2 sinks"),
        "{msg}"
    );
    for name in ["a.jsonl", "b.jsonl"] {
        let text = std::fs::read_to_string(dir.path().join(name)).unwrap();
        let lines: Vec<serde_json::Value> = text
            .lines()
            .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{name}: {e}: {l}")))
            .collect();
        let torque = |v: &serde_json::Value| v["torque_nm"].as_f64().unwrap();
        let at = lines
            .iter()
            .position(|v| v["fault"] == "out_of_memory")
            .unwrap_or_else(|| panic!("{name}: no out_of_memory record in {} lines", lines.len()));
        assert!(
            lines[..at].iter().any(|v| torque(v) != 0.0),
            "{name}: the controller never drove torque before the failure"
        );
        assert_eq!(lines[at]["event"], "safety", "{name}");
        for v in &lines[at..] {
            assert_eq!(torque(v), 0.0, "{name}: torque after the failure: {v}");
            assert_eq!(v["state"], "fault", "{name}: {v}");
        }
        // The records written before the failure reach at most the failing sample.
        let last_seq = lines[at - 1]["seq"].as_u64().unwrap();
        assert!(last_seq < FAIL_AT as u64, "{name}: seq {last_seq}");
    }
}
