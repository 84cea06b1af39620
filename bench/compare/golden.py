"""Checks wchain.py step by step against the vectors of an independent implementation in
../shared/golden (its README gives the settings): down-sampling, envelope, normalisation
constants (Myo Male0 cycles 0-2; pilot P1's mvc files), mRMR, window features and the KNN
predictions. Prints one line per step and exits 1 on a mismatch.

The golden README calls its VAR the population variance, but its feature file holds the
sample variance (n - 1), as wristemg and wchain.py compute it; the check shows that.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

import wchain

ROOT = Path(__file__).resolve().parent.parent.parent


def csv(path: Path) -> np.ndarray:
    return np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data"))
    ap.add_argument("--golden", default=str(ROOT.parent / "shared" / "golden"))
    a = ap.parse_args()
    g, data = Path(a.golden), Path(a.data)
    bad = []

    def check(what, mine, ref, rtol=1e-7, atol=1e-9):
        mine, ref = np.asarray(mine, float), np.asarray(ref, float)
        if mine.shape != ref.shape:
            bad.append(what)
            print(f"golden {what}: shape {mine.shape} vs {ref.shape}  <-- FAIL")
            return
        err = np.max(np.abs(mine - ref) / (np.abs(ref) * rtol + atol)) if ref.size else 0.0
        ok = err <= 1.0
        worst = np.max(np.abs(mine - ref)) if ref.size else 0.0
        print(f"golden {what}: {ref.size} values, max abs diff {worst:.3g}" + ("" if ok else "  <-- FAIL"))
        if not ok:
            bad.append(what)

    male0 = data / "myo-armband-dataset" / "PreTrainingDataset" / "Male0" / "training0"
    recs = {i: wchain.read_myo_file(male0 / f"classe_{i}.dat") for i in range(28)}
    r2 = recs[2]
    x = r2.emg[:: wchain.decimation_factor(r2.rate_hz)]
    check("down-sampled raw (classe_2)", x, csv(g / "myo_male0_classe2_raw100.csv"))
    env2 = wchain.envelope(x, 100.0)
    check("envelope (classe_2)", env2, csv(g / "myo_male0_classe2_envelope.csv"))
    envs = {i: wchain.envelope(r.emg[::2], 100.0) for i, r in recs.items()}
    train = [i for i in range(21) if i % 7 <= wchain.CLOSE]  # cycles 0-2, classes 0-5
    scale = wchain.percentile(np.concatenate([envs[i] for i in range(21)]))
    check("normalisation constants (Male0, cycles 0-2)", scale, csv(g / "myo_male0_scale.csv")[0])
    rows = np.concatenate([envs[i][wchain.WINDOW - 1 :] for i in train]) / scale
    y = np.concatenate([np.full(len(envs[i]) - wchain.WINDOW + 1, i % 7) for i in train])
    ref = json.load(open(g / "myo_male0_mrmr.json"))
    order, scores, rel = wchain.mrmr_scores(rows, y)
    ok = order == ref["order_0based"]
    print(f"golden mRMR order: {[c + 1 for c in order]} (1-based)" + ("" if ok else "  <-- FAIL"))
    if not ok:
        bad.append("mRMR order")
    check("mRMR relevance", rel, ref["relevance_nats_by_channel"], rtol=1e-9)
    check("mRMR scores", scores, ref["scores_by_channel"], rtol=1e-9)
    top3 = order[:3]
    d = wchain.StudyData(task="gr", channels=8, stride=1)
    pos = np.arange(wchain.WINDOW - 1, len(env2))
    d.env, d.feat = env2[pos], wchain.raw_window_features(env2, pos)
    f = wchain.feature_matrix(d, np.arange(len(pos)), top3, scale)
    check("window features (classe_2, top 3)", f, csv(g / "myo_male0_classe2_features_top3.csv"), rtol=1e-6)

    def feats(ids):
        out, lab = [], []
        for i in ids:
            e = envs[i]
            p = np.arange(wchain.WINDOW - 1, len(e))
            dd = wchain.StudyData(task="gr", channels=8, stride=1)
            dd.env, dd.feat = e[p], wchain.raw_window_features(e, p)
            out.append(wchain.feature_matrix(dd, np.arange(len(p)), top3, scale))
            lab.append(np.full(len(p), i % 7))
        return np.concatenate(out), np.concatenate(lab)

    xtr, ytr = feats(train)
    xte, yte = feats([i for i in range(21, 28) if i % 7 <= wchain.CLOSE])
    pred, _ = wchain.fit_predict("gr", xtr, ytr, xte)
    ref = csv(g / "myo_male0_knn_top3_cycle3.csv")
    same = np.mean(pred == ref[:, 1]) if len(ref) == len(pred) else 0.0
    ok = len(ref) == len(pred) and np.array_equal(yte, ref[:, 0]) and same >= 0.999
    print(f"golden KNN predictions (cycle 3, top 3): {len(pred)} instances, {100 * same:.2f}% equal"
          + ("" if ok else "  <-- FAIL"))
    if not ok:
        bad.append("KNN predictions")

    p1 = sorted((data / "wrist-effort-pilot" / "P1").glob("*mvc*.csv"))
    mv = [wchain.read_pilot_file(p) for p in p1]
    sc = wchain.percentile(np.concatenate([wchain.envelope(r.emg, 100.0) for r in mv]))
    check("pilot P1 mvc constants", sc, csv(g / "pilot_p1_mvc_scale.csv")[0])
    for b in bad:
        print(f"FAIL: golden {b}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
