"""Per-sample prediction: `wristemg bench latency` beside scikit-learn's single-row predict
on a model of the same size, in the same run.

1. 3 channels, pilot P1 (trained on its static holds, as the README's walkthrough): wristemg's
   p50/p99 per sample of the whole chain over P1's dynamic recording; in Python the same
   model (the channels wristemg chose, P1's MVC constants) timed two ways per sample of that
   recording: the model alone (`predict` of one standardised-PCA-KNN row), and the whole
   per-sample chain (envelope filter step, window features, standardise, PCA, KNN).
2. 8 channels: wristemg's simulated subject (28,256 training points, 35 PCA dimensions);
   in Python a KNN over the same number of training points, from the pilot recordings on all
   8 channels, timed by single-row predict.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy import signal
from sklearn.decomposition import PCA
from sklearn.neighbors import KNeighborsClassifier
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler

import wchain


def run(cmd):
    p = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    if p.returncode != 0:
        sys.stdout.write(p.stdout)
        raise SystemExit(f"FAIL: {' '.join(map(str, cmd))} exited with {p.returncode}")
    return p.stdout


def wristemg_figures(out: str) -> tuple[float, float, str]:
    lines = [l for l in out.splitlines() if l.startswith("per computed sample")] or \
            [l for l in out.splitlines() if l.startswith("per sample")]
    m = re.search(r"p50\s+([\d.]+) µs\s+p99\s+([\d.]+) µs", lines[0])
    return float(m.group(1)), float(m.group(2)), lines[0]


def pct(t_ns: list[int]) -> str:
    a = np.asarray(t_ns) / 1000.0
    return f"p50 {np.percentile(a, 50):8.1f} µs  p99 {np.percentile(a, 99):8.1f} µs"


def pipeline_for(xtr, ytr):
    return make_pipeline(StandardScaler(), PCA(n_components=wchain.PCA_VARIANCE, svd_solver="full"),
                         KNeighborsClassifier(n_neighbors=wchain.KNN_K)).fit(xtr, ytr)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--wristemg", required=True)
    ap.add_argument("--data", required=True)
    a = ap.parse_args()
    p1 = Path(a.data) / "wrist-effort-pilot" / "P1"
    dyn = next(p1.glob("*dynamic*.csv"))
    print("\nper-sample prediction (µs per computed sample)")
    with tempfile.TemporaryDirectory() as tmp:
        model = f"{tmp}/p1-gr.json"
        run([a.wristemg, "train", "--task", "gr", str(p1), "--train-tasks", "neutral,flexion,extension",
             "--test-tasks", "dynamic", "--cv", "tasks", "--out", model, "--quiet"])
        channels = json.load(open(model))["fitted"]["channels"]
        w50, w99, line = wristemg_figures(run([a.wristemg, "bench", "latency", "--gr-model", model,
                                               "--recording", str(dyn), "--watchdog-ms", "10000"]))
    print(f"  3 ch (P1): wristemg bench latency, whole chain: p50 {w50:8.1f} µs  p99 {w99:8.1f} µs")

    recs = wchain.read_dataset(str(p1.parent), ["P1"])
    d = wchain.prepare(recs, "gr", ["neutral", "flexion", "extension"])
    scale = d.mvc_scale["P1"]
    rows = np.arange(len(d.rec))
    pipe = pipeline_for(wchain.feature_matrix(d, rows, channels, scale), d.cls)
    # The held-out recording, sample by sample.
    x = wchain.read_pilot_file(dyn).emg[:, channels]
    sos = signal.butter(wchain.ENV_ORDER, wchain.ENV_CUTOFF_HZ, fs=100.0, output="sos")
    zi = np.zeros((sos.shape[0], 2, len(channels)))
    buf = np.zeros((wchain.WINDOW, len(channels)))
    one = wchain.StudyData(task="gr", channels=len(channels), stride=1)
    t_model, t_chain = [], []
    sc = scale[channels]
    for i, row in enumerate(x):
        t0 = time.perf_counter_ns()
        y, zi = signal.sosfilt(sos, np.abs(row)[None, :], axis=0, zi=zi)
        buf = np.roll(buf, -1, axis=0)
        buf[-1] = y[0]
        if i < wchain.WINDOW - 1:
            continue
        one.env = buf[-1:]
        one.feat = wchain.raw_window_features(buf, np.array([wchain.WINDOW - 1]))
        f = wchain.feature_matrix(one, np.array([0]), list(range(len(channels))), sc)
        t1 = time.perf_counter_ns()
        pipe.predict(f)
        t2 = time.perf_counter_ns()
        t_model.append(t2 - t1)
        t_chain.append(t2 - t0)
    print(f"  3 ch (P1): scikit-learn single-row predict:  {pct(t_model)}  "
          f"(ratio of p50 {np.percentile(t_model, 50) / 1000 / w50:.0f}x)")
    print(f"  3 ch (P1): Python whole per-sample chain:     {pct(t_chain)}  "
          f"(ratio of p50 {np.percentile(t_chain, 50) / 1000 / w50:.0f}x)")

    out8 = run([a.wristemg, "bench", "latency", "--channels", "8", "--repeat", "1",
                "--watchdog-ms", "10000"])
    w50, w99, _ = wristemg_figures(out8)
    m = re.search(r"over (\d+) training points in (\d+) dims", out8)
    n_train = int(m.group(1)) if m else 28256
    print(f"  8 ch (simulated subject, {n_train} points, {m.group(2) if m else '?'} dims): "
          f"wristemg: p50 {w50:8.1f} µs  p99 {w99:8.1f} µs")
    recs = wchain.read_dataset(str(p1.parent))
    d = wchain.prepare(recs, "gr")
    xall = np.concatenate([wchain.feature_matrix(d, np.flatnonzero(d.subject == s), list(range(8)),
                                                 d.mvc_scale[s]) for s in sorted(set(d.subject))])
    yall = np.concatenate([d.cls[d.subject == s] for s in sorted(set(d.subject))])
    perm = np.random.default_rng(0).permutation(len(xall))
    tr, te = perm[:n_train], perm[n_train:][:2000]
    pipe = pipeline_for(xall[tr], yall[tr])
    dims = pipe.named_steps["pca"].n_components_
    t = []
    for r in te:
        q = xall[r : r + 1]
        t0 = time.perf_counter_ns()
        pipe.predict(q)
        t.append(time.perf_counter_ns() - t0)
    print(f"  8 ch (pilot, {len(tr)} points, {dims} dims): scikit-learn single-row predict: {pct(t)}  "
          f"(ratio of p50 {np.percentile(t, 50) / 1000 / w50:.0f}x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
