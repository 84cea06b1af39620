//! Hostile and impossible input, built here in temporary folders: small files that claim huge
//! sizes, device files, symbolic-link loops, impossible rates, huge fields, values beyond the
//! device's range, reordered timestamps. Each must end in a clear error naming the file (and
//! the line, field or element) or in a quirk, within bounded memory and time.

use flate2::{Compression, write::ZlibEncoder};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Duration;
use wristemg_core::{EmgUnit, Meta, Recording, Signals};
use wristemg_io::{IoError, ReadOptions, limits, mat, read_path, read_recording, wemg};

fn put(dir: &Path, rel: &str, content: &[u8]) -> PathBuf {
    let p = dir.join(rel);
    std::fs::create_dir_all(p.parent().unwrap()).unwrap();
    std::fs::write(&p, content).unwrap();
    p
}

/// Runs `f` on another thread and fails the test if it takes longer than `secs` (the old
/// reader hung on these inputs).
fn within<T: Send + 'static>(secs: u64, f: impl FnOnce() -> T + Send + 'static) -> T {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(f());
    });
    rx.recv_timeout(Duration::from_secs(secs))
        .expect("the reader did not return in time (hang)")
}

// ---------- MAT-files ----------

fn mat_header() -> Vec<u8> {
    let mut b = format!("{:<116}", "MATLAB 5.0 MAT-file, Platform: test").into_bytes();
    b.extend([0u8; 8]);
    b.extend([0x00, 0x01]);
    b.extend(b"IM");
    b
}

fn element(dtype: u32, data: &[u8]) -> Vec<u8> {
    let mut e = Vec::new();
    e.extend(dtype.to_le_bytes());
    e.extend((data.len() as u32).to_le_bytes());
    e.extend(data);
    while e.len() % 8 != 0 {
        e.push(0);
    }
    e
}

fn matrix(name: &str, class: u32, dims: &[i32], dtype: u32, data: &[u8]) -> Vec<u8> {
    let mut body = Vec::new();
    body.extend(6u32.to_le_bytes());
    body.extend(8u32.to_le_bytes());
    body.extend(class.to_le_bytes());
    body.extend(0u32.to_le_bytes());
    let dims_b: Vec<u8> = dims.iter().flat_map(|d| d.to_le_bytes()).collect();
    body.extend(element(5, &dims_b));
    body.extend(element(1, name.as_bytes()));
    body.extend(element(dtype, data));
    element(14, &body)
}

fn compressed(inner: &[u8]) -> Vec<u8> {
    let mut z = ZlibEncoder::new(Vec::new(), Compression::best());
    z.write_all(inner).unwrap();
    let c = z.finish().unwrap();
    let mut e = Vec::new();
    e.extend(15u32.to_le_bytes());
    e.extend((c.len() as u32).to_le_bytes());
    e.extend(c);
    e
}

#[test]
fn mat_zero_tags_cost_one_quirk_not_one_per_tag() {
    // A compressed element inflating to 4 MiB of zeros: half a million empty tags. The old
    // reader decompressed all of it and stored a quirk for each.
    let mut b = mat_header();
    b.extend(compressed(&vec![0u8; 4 << 20]));
    // ... and 64 KiB of plain zero tags at the top level.
    b.extend(vec![0u8; 64 << 10]);
    assert!(b.len() < 80_000, "{} bytes", b.len());
    let m = mat::parse(Path::new("zeros.mat"), &b).unwrap();
    let kinds: Vec<&str> = m.skipped.iter().map(|q| q.kind.as_str()).collect();
    assert!(m.skipped.len() <= 2, "{kinds:?}");
    let skipped = m
        .skipped
        .iter()
        .find(|q| q.kind == "skipped_element")
        .unwrap();
    // 1 tag read from the compressed element + 8192 plain ones, counted in one entry.
    assert!(
        skipped.detail.starts_with("8193 occurrences"),
        "{}",
        skipped.detail
    );
    let text: usize = m.skipped.iter().map(|q| q.detail.len()).sum();
    assert!(text < 3000, "{text} bytes of quirk text");
    assert!(kinds.contains(&"trailing_data"));
}

#[test]
fn mat_emg_claiming_millions_of_samples_is_refused() {
    // 4 194 305 samples x 1 channel of int8 zeros: a few KiB compressed.
    let n = limits::MAX_SAMPLES as i32 + 1;
    let data = vec![0u8; n as usize];
    let mut b = mat_header();
    b.extend(compressed(&matrix("emg", 8, &[n, 1], 1, &data)));
    assert!(b.len() < 40_000, "{} bytes", b.len());
    let dir = tempfile::tempdir().unwrap();
    let p = put(dir.path(), "recording_force_v9.mat", &b);
    let e = read_recording(&p, &ReadOptions::default()).unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, IoError::TooLarge { .. }), "{msg}");
    assert!(msg.contains("recording_force_v9.mat") && msg.contains("samples of 'emg'"));
}

#[test]
fn mat_array_dimensions_beyond_the_value_limit_are_refused_before_converting() {
    // dims 2^20 x 64 = 2^26 values, data 8 bytes: refused from the dimensions alone.
    let mut b = mat_header();
    b.extend(matrix("emg", 6, &[1 << 20, 64], 9, &[0u8; 8]));
    let e = mat::parse(Path::new("dims.mat"), &b)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("dims.mat") && e.contains("emg") && e.contains("33554432"),
        "{e}"
    );
}

#[test]
fn mat_compressed_element_declaring_huge_sizes_is_refused_before_allocating() {
    // The inner tag claims 4 GiB.
    let mut inner = Vec::new();
    inner.extend(14u32.to_le_bytes());
    inner.extend(0xFFFF_FFF0u32.to_le_bytes());
    inner.extend([0u8; 64]);
    let mut b = mat_header();
    b.extend(compressed(&inner));
    let e = mat::parse(Path::new("huge.mat"), &b)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("huge.mat") && e.contains("#0") && e.contains("declares 4294967288 bytes"),
        "{e}"
    );
    // 200 MiB claimed (under the element limit) from a few dozen compressed bytes: more than
    // zlib can expand to, refused without allocating it.
    let mut inner = Vec::new();
    inner.extend(14u32.to_le_bytes());
    inner.extend((200u32 << 20).to_le_bytes());
    inner.extend([0u8; 64]);
    let mut b = mat_header();
    b.extend(compressed(&inner));
    let e = mat::parse(Path::new("ratio.mat"), &b)
        .unwrap_err()
        .to_string();
    assert!(e.contains("zlib expands at most 1032:1"), "{e}");
}

#[test]
fn mat_fraction_emg_becomes_counts_and_ts_of_zero_is_an_error() {
    let mut b = mat_header();
    let vals: Vec<f64> = (0..16).map(|i| (i as f64 - 8.0) / 128.0).collect();
    let bytes: Vec<u8> = vals.iter().flat_map(|v| v.to_le_bytes()).collect();
    b.extend(matrix("emg", 6, &[2, 8], 9, &bytes));
    let ok = b.clone();
    b.extend(matrix("Ts", 6, &[1, 1], 9, &0.0f64.to_le_bytes()));
    let dir = tempfile::tempdir().unwrap();
    let p = put(dir.path(), "recording_force_v8.mat", &ok);
    let r = read_recording(&p, &ReadOptions::default()).unwrap();
    assert_eq!(r.meta.emg_unit, EmgUnit::MyoCounts);
    // Column-major: channel 0 holds stored values 0 and 1 -> -8/128 and -7/128.
    assert_eq!(r.emg.channel_vec(0), vec![-8.0, -7.0]);
    let p = put(dir.path(), "recording_force_v8.mat", &b);
    let e = read_recording(&p, &ReadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("recording_force_v8.mat") && e.contains("'Ts'") && e.contains("impossible"),
        "{e}"
    );
}

// ---------- .wemg ----------

fn small_wemg() -> String {
    let mut rec = Recording::new(
        Meta {
            emg_unit: EmgUnit::MyoCounts,
            ..Meta::default()
        },
        200.0,
        Signals::new(2, vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]).unwrap(),
    );
    rec.time_s = Some(vec![0.0, 0.005, 0.010]);
    String::from_utf8(wemg::to_bytes(&rec).unwrap()).unwrap()
}

#[test]
fn wemg_claiming_ten_billion_channels_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let text = small_wemg().replace("\"channels\":2", "\"channels\":10000000000");
    let p = put(dir.path(), "big.wemg", text.as_bytes());
    let e = read_recording(&p, &ReadOptions::default()).unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, IoError::TooLarge { .. }), "{msg}");
    assert!(
        msg.contains("big.wemg") && msg.contains("'channels'"),
        "{msg}"
    );
    // Samples claimed beyond what the file's bytes can hold.
    let text = small_wemg().replace("\"samples\":3", "\"samples\":4000000");
    let p = put(dir.path(), "rows.wemg", text.as_bytes());
    let msg = read_recording(&p, &ReadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("rows.wemg") && msg.contains("announces 4000000 rows"),
        "{msg}"
    );
}

#[test]
fn wemg_impossible_rates_are_errors_naming_file_and_field() {
    let dir = tempfile::tempdir().unwrap();
    for bad in ["0", "-200", "NaN", "inf", "1e300", "0.5"] {
        let text = small_wemg().replace("\"rate_hz\":\"200\"", &format!("\"rate_hz\":\"{bad}\""));
        let p = put(dir.path(), "rate.wemg", text.as_bytes());
        let e = read_recording(&p, &ReadOptions::default()).unwrap_err();
        let msg = e.to_string();
        assert!(matches!(e, IoError::Rate { .. }), "{bad}: {msg}");
        assert!(
            msg.contains("rate.wemg") && msg.contains("'rate_hz'"),
            "{msg}"
        );
        assert!(wemg::read(&p).is_err(), "{bad}");
    }
}

#[test]
fn wemg_keeps_the_unit_and_upgrades_old_files() {
    let text = small_wemg();
    assert!(text.contains("\"emg_unit\":\"myo_counts\""));
    let dir = tempfile::tempdir().unwrap();
    let p = put(dir.path(), "r.wemg", text.as_bytes());
    assert_eq!(wemg::read(&p).unwrap().meta.emg_unit, EmgUnit::MyoCounts);
    // A file from before meta.emg_unit: the unit was in extra, fractions as stored.
    let old = text
        .replace("\"emg_unit\":\"myo_counts\",", "")
        .replace("\"extra\":{}", "\"extra\":{\"emg_unit\":\"fraction\"}");
    assert!(
        old.contains("\"extra\":{\"emg_unit\":\"fraction\"}"),
        "{old}"
    );
    let p = put(dir.path(), "old.wemg", old.as_bytes());
    let r = wemg::read(&p).unwrap();
    assert_eq!(r.meta.emg_unit, EmgUnit::MyoCounts);
    assert_eq!(r.emg.row(0), &[128.0, 256.0]);
    assert!(r.quirks.iter().any(|q| q.kind == "emg_unit_converted"));
    assert!(!r.meta.extra.contains_key("emg_unit"));
}

#[test]
fn wemg_reordered_timestamps_are_a_quirk() {
    let text = small_wemg();
    let dir = tempfile::tempdir().unwrap();
    // Swap the time stamps of rows 2 and 3.
    let edited = text
        .replace("\n0.005,3,4", "\n0.01,3,4")
        .replace("\n0.01,5,6", "\n0.005,5,6");
    assert_ne!(edited, text);
    let p = put(dir.path(), "t.wemg", edited.as_bytes());
    let r = read_recording(&p, &ReadOptions::default()).unwrap();
    let q = r
        .quirks
        .iter()
        .find(|q| q.kind == "decreasing_timestamps")
        .unwrap_or_else(|| panic!("{:?}", r.quirks));
    assert!(q.detail.contains("sample 2"), "{}", q.detail);
}

// ---------- CSV ----------

#[test]
fn a_ten_megabyte_field_is_refused_with_a_short_message() {
    let dir = tempfile::tempdir().unwrap();
    let big = "7".repeat(10 << 20);
    let text = format!("time,emg1,emg2\n0,1,2\n0.005,{big},4\n");
    let p = put(dir.path(), "big.csv", text.as_bytes());
    let msg = read_recording(&p, &ReadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(msg.len() < 400, "{} bytes: {}", msg.len(), &msg[..400]);
    assert!(
        msg.contains("big.csv") && msg.contains("line 3") && msg.contains("field 2"),
        "{msg}"
    );
    // Under the field limit but not a number: quoted in at most 80 characters.
    let text = format!("time,emg1,emg2\n0,1,2\n0.005,{},4\n", "x".repeat(900));
    let p = put(dir.path(), "word.csv", text.as_bytes());
    let msg = read_recording(&p, &ReadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(msg.len() < 300, "{msg}");
    assert!(msg.contains("line 3") && msg.contains("'emg1'") && msg.contains("900 bytes"));
}

#[test]
fn impossible_rates_of_a_generic_csv_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    // Timestamps 1e-300 s apart: a rate of 1e300 Hz.
    let p = put(
        dir.path(),
        "fast.csv",
        b"time,emg1\n0,1\n1e-300,2\n2e-300,3\n",
    );
    let msg = read_recording(&p, &ReadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("fast.csv") && msg.contains("time column 'time'"),
        "{msg}"
    );
    for bad in ["rate=1e300", "rate=0", "rate=0.001"] {
        assert!(bad.parse::<wristemg_io::ColumnMap>().is_err(), "{bad}");
    }
}

#[test]
fn declared_units_values_beyond_the_device_and_reordered_rows() {
    let dir = tempfile::tempdir().unwrap();
    let p = put(
        dir.path(),
        "u.csv",
        b"time,emg1,emg2\n0,0.5,-0.25\n0.005,1e300,0\n0.0025,0,0\n",
    );
    // Undeclared: unknown unit, values as stored, no range check possible.
    let r = read_recording(&p, &ReadOptions::default()).unwrap();
    assert_eq!(r.meta.emg_unit, EmgUnit::Unknown);
    assert_eq!(r.emg.row(0), &[0.5, -0.25]);
    assert!(r.quirks.iter().all(|q| q.kind != "out_of_range"));
    // A two-interval file going backwards is reported.
    assert!(r.quirks.iter().any(|q| q.kind == "decreasing_timestamps"));
    let opts = |m: &str| ReadOptions {
        columns: Some(m.parse().unwrap()),
        ..ReadOptions::default()
    };
    let r = read_recording(&p, &opts("unit=fraction")).unwrap();
    assert_eq!(r.meta.emg_unit, EmgUnit::MyoCounts);
    assert_eq!(r.emg.row(0), &[64.0, -32.0]);
    let q = r.quirks.iter().find(|q| q.kind == "out_of_range").unwrap();
    assert!(q.detail.contains("1 EMG values") && q.detail.contains("sample 1, channel 1"));
    let r = read_recording(&p, &opts("unit=counts")).unwrap();
    assert_eq!(r.emg.row(0), &[0.5, -0.25]);
    assert!(r.quirks.iter().any(|q| q.kind == "out_of_range"));
}

// ---------- special files ----------

#[test]
fn dev_zero_is_refused_as_a_recording() {
    for read in [
        |p: &Path| read_recording(p, &ReadOptions::default()).map(|_| ()),
        |p: &Path| read_path(p, &ReadOptions::default()).map(|_| ()),
    ] {
        let e = within(10, move || read(Path::new("/dev/zero")).unwrap_err());
        let msg = e.to_string();
        assert!(matches!(e, IoError::NotRegular { .. }), "{msg}");
        assert!(msg.contains("/dev/zero") && msg.contains("character device"));
    }
}

#[cfg(unix)]
fn mkfifo(p: &Path) {
    let ok = std::process::Command::new("mkfifo")
        .arg(p)
        .status()
        .unwrap()
        .success();
    assert!(ok);
}

#[cfg(unix)]
#[test]
fn a_fifo_is_refused_alone_and_skipped_in_a_folder() {
    let dir = tempfile::tempdir().unwrap();
    put(dir.path(), "a.csv", b"time,emg1\n0,1\n0.005,2\n");
    let fifo = dir.path().join("b.csv");
    mkfifo(&fifo);
    let f = fifo.clone();
    let e = within(10, move || {
        read_recording(&f, &ReadOptions::default()).unwrap_err()
    });
    assert!(e.to_string().contains("FIFO"), "{e}");
    let d = dir.path().to_path_buf();
    let ds = within(10, move || read_path(&d, &ReadOptions::default()).unwrap());
    assert_eq!(ds.recordings.len(), 1);
    assert!(
        ds.quirks
            .iter()
            .any(|q| q.kind == "not_regular_file" && q.detail.contains("FIFO")),
        "{:?}",
        ds.quirks
    );
}

// ---------- folder walks ----------

fn two_files(dir: &Path) {
    put(dir, "a.csv", b"time,emg1\n0,1\n0.005,2\n");
    put(dir, "b.csv", b"time,emg1\n0,3\n0.005,4\n");
}

#[cfg(unix)]
#[test]
fn two_links_to_the_folder_itself_end_quickly_with_a_warning() {
    let dir = tempfile::tempdir().unwrap();
    two_files(dir.path());
    std::os::unix::fs::symlink(".", dir.path().join("l1")).unwrap();
    std::os::unix::fs::symlink(".", dir.path().join("l2")).unwrap();
    let d = dir.path().to_path_buf();
    let ds = within(20, move || read_path(&d, &ReadOptions::default()).unwrap());
    assert_eq!(ds.recordings.len(), 2);
    let q = ds.quirks.iter().find(|q| q.kind == "symlink_loop").unwrap();
    assert!(q.detail.starts_with("2 occurrences"), "{}", q.detail);
}

#[cfg(unix)]
#[test]
fn a_self_link_gives_each_file_once() {
    let dir = tempfile::tempdir().unwrap();
    two_files(dir.path());
    std::os::unix::fs::symlink(".", dir.path().join("again")).unwrap();
    // A second path to a file is read once too.
    std::os::unix::fs::symlink("a.csv", dir.path().join("c.csv")).unwrap();
    let ds = read_path(dir.path(), &ReadOptions::default()).unwrap();
    assert_eq!(ds.recordings.len(), 2, "{:?}", ds.quirks);
    let kinds: Vec<&str> = ds.quirks.iter().map(|q| q.kind.as_str()).collect();
    assert!(kinds.contains(&"symlink_loop"), "{kinds:?}");
    assert!(kinds.contains(&"linked_file"), "{kinds:?}");
}

#[test]
fn a_recording_below_the_depth_limit_is_reported() {
    let dir = tempfile::tempdir().unwrap();
    two_files(dir.path());
    let deep: PathBuf = (0..=limits::MAX_DEPTH).map(|i| format!("d{i}")).collect();
    put(
        &dir.path().join(&deep),
        "deep.csv",
        b"time,emg1\n0,1\n0.005,2\n",
    );
    let ds = read_path(dir.path(), &ReadOptions::default()).unwrap();
    assert_eq!(ds.recordings.len(), 2);
    let q = ds.quirks.iter().find(|q| q.kind == "too_deep").unwrap();
    assert!(q.detail.contains("d32"), "{}", q.detail);
    // One level less is read.
    let ok: PathBuf = (0..limits::MAX_DEPTH).map(|i| format!("e{i}")).collect();
    put(
        &dir.path().join(&ok),
        "ok.csv",
        b"time,emg1\n0,1\n0.005,2\n",
    );
    let ds = read_path(dir.path(), &ReadOptions::default()).unwrap();
    assert_eq!(ds.recordings.len(), 3);
}

// ---------- pilot logger ----------

#[test]
fn pilot_emg_beyond_int8_is_a_quirk() {
    let header =
        "TimeStamp,myo_emg0,myo_emg1,myo_emg2,myo_emg3,myo_emg4,myo_emg5,myo_emg6,myo_emg7,";
    let mut text = format!("{header}\n");
    for i in 0..4 {
        let v = if i == 2 { "1e300" } else { "3" };
        text.push_str(&format!("{},{v},1,1,1,1,1,1,1,\n", i as f64 * 0.01));
    }
    let dir = tempfile::tempdir().unwrap();
    let p = put(
        dir.path(),
        "P3/dm_log_2022-11-07_23%3A20%3A38_p3_neutral.dat.csv",
        text.as_bytes(),
    );
    let r = read_recording(&p, &ReadOptions::default()).unwrap();
    assert_eq!(r.meta.emg_unit, EmgUnit::MyoCounts);
    let q = r.quirks.iter().find(|q| q.kind == "out_of_range").unwrap();
    assert!(q.detail.contains("1e300"), "{}", q.detail);
}
