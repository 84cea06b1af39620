//! The incremental `.wemg` variant written by `wristemg record`: readable while unfinished,
//! a torn last line reported, a finished file checked against its end line.

use wristemg_core::{ForceChannel, Gesture, LabelSource, Labels, Meta, Phase, Recording, Signals};
use wristemg_io::wemg::{self, END_PREFIX, End};

fn rec(n: usize) -> Recording {
    let data: Vec<f64> = (0..n * 2)
        .map(|i| (i as f64 * 0.37).sin().round() * 9.0)
        .collect();
    let mut r = Recording::new(Meta::default(), 200.0, Signals::new(2, data).unwrap());
    r.time_s = Some((0..n).map(|i| i as f64 / 200.0 + 0.125).collect());
    r.force = vec![ForceChannel {
        name: "force".into(),
        unit: "N".into(),
        values: (0..n).map(|i| i as f64 * 0.5).collect(),
    }];
    r.labels = Labels {
        gesture: Some(
            (0..n)
                .map(|i| (i > 3).then_some(Gesture::HandClose))
                .collect(),
        ),
        phase: Some(
            (0..n)
                .map(|i| Some(if i > 3 { Phase::Step(40) } else { Phase::Rest }))
                .collect(),
        ),
        source: LabelSource::ProtocolTiming,
    };
    r
}

/// The bytes the recorder writes for `r`: preamble with `incremental`, rows, optional end.
fn incremental_bytes(r: &Recording, end: Option<&End>) -> Vec<u8> {
    let mut h = wemg::header_of(r);
    h.incremental = true;
    h.samples = 0;
    let mut out = wemg::preamble(&h).unwrap();
    for i in 0..r.len() {
        let mut v = vec![r.time_s.as_ref().unwrap()[i]];
        v.extend_from_slice(r.emg.row(i));
        v.push(r.force[0].values[i]);
        let g = r.labels.gesture.as_ref().unwrap()[i];
        let p = r.labels.phase.as_ref().unwrap()[i];
        wemg::write_row(&mut out, &v, g, p);
    }
    if let Some(e) = end {
        out.extend_from_slice(END_PREFIX.as_bytes());
        out.extend_from_slice(serde_json::to_string(e).unwrap().as_bytes());
        out.push(b'\n');
    }
    out
}

#[test]
fn rows_written_one_by_one_equal_the_whole_file_writer() {
    let r = rec(20);
    let whole = wemg::to_bytes(&r).unwrap();
    let mut h = wemg::header_of(&r);
    let mut by_row = wemg::preamble(&h).unwrap();
    let inc = incremental_bytes(&r, None);
    // Same rows after the preamble.
    h.incremental = true;
    h.samples = 0;
    let pre = wemg::preamble(&h).unwrap();
    by_row.extend_from_slice(&inc[pre.len()..]);
    assert_eq!(
        String::from_utf8(by_row).unwrap(),
        String::from_utf8(whole).unwrap()
    );
}

#[test]
fn a_finished_incremental_file_reads_back_equal_with_its_end_quirks() {
    let r = rec(20);
    let q = wristemg_core::Quirk {
        kind: "gap".into(),
        detail: "test".into(),
    };
    let end = End {
        samples: 20,
        quirks: vec![q.clone()],
    };
    let p = std::path::Path::new("x.wemg");
    let got = wemg::parse(p, &incremental_bytes(&r, Some(&end)), false).unwrap();
    let mut want = r.clone();
    want.quirks.push(q);
    assert_eq!(got, want);
    // A wrong count on the end line is refused.
    let bad = End {
        samples: 19,
        quirks: vec![],
    };
    let e = wemg::parse(p, &incremental_bytes(&r, Some(&bad)), false).unwrap_err();
    assert!(e.to_string().contains("more data rows than the 19"), "{e}");
}

#[test]
fn an_unfinished_file_is_read_to_its_last_complete_row_and_says_so() {
    let r = rec(20);
    let full = incremental_bytes(&r, None);
    let p = std::path::Path::new("killed.wemg");
    // Cut at a row boundary: every row, and the `unfinished` quirk.
    let got = wemg::parse(p, &full, false).unwrap();
    assert_eq!(got.len(), 20);
    assert_eq!(got.emg, r.emg);
    assert_eq!(got.quirks.len(), 1);
    assert_eq!(got.quirks[0].kind, "unfinished");
    // Cut in the middle of row 20 (line 23): 19 rows and a torn-row quirk naming the line.
    let cut = &full[..full.len() - 20];
    let got = wemg::parse(p, cut, false).unwrap();
    assert_eq!(got.len(), 19);
    assert_eq!(got.emg.data[..], r.emg.data[..38]);
    let torn = got
        .quirks
        .iter()
        .find(|q| q.kind == "torn_last_row")
        .unwrap();
    assert!(torn.detail.starts_with("line 23:"), "{}", torn.detail);
    // Without the incremental flag the same bytes are refused as truncated.
    let mut h = wemg::header_of(&r);
    h.samples = 20;
    let mut plain = wemg::preamble(&h).unwrap();
    let pre = {
        let mut hi = h.clone();
        hi.incremental = true;
        hi.samples = 0;
        wemg::preamble(&hi).unwrap().len()
    };
    plain.extend_from_slice(&cut[pre..]);
    assert!(wemg::parse(p, &plain, false).is_err());
}
