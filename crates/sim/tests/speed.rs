//! Simulation speed, alone in its own test binary so other tests do not share the cores.

use wristemg_sim::{SimConfig, simulate_cohort, simulate_cohort_threads};

#[test]
fn cohort_simulates_quickly() {
    let cfg = SimConfig::default();
    // Best of three, so a moment of load from other processes does not decide the outcome.
    let mut best = f64::INFINITY;
    let mut samples = 0;
    for _ in 0..3 {
        let t = std::time::Instant::now();
        let c = simulate_cohort(&cfg).unwrap();
        best = best.min(t.elapsed().as_secs_f64());
        samples = c.iter().map(|r| r.len()).sum::<usize>();
        assert_eq!(c.len(), 72);
    }
    let t = std::time::Instant::now();
    simulate_cohort_threads(&cfg, 1).unwrap();
    let single = t.elapsed().as_secs_f64();
    println!("cohort: {samples} samples, best {best:.3} s (all cores), {single:.3} s (one thread)");
    // Unloaded, a release build takes about 0.3 s on one core; the bound leaves room for a
    // machine shared with other builds. Unoptimised builds only get a sanity bound.
    let limit = if cfg!(debug_assertions) { 30.0 } else { 1.5 };
    assert!(best < limit, "{best} s");
}
