//! Cross-validation folds: partitions, purge gaps, determinism.

use std::collections::BTreeSet;
use std::sync::Arc;
use wristemg_learn::{CvScheme, InstanceInfo, LearnError};

/// `recs` recordings of `len` instances each; recording r has subject r % 3, session
/// r % 2, cycle r / 6, task "t{r % 4}".
fn instances(recs: usize, len: usize) -> Vec<InstanceInfo> {
    let mut v = Vec::new();
    for r in 0..recs {
        let subject: Arc<str> = format!("S{}", r % 3).into();
        let session: Arc<str> = format!("s{}", r % 2).into();
        let task: Arc<str> = format!("t{}", r % 4).into();
        for p in 0..len {
            v.push(InstanceInfo {
                group: r,
                pos: 19 + p,
                subject: subject.clone(),
                session: session.clone(),
                cycle: Some((r / 6) as u32),
                task: task.clone(),
            });
        }
    }
    v
}

/// Test sets are pairwise disjoint, train and test of a fold are disjoint, and (when
/// `cover`) the test sets cover every instance exactly once.
fn check_partition(folds: &[wristemg_learn::Fold], n: usize, cover: bool) {
    let mut seen = vec![0usize; n];
    for f in folds {
        let tr: BTreeSet<usize> = f.train.iter().copied().collect();
        assert_eq!(tr.len(), f.train.len(), "duplicate training index");
        assert!(f.test.iter().all(|i| !tr.contains(i)), "train/test overlap");
        assert!(f.train.windows(2).all(|w| w[0] < w[1]));
        assert!(f.test.windows(2).all(|w| w[0] < w[1]));
        f.test.iter().for_each(|&i| seen[i] += 1);
    }
    if cover {
        assert!(seen.iter().all(|&c| c == 1), "test sets do not partition");
    }
}

#[test]
fn shuffled_partitions_and_is_deterministic() {
    let inst = instances(7, 103);
    let n = inst.len();
    let a = CvScheme::Shuffled { k: 5, seed: 11 }.folds(&inst).unwrap();
    check_partition(&a, n, true);
    for f in &a {
        assert_eq!(f.train.len() + f.test.len(), n);
        assert!(f.test.len() == n / 5 || f.test.len() == n / 5 + 1);
    }
    assert_eq!(
        a,
        CvScheme::Shuffled { k: 5, seed: 11 }.folds(&inst).unwrap()
    );
    assert_ne!(
        a,
        CvScheme::Shuffled { k: 5, seed: 12 }.folds(&inst).unwrap()
    );
    // Actually shuffled: fold 0 is not a contiguous run.
    assert!(a[0].test.windows(2).any(|w| w[1] != w[0] + 1));
}

#[test]
fn blocked_has_contiguous_blocks_and_purge_gap() {
    let inst = instances(5, 100);
    let n = inst.len();
    let purge = 19;
    let folds = CvScheme::Blocked { k: 5, purge }.folds(&inst).unwrap();
    check_partition(&folds, n, true);
    for (j, f) in folds.iter().enumerate() {
        for r in 0..5 {
            let pos: Vec<usize> = f
                .test
                .iter()
                .filter(|&&i| inst[i].group == r)
                .map(|&i| inst[i].pos)
                .collect();
            assert_eq!(pos.len(), 20);
            assert!(
                pos.windows(2).all(|w| w[1] == w[0] + 1),
                "block not contiguous"
            );
            assert_eq!(pos[0], 19 + 20 * j);
        }
        // No training instance within `purge` samples of a test instance of its recording.
        for &t in &f.train {
            for &s in &f.test {
                if inst[t].group == inst[s].group {
                    assert!(inst[t].pos.abs_diff(inst[s].pos) > purge);
                }
            }
        }
        // And nothing further away was dropped: interior folds lose 2 * purge per recording.
        let lost = n - f.test.len() - f.train.len();
        let edges = if j == 0 || j == 4 { 1 } else { 2 };
        assert_eq!(lost, 5 * edges * purge);
    }
    let no_purge = CvScheme::Blocked { k: 5, purge: 0 }.folds(&inst).unwrap();
    assert!(no_purge.iter().all(|f| f.train.len() + f.test.len() == n));
}

#[test]
fn leave_one_cycle_out_and_by_recording() {
    let inst = instances(18, 10);
    let folds = CvScheme::LeaveOneCycleOut.folds(&inst).unwrap();
    assert_eq!(folds.len(), 3);
    check_partition(&folds, inst.len(), true);
    for (c, f) in folds.iter().enumerate() {
        assert!(f.test.iter().all(|&i| inst[i].cycle == Some(c as u32)));
        assert!(f.train.iter().all(|&i| inst[i].cycle != Some(c as u32)));
        assert_eq!(f.train.len() + f.test.len(), inst.len());
    }
    let mut none = inst.clone();
    none.iter_mut().for_each(|i| i.cycle = None);
    assert_eq!(CvScheme::LeaveOneCycleOut.folds(&none).unwrap().len(), 18);
    none[0].cycle = Some(1);
    assert!(matches!(
        CvScheme::LeaveOneCycleOut.folds(&none),
        Err(LearnError::Scheme { .. })
    ));
}

#[test]
fn sessions_subjects_tasks() {
    let inst = instances(12, 5);
    let s = CvScheme::Sessions.folds(&inst).unwrap();
    assert_eq!(s.len(), 2);
    for (k, f) in s.iter().enumerate() {
        let name = format!("s{k}");
        assert!(f.train.iter().all(|&i| *inst[i].session == *name));
        assert!(f.test.iter().all(|&i| *inst[i].session != *name));
    }
    let l = CvScheme::LeaveOneSubjectOut.folds(&inst).unwrap();
    assert_eq!(l.len(), 3);
    check_partition(&l, inst.len(), true);
    for (k, f) in l.iter().enumerate() {
        let name = format!("S{k}");
        assert!(f.test.iter().all(|&i| *inst[i].subject == *name));
        assert!(f.train.iter().all(|&i| *inst[i].subject != *name));
    }
    let t = CvScheme::Tasks {
        train: vec!["t0".into(), "t1".into()],
        test: vec!["t3".into()],
    }
    .folds(&inst)
    .unwrap();
    assert_eq!(t.len(), 1);
    assert_eq!(t[0].train.len(), 6 * 5);
    assert_eq!(t[0].test.len(), 3 * 5);
    assert!(t[0].test.iter().all(|&i| &*inst[i].task == "t3"));
    assert!(
        CvScheme::Tasks {
            train: vec!["t0".into()],
            test: vec!["t0".into()]
        }
        .folds(&inst)
        .is_err()
    );
    assert!(
        CvScheme::Tasks {
            train: vec!["t0".into()],
            test: vec!["nope".into()]
        }
        .folds(&inst)
        .is_err()
    );
}

#[test]
fn bad_k_and_single_group_are_errors() {
    let inst = instances(1, 4);
    assert!(CvScheme::Shuffled { k: 1, seed: 0 }.folds(&inst).is_err());
    assert!(CvScheme::Shuffled { k: 5, seed: 0 }.folds(&inst).is_err());
    assert!(CvScheme::LeaveOneSubjectOut.folds(&inst).is_err());
    assert!(CvScheme::Sessions.folds(&inst).is_err());
}
