//! Rough timing of the per-sample feature path for the paper's sizes (K = 3, N = 20, AR4).
//! `cargo run -p wristemg-features --release --example features_timing`
//!
//! Reports wall-clock time and, on Linux, the thread's on-CPU time from
//! `/proc/thread-self/schedstat`, which stays meaningful when the machine is shared and busy.

use std::hint::black_box;
use std::time::Instant;
use wristemg_features::{FeatureExtractor, FeatureSpec};

/// Nanoseconds this thread has run on a CPU (Linux), if available.
fn cpu_ns() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    s.split_whitespace().next()?.parse().ok()
}

/// Runs `f` `iters` times; returns (wall, on-CPU) seconds per call.
fn time(iters: usize, mut f: impl FnMut(usize)) -> (f64, Option<f64>) {
    let c0 = cpu_ns();
    let t0 = Instant::now();
    for i in 0..iters {
        f(i);
    }
    let wall = t0.elapsed().as_secs_f64() / iters as f64;
    let cpu = c0
        .zip(cpu_ns())
        .map(|(a, b)| (b - a) as f64 * 1e-9 / iters as f64);
    (wall, cpu)
}

fn main() {
    let spec = FeatureSpec::paper();
    let mut fx = FeatureExtractor::new(spec.clone(), 3).expect("valid spec");
    let mut out = vec![0.0; spec.len(3)];
    // Inputs prepared outside the timed loops.
    let frames: Vec<[f64; 3]> = (0..4096)
        .map(|i| {
            let v = (i as f64 * 0.37).sin().abs();
            [v, 0.5 * v, 1.0 - v]
        })
        .collect();
    for f in frames.iter().take(20) {
        fx.push(f);
    }
    let iters = 1_000_000;
    let (push_wall, push_cpu) = time(iters, |i| {
        fx.push(black_box(&frames[i % frames.len()]));
    });
    let (feat_wall, feat_cpu) = time(iters, |_| fx.features(black_box(&mut out)));
    let ns = |v: Option<f64>| v.map_or("n/a".to_string(), |s| format!("{:.1} ns", s * 1e9));
    println!("K = 3, N = 20, {} features per vector", out.len());
    println!(
        "push:       wall {:.1} ns, on-CPU {}",
        push_wall * 1e9,
        ns(push_cpu)
    );
    println!(
        "features(): wall {:.1} ns, on-CPU {}",
        feat_wall * 1e9,
        ns(feat_cpu)
    );
}
