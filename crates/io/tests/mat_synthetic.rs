//! The MAT v5 reader on small files built here: every storage type, both orientations,
//! compressed and plain elements, small data elements, big-endian, skipped classes, truncation.

use flate2::{Compression, write::ZlibEncoder};
use std::io::Write;
use std::path::Path;
use wristemg_core::EmgUnit;
use wristemg_io::{Format, IoError, ReadOptions, mat, read_path, read_recording};

/// Builds level-5 MAT-files, in either byte order.
struct Mat {
    be: bool,
    bytes: Vec<u8>,
}

impl Mat {
    fn new(be: bool) -> Self {
        let mut bytes = format!("{:<116}", "MATLAB 5.0 MAT-file, Platform: test").into_bytes();
        bytes.extend([0u8; 8]);
        if be {
            bytes.extend([0x01, 0x00]);
            bytes.extend(b"MI");
        } else {
            bytes.extend([0x00, 0x01]);
            bytes.extend(b"IM");
        }
        Mat { be, bytes }
    }
    fn u32(&self, v: u32) -> [u8; 4] {
        if self.be {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        }
    }
    /// One element with an 8-byte tag, padded to 8 bytes (or the 4-byte small format).
    fn element(&self, dtype: u32, data: &[u8]) -> Vec<u8> {
        let mut e = Vec::new();
        if data.len() <= 4 && !data.is_empty() {
            e.extend(self.u32(((data.len() as u32) << 16) | dtype));
            e.extend(data);
            e.resize(8, 0);
            return e;
        }
        e.extend(self.u32(dtype));
        e.extend(self.u32(data.len() as u32));
        e.extend(data);
        while e.len() % 8 != 0 {
            e.push(0);
        }
        e
    }
    /// A miMATRIX element.
    fn matrix(
        &self,
        name: &str,
        class: u8,
        complex: bool,
        dims: &[i32],
        parts: &[(u32, Vec<u8>)],
    ) -> Vec<u8> {
        let mut flags = Vec::new();
        flags.extend(self.u32(class as u32 | if complex { 0x0800 } else { 0 }));
        flags.extend(self.u32(0));
        let mut body = Vec::new();
        // array flags always use the full tag
        body.extend(self.u32(6));
        body.extend(self.u32(8));
        body.extend(flags);
        let dims_b: Vec<u8> = dims.iter().flat_map(|d| self.u32(*d as u32)).collect();
        body.extend(self.element(5, &dims_b));
        body.extend(self.element(1, name.as_bytes()));
        for (t, d) in parts {
            body.extend(self.element(*t, d));
        }
        self.element(14, &body)
    }
    fn push(&mut self, el: Vec<u8>) -> &mut Self {
        self.bytes.extend(el);
        self
    }
    fn push_compressed(&mut self, el: Vec<u8>) -> &mut Self {
        let mut z = ZlibEncoder::new(Vec::new(), Compression::default());
        z.write_all(&el).unwrap();
        let c = z.finish().unwrap();
        let mut e = Vec::new();
        e.extend(self.u32(15));
        e.extend(self.u32(c.len() as u32));
        e.extend(c);
        self.bytes.extend(e);
        self
    }
    fn i16s(&self, v: &[i16]) -> Vec<u8> {
        v.iter()
            .flat_map(|x| {
                if self.be {
                    x.to_be_bytes()
                } else {
                    x.to_le_bytes()
                }
            })
            .collect()
    }
    fn f64s(&self, v: &[f64]) -> Vec<u8> {
        v.iter()
            .flat_map(|x| {
                if self.be {
                    x.to_be_bytes()
                } else {
                    x.to_le_bytes()
                }
            })
            .collect()
    }
}

/// 4 samples x 8 channels, value = 10*sample + channel, column-major.
fn emg_colmajor(n: usize) -> Vec<i16> {
    let mut v = vec![0i16; n * 8];
    for i in 0..n {
        for c in 0..8 {
            v[i + c * n] = (10 * i + c) as i16 - 40;
        }
    }
    v
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

#[test]
fn reads_double_stored_as_int16_with_force_and_skips_objects() {
    for be in [false, true] {
        let mut m = Mat::new(be);
        let emg = m.i16s(&emg_colmajor(4));
        let force = vec![0u8, 5, 200, 255];
        let opaque = {
            // flags (class 17), name, "MCOS", class name, then content
            let mut body = Vec::new();
            body.extend(m.u32(6));
            body.extend(m.u32(8));
            body.extend(m.u32(17));
            body.extend(m.u32(0));
            body.extend(m.element(1, b"datalogs"));
            body.extend(m.element(1, b"MCOS"));
            body.extend(m.element(1, b"string"));
            body.extend(m.matrix("", 6, false, &[1, 1], &[(9, m.f64s(&[1.0]))]));
            m.element(14, &body)
        };
        let cell = m.matrix("notes", 1, false, &[1, 1], &[]);
        let weird = m.matrix("future", 42, false, &[1, 1], &[]);
        let cplx = m.matrix(
            "z",
            6,
            true,
            &[1, 2],
            &[(9, m.f64s(&[1.0, 2.0])), (9, m.f64s(&[3.0, 4.0]))],
        );
        let e = m.matrix("emg", 6, false, &[4, 8], &[(3, emg)]);
        let f = m.matrix("Force", 6, false, &[1, 4], &[(2, force)]);
        let ts = m.matrix("Ts", 6, false, &[1, 1], &[(9, m.f64s(&[0.005]))]);
        m.push_compressed(opaque)
            .push(cell)
            .push(weird)
            .push(cplx)
            .push_compressed(e)
            .push(f)
            .push(ts);
        let dir = tempfile::tempdir().unwrap();
        let p = write(dir.path(), "recording_force_v9_3.mat", &m.bytes);
        let parsed = mat::parse(&p, &m.bytes).unwrap();
        assert_eq!(parsed.big_endian, be);
        assert_eq!(parsed.get("z").unwrap().real, vec![1.0, 2.0]);
        let rec = read_recording(&p, &ReadOptions::default()).unwrap();
        assert_eq!(rec.meta.subject, "v9");
        assert_eq!(rec.meta.session, "3");
        assert_eq!(rec.meta.format, "mat");
        assert_eq!(rec.len(), 4);
        assert_eq!(
            rec.emg.row(2),
            &[-20.0, -19.0, -18.0, -17.0, -16.0, -15.0, -14.0, -13.0]
        );
        assert_eq!(rec.force[0].values, vec![0.0, 5.0, 200.0, 255.0]);
        assert_eq!(rec.force[0].unit, "counts");
        assert_eq!(rec.meta.emg_unit, EmgUnit::MyoCounts);
        assert_eq!(rec.meta.extra["emg_conversion"], "none");
        assert_eq!(rec.rate_hz, 200.0);
        let kinds: Vec<&str> = rec.quirks.iter().map(|q| q.kind.as_str()).collect();
        // One entry per kind, counting its occurrences.
        let skipped: Vec<_> = rec
            .quirks
            .iter()
            .filter(|q| q.kind == "skipped_element")
            .collect();
        assert_eq!(skipped.len(), 1, "{:?}", rec.quirks);
        assert!(
            skipped[0].detail.starts_with("3 occurrences: "),
            "{:?}",
            skipped
        );
        assert!(kinds.contains(&"imaginary_part"));
        let all = format!("{:?}", rec.quirks);
        assert!(all.contains("datalogs") && all.contains("string"));
        assert!(all.contains("'notes' of class cell"));
        assert!(all.contains("unknown class 42"));
    }
}

#[test]
fn every_storage_type_and_the_transposed_orientation() {
    let m0 = Mat::new(false);
    // 8 x 3 (channels x samples): the axis of length 8 is the channel axis.
    let n = 3;
    let mut vals = vec![0f64; 8 * n];
    for i in 0..n {
        for c in 0..8 {
            vals[c + i * 8] = (i * 8 + c) as f64 / 64.0;
        }
    }
    let types: Vec<(u32, Vec<u8>)> = vec![
        (9, vals.iter().flat_map(|v| v.to_le_bytes()).collect()),
        (
            7,
            vals.iter()
                .flat_map(|v| (*v as f32).to_le_bytes())
                .collect(),
        ),
    ];
    for (t, data) in types {
        let mut m = Mat::new(false);
        m.push(m0.matrix("emg", 6, false, &[8, n as i32], &[(t, data)]));
        let dir = tempfile::tempdir().unwrap();
        let p = write(dir.path(), "recording_force_v1.mat", &m.bytes);
        let rec = read_recording(&p, &ReadOptions::default()).unwrap();
        assert_eq!(rec.len(), 3);
        // Fractions of full scale come out as Myo counts (x128).
        assert_eq!(rec.emg.row(1)[2], 10.0 / 64.0 * 128.0);
        assert_eq!(rec.meta.emg_unit, EmgUnit::MyoCounts);
        assert!(rec.meta.extra["emg_stored_unit"].starts_with("fractions of full scale"));
        assert!(rec.quirks.iter().any(|q| q.kind == "emg_unit_converted"));
        assert_eq!(rec.meta.session, "1");
        assert!(rec.quirks.iter().any(|q| q.kind == "no_force"));
    }
    // integer storage types of an integer class
    let ints: Vec<(u8, u32, Vec<u8>, f64)> = vec![
        (8, 1, vec![0xFFu8; 8], -1.0),
        (9, 2, vec![0xFFu8; 8], 255.0),
        (12, 5, (-7i32).to_le_bytes().repeat(8), -7.0),
        (13, 6, 7u32.to_le_bytes().repeat(8), 7.0),
        (14, 12, (-9i64).to_le_bytes().repeat(8), -9.0),
        (15, 13, 9u64.to_le_bytes().repeat(8), 9.0),
        (11, 4, 60000u16.to_le_bytes().repeat(8), 60000.0),
    ];
    for (class, t, data, want) in ints {
        let mut m = Mat::new(false);
        m.push(m0.matrix("emg", class, false, &[1, 8], &[(t, data)]));
        let parsed = mat::parse(Path::new("x.mat"), &m.bytes).unwrap();
        assert_eq!(
            parsed.arrays[0].real,
            vec![want; 8],
            "class {class} type {t}"
        );
    }
}

#[test]
fn force_of_another_length_is_held_or_refused() {
    let m0 = Mat::new(false);
    let emg = m0.i16s(&emg_colmajor(8));
    let mk = |force_len: usize| {
        let mut m = Mat::new(false);
        m.push(m0.matrix("emg", 6, false, &[8, 8], &[(3, emg.clone())]));
        let f: Vec<f64> = (0..force_len).map(|k| k as f64 * 0.25 + 0.125).collect();
        m.push(m0.matrix(
            "Force",
            6,
            false,
            &[force_len as i32, 1],
            &[(9, m0.f64s(&f))],
        ));
        m.bytes
    };
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "recording_force_v2.mat", &mk(4));
    let rec = read_recording(&p, &ReadOptions::default()).unwrap();
    assert_eq!(
        rec.force[0].values,
        vec![0.125, 0.125, 0.375, 0.375, 0.625, 0.625, 0.875, 0.875]
    );
    assert_eq!(rec.force[0].unit, "fraction");
    assert!(rec.quirks.iter().any(|q| q.kind == "force_resampled"));
    // 8 EMG samples and 1000 force samples: not a plausible pairing
    let p = write(dir.path(), "recording_force_v2.mat", &mk(1000));
    let e = read_recording(&p, &ReadOptions::default()).unwrap_err();
    assert!(matches!(e, IoError::Invalid { .. }), "{e}");
    assert!(e.to_string().contains("'Force' has 1000 samples"), "{e}");
}

#[test]
fn truncated_mid_element_names_the_element() {
    let real = wristemg_core::testing::data_path("grip-force/recording_force_v5.mat");
    let bytes = std::fs::read(real).unwrap();
    let dir = tempfile::tempdir().unwrap();
    for cut in [100, 128 + 5, bytes.len() / 2, bytes.len() - 3] {
        let p = write(dir.path(), "recording_force_v5.mat", &bytes[..cut]);
        let e = read_recording(&p, &ReadOptions::default()).unwrap_err();
        let msg = e.to_string();
        assert!(matches!(e, IoError::Mat { .. }), "{msg}");
        assert!(msg.contains("truncated"), "cut {cut}: {msg}");
        assert!(msg.contains("recording_force_v5.mat"), "{msg}");
    }
    // a plain (uncompressed) element cut inside its data
    let m0 = Mat::new(false);
    let mut m = Mat::new(false);
    m.push(m0.matrix("emg", 6, false, &[4, 8], &[(3, m0.i16s(&emg_colmajor(4)))]));
    let cut = m.bytes.len() - 20;
    let e = mat::parse(Path::new("t.mat"), &m.bytes[..cut]).unwrap_err();
    assert!(e.to_string().contains("truncated"), "{e}");
}

#[test]
fn not_a_mat_file_and_missing_emg() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "a.mat", b"");
    assert!(matches!(
        read_recording(&p, &ReadOptions::default()),
        Err(IoError::Empty { .. })
    ));
    let p = write(dir.path(), "b.mat", &[b'x'; 300]);
    let e = read_recording(&p, &ReadOptions::default()).unwrap_err();
    assert!(e.to_string().contains("MATLAB 5.0"), "{e}");
    let m0 = Mat::new(false);
    let mut m = Mat::new(false);
    m.push(m0.matrix("other", 6, false, &[1, 1], &[(9, m0.f64s(&[1.0]))]));
    let p = write(dir.path(), "c.mat", &m.bytes);
    let e = read_recording(&p, &ReadOptions::default()).unwrap_err();
    assert!(matches!(e, IoError::Missing { .. }), "{e}");
    assert!(e.to_string().contains("other"), "lists what was found: {e}");
}

#[test]
fn nan_in_mat_emg_is_refused_by_default_and_kept_on_request() {
    let m0 = Mat::new(false);
    let mut vals = vec![0.5f64; 16];
    vals[9] = f64::NAN; // sample 1, channel 4 of a 2 x 8 column-major array
    let mut m = Mat::new(false);
    m.push(m0.matrix("emg", 6, false, &[2, 8], &[(9, m0.f64s(&vals))]));
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "recording_force_v1.mat", &m.bytes);
    match read_recording(&p, &ReadOptions::default()) {
        Err(IoError::NonFiniteMat {
            sample, channel, ..
        }) => assert_eq!((sample, channel), (1, 4)),
        other => panic!("{other:?}"),
    }
    let opts = ReadOptions {
        allow_non_finite: true,
        ..ReadOptions::default()
    };
    let rec = read_recording(&p, &opts).unwrap();
    assert!(rec.emg.row(1)[4].is_nan());
    assert!(rec.quirks.iter().any(|q| q.kind == "nan"));
}

#[test]
fn duplicate_files_are_reported() {
    let dir = tempfile::tempdir().unwrap();
    let src = wristemg_core::testing::data_path("grip-force/recording_force_v5.mat");
    std::fs::copy(&src, dir.path().join("recording_force_v5.mat")).unwrap();
    std::fs::copy(&src, dir.path().join("recording_force_v8.mat")).unwrap();
    let ds = read_path(
        dir.path(),
        &ReadOptions {
            format: Some(Format::Mat),
            ..ReadOptions::default()
        },
    )
    .unwrap();
    assert_eq!(ds.recordings.len(), 2);
    let d: Vec<_> = ds
        .quirks
        .iter()
        .filter(|q| q.kind == "duplicate_file")
        .collect();
    assert_eq!(d.len(), 1);
    assert!(
        d[0].detail.contains("recording_force_v8.mat")
            && d[0].detail.contains("recording_force_v5.mat")
    );
}
