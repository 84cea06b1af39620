//! Proves that `Engine::process_sample` allocates nothing per sample after warm-up, and that
//! the engine thread's run loop allocates a fixed amount independent of the sample count.
//!
//! The counting allocator counts per thread (a `const` thread-local needs no allocation to
//! access), so the source and sink threads may allocate freely meanwhile.

mod counting;

use counting::allocs;
use std::sync::atomic::AtomicBool;
use wristemg_control::ControllerConfig;
use wristemg_stream::source::ReplaySource;
use wristemg_stream::testing::{CollectSink, mock_engine, synthetic};
use wristemg_stream::{Engine, EngineConfig, RunOptions, run_threads};

fn engine(channels: usize) -> Engine {
    let mut e = mock_engine(
        ControllerConfig::default(),
        wristemg_stream::testing::relaxed(EngineConfig::default()),
        channels,
        40,
    );
    e.enable().unwrap();
    e
}

#[test]
fn process_sample_allocates_nothing_per_sample() {
    let samples = synthetic(20_000, 3, 200.0, 300);
    let mut e = engine(3);
    for s in &samples[..500] {
        e.process_sample(s);
    }
    let before = allocs();
    let mut active = 0;
    for s in &samples[500..] {
        let r = e.process_sample(s);
        active += (r.command.torque_nm != 0.0) as u32;
    }
    let during = allocs() - before;
    assert_eq!(during, 0, "{during} allocations in 19 500 samples");
    assert!(
        active > 1000,
        "the controller did command torque ({active} samples)"
    );
    // The counter works: a Vec allocates.
    let b = allocs();
    let v = std::hint::black_box(vec![1u8; 10]);
    drop(v);
    assert_eq!(allocs() - b, 1);
}

#[test]
fn run_loop_allocations_do_not_grow_with_samples() {
    let count = |n: usize| {
        let e = engine(3);
        let src = ReplaySource::new(synthetic(n, 3, 200.0, 300), None);
        let sink = CollectSink::default();
        let stop = std::sync::Arc::new(AtomicBool::new(false));
        let opts = RunOptions {
            input_capacity: 256,
            output_capacity: 256,
            enable: false,
        };
        let before = allocs();
        let (rep, _) = run_threads(e, Box::new(src), vec![Box::new(sink)], opts, stop).unwrap();
        let a = allocs() - before;
        assert_eq!(rep.samples, n as u64);
        a
    };
    // The first run in a process installs the engine's panic hook (one allocation, once).
    count(100);
    let small = count(2_000);
    let large = count(20_000);
    assert_eq!(
        small, large,
        "engine-thread allocations: {small} vs {large}"
    );
}

#[test]
fn run_loop_with_a_live_view_allocates_nothing_per_sample() {
    use std::sync::Arc;
    use std::sync::atomic::Ordering;
    use wristemg_stream::{Event, SnapshotSlot};
    let count = |n: usize| {
        let mut e = engine(3);
        let slot = Arc::new(SnapshotSlot::new());
        e.attach_view(slot.clone());
        // A reader polling the slot as fast as it can meanwhile (the view thread's part).
        let done = Arc::new(AtomicBool::new(false));
        let (r_slot, r_done) = (slot.clone(), done.clone());
        let reader = std::thread::spawn(move || {
            let mut reads = 0u64;
            while !r_done.load(Ordering::Relaxed) {
                reads += r_slot.read().is_some() as u64;
            }
            reads
        });
        let src = ReplaySource::new(synthetic(n, 3, 200.0, 300), None);
        let stop = Arc::new(AtomicBool::new(false));
        let opts = RunOptions {
            input_capacity: 256,
            output_capacity: 256,
            enable: false,
        };
        let before = allocs();
        let sink = CollectSink::default();
        let (rep, _) = run_threads(e, Box::new(src), vec![Box::new(sink)], opts, stop).unwrap();
        let a = allocs() - before;
        done.store(true, Ordering::Relaxed);
        let reads = reader.join().unwrap();
        assert_eq!(rep.samples, n as u64);
        // Every record was published, the end record last.
        assert_eq!(slot.published(), n as u64 + 1);
        let last = slot.read().unwrap();
        assert_eq!(last.record.event, Event::End);
        assert_eq!(last.record.seq, n as u64 - 1);
        assert_eq!(last.channels, 3);
        (a, reads)
    };
    count(100);
    let (small, _) = count(2_000);
    let (large, reads) = count(20_000);
    assert_eq!(
        small, large,
        "engine-thread allocations with a view: {small} vs {large}"
    );
    assert!(reads > 0, "the reader saw snapshots");
}
