//! Cross-validation fold generators.

use crate::LearnError;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use std::collections::BTreeMap;
use std::sync::Arc;

/// Where one instance (one feature vector) comes from.
///
/// Cheap to clone: the names are shared `Arc<str>`s (make one per recording and clone it
/// into each of its instances).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct InstanceInfo {
    /// Recording index (instances of one recording share it).
    pub group: usize,
    /// Sample index within the recording at which the instance is stamped (a window's
    /// last sample).
    pub pos: usize,
    /// Subject id.
    pub subject: Arc<str>,
    /// Session id.
    pub session: Arc<str>,
    /// Repetition cycle, when the protocol has cycles.
    pub cycle: Option<u32>,
    /// Task name.
    pub task: Arc<str>,
}

/// One train/test split, as sorted instance indices.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Fold {
    /// Training instances.
    pub train: Vec<usize>,
    /// Test instances.
    pub test: Vec<usize>,
}

/// A cross-validation scheme.
///
/// ```
/// use std::sync::Arc;
/// use wristemg_learn::{CvScheme, InstanceInfo};
/// let s: Arc<str> = "Male0".into();
/// let inst: Vec<InstanceInfo> = (0..10)
///     .map(|i| InstanceInfo { group: 0, pos: i, subject: s.clone(), session: s.clone(),
///                             cycle: None, task: s.clone() })
///     .collect();
/// let folds = CvScheme::Shuffled { k: 5, seed: 1 }.folds(&inst).unwrap();
/// assert_eq!(folds.len(), 5);
/// assert!(folds.iter().all(|f| f.test.len() == 2 && f.train.len() == 8));
/// ```
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CvScheme {
    /// The paper's scheme: instances shuffled (ChaCha8 seeded with `seed`) and cut into `k`
    /// folds of near-equal size (the first `n mod k` folds get one more, as scikit-learn's
    /// `KFold`). Neighbouring, overlapping windows land in train and test alike, so this
    /// measures interpolation within recordings, not generalisation to new ones.
    Shuffled {
        /// Number of folds.
        k: usize,
        /// RNG seed.
        seed: u64,
    },
    /// Per recording, `k` contiguous blocks in time (by `pos` order, near-equal counts);
    /// test fold `j` = block `j` of every recording. Training drops instances of the same
    /// recording whose `pos` is within `purge` samples (`|p - q| <= purge`) of a test
    /// instance: with windows of N samples, `purge = N - 1` leaves no window overlap.
    Blocked {
        /// Number of folds.
        k: usize,
        /// Gap in samples.
        purge: usize,
    },
    /// One fold per distinct cycle (test = that cycle, train = the rest). When no instance
    /// has a cycle, one fold per recording (`group`) instead. Mixed is an error.
    LeaveOneCycleOut,
    /// One fold per session, ascending by name: train on that session, test on all others.
    Sessions,
    /// One fold per subject, ascending by name: test on that subject, train on the rest.
    LeaveOneSubjectOut,
    /// One fold: train on the listed tasks, test on the other list.
    Tasks {
        /// Training tasks.
        train: Vec<String>,
        /// Test tasks.
        test: Vec<String>,
    },
}

impl CvScheme {
    fn name(&self) -> &'static str {
        match self {
            CvScheme::Shuffled { .. } => "shuffled",
            CvScheme::Blocked { .. } => "blocked",
            CvScheme::LeaveOneCycleOut => "leave-one-cycle-out",
            CvScheme::Sessions => "sessions",
            CvScheme::LeaveOneSubjectOut => "leave-one-subject-out",
            CvScheme::Tasks { .. } => "tasks",
        }
    }

    fn err(&self, reason: impl Into<String>) -> LearnError {
        LearnError::Scheme {
            scheme: self.name(),
            reason: reason.into(),
        }
    }

    /// Builds the folds over `instances` (indices into that slice). Every fold has a
    /// non-empty training and test set.
    ///
    /// Errors: `k < 2` or more folds than instances; fewer than two distinct cycles,
    /// sessions or subjects; an empty or overlapping task list.
    pub fn folds(&self, instances: &[InstanceInfo]) -> Result<Vec<Fold>, LearnError> {
        let n = instances.len();
        let folds = match self {
            CvScheme::Shuffled { k, seed } => {
                self.check_k(*k, n)?;
                let mut perm: Vec<usize> = (0..n).collect();
                perm.shuffle(&mut ChaCha8Rng::seed_from_u64(*seed));
                let mut fold_of = vec![0usize; n];
                let mut at = 0;
                for j in 0..*k {
                    let size = n / k + usize::from(j < n % k);
                    for &i in &perm[at..at + size] {
                        fold_of[i] = j;
                    }
                    at += size;
                }
                (0..*k)
                    .map(|j| {
                        let (test, train) = (0..n).partition(|&i| fold_of[i] == j);
                        Fold { train, test }
                    })
                    .collect()
            }
            CvScheme::Blocked { k, purge } => {
                self.check_k(*k, n)?;
                self.blocked(instances, *k, *purge)
            }
            CvScheme::LeaveOneCycleOut => {
                let with = instances.iter().filter(|i| i.cycle.is_some()).count();
                if with == n {
                    self.by_key(instances, |i| i.cycle, true)?
                } else if with == 0 {
                    self.by_key(instances, |i| i.group, true)?
                } else {
                    return Err(self.err(format!(
                        "{with} of {n} instances have a cycle; all or none must"
                    )));
                }
            }
            CvScheme::Sessions => self.by_key(instances, |i| i.session.clone(), false)?,
            CvScheme::LeaveOneSubjectOut => self.by_key(instances, |i| i.subject.clone(), true)?,
            CvScheme::Tasks { train, test } => {
                if let Some(t) = train.iter().find(|t| test.contains(t)) {
                    return Err(self.err(format!("task '{t}' is in both lists")));
                }
                let tr: Vec<usize> = (0..n)
                    .filter(|&i| train.iter().any(|t| **t == *instances[i].task))
                    .collect();
                let te: Vec<usize> = (0..n)
                    .filter(|&i| test.iter().any(|t| **t == *instances[i].task))
                    .collect();
                vec![Fold {
                    train: tr,
                    test: te,
                }]
            }
        };
        for (j, f) in folds.iter().enumerate() {
            if f.train.is_empty() || f.test.is_empty() {
                return Err(self.err(format!(
                    "fold {j} has {} training and {} test instances; both must be non-empty",
                    f.train.len(),
                    f.test.len()
                )));
            }
        }
        Ok(folds)
    }

    fn check_k(&self, k: usize, n: usize) -> Result<(), LearnError> {
        if k < 2 || k > n {
            return Err(self.err(format!("k = {k} must be in 2..={n} (the instance count)")));
        }
        Ok(())
    }

    /// One fold per distinct key, ascending; `leave_out`: test = key, else train = key.
    fn by_key<K: Ord>(
        &self,
        instances: &[InstanceInfo],
        key: impl Fn(&InstanceInfo) -> K,
        leave_out: bool,
    ) -> Result<Vec<Fold>, LearnError> {
        let mut groups: BTreeMap<K, Vec<usize>> = BTreeMap::new();
        for (i, inst) in instances.iter().enumerate() {
            groups.entry(key(inst)).or_default().push(i);
        }
        if groups.len() < 2 {
            return Err(self.err(format!(
                "needs at least 2 distinct values, found {}",
                groups.len()
            )));
        }
        let n = instances.len();
        let mut member = vec![false; n];
        Ok(groups
            .values()
            .map(|g| {
                member.fill(false);
                g.iter().for_each(|&i| member[i] = true);
                let (inside, outside): (Vec<usize>, Vec<usize>) = (0..n).partition(|&i| member[i]);
                if leave_out {
                    Fold {
                        train: outside,
                        test: inside,
                    }
                } else {
                    Fold {
                        train: inside,
                        test: outside,
                    }
                }
            })
            .collect())
    }

    fn blocked(&self, instances: &[InstanceInfo], k: usize, purge: usize) -> Vec<Fold> {
        let n = instances.len();
        let mut by_rec: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
        for (i, inst) in instances.iter().enumerate() {
            by_rec.entry(inst.group).or_default().push(i);
        }
        // block[i] = which block of its recording instance i is in.
        let mut block = vec![0usize; n];
        for idx in by_rec.values_mut() {
            idx.sort_by_key(|&i| (instances[i].pos, i));
            let m = idx.len();
            for (r, &i) in idx.iter().enumerate() {
                block[i] = r * k / m;
            }
        }
        (0..k)
            .map(|j| {
                let test: Vec<usize> = (0..n).filter(|&i| block[i] == j).collect();
                // Per recording, the sorted test positions, to find the nearest one.
                let mut test_pos: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
                for &i in &test {
                    test_pos
                        .entry(instances[i].group)
                        .or_default()
                        .push(instances[i].pos);
                }
                test_pos.values_mut().for_each(|v| v.sort_unstable());
                let train = (0..n)
                    .filter(|&i| {
                        if block[i] == j {
                            return false;
                        }
                        let Some(ps) = test_pos.get(&instances[i].group) else {
                            return true;
                        };
                        let p = instances[i].pos;
                        let at = ps.partition_point(|&q| q < p);
                        let near_after = ps.get(at).is_some_and(|&q| q - p <= purge);
                        let near_before = at > 0 && p - ps[at - 1] <= purge;
                        !(near_after || near_before)
                    })
                    .collect();
                Fold { train, test }
            })
            .collect()
    }
}
