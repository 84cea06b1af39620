//! The XDF reader on files built here chunk by chunk (as LabRecorder writes them), good and bad.

use std::path::{Path, PathBuf};
use wristemg_core::{EmgUnit, Hand};
use wristemg_io::xdf::{self, BOUNDARY_UUID};
use wristemg_io::{Format, IoError, ReadOptions, read_path, read_recording};

/// A small XDF writer: the magic, then chunks with the length width chosen per chunk.
struct Writer {
    buf: Vec<u8>,
    nlb: u8,
}

impl Writer {
    fn new() -> Self {
        Writer {
            buf: b"XDF:".to_vec(),
            nlb: 4,
        }
    }

    fn chunk(&mut self, tag: u16, content: &[u8]) -> &mut Self {
        let len = (content.len() + 2) as u64;
        // As LabRecorder: the width asked for, or a wider one when the length needs it.
        let nlb = if self.nlb == 1 && len > 255 {
            4
        } else {
            self.nlb
        };
        self.buf.push(nlb);
        self.buf
            .extend_from_slice(&len.to_le_bytes()[..nlb as usize]);
        self.buf.extend_from_slice(&tag.to_le_bytes());
        self.buf.extend_from_slice(content);
        self
    }

    fn file_header(&mut self) -> &mut Self {
        self.chunk(
            1,
            b"<?xml version=\"1.0\"?><info><version>1.0</version></info>",
        )
    }

    fn with_id(&mut self, tag: u16, id: u32, rest: &[u8]) -> &mut Self {
        let mut c = id.to_le_bytes().to_vec();
        c.extend_from_slice(rest);
        self.chunk(tag, &c)
    }

    fn stream(&mut self, id: u32, xml: &str) -> &mut Self {
        self.with_id(2, id, xml.as_bytes())
    }

    /// Samples: each is (an explicit timestamp or "deduced", the encoded values).
    fn samples(&mut self, id: u32, samples: &[(Option<f64>, Vec<u8>)]) -> &mut Self {
        let mut c = vec![4u8];
        c.extend_from_slice(&(samples.len() as u32).to_le_bytes());
        for (ts, v) in samples {
            match ts {
                Some(t) => {
                    c.push(8);
                    c.extend_from_slice(&t.to_le_bytes());
                }
                None => c.push(0),
            }
            c.extend_from_slice(v);
        }
        self.with_id(3, id, &c)
    }

    fn clock_offset(&mut self, id: u32, at: f64, offset: f64) -> &mut Self {
        let mut c = at.to_le_bytes().to_vec();
        c.extend_from_slice(&offset.to_le_bytes());
        self.with_id(4, id, &c)
    }

    fn boundary(&mut self) -> &mut Self {
        self.chunk(5, &BOUNDARY_UUID)
    }

    fn footer(&mut self, id: u32, count: usize) -> &mut Self {
        let xml = format!(
            "<?xml version=\"1.0\"?><info><writer>LabRecorder xdfwriter</writer>\
             <sample_count>{count}</sample_count></info>"
        );
        self.with_id(6, id, xml.as_bytes())
    }

    fn bytes(&self) -> Vec<u8> {
        self.buf.clone()
    }
}

fn info(name: &str, kind: &str, cc: usize, srate: f64, fmt: &str, desc: &str) -> String {
    format!(
        "<?xml version=\"1.0\"?><info><name>{name}</name><type>{kind}</type>\
         <channel_count>{cc}</channel_count><nominal_srate>{srate}</nominal_srate>\
         <channel_format>{fmt}</channel_format><source_id>src-{name}</source_id>\
         <version>1.1</version><created_at>100.0</created_at><uid>u</uid>\
         <hostname>rig</hostname><desc>{desc}</desc></info>"
    )
}

fn myo_desc() -> String {
    let mut d = String::from("<channels>");
    for k in 1..=8 {
        d.push_str(&format!(
            "<channel><label>EMG{k}</label><unit>counts</unit><type>EMG</type></channel>"
        ));
    }
    d.push_str(
        "</channels><acquisition><manufacturer>Thalmic Labs</manufacturer><model>Myo</model>\
         <hand>right</hand></acquisition>",
    );
    d
}

fn emg_row(k: usize) -> Vec<u8> {
    (0..8)
        .map(|c| ((k * 3 + c) as i8).wrapping_sub(60) as u8)
        .collect()
}

fn f32s(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn put(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

/// An EMG stream (id 1, 200 Hz int8, 40 samples in two chunks, some timestamps deduced), a
/// force stream (id 2, 100 Hz float32, a ramp 0, 1, 2, ... N), a marker stream (id 3), clock
/// offsets and footers.
fn lab_file() -> Writer {
    let mut w = Writer::new();
    w.file_header()
        .stream(1, &info("MyoEMG", "EMG", 8, 200.0, "int8", &myo_desc()))
        .stream(
            2,
            &info(
                "Dynamometer",
                "Force",
                1,
                100.0,
                "float32",
                "<channels><channel><label>grip</label><unit>N</unit></channel></channels>",
            ),
        )
        .stream(3, &info("Cues", "Markers", 1, 0.0, "string", ""))
        .clock_offset(1, 99.0, 0.5)
        .clock_offset(2, 99.0, 0.5);
    // EMG: sample k at 100 + k/200 s; every other timestamp deduced.
    let first: Vec<(Option<f64>, Vec<u8>)> = (0..20)
        .map(|k| ((k % 2 == 0).then_some(100.0 + k as f64 / 200.0), emg_row(k)))
        .collect();
    w.samples(1, &first);
    // Force: 100 Hz from 99.99 s to 100.25 s, value = 100 * (t - 99.99).
    let force: Vec<(Option<f64>, Vec<u8>)> = (0..27)
        .map(|k| {
            let t = 99.99 + k as f64 / 100.0;
            (Some(t), f32s(&[k as f32]))
        })
        .collect();
    w.samples(2, &force);
    let mut marker = vec![1u8, 5];
    marker.extend_from_slice(b"start");
    w.samples(3, &[(Some(100.0), marker)]);
    w.boundary();
    let second: Vec<(Option<f64>, Vec<u8>)> = (20..40)
        .map(|k| ((k == 20).then_some(100.0 + k as f64 / 200.0), emg_row(k)))
        .collect();
    w.samples(1, &second)
        .clock_offset(1, 101.0, 0.5)
        .footer(1, 40)
        .footer(2, 27)
        .footer(3, 1);
    w
}

fn err_text(bytes: &[u8], name: &str) -> String {
    let dir = tempfile::tempdir().unwrap();
    let p = put(dir.path(), name, bytes);
    let e = read_recording(&p, &ReadOptions::default()).unwrap_err();
    assert!(
        matches!(e, IoError::Xdf { .. } | IoError::Missing { .. }),
        "{e:?}"
    );
    let s = e.to_string();
    assert!(s.contains(name), "the error names the file: {s}");
    s
}

#[test]
fn a_labrecorder_style_file_reads_into_a_recording() {
    let dir = tempfile::tempdir().unwrap();
    let p = put(
        dir.path(),
        "sub-P7_ses-S2_task-grip_run-001_eeg.xdf",
        &lab_file().bytes(),
    );
    let r = read_recording(&p, &ReadOptions::default()).unwrap();
    assert_eq!(r.meta.format, "xdf");
    assert_eq!(
        (
            r.meta.subject.as_str(),
            r.meta.session.as_str(),
            r.meta.task.as_str()
        ),
        ("P7", "S2", "grip")
    );
    assert_eq!(r.meta.hand, Hand::Right);
    assert_eq!(r.meta.emg_unit, EmgUnit::MyoCounts);
    assert_eq!(r.rate_hz, 200.0);
    assert_eq!(r.len(), 40);
    assert_eq!(r.channels(), 8);
    for k in [0, 1, 19, 20, 39] {
        let want: Vec<f64> = emg_row(k).iter().map(|&b| f64::from(b as i8)).collect();
        assert_eq!(r.emg.row(k), &want[..], "sample {k}");
    }
    // Deduced timestamps continue at 1/200 s; the clock offset (0.5 s) is added.
    let t = r.time_s.as_ref().unwrap();
    for (k, &tk) in t.iter().enumerate() {
        let want = 100.5 + k as f64 / 200.0;
        assert!((tk - want).abs() < 1e-9, "t[{k}] = {tk}, want {want}");
    }
    // Force: 100 (t - 99.99) N on the same clock, interpolated at each EMG sample.
    assert_eq!(r.force.len(), 1);
    let f = &r.force[0];
    assert_eq!((f.name.as_str(), f.unit.as_str()), ("grip", "N"));
    for (k, &v) in f.values.iter().enumerate() {
        let want = 100.0 * (100.0 + k as f64 / 200.0 - 99.99);
        assert!((v - want).abs() < 1e-6, "force[{k}] = {v}, want {want}");
    }
    assert_eq!(
        r.meta.extra["emg_labels"],
        "EMG1,EMG2,EMG3,EMG4,EMG5,EMG6,EMG7,EMG8"
    );
    assert_eq!(r.meta.extra["xdf_source_id"], "src-MyoEMG");
    assert_eq!(r.meta.extra["xdf_clock_offsets"], "2");
    let kinds: Vec<&str> = r.quirks.iter().map(|q| q.kind.as_str()).collect();
    assert!(kinds.contains(&"force_resampled"), "{kinds:?}");
    let other = r.quirks.iter().find(|q| q.kind == "other_streams").unwrap();
    assert!(
        other.detail.contains("'Cues' (type 'Markers', 1 samples)"),
        "{}",
        other.detail
    );
    assert!(
        !kinds.contains(&"no_footer") && !kinds.contains(&"truncated"),
        "{kinds:?}"
    );
    r.validate().unwrap();

    // Found by extension in a folder walk, and by its magic under another name.
    let ds = read_path(dir.path(), &ReadOptions::default()).unwrap();
    assert_eq!((ds.format.as_str(), ds.recordings.len()), ("xdf", 1));
    assert_eq!(
        wristemg_io::detect_format(Path::new("rec.bin"), &lab_file().bytes()),
        Some(Format::Xdf)
    );
}

#[test]
fn every_length_width_and_numeric_format_reads() {
    for (nlb, fmt, bytes_of) in [
        (1u8, "int16", 2usize),
        (4, "int32", 4),
        (8, "int64", 8),
        (8, "double64", 8),
        (1, "float32", 4),
    ] {
        let mut w = Writer::new();
        w.nlb = nlb;
        w.stream(7, &info("e", "emg", 2, 50.0, fmt, ""));
        let enc = |x: f64| -> Vec<u8> {
            match fmt {
                "int16" => (x as i16).to_le_bytes().to_vec(),
                "int32" => (x as i32).to_le_bytes().to_vec(),
                "int64" => (x as i64).to_le_bytes().to_vec(),
                "double64" => x.to_le_bytes().to_vec(),
                _ => (x as f32).to_le_bytes().to_vec(),
            }
        };
        let s: Vec<(Option<f64>, Vec<u8>)> = (0..5)
            .map(|k| {
                let mut v = enc(-300.0 + k as f64);
                v.extend(enc(1000.0 * k as f64));
                assert_eq!(v.len(), 2 * bytes_of);
                ((k == 0).then_some(3.0), v)
            })
            .collect();
        w.samples(7, &s).footer(7, 5);
        let dir = tempfile::tempdir().unwrap();
        let p = put(dir.path(), "r.xdf", &w.bytes());
        let r = read_recording(&p, &ReadOptions::default()).unwrap();
        assert_eq!(r.len(), 5, "{fmt}");
        assert_eq!(r.emg.row(4), &[-296.0, 4000.0], "{fmt}");
        assert_eq!(r.time_s.as_ref().unwrap()[4], 3.0 + 4.0 / 50.0, "{fmt}");
        // No Myo markings: the unit stays unknown; the subject is the file stem.
        assert_eq!(r.meta.emg_unit, EmgUnit::Unknown);
        assert_eq!(r.meta.subject, "r");
    }
}

#[test]
fn an_irregular_stream_takes_its_effective_rate() {
    let mut w = Writer::new();
    w.stream(1, &info("e", "EMG", 1, 0.0, "float32", ""));
    let s: Vec<(Option<f64>, Vec<u8>)> = (0..11)
        .map(|k| (Some(k as f64 * 0.01), f32s(&[k as f32])))
        .collect();
    w.samples(1, &s).footer(1, 11);
    let dir = tempfile::tempdir().unwrap();
    let r = read_recording(
        &put(dir.path(), "i.xdf", &w.bytes()),
        &ReadOptions::default(),
    )
    .unwrap();
    assert!((r.rate_hz - 100.0).abs() < 1e-6, "{}", r.rate_hz);
    assert!(r.quirks.iter().any(|q| q.kind == "irregular_stream"));
}

#[test]
fn a_file_cut_off_in_its_last_chunk_keeps_the_chunks_before() {
    let whole = lab_file().bytes();
    // Without the footers and the last samples' tail: the second EMG chunk is cut in two.
    let mut w = Writer::new();
    w.file_header()
        .stream(1, &info("MyoEMG", "EMG", 8, 200.0, "int8", &myo_desc()));
    let s: Vec<(Option<f64>, Vec<u8>)> = (0..10)
        .map(|k| (Some(k as f64 / 200.0), emg_row(k)))
        .collect();
    w.samples(1, &s);
    let keep = w.bytes().len();
    w.samples(1, &s);
    let mut cut = w.bytes();
    cut.truncate(keep + 30);
    let dir = tempfile::tempdir().unwrap();
    let r = read_recording(&put(dir.path(), "cut.xdf", &cut), &ReadOptions::default()).unwrap();
    assert_eq!(r.len(), 10);
    let q = r.quirks.iter().find(|q| q.kind == "truncated").unwrap();
    assert!(q.detail.contains(&format!("byte {keep}")), "{}", q.detail);
    assert!(r.quirks.iter().any(|q| q.kind == "no_footer"));
    // Cut inside a chunk's framing (its length bytes).
    let r = read_recording(
        &put(dir.path(), "cut2.xdf", &cut[..keep + 2]),
        &ReadOptions::default(),
    )
    .unwrap();
    assert_eq!(r.len(), 10);
    assert!(whole.len() > cut.len());
}

#[test]
fn a_huge_chunk_length_is_refused_before_anything_is_allocated() {
    let mut b = lab_file().bytes();
    let at = b.len();
    b.push(8);
    b.extend_from_slice(&(1u64 << 62).to_le_bytes());
    b.extend_from_slice(&3u16.to_le_bytes());
    let e = err_text(&b, "huge.xdf");
    assert!(
        e.contains(&format!("byte {at}")) && e.contains("beyond the limit"),
        "{e}"
    );
}

#[test]
fn a_sample_count_that_cannot_fit_its_chunk_is_refused() {
    let mut w = Writer::new();
    w.stream(1, &info("e", "EMG", 8, 200.0, "int8", ""));
    // NumSamples = 2^32 - 1 with 9 bytes of content.
    let mut c = vec![4u8];
    c.extend_from_slice(&u32::MAX.to_le_bytes());
    c.push(0);
    c.extend_from_slice(&[1u8; 8]);
    w.with_id(3, 1, &c);
    let e = err_text(&w.bytes(), "count.xdf");
    assert!(
        e.contains("chunk 2 (Samples of stream 1)") && e.contains("NumSamples 4294967295"),
        "{e}"
    );
}

#[test]
fn bad_fields_are_named() {
    let cases: Vec<(Vec<u8>, &str)> = vec![
        (
            {
                let mut w = Writer::new();
                w.stream(1, &info("e", "EMG", 8, 200.0, "float128", ""));
                w.bytes()
            },
            "field channel_format: unknown format 'float128'",
        ),
        (
            {
                let mut w = Writer::new();
                w.stream(1, &info("e", "EMG", 0, 200.0, "int8", ""));
                w.bytes()
            },
            "field channel_count: 0",
        ),
        (
            {
                let mut w = Writer::new();
                w.stream(1, &info("e", "EMG", 100_000, 200.0, "int8", ""));
                w.bytes()
            },
            "field channel_count: 100000",
        ),
        (
            {
                let mut w = Writer::new();
                w.stream(1, &info("e", "EMG", 1, -5.0, "int8", ""));
                w.bytes()
            },
            "field nominal_srate: -5",
        ),
        (
            {
                let mut w = Writer::new();
                w.stream(1, "<info><name>e</name");
                w.bytes()
            },
            "stream header XML",
        ),
        (
            {
                let mut w = Writer::new();
                w.samples(4, &[(None, vec![0])]);
                w.bytes()
            },
            "samples of stream id 4, which has no header before them",
        ),
        (
            {
                let mut w = Writer::new();
                w.stream(1, &info("e", "EMG", 1, 200.0, "int8", ""));
                let mut c = vec![1u8, 1, 4];
                c.extend_from_slice(&[0; 4]);
                c.push(0);
                w.with_id(3, 1, &c);
                w.bytes()
            },
            "TimeStampBytes is 4 (expected 0 or 8)",
        ),
        (
            {
                let mut w = Writer::new();
                w.stream(1, &info("e", "EMG", 1, 200.0, "int8", ""));
                w.with_id(3, 1, &[3, 1, 0, 0, 0]);
                w.bytes()
            },
            "NumSamples: a length prefix of 3 bytes",
        ),
        (
            {
                let mut w = Writer::new();
                w.stream(1, &info("e", "EMG", 1, 200.0, "int8", ""));
                // One sample declared and present, then a stray byte.
                w.with_id(3, 1, &[1, 1, 0, 5, 9]);
                w.bytes()
            },
            "1 bytes after the chunk's 1 samples",
        ),
        (
            {
                let mut w = Writer::new();
                w.stream(1, &info("e", "EMG", 1, 200.0, "int8", ""));
                w.stream(1, &info("e", "EMG", 1, 200.0, "int8", ""));
                w.bytes()
            },
            "a second header for stream id 1",
        ),
        (
            {
                let mut b = b"XDF:".to_vec();
                b.extend_from_slice(&[3, 9, 0, 0, 1, 0]);
                b
            },
            "chunk 1 (framing), byte 4: NumLengthBytes is 3",
        ),
        (
            {
                let mut w = Writer::new();
                w.clock_offset(1, 0.0, 0.0);
                w.bytes()
            },
            "clock offset of stream id 1, which has no header",
        ),
        (b"XDG:\x01\x02\x01\x00".to_vec(), "magic"),
    ];
    for (bytes, want) in cases {
        let dir = tempfile::tempdir().unwrap();
        let p = put(dir.path(), "bad.xdf", &bytes);
        let e = read_recording(
            &p,
            &ReadOptions {
                format: Some(Format::Xdf),
                ..ReadOptions::default()
            },
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("bad.xdf") && e.contains(want),
            "want '{want}' in: {e}"
        );
    }
}

#[test]
fn a_file_without_an_emg_stream_lists_what_it_has() {
    let mut w = Writer::new();
    w.file_header()
        .stream(1, &info("Dyn", "Force", 1, 100.0, "float32", ""))
        .samples(1, &[(Some(1.0), f32s(&[3.0]))]);
    let e = err_text(&w.bytes(), "noemg.xdf");
    assert!(e.contains("'Dyn' (type 'Force', 1 samples)"), "{e}");
}

#[test]
fn non_finite_emg_is_refused_unless_allowed() {
    let mut w = Writer::new();
    w.stream(1, &info("e", "EMG", 2, 100.0, "float32", ""));
    w.samples(
        1,
        &[
            (Some(0.0), f32s(&[1.0, 2.0])),
            (None, f32s(&[f32::NAN, 2.0])),
        ],
    );
    let e = err_text(&w.bytes(), "nan.xdf");
    assert!(
        e.contains("sample 1, channel 1") && e.contains("non-finite"),
        "{e}"
    );
    let dir = tempfile::tempdir().unwrap();
    let p = put(dir.path(), "nan.xdf", &w.bytes());
    let r = read_recording(
        &p,
        &ReadOptions {
            allow_non_finite: true,
            ..ReadOptions::default()
        },
    )
    .unwrap();
    assert!(r.quirks.iter().any(|q| q.kind == "nan"));
}

#[test]
fn streams_can_be_read_without_mapping() {
    let f = xdf::read_streams(Path::new("x.xdf"), &lab_file().bytes(), |_| true).unwrap();
    assert_eq!(f.version, "1.0");
    let names: Vec<(&str, usize, bool)> = f
        .streams
        .iter()
        .map(|s| (s.info.name.as_str(), s.sample_count, s.values.is_some()))
        .collect();
    // Strings are counted, never kept as numbers.
    assert_eq!(
        names,
        vec![
            ("MyoEMG", 40, true),
            ("Dynamometer", 27, true),
            ("Cues", 1, false)
        ]
    );
    assert_eq!(f.streams[0].info.channels[7].label, "EMG8");
    assert_eq!(f.streams[0].clock_offsets, vec![(99.0, 0.5), (101.0, 0.5)]);
}
