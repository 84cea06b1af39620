"""The wristemg channel study, written again with NumPy, SciPy and scikit-learn.

This module is the Python side of the comparison harness (bench/compare/). It follows the
chain of the Rust workspace step by step, with the settings of its `reference` preset:

  read -> keep every n-th sample to reach 100 Hz -> |x| -> causal 4th-order 5 Hz Butterworth
  from a zero state -> divide each channel by its 95th percentile (pilot: the mvc* files;
  otherwise the fold's training part) -> mRMR ranking (32 equal-frequency bins, MIQ) on the
  fold's training part -> window features (N = 20) of the chosen channels -> standardise ->
  PCA 95 % -> KNN k = 10 (GR) or regression tree, min leaf 10 (FE) -> metrics per subject,
  then the mean over subjects. FE predictions are low-passed per recording (1 Hz, order 2,
  zero phase) before the MdAPE (truth above 5 % of its range) and the RMSE.

Deliberate differences from the Rust code (see docs/COMPARE.md):
  * `shuffled5` folds come from scikit-learn's KFold(shuffle=True, random_state=seed); the
    Rust side shuffles with its own generator, so the folds differ and the two metrics agree
    only up to fold-assignment noise (a few tenths of a point).
  * Window features are computed once per recording on the unnormalised envelope and then
    rescaled by each fold's constants (MAV, RMS, STD, MAX, MIN, WL scale with 1/s, VAR with
    1/s^2, AR coefficients not at all). This is an identity, not an approximation; the Rust
    study caches its features in the same spirit.
  * The tree is scikit-learn's DecisionTreeRegressor; ties between equally good splits may be
    broken differently from the Rust tree.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import unquote

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy import signal

# --- settings of the reference preset ------------------------------------------------------

TARGET_RATE_HZ = 100.0
ENV_ORDER, ENV_CUTOFF_HZ = 4, 5.0
NORM_PERCENTILE = 95.0
MRMR_BINS = 32
WINDOW = 20
AR_ORDER = 4
PCA_VARIANCE = 0.95
KNN_K = 10
TREE_MIN_LEAF = 10
FORCE_ORDER, FORCE_CUTOFF_HZ = 2, 1.0
MDAPE_FRACTION = 0.05
BLOCKED_PURGE = WINDOW + 50
MIQ_FLOOR = 1e-12
# Gesture codes (as wristemg_core::Gesture): the paper's five gestures plus rest are 0..=5.
NEUTRAL, RADIAL, FLEXION, ULNAR, EXTENSION, CLOSE, OPEN = range(7)
PER_CHANNEL = ["MAV", "RMS", "VAR", "STD", "MAX", "MIN", "WL"] + [
    f"AR{i + 1}" for i in range(AR_ORDER)
]
SPATIAL = ["S_MEAN", "S_STD", "S_MAX", "S_MIN"]


@dataclass
class Recording:
    """One recording as read: EMG in Myo counts (samples x channels) at `rate_hz`."""

    path: str
    subject: str
    session: str
    task: str
    cycle: int | None
    rate_hz: float
    emg: np.ndarray
    gesture: np.ndarray | None  # class code per sample, -1 = unlabelled
    force: np.ndarray | None


# --- readers ------------------------------------------------------------------------------


def _pilot_task(name: str) -> str:
    # The task is the last word before ".csv" / ".dat.csv" (a few names are irregular).
    stem = name[: -len(".csv")] if name.endswith(".csv") else name
    if stem.endswith(".dat"):
        stem = stem[: -len(".dat")]
    return re.split(r"[_.]", stem)[-1]


def _pilot_subject(path: Path) -> str:
    is_pn = lambda s: len(s) >= 2 and s[0] in "Pp" and s[1:].isdigit()
    if is_pn(path.parent.name):
        return path.parent.name.upper()
    for w in re.split(r"[_.]", path.name):
        if is_pn(w):
            return w.upper()
    return path.parent.name


def protocol_labels(task: str, n: int) -> np.ndarray | None:
    """The pilot protocol's labels: static tasks whole-file; dynamic in equal fifths; mvc* in
    equal thirds. Segment k of m covers n*k//m .. n*(k+1)//m (the Rust reader's rule)."""
    segs = {
        "neutral": [NEUTRAL],
        "flexion": [FLEXION],
        "extension": [EXTENSION],
        "dynamic": [NEUTRAL, FLEXION, NEUTRAL, EXTENSION, NEUTRAL],
        "mvcflex": [NEUTRAL, FLEXION, NEUTRAL],
        "mvcext": [NEUTRAL, EXTENSION, NEUTRAL],
    }.get(task)
    if segs is None:
        return None
    m = len(segs)
    out = np.empty(n, dtype=np.int16)
    for k, g in enumerate(segs):
        out[n * k // m : n * (k + 1) // m] = g
    return out


def read_pilot_file(path: Path) -> Recording:
    import csv

    with open(path, newline="", encoding="utf-8", errors="replace") as f:
        rows = list(csv.reader(f))
    header = [h.strip() for h in rows[0]]
    cols = [header.index(f"myo_emg{c}") for c in range(8)]
    data = []
    for r in rows[1:]:
        if not any(x.strip() for x in r):
            continue  # the logger's final row of empty fields
        data.append([float(r[c]) for c in cols])
    if not data:
        raise ValueError(f"{path}: no data rows")
    emg = np.asarray(data, dtype=np.float64)
    task = _pilot_task(unquote(path.name))
    return Recording(
        str(path), _pilot_subject(path), "", task, None, 100.0, emg,
        protocol_labels(task, len(emg)), None,
    )


def read_myo_file(path: Path) -> Recording:
    raw = np.fromfile(path, dtype="<i2")
    if raw.size % 8:
        raise ValueError(f"{path}: {raw.size} int16 values, not a multiple of 8 channels")
    emg = raw.reshape(-1, 8).astype(np.float64)
    i = int(re.search(r"classe_(\d+)\.dat$", path.name).group(1))
    g = i % 7
    return Recording(
        str(path), path.parent.parent.name, path.parent.name, str(g), i // 7, 200.0, emg,
        np.full(len(emg), g, dtype=np.int16), None,
    )


def read_mat_file(path: Path) -> Recording:
    from scipy.io import loadmat

    m = loadmat(path, squeeze_me=False)
    emg = np.asarray(m["emg"], dtype=np.float64)
    if emg.shape[1] != 8 and emg.shape[0] == 8:
        emg = emg.T
    # Fractions of full scale (every value in [-1, 1], some not whole) become Myo counts.
    if np.all(np.abs(emg) <= 1.0) and np.any(emg != np.round(emg)):
        emg = emg * 128.0
    rate = 200.0
    if "Ts" in m and np.asarray(m["Ts"]).size == 1:
        r = 1.0 / float(np.asarray(m["Ts"]).ravel()[0])
        rate = round(r) if abs(r - round(r)) < 1e-6 * r else r
    force = None
    if "Force" in m:
        f = np.asarray(m["Force"], dtype=np.float64).ravel()
        n = len(emg)
        if len(f) != n:  # held onto the EMG's time base (last sample at or before)
            f = f[(np.arange(n) * len(f)) // n]
        force = f
    stem = path.stem.removeprefix("recording_force_")
    subject, _, session = stem.partition("_")
    return Recording(
        str(path), subject, session or "1", "grip", None, rate, emg, None, force,
    )


def read_dataset(folder: str, subjects: list[str] | None = None) -> list[Recording]:
    """Every recording of one of the three public data sets, by what the folder holds."""
    root = Path(folder)
    recs: list[Recording] = []
    files = sorted(p for p in root.rglob("*") if p.is_file())
    for p in files:
        if p.name.endswith(".csv") and p.name.startswith("dm_log_"):
            recs.append(read_pilot_file(p))
        elif re.fullmatch(r"classe_\d+\.dat", p.name):
            recs.append(read_myo_file(p))
        elif p.suffix == ".mat":
            recs.append(read_mat_file(p))
    if not recs:
        raise ValueError(f"{folder}: no pilot CSV, Myo .dat or MAT recording found")
    if subjects is not None:
        known = {r.subject for r in recs}
        missing = [s for s in subjects if s not in known]
        if missing:
            raise ValueError(f"no subject {missing} in {folder}; it has {sorted(known)}")
        recs = [r for r in recs if r.subject in subjects]
    return recs


# --- signal chain -------------------------------------------------------------------------


def decimation_factor(rate_hz: float) -> int:
    return max(1, round(rate_hz / TARGET_RATE_HZ)) if rate_hz >= 1.5 * TARGET_RATE_HZ else 1


def envelope(x: np.ndarray, rate_hz: float) -> np.ndarray:
    """|x| then the causal Butterworth low-pass from a zero state, per channel."""
    sos = signal.butter(ENV_ORDER, ENV_CUTOFF_HZ, fs=rate_hz, output="sos")
    return signal.sosfilt(sos, np.abs(x), axis=0)


def percentile(x: np.ndarray, axis=0) -> np.ndarray:
    return np.percentile(x, NORM_PERCENTILE, axis=axis)  # linear interpolation (the default)


def normalise_force(f: np.ndarray) -> np.ndarray:
    s = f - f.min()
    p = np.percentile(s, 95.0)
    if not p > 0:
        raise ValueError("the force's 95th percentile above its minimum is 0: no force")
    return s / p


def raw_window_features(env: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """Per-channel features of the causal windows ending at `pos` on the unnormalised envelope:
    an array (instances, channels, 11) in PER_CHANNEL order. VAR is the sample variance (the
    Rust FeatureSpec::paper default), AR1..AR4 are Yule-Walker coefficients (biased
    autocorrelation of the mean-removed window, Levinson-Durbin)."""
    w = sliding_window_view(env, WINDOW, axis=0)[pos - (WINDOW - 1)]  # (m, ch, N)
    n = WINDOW
    mean = w.mean(axis=2)
    dev = w - mean[..., None]
    ssd = np.einsum("mcn,mcn->mc", dev, dev)
    var = ssd / (n - 1)
    out = np.empty(w.shape[:2] + (len(PER_CHANNEL),))
    out[..., 0] = np.abs(w).mean(axis=2)
    out[..., 1] = np.sqrt(np.einsum("mcn,mcn->mc", w, w) / n)
    out[..., 2] = var
    out[..., 3] = np.sqrt(var)
    out[..., 4] = w.max(axis=2)
    out[..., 5] = w.min(axis=2)
    out[..., 6] = np.abs(np.diff(w, axis=2)).sum(axis=2)
    out[..., 7:] = yule_walker(dev)
    return out


def yule_walker(dev: np.ndarray) -> np.ndarray:
    """AR coefficients of order AR_ORDER for every mean-removed window (last axis)."""
    n = dev.shape[-1]
    p = AR_ORDER
    r = np.stack(
        [np.einsum("...n,...n->...", dev[..., : n - k], dev[..., k:]) / n for k in range(p + 1)],
        axis=-1,
    )
    shape = dev.shape[:-1]
    a = np.zeros(shape + (p + 1,))
    res = np.zeros(shape + (p,))
    err = r[..., 0].copy()
    alive = (err > 0) & np.isfinite(err)  # a constant window has no dynamics: zeros
    with np.errstate(divide="ignore", invalid="ignore"):
        for order in range(1, p + 1):
            acc = r[..., order].copy()
            for j in range(1, order):
                acc -= a[..., j] * r[..., order - j]
            kappa = np.where(alive, acc / np.where(alive, err, 1.0), 0.0)
            prev = a.copy()
            a[..., order] = kappa
            for j in range(1, order):
                a[..., j] = prev[..., j] - kappa * prev[..., order - j]
            a = np.where(alive[..., None], a, prev)
            err = err * (1.0 - kappa * kappa)
            # Perfectly predictable at this order: keep what is solved, zero the rest.
            stop = alive & (err <= 0)
            res[stop] = np.concatenate([a[..., 1 : order + 1], np.zeros(shape + (p - order,))], -1)[stop]
            alive &= ~stop
    res[alive] = a[..., 1:][alive]
    return res


# --- mRMR ---------------------------------------------------------------------------------


def equal_frequency_codes(v: np.ndarray, bins: int = MRMR_BINS) -> np.ndarray:
    """Bin codes 0..bins-1: inner edges at the k/bins quantiles (linear interpolation), a value
    equal to an edge goes to the upper bin."""
    edges = np.quantile(v, np.arange(1, bins) / bins)
    return np.searchsorted(edges, v, side="right")


def mutual_information(a: np.ndarray, b: np.ndarray) -> float:
    na, nb = int(a.max()) + 1, int(b.max()) + 1
    joint = np.bincount(a * nb + b, minlength=na * nb).reshape(na, nb).astype(np.float64)
    n = len(a)
    ca, cb = joint.sum(1), joint.sum(0)
    nz = joint > 0
    c = joint[nz]
    outer = np.outer(ca, cb)[nz]
    return max(0.0, float(np.sum(c / n * np.log(c * n / outer))))


def mrmr(x: np.ndarray, y_codes: np.ndarray) -> list[int]:
    """Channel order, best first: first the most relevant, then the channel maximising
    relevance / mean redundancy with those already picked (MIQ)."""
    d = x.shape[1]
    codes = [equal_frequency_codes(x[:, j]) for j in range(d)]
    rel = np.array([mutual_information(c, y_codes) for c in codes])
    picked = [int(np.argmax(rel))]  # argmax keeps the first of equal maxima, as Rust
    red = np.zeros(d)
    while len(picked) < d:
        last = picked[-1]
        best, bv = None, None
        for j in range(d):
            if j in picked:
                continue
            red[j] += mutual_information(codes[j], codes[last])
            v = rel[j] / max(red[j] / len(picked), MIQ_FLOOR)
            if bv is None or v > bv:
                best, bv = j, v
        picked.append(best)
    return picked


def mrmr_scores(x: np.ndarray, y_codes: np.ndarray):
    """The same ranking with its normalised scores and relevance (for the golden check)."""
    d = x.shape[1]
    codes = [equal_frequency_codes(x[:, j]) for j in range(d)]
    rel = np.array([mutual_information(c, y_codes) for c in codes])
    crit = np.zeros(d)
    order = mrmr(x, y_codes)
    red = np.zeros(d)
    crit[order[0]] = rel[order[0]]
    for m in range(1, d):
        last = order[m - 1]
        for j in order[m:]:
            red[j] += mutual_information(codes[j], codes[last])
        j = order[m]
        crit[j] = rel[j] / max(red[j] / m, MIQ_FLOOR)
    return order, crit / crit.sum(), rel


# --- study --------------------------------------------------------------------------------


@dataclass
class StudyData:
    """Prepared recordings and their instances, as wristemg_pipeline::StudyData."""

    task: str
    channels: int
    stride: int
    rec_rate: list[float] = field(default_factory=list)  # chain rate of each recording
    mvc_scale: dict[str, np.ndarray] = field(default_factory=dict)  # subject -> constants
    # One entry per instance, ordered by recording then position:
    rec: np.ndarray = None  # recording index
    pos: np.ndarray = None  # sample index at the chain's rate
    cls: np.ndarray = None  # class code (GR)
    force: np.ndarray = None  # normalised force (FE)
    subject: np.ndarray = None
    task_of: np.ndarray = None
    cycle: np.ndarray = None
    env: np.ndarray = None  # (instances, channels): envelope at the instance, unnormalised
    feat: np.ndarray = None  # (instances, channels, 11): raw window features


def prepare(recs: list[Recording], task: str, tasks: list[str] | None = None,
            all_gestures: bool = False) -> StudyData:
    channels = recs[0].emg.shape[1]
    use, mvc = [], []
    for r in recs:
        is_mvc = r.task.lower().startswith("mvc")
        if is_mvc and (task == "gr" or r.force is None):
            mvc.append(r)
            continue
        if tasks is not None and r.task not in tasks:
            continue
        if (task == "gr" and r.gesture is None) or (task == "fe" and r.force is None):
            continue
        use.append(r)
    if not use:
        raise ValueError("no usable recording (GR needs labels, FE needs force)")
    stride = 2 if use[0].path.endswith(".dat") else 1
    d = StudyData(task=task, channels=channels, stride=stride)
    by_subject: dict[str, list[np.ndarray]] = {}
    for r in mvc:
        f = decimation_factor(r.rate_hz)
        by_subject.setdefault(r.subject, []).append(envelope(r.emg[::f], r.rate_hz / f))
    d.mvc_scale = {s: percentile(np.concatenate(v)) for s, v in by_subject.items()}
    parts = {k: [] for k in ("rec", "pos", "cls", "force", "subject", "task_of", "cycle", "env", "feat")}
    for ri, r in enumerate(use):
        f = decimation_factor(r.rate_hz)
        x = r.emg[::f]
        rate = r.rate_hz / f
        d.rec_rate.append(rate)
        env = envelope(x, rate)
        n = len(env)
        pos = np.arange(WINDOW - 1, n, stride)
        if task == "gr":
            g = r.gesture[::f][:n][pos]
            keep = (g >= 0) & ((g <= CLOSE) | all_gestures)
            pos, cls = pos[keep], g[keep]
            frc = np.zeros(len(pos))
        else:
            cls = np.zeros(len(pos), dtype=np.int16)
            frc = normalise_force(r.force[::f][:n])[pos]
        if len(pos) == 0:
            continue
        parts["rec"].append(np.full(len(pos), ri))
        parts["pos"].append(pos)
        parts["cls"].append(cls.astype(np.int64))
        parts["force"].append(frc)
        parts["subject"].append(np.full(len(pos), r.subject, dtype=object))
        parts["task_of"].append(np.full(len(pos), r.task, dtype=object))
        parts["cycle"].append(np.full(len(pos), -1 if r.cycle is None else r.cycle))
        parts["env"].append(env[pos])
        parts["feat"].append(raw_window_features(env, pos))
    for k, v in parts.items():
        setattr(d, k, np.concatenate(v))
    return d


def shuffled_folds(n: int, k: int, seed: int):
    from sklearn.model_selection import KFold

    for tr, te in KFold(n_splits=k, shuffle=True, random_state=seed).split(np.zeros(n)):
        yield tr, te


def blocked_folds(rec: np.ndarray, pos: np.ndarray, k: int, purge: int):
    """K contiguous blocks per recording; training drops instances of the same recording
    within `purge` samples of a test instance (the Rust CvScheme::Blocked)."""
    n = len(rec)
    block = np.zeros(n, dtype=np.int64)
    for r in np.unique(rec):
        idx = np.flatnonzero(rec == r)
        idx = idx[np.lexsort((idx, pos[idx]))]
        block[idx] = np.arange(len(idx)) * k // len(idx)
    for j in range(k):
        test = np.flatnonzero(block == j)
        train_ok = block != j
        for r in np.unique(rec[test]):
            tp = np.sort(pos[test][rec[test] == r])
            mine = np.flatnonzero((rec == r) & train_ok)
            p = pos[mine]
            at = np.searchsorted(tp, p, side="left")
            after = np.where(at < len(tp), tp[np.minimum(at, len(tp) - 1)] - p, purge + 1)
            before = np.where(at > 0, p - tp[np.maximum(at - 1, 0)], purge + 1)
            near = (after <= purge) | (before <= purge)
            train_ok[mine[near]] = False
        yield np.flatnonzero(train_ok), test


def key_folds(keys: np.ndarray, leave_out: bool = True):
    for v in sorted(set(keys.tolist())):
        inside = np.flatnonzero(keys == v)
        outside = np.flatnonzero(keys != v)
        yield (outside, inside) if leave_out else (inside, outside)


def unit_folds(d: StudyData, idx: np.ndarray, scheme: str, seed: int,
               train_tasks: list[str], test_tasks: list[str]):
    """Folds over the unit's instances `idx`, returned as global instance indices."""
    if scheme.startswith("shuffled"):
        gen = shuffled_folds(len(idx), int(scheme[8:] or 5), seed)
    elif scheme.startswith("blocked"):
        gen = blocked_folds(d.rec[idx], d.pos[idx], int(scheme[7:] or 5), BLOCKED_PURGE)
    elif scheme == "loco":
        cyc = d.cycle[idx]
        gen = key_folds(cyc if (cyc >= 0).all() else d.rec[idx])
    elif scheme == "tasks":
        t = d.task_of[idx]
        gen = iter([(np.flatnonzero(np.isin(t, train_tasks)), np.flatnonzero(np.isin(t, test_tasks)))])
    else:
        raise ValueError(f"scheme {scheme!r}: this script knows shuffled<K>, blocked<K>, loco, tasks")
    for tr, te in gen:
        if len(tr) == 0 or len(te) == 0:
            raise ValueError(f"scheme {scheme}: a fold with {len(tr)} training, {len(te)} test instances")
        yield idx[tr], idx[te]


_SCALE_POWER = np.array([1, 1, 2, 1, 1, 1, 1, 0, 0, 0, 0], dtype=np.float64)


def feature_matrix(d: StudyData, rows: np.ndarray, channels: list[int], scale: np.ndarray) -> np.ndarray:
    """The window features of `rows` on `channels`, each channel's envelope divided by its
    constant: per channel (in the given order) MAV RMS VAR STD MAX MIN WL AR1..4, then the
    spatial mean, std (population), max and min of the normalised values at the sample."""
    s = scale[channels]
    f = d.feat[rows][:, channels, :] / (s[None, :, None] ** _SCALE_POWER[None, None, :])
    e = d.env[rows][:, channels] / s[None, :]
    spatial = np.stack([e.mean(1), e.std(1), e.max(1), e.min(1)], axis=1)
    return np.concatenate([f.reshape(len(rows), -1), spatial], axis=1)


def fit_predict(task: str, xtr, ytr, xte):
    from sklearn.decomposition import PCA
    from sklearn.neighbors import KNeighborsClassifier
    from sklearn.preprocessing import StandardScaler
    from sklearn.tree import DecisionTreeRegressor

    sc = StandardScaler().fit(xtr)
    pca = PCA(n_components=PCA_VARIANCE, svd_solver="full").fit(sc.transform(xtr))
    ztr, zte = pca.transform(sc.transform(xtr)), pca.transform(sc.transform(xte))
    if task == "gr":
        model = KNeighborsClassifier(n_neighbors=KNN_K).fit(ztr, ytr)
    else:
        model = DecisionTreeRegressor(min_samples_leaf=TREE_MIN_LEAF, random_state=0).fit(ztr, ytr)
    return model.predict(zte), pca.n_components_


def evaluate_subject(d: StudyData, subject: str, scheme: str, seed: int, sets, train_tasks, test_tasks):
    """Out-of-fold predictions for one subject: {set name: (test indices, predictions)}."""
    idx = np.flatnonzero(d.subject == subject)
    preds = {name: ([], [], []) for name, _ in sets}
    for tr, te in unit_folds(d, idx, scheme, seed, train_tasks, test_tasks):
        scale = d.mvc_scale.get(subject)
        if scale is None:
            scale = percentile(d.env[tr])
        if not np.all(scale > 0):
            raise ValueError(f"subject {subject}: a channel has a zero envelope percentile")
        if d.task == "gr":
            y_rank, ytr = d.cls[tr], d.cls[tr]
        else:
            y_rank, ytr = equal_frequency_codes(d.force[tr]), d.force[tr]
        order = mrmr(d.env[tr] / scale, y_rank)
        for name, fixed in sets:
            ch = fixed if fixed is not None else order[: int(name)]
            p, ncomp = fit_predict(d.task, feature_matrix(d, tr, ch, scale), ytr,
                                   feature_matrix(d, te, ch, scale))
            preds[name][0].append(te)
            preds[name][1].append(p)
            preds[name][2].append(ncomp)
    return {k: (np.concatenate(a), np.concatenate(b), float(np.mean(c))) for k, (a, b, c) in preds.items()}


def force_filtered(d: StudyData, te: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """FE predictions low-passed per recording in time order (zero phase when long enough)."""
    order = np.lexsort((d.pos[te], d.rec[te]))
    te, p = te[order], p[order].astype(np.float64)
    out = np.empty_like(p)
    for r in np.unique(d.rec[te]):
        m = d.rec[te] == r
        sos = signal.butter(FORCE_ORDER, FORCE_CUTOFF_HZ, fs=d.rec_rate[r] / d.stride, output="sos")
        padlen = 3 * (2 * len(sos) + 1 - min((sos[:, 2] == 0).sum(), (sos[:, 5] == 0).sum()))
        out[m] = signal.sosfiltfilt(sos, p[m]) if m.sum() > padlen else signal.sosfilt(sos, p[m])
    return te, out


def metric(d: StudyData, te: np.ndarray, p: np.ndarray) -> dict | float:
    if d.task == "gr":
        return float(np.mean(d.cls[te] == p))
    te, p = force_filtered(d, te, p)
    t = d.force[te]
    cut = t.min() + MDAPE_FRACTION * (t.max() - t.min())
    sel = (t > cut) & (t != 0)
    mdape = float(np.median(np.abs(p[sel] - t[sel]) / np.abs(t[sel]) * 100))
    rmse = float(np.sqrt(np.mean((p - t) ** 2)))
    return {"mdape": mdape, "rmse": rmse}
