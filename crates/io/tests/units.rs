//! Every reader delivers EMG in one canonical unit (Myo counts) where it knows the stored one;
//! the grip-force files stored as fractions and those stored as int8 counts come out alike.

use wristemg_core::testing::data_path;
use wristemg_core::{EmgUnit, Recording};
use wristemg_io::{ReadOptions, inspect, read_path, read_recording};

fn abs_quantile(r: &Recording, q: f64) -> f64 {
    let mut a: Vec<f64> = r.emg.data.iter().map(|v| v.abs()).collect();
    a.sort_by(f64::total_cmp);
    a[((a.len() - 1) as f64 * q) as usize]
}

#[test]
fn grip_force_v3_and_v3_2_come_out_in_the_same_unit_and_range() {
    let opts = ReadOptions::default();
    let v3 = read_recording(&data_path("grip-force/recording_force_v3.mat"), &opts).unwrap();
    let v32 = read_recording(&data_path("grip-force/recording_force_v3_2.mat"), &opts).unwrap();
    for r in [&v3, &v32] {
        assert_eq!(
            r.meta.emg_unit,
            EmgUnit::MyoCounts,
            "{}",
            r.meta.source.display()
        );
        let max = abs_quantile(r, 1.0);
        assert!(max <= 128.0, "{}: max |x| {max}", r.meta.source.display());
        // Whole numbers of counts (fractions of 1/128 scaled back exactly).
        assert!(r.emg.data.iter().all(|v| v.fract() == 0.0));
        assert!(r.quirks.iter().all(|q| q.kind != "out_of_range"));
    }
    assert!(v3.meta.extra["emg_stored_unit"].starts_with("fractions of full scale"));
    assert!(v3.meta.extra["emg_conversion"].starts_with("multiplied by 128"));
    assert!(v3.quirks.iter().any(|q| q.kind == "emg_unit_converted"));
    assert_eq!(v32.meta.extra["emg_conversion"], "none");
    // Same subject, same task: the activity levels agree to within a factor of 3 (before the
    // conversion v3 was 128 times smaller).
    let (a, b) = (abs_quantile(&v3, 0.95), abs_quantile(&v32, 0.95));
    eprintln!("95th percentile |x|: v3 {a}, v3_2 {b}");
    assert!(
        a > 1.0 && b > 1.0 && a / b < 3.0 && b / a < 3.0,
        "{a} vs {b}"
    );
}

#[test]
fn every_real_data_set_is_in_myo_counts_within_the_device_range() {
    for set in ["wrist-effort-pilot", "myo-armband-dataset", "grip-force"] {
        let ds = read_path(&data_path(set), &ReadOptions::default()).unwrap();
        let s = inspect::summarize(&ds);
        assert_eq!(
            s.emg_units.get("myo_counts"),
            Some(&ds.recordings.len()),
            "{set}"
        );
        assert!(s.to_string().contains("EMG unit: myo_counts"), "{set}");
        for r in &ds.recordings {
            assert!(
                r.quirks.iter().all(|q| q.kind != "out_of_range"),
                "{}: {:?}",
                r.meta.source.display(),
                r.quirks
            );
            // One quirk per kind.
            let mut kinds: Vec<&str> = r.quirks.iter().map(|q| q.kind.as_str()).collect();
            kinds.sort();
            let n = kinds.len();
            kinds.dedup();
            assert_eq!(kinds.len(), n, "{}", r.meta.source.display());
        }
        let json = serde_json::to_value(&s).unwrap();
        assert_eq!(json["recordings"][0]["emg_unit"], "myo_counts");
        assert!(json["recordings"][0]["emg_conversion"].is_string());
    }
}
