//! Shared glue of the fuzz targets in `fuzz_targets/`: the input as a file (the readers and
//! the model loader take a path), the common checks on a recording, and a stream source run
//! to its end on its own thread.

use std::path::{Path, PathBuf};
use wristemg_io::{Format, ReadOptions, read_recording};
use wristemg_stream::source::{Source, spawn_source};
use wristemg_stream::{Sample, SourceMsg, StreamError};

/// Writes `data` to `name` in this process's scratch folder (on `/dev/shm` when it exists, so
/// no disk is touched) and returns the path. The folder is `wristemg-fuzz-<pid>`;
/// `.ci/fuzz run` removes it when the fuzzer ends.
pub fn input_file(name: &str, data: &[u8]) -> PathBuf {
    let base = if Path::new("/dev/shm").is_dir() {
        PathBuf::from("/dev/shm")
    } else {
        std::env::temp_dir()
    };
    let dir = base.join(format!("wristemg-fuzz-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("creating the fuzz scratch folder");
    let path = dir.join(name);
    std::fs::write(&path, data).expect("writing the fuzz input file");
    path
}

/// Reads `data` as a file called `name`, in `format` (or recognised when `None`), with the
/// default options and again keeping NaN and removing repeated rows. A reader may refuse the
/// input but must not panic; what it accepts must be a consistent recording.
pub fn read_both_ways(format: Option<Format>, name: &str, data: &[u8]) {
    let path = input_file(name, data);
    let plain = ReadOptions {
        format,
        ..ReadOptions::default()
    };
    let lenient = ReadOptions {
        format,
        drop_repeated: true,
        allow_non_finite: true,
        ..ReadOptions::default()
    };
    for opts in [plain, lenient] {
        if let Ok(rec) = read_recording(&path, &opts) {
            check_recording(&rec);
        }
    }
}

/// The shape a recording promises its users: every per-sample vector has one entry per
/// sample and the EMG has at least one channel.
pub fn check_recording(rec: &wristemg_core::Recording) {
    let n = rec.len();
    assert!(rec.channels() > 0, "a recording without channels");
    assert_eq!(rec.emg.data.len(), n * rec.channels(), "EMG data length");
    if let Some(t) = &rec.time_s {
        assert_eq!(t.len(), n, "timestamps");
    }
    for f in &rec.force {
        assert_eq!(f.values.len(), n, "force channel {}", f.name);
    }
    if let Some(imu) = &rec.imu {
        assert_eq!(imu.signals.len(), n, "IMU rows");
    }
    if let Some(g) = &rec.labels.gesture {
        assert_eq!(g.len(), n, "gesture labels");
    }
    if let Some(p) = &rec.labels.phase {
        assert_eq!(p.len(), n, "phase labels");
    }
}

/// Runs `source` on its thread (as `wristemg run` does) and collects what it sends until its
/// end message. Returns the samples, whether it ended normally, and the source's own result.
pub fn drain_source(source: Box<dyn Source>) -> (Vec<Sample>, bool, Result<(), StreamError>) {
    let (prod, mut cons) = rtrb::RingBuffer::new(256);
    let handle = spawn_source(source, prod).expect("spawning the source thread");
    let mut samples = Vec::new();
    let ended_normally = loop {
        match cons.pop() {
            Ok(SourceMsg::Sample(s)) => samples.push(s),
            Ok(SourceMsg::End) => break true,
            Ok(SourceMsg::Disconnected) => break false,
            Err(_) => std::thread::yield_now(),
        }
    };
    let (_, result) = handle.join();
    if let Err(StreamError::Panicked(what)) = &result {
        panic!("the {what} thread panicked");
    }
    (samples, ended_normally, result)
}

/// A sample as a source hands it over: 1..=8 channels.
pub fn check_sample(s: &Sample) {
    assert!((1..=wristemg_stream::MAX_CHANNELS).contains(&s.emg().len()));
}
