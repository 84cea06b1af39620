//! `wristemg-fuzz-seeds DATA CORPUS`: writes a small seed corpus for every fuzz target into
//! `CORPUS/<target>/`, made from the real recordings under `DATA` (the shared data folder).
//!
//! Seeds are kept small (libFuzzer is fastest on inputs of a few KB): text files are cut to
//! their first rows, binary ones to their first samples, and the MAT-files are rewritten with
//! the first samples of their real `emg`, `Force` and `Ts` (stored and compressed). Seeds that
//! need a format no file of the data set has (generic CSV, `.wemg`, the stream formats) are
//! written from real recordings with the project's own writers.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use wristemg_core::Recording;
use wristemg_io::mat::{MatArray, MatClass};
use wristemg_io::{ReadOptions, read_recording};
use wristemg_stream::Sample;
use wristemg_stream::frame::{MAX_FRAME_LEN, SampleEncoding, encode_end, encode_frame};

/// Samples kept per recording in a seed.
const SEED_SAMPLES: usize = 120;
/// Rows of each pilot file (x 4 for the grip-force file) the model seeds are trained on:
/// enough for a few dozen instances, so that a model file stays a few tens of KB.
const TRAIN_ROWS: usize = 50;

struct Corpus {
    root: PathBuf,
    written: usize,
}

impl Corpus {
    fn put(&mut self, target: &str, name: &str, bytes: &[u8]) {
        let dir = self.root.join(target);
        std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("creating {}: {e}", dir.display()));
        let p = dir.join(format!("seed-{name}"));
        std::fs::write(&p, bytes).unwrap_or_else(|e| panic!("writing {}: {e}", p.display()));
        self.written += 1;
    }
}

fn files_under(dir: &Path, ext: &str, out: &mut Vec<PathBuf>) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    let mut entries: Vec<PathBuf> = rd.filter_map(|e| e.ok().map(|e| e.path())).collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            files_under(&p, ext, out);
        } else if p.to_string_lossy().ends_with(ext) {
            out.push(p);
        }
    }
}

/// The first `n` samples of a recording, every per-sample field cut alike.
fn head(rec: &Recording, n: usize) -> Recording {
    let n = n.min(rec.len());
    let mut r = rec.clone();
    r.emg = rec.emg.slice(0, n);
    if let Some(t) = &mut r.time_s {
        t.truncate(n);
    }
    for f in &mut r.force {
        f.values.truncate(n);
    }
    if let Some(imu) = &mut r.imu {
        imu.signals = imu.signals.slice(0, n);
    }
    if let Some(g) = &mut r.labels.gesture {
        g.truncate(n);
    }
    if let Some(p) = &mut r.labels.phase {
        p.truncate(n);
    }
    r
}

fn stem(p: &Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().replace(['%', '.'], "_"))
        .unwrap_or_default()
}

/// The first `rows` lines of a text file, and its header with its last `rows` lines.
fn text_cuts(bytes: &[u8], rows: usize) -> (Vec<u8>, Vec<u8>) {
    let lines: Vec<&[u8]> = bytes.split_inclusive(|&b| b == b'\n').collect();
    let first = lines
        .iter()
        .take(rows + 1)
        .copied()
        .flatten()
        .copied()
        .collect();
    let mut last: Vec<u8> = lines.first().copied().unwrap_or_default().to_vec();
    for l in &lines[lines.len().saturating_sub(rows).max(1)..] {
        last.extend_from_slice(l);
    }
    (first, last)
}

fn generic_csv(rec: &Recording) -> Vec<u8> {
    let k = rec.channels();
    let mut s = String::from("time");
    for c in 1..=k {
        s += &format!(",emg{c}");
    }
    for (i, _) in rec.force.iter().enumerate() {
        s += &format!(",force{}", i + 1);
    }
    let labels = rec.labels.gesture.as_ref();
    if labels.is_some() {
        s += ",label";
    }
    s.push('\n');
    for (i, row) in rec.emg.rows().enumerate() {
        let t = rec.time_s.as_ref().map_or(i as f64 / rec.rate_hz, |t| t[i]);
        s += &t.to_string();
        for v in row {
            s += &format!(",{v}");
        }
        for f in &rec.force {
            s += &format!(",{}", f.values[i]);
        }
        if let Some(l) = labels {
            s += &format!(",{}", l[i].map(|g| g.name()).unwrap_or(""));
        }
        s.push('\n');
    }
    s.into_bytes()
}

fn stream_samples(rec: &Recording) -> Vec<Sample> {
    let k = rec.channels().min(wristemg_stream::MAX_CHANNELS);
    rec.emg
        .rows()
        .enumerate()
        .filter_map(|(i, row)| {
            let t = rec.time_s.as_ref().map_or(i as f64 / rec.rate_hz, |t| t[i]);
            let force = rec.force.first().map(|f| f.values[i]);
            Sample::new(t, i as u64, &row[..k], force).ok()
        })
        .collect()
}

fn stream_csv(samples: &[Sample], with_header: bool) -> Vec<u8> {
    let mut s = String::new();
    if with_header {
        s += "t,emg1,emg2,emg3,emg4,emg5,emg6,emg7,emg8\n";
    }
    for x in samples {
        s += &x.t_s.to_string();
        for v in x.emg() {
            s += &format!(",{v}");
        }
        if let Some(f) = x.force {
            s += &format!(",{f}");
        }
        s.push('\n');
    }
    s.into_bytes()
}

fn frames(samples: &[Sample], enc: SampleEncoding, end: bool) -> Vec<u8> {
    let mut out = Vec::new();
    let mut buf = [0u8; MAX_FRAME_LEN];
    for s in samples {
        let n = encode_frame(s, enc, &mut buf);
        out.extend_from_slice(&buf[..n]);
    }
    if end {
        let n = encode_end(samples.len() as u64, &mut buf);
        out.extend_from_slice(&buf[..n]);
    }
    out
}

/// A level-5 MAT-file holding `arrays` (first `rows` rows of each, in their own class), each
/// element stored plainly or zlib-compressed.
fn mat_file(arrays: &[(&MatArray, usize)], compressed: bool) -> Vec<u8> {
    let mut out = Vec::new();
    let mut text =
        b"MATLAB 5.0 MAT-file, written by wristemg-fuzz-seeds from a real recording".to_vec();
    text.resize(116, b' ');
    out.extend_from_slice(&text);
    out.extend_from_slice(&[0; 8]);
    out.extend_from_slice(&0x0100u16.to_le_bytes());
    out.extend_from_slice(b"IM");
    for &(a, rows) in arrays {
        let el = mat_matrix(a, rows);
        if compressed {
            let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
            z.write_all(&el).expect("compressing in memory");
            let z = z.finish().expect("compressing in memory");
            out.extend_from_slice(&15u32.to_le_bytes());
            out.extend_from_slice(&(z.len() as u32).to_le_bytes());
            out.extend_from_slice(&z);
        } else {
            out.extend_from_slice(&el);
        }
    }
    out
}

fn sub(out: &mut Vec<u8>, mi: u32, data: &[u8]) {
    out.extend_from_slice(&mi.to_le_bytes());
    out.extend_from_slice(&(data.len() as u32).to_le_bytes());
    out.extend_from_slice(data);
    out.resize(out.len().next_multiple_of(8), 0);
}

fn mat_matrix(a: &MatArray, rows: usize) -> Vec<u8> {
    use MatClass::*;
    let (r0, c0) = (a.rows(), a.cols());
    // Keep the first `rows` samples along the longer axis (a row vector keeps its shape).
    let (r, c) = if r0 >= c0 {
        (r0.min(rows), c0)
    } else {
        (r0, c0.min(rows))
    };
    let mut vals = Vec::with_capacity(r * c);
    for j in 0..c {
        for i in 0..r {
            vals.push(a.real[i + j * r0]);
        }
    }
    let (class, mi, bytes): (u8, u32, Vec<u8>) = match a.class {
        Double => (6, 9, vals.iter().flat_map(|v| v.to_le_bytes()).collect()),
        Single => (
            7,
            7,
            vals.iter()
                .flat_map(|&v| (v as f32).to_le_bytes())
                .collect(),
        ),
        Int8 => (8, 1, vals.iter().map(|&v| v as i8 as u8).collect()),
        UInt8 => (9, 2, vals.iter().map(|&v| v as u8).collect()),
        Int16 => (
            10,
            3,
            vals.iter()
                .flat_map(|&v| (v as i16).to_le_bytes())
                .collect(),
        ),
        UInt16 => (
            11,
            4,
            vals.iter()
                .flat_map(|&v| (v as u16).to_le_bytes())
                .collect(),
        ),
        Int32 => (
            12,
            5,
            vals.iter()
                .flat_map(|&v| (v as i32).to_le_bytes())
                .collect(),
        ),
        UInt32 => (
            13,
            6,
            vals.iter()
                .flat_map(|&v| (v as u32).to_le_bytes())
                .collect(),
        ),
        Int64 => (
            14,
            12,
            vals.iter()
                .flat_map(|&v| (v as i64).to_le_bytes())
                .collect(),
        ),
        UInt64 => (
            15,
            13,
            vals.iter()
                .flat_map(|&v| (v as u64).to_le_bytes())
                .collect(),
        ),
    };
    let mut body = Vec::new();
    sub(&mut body, 6, &[class, 0, 0, 0, 0, 0, 0, 0]);
    let dims: Vec<u8> = [r as i32, c as i32]
        .iter()
        .flat_map(|d| d.to_le_bytes())
        .collect();
    sub(&mut body, 5, &dims);
    sub(&mut body, 1, a.name.as_bytes());
    sub(&mut body, mi, &bytes);
    let mut el = Vec::new();
    el.extend_from_slice(&14u32.to_le_bytes());
    el.extend_from_slice(&(body.len() as u32).to_le_bytes());
    el.extend_from_slice(&body);
    el
}

/// A LabRecorder-style XDF file holding `rec`: the magic, a file header, an EMG stream
/// (`int8` when every value is a whole number in range, else `float32`) and, when the
/// recording has one, a force stream (`float32`, N), then boundary, clock offset and footer
/// chunks. Chunk lengths alternate between 1-, 4- and 8-byte widths so every length form the
/// format allows is in the corpus; timestamps are explicit on every fourth sample and
/// deduced (from the nominal rate) on the others. Written here because no file of the data set
/// is XDF; the layout follows the XDF 1.0 chunk specification.
fn xdf_file(rec: &Recording, width_seed: usize) -> Vec<u8> {
    let widths = [1u8, 4, 8];
    let mut nth = width_seed;
    let mut out = b"XDF:".to_vec();
    let mut chunk = |out: &mut Vec<u8>, tag: u16, content: &[u8]| {
        let len = (content.len() + 2) as u64;
        let mut nlb = widths[nth % widths.len()];
        nth += 1;
        if nlb == 1 && len > 255 {
            nlb = 4;
        }
        out.push(nlb);
        out.extend_from_slice(&len.to_le_bytes()[..nlb as usize]);
        out.extend_from_slice(&tag.to_le_bytes());
        out.extend_from_slice(content);
    };
    let with_id = |id: u32, rest: &[u8]| {
        let mut c = id.to_le_bytes().to_vec();
        c.extend_from_slice(rest);
        c
    };
    chunk(
        &mut out,
        1,
        b"<?xml version=\"1.0\"?><info><version>1.0</version></info>",
    );
    let ch = rec.channels();
    let ints = rec
        .emg
        .data
        .iter()
        .all(|v| v.fract() == 0.0 && (-128.0..=127.0).contains(v));
    let fmt = if ints { "int8" } else { "float32" };
    let mut desc = String::from("<channels>");
    for k in 1..=ch {
        desc.push_str(&format!(
            "<channel><label>EMG{k}</label><unit>counts</unit><type>EMG</type></channel>"
        ));
    }
    desc.push_str("</channels>");
    let info = |name: &str, kind: &str, cc: usize, fmt: &str, desc: &str| {
        format!(
            "<?xml version=\"1.0\"?><info><name>{name}</name><type>{kind}</type>\
             <channel_count>{cc}</channel_count><nominal_srate>{}</nominal_srate>\
             <channel_format>{fmt}</channel_format><source_id>seed</source_id>\
             <created_at>10.0</created_at><desc>{desc}</desc></info>",
            rec.rate_hz
        )
    };
    chunk(
        &mut out,
        2,
        &with_id(1, info("EMG", "EMG", ch, fmt, &desc).as_bytes()),
    );
    let force = rec.force.first();
    if let Some(f) = force {
        let d = format!(
            "<channels><channel><label>{}</label><unit>N</unit></channel></channels>",
            f.name
        );
        chunk(
            &mut out,
            2,
            &with_id(2, info("Force", "Force", 1, "float32", &d).as_bytes()),
        );
    }
    let n = rec.len();
    let t0 = 10.0;
    let stamp = |k: usize, c: &mut Vec<u8>| {
        if k % 4 == 0 {
            let t = rec.time_s.as_ref().map_or(k as f64 / rec.rate_hz, |t| t[k]);
            c.push(8);
            c.extend_from_slice(&(t0 + t).to_le_bytes());
        } else {
            c.push(0);
        }
    };
    // Two sample chunks per stream with a boundary chunk between them.
    for (lo, hi) in [(0, n / 2), (n / 2, n)] {
        let mut c = vec![4u8];
        c.extend_from_slice(&((hi - lo) as u32).to_le_bytes());
        for k in lo..hi {
            stamp(k, &mut c);
            for &v in rec.emg.row(k) {
                if ints {
                    c.push(v as i8 as u8);
                } else {
                    c.extend_from_slice(&(v as f32).to_le_bytes());
                }
            }
        }
        chunk(&mut out, 3, &with_id(1, &c));
        if let Some(f) = force {
            let mut c = vec![4u8];
            c.extend_from_slice(&((hi - lo) as u32).to_le_bytes());
            for k in lo..hi {
                stamp(k, &mut c);
                c.extend_from_slice(&(f.values[k] as f32).to_le_bytes());
            }
            chunk(&mut out, 3, &with_id(2, &c));
        }
        if lo == 0 {
            chunk(&mut out, 5, &wristemg_io::xdf::BOUNDARY_UUID);
        }
    }
    let mut off = (t0 + 1.0f64).to_le_bytes().to_vec();
    off.extend_from_slice(&0.25f64.to_le_bytes());
    chunk(&mut out, 4, &with_id(1, &off));
    let footer = format!("<?xml version=\"1.0\"?><info><sample_count>{n}</sample_count></info>");
    chunk(&mut out, 6, &with_id(1, footer.as_bytes()));
    out
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.len() != 4 {
        eprintln!("usage: wristemg-fuzz-seeds DATA CORPUS TRAIN");
        std::process::exit(2);
    }
    let data = PathBuf::from(&args[1]);
    let mut corpus = Corpus {
        root: PathBuf::from(&args[2]),
        written: 0,
    };
    // Small real subsets to train the model seeds on (`TRAIN/gr`, `TRAIN/fe`).
    let train = PathBuf::from(&args[3]);
    let opts = ReadOptions::default();
    let mut recs: Vec<(String, Recording)> = Vec::new();

    // Pilot logger CSV: the first rows, and the header with the last rows (the empty row).
    let mut pilot = Vec::new();
    files_under(&data.join("wrist-effort-pilot"), ".csv", &mut pilot);
    for (i, p) in pilot.iter().enumerate() {
        let bytes = std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        let (first, last) = text_cuts(&bytes, 40);
        let name = stem(p);
        if p.parent()
            .and_then(|d| d.file_name())
            .is_some_and(|d| d == "P1")
        {
            let dir = train.join("gr/P1");
            std::fs::create_dir_all(&dir).expect("creating the training folder");
            let (rows, _) = text_cuts(&bytes, TRAIN_ROWS);
            std::fs::write(dir.join(p.file_name().unwrap()), rows)
                .expect("writing a training file");
        }
        corpus.put("pilot_csv", &format!("{name}-head"), &first);
        corpus.put("pilot_csv", &format!("{name}-tail"), &last);
        if i % 6 == 0 {
            corpus.put("detect", &format!("{name}-head"), &first);
        }
        if i % 3 == 0
            && let Ok(r) = read_recording(p, &opts)
        {
            recs.push((name, head(&r, SEED_SAMPLES)));
        }
    }

    // Myo data set: the first 256 samples of the classes of two subjects.
    let mut dats = Vec::new();
    files_under(&data.join("myo-armband-dataset"), ".dat", &mut dats);
    for (i, p) in dats
        .iter()
        .enumerate()
        .filter(|(i, _)| i % 11 == 0)
        .take(40)
    {
        let bytes = std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        let cut = &bytes[..bytes.len().min(256 * 16)];
        let name = format!("{i}-{}", stem(p));
        corpus.put("myo_dat", &name, cut);
        if i % 4 == 0 {
            let short = std::env::temp_dir().join(format!(
                "wristemg-seed-{}",
                p.file_name().unwrap().to_string_lossy()
            ));
            std::fs::write(&short, cut).expect("temp file");
            let myo = ReadOptions {
                format: Some(wristemg_io::Format::MyoDat),
                ..ReadOptions::default()
            };
            if let Ok(r) = read_recording(&short, &myo) {
                recs.push((name, r));
            }
            let _ = std::fs::remove_file(&short);
        }
    }

    // MAT-files: the real files whole, and rewritten small (plain and compressed).
    let mut mats = Vec::new();
    files_under(&data.join("grip-force"), ".mat", &mut mats);
    for p in &mats {
        let bytes = std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        let name = stem(p);
        corpus.put("mat", &format!("{name}-whole"), &bytes);
        let Ok(m) = wristemg_io::mat::parse(p, &bytes) else {
            continue;
        };
        let keep: Vec<(&MatArray, usize)> = m
            .arrays
            .iter()
            .filter(|a| {
                a.real.len() <= 16
                    || ["emg", "force"].contains(&a.name.to_ascii_lowercase().as_str())
            })
            .map(|a| (a, SEED_SAMPLES))
            .collect();
        if name.starts_with("recording_force_v2_") {
            let dir = train.join("fe");
            std::fs::create_dir_all(&dir).expect("creating the training folder");
            let rows: Vec<(&MatArray, usize)> =
                keep.iter().map(|&(a, _)| (a, TRAIN_ROWS * 4)).collect();
            std::fs::write(dir.join("recording_force_v2.mat"), mat_file(&rows, true))
                .expect("writing a training file");
        }
        for compressed in [false, true] {
            let small = mat_file(&keep, compressed);
            let tag = if compressed { "small-z" } else { "small" };
            corpus.put("mat", &format!("{name}-{tag}"), &small);
            corpus.put("detect", &format!("{name}-{tag}"), &small);
        }
        if let Ok(r) = read_recording(p, &opts) {
            recs.push((name, head(&r, SEED_SAMPLES)));
        }
    }

    // Written from the real recordings: generic CSV, .wemg and the stream formats.
    for (i, (name, r)) in recs.iter().enumerate() {
        let x = xdf_file(r, i);
        corpus.put("xdf", name, &x);
        // A file cut off in its last chunk, as a recorder that stopped mid-write leaves it.
        corpus.put("xdf", &format!("{name}-cut"), &x[..x.len() - x.len() / 7]);
        if i % 4 == 0 {
            corpus.put("detect", &format!("{name}-xdf"), &x);
        }
        let csv = generic_csv(r);
        corpus.put("generic_csv", name, &csv);
        match wristemg_io::wemg::to_bytes(r) {
            Ok(w) => {
                corpus.put("wemg", name, &w);
                corpus.put("generic_csv", &format!("{name}-wemg"), &w);
                corpus.put("detect", &format!("{name}-wemg"), &w);
            }
            Err(e) => eprintln!("wristemg-fuzz-seeds: {name}: not written as .wemg: {e}"),
        }
        let samples = stream_samples(r);
        corpus.put("stream_csv", name, &stream_csv(&samples, false));
        corpus.put(
            "stream_csv",
            &format!("{name}-header"),
            &stream_csv(&samples[..samples.len().min(20)], true),
        );
        corpus.put(
            "stream_binary",
            &format!("{name}-i16"),
            &frames(&samples, SampleEncoding::I16, true),
        );
        corpus.put(
            "stream_binary",
            &format!("{name}-f32"),
            &frames(
                &samples[..samples.len().min(40)],
                SampleEncoding::F32,
                false,
            ),
        );
        for (j, s) in samples.iter().take(2).enumerate() {
            corpus.put(
                "udp_frame",
                &format!("{name}-{j}-i16"),
                &frames(std::slice::from_ref(s), SampleEncoding::I16, false),
            );
            corpus.put(
                "udp_frame",
                &format!("{name}-{j}-f32"),
                &frames(std::slice::from_ref(s), SampleEncoding::F32, false),
            );
        }
    }
    corpus.put("udp_frame", "end", &frames(&[], SampleEncoding::I16, true));
    println!(
        "wrote {} seeds under {} from {} recordings",
        corpus.written,
        corpus.root.display(),
        recs.len()
    );
}
