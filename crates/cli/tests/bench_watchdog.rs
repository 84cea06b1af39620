//! `wristemg bench latency --watchdog-ms`: the controller's watchdog for the replay (raised
//! when instructions are counted under valgrind or qemu, see bench/cpu_budget.sh).

use std::process::Command;

fn bench_latency(watchdog: &str) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_wristemg"))
        .args(["bench", "latency", &format!("--watchdog-ms={watchdog}")])
        .output()
        .expect("running wristemg")
}

#[test]
fn a_watchdog_that_is_not_a_positive_period_is_refused_naming_the_flag() {
    for bad in ["0", "-5", "NaN", "inf"] {
        let out = bench_latency(bad);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "--watchdog-ms {bad}: {err}");
        assert!(
            err.contains(&format!("--watchdog-ms {bad}")) && err.contains("> 0 ms"),
            "--watchdog-ms {bad}: {err}"
        );
    }
}

#[test]
fn a_watchdog_that_is_not_a_number_is_a_usage_error() {
    let out = bench_latency("soon");
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--watchdog-ms"));
}
