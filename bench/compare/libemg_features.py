"""Window features: LibEMG's FeatureExtractor beside wchain.py's (whose values equal
wristemg's: golden.py checks both against the same vectors), on the features both have.

Run with the LibEMG environment's Python (run.sh makes it; LibEMG pins an older NumPy, so it
lives apart from the main comparison). Input: the normalised envelopes of pilot participant
P1's recordings, all 8 channels, windows of N = 20 with one window per sample (one
participant only: LibEMG's AR fit takes minutes on the whole set).

Features in both: MAV, RMS, WL, VAR (LibEMG's is the population variance, wristemg's the
sample variance: compared after the n / (n - 1) factor). MAX and MIN are not in LibEMG's list.
AR is in both but LibEMG fits it with a different estimator (linear prediction by Burg's
method, coefficients of the prediction-error filter), so its values are shown, not required
to agree.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

import wchain


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", required=True)
    a = ap.parse_args()
    import libemg
    from libemg.feature_extractor import FeatureExtractor

    recs = wchain.read_dataset(str(Path(a.data) / "wrist-effort-pilot"), ["P1"])
    envs = []
    for r in recs:
        e = wchain.envelope(r.emg, r.rate_hz)
        envs.append(e / wchain.percentile(e))
    n = wchain.WINDOW
    windows = np.concatenate([np.lib.stride_tricks.sliding_window_view(e, n, axis=0) for e in envs])
    windows = np.ascontiguousarray(windows)  # (windows, channels, N), LibEMG's layout
    print(f"\nfeature extraction: {windows.shape[0]} windows x {windows.shape[1]} channels x N = {n} "
          f"(pilot P1, normalised envelopes); LibEMG {getattr(libemg, '__version__', '2.0.3')}, "
          f"numpy {np.__version__}")
    fe = FeatureExtractor()
    t0 = time.perf_counter()
    lib = fe.extract_features(["MAV", "RMS", "WL", "VAR"], windows)
    t_lib4 = time.perf_counter() - t0
    lib.update(fe.extract_features(["AR"], windows, feature_dic={"AR_order": wchain.AR_ORDER}))
    t_lib = time.perf_counter() - t0
    t0 = time.perf_counter()
    ours = []
    for e in envs:
        pos = np.arange(n - 1, len(e))
        ours.append(wchain.raw_window_features(e, pos))
    ours = np.concatenate(ours)  # (windows, channels, 11) in wchain.PER_CHANNEL order
    t_ours = time.perf_counter() - t0
    print(f"  time: LibEMG MAV RMS WL VAR {t_lib4:.3f} s, with AR4 {t_lib:.3f} s; "
          f"wchain.py (NumPy, all 11 per-channel features incl. AR4) {t_ours:.3f} s")
    col = {k: wchain.PER_CHANNEL.index(k) for k in ("MAV", "RMS", "WL", "VAR")}
    bad = []
    for k, j in col.items():
        mine = ours[:, :, j]
        if k == "VAR":
            mine = mine * (n - 1) / n
        ref = np.asarray(lib[k])
        err = np.max(np.abs(mine - ref) / np.maximum(np.abs(ref), 1e-12))
        ok = err < 1e-9
        print(f"  {k:<4} max relative difference {err:.2e}" + ("" if ok else "  <-- FAIL"))
        if not ok:
            bad.append(k)
    ar = np.asarray(lib["AR"]).reshape(len(windows), windows.shape[1], wchain.AR_ORDER)
    mine = ours[:, :, 7:]
    corr = [np.corrcoef(mine[..., i].ravel(), ar[..., i].ravel())[0, 1] for i in range(wchain.AR_ORDER)]
    print("  AR   different estimators (Yule-Walker vs LibEMG's); correlation per coefficient: "
          + ", ".join(f"{c:+.2f}" for c in corr))
    for b in bad:
        print(f"FAIL: LibEMG feature {b} differs")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
