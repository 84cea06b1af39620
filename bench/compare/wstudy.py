"""`wristemg study` in NumPy/SciPy/scikit-learn (the chain is in wchain.py).

    python wstudy.py --task gr DATA [--cv shuffled5,blocked5] [--subjects A,B]
                     [--train-tasks T --test-tasks T] [--workers 2] --json OUT

Writes the mean over subjects of each channel set's metric per scheme, in the layout the
harness compares with wristemg's JSON: {"schemes": [{"cv", "mean_by_k", "fixed",
"per_subject"}], "seconds"}. GR metrics are accuracies in [0, 1]; FE {mdape %, rmse}.
The subjects of each scheme are spread over `--workers` processes (fork), each
single-threaded, as wristemg spreads them over its thread pool.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys
import time

import numpy as np

import wchain

_DATA: wchain.StudyData | None = None


def _job(args):
    subject, scheme, seed, sets, train_tasks, test_tasks = args
    out = wchain.evaluate_subject(_DATA, subject, scheme, seed, sets, train_tasks, test_tasks)
    return scheme, subject, {k: (wchain.metric(_DATA, te, p), ncomp) for k, (te, p, ncomp) in out.items()}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("data")
    ap.add_argument("--task", choices=["gr", "fe"], required=True)
    ap.add_argument("--cv", default="shuffled5,blocked5")
    ap.add_argument("--channels", default="1..8")
    ap.add_argument("--fixed", default="2,5,8", help="1-based channels of the fixed set")
    ap.add_argument("--subjects")
    ap.add_argument("--train-tasks")
    ap.add_argument("--test-tasks")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", required=True)
    a = ap.parse_args()
    t0 = time.perf_counter()
    global _DATA
    lo, _, hi = a.channels.partition("..")
    counts = list(range(int(lo), int(hi) + 1)) if hi else [int(c) for c in a.channels.split(",")]
    fixed = [int(c) - 1 for c in a.fixed.split(",")]
    sets = [(str(k), None) for k in counts] + [("{" + a.fixed + "}", fixed)]
    train_tasks = a.train_tasks.split(",") if a.train_tasks else []
    test_tasks = a.test_tasks.split(",") if a.test_tasks else []
    schemes = a.cv.split(",")
    tasks = train_tasks + test_tasks if "tasks" in schemes else None
    subjects = a.subjects.split(",") if a.subjects else None
    recs = wchain.read_dataset(a.data, subjects)
    _DATA = wchain.prepare(recs, a.task, tasks)
    subs = sorted(set(_DATA.subject.tolist()))
    jobs = [(s, sc, a.seed, sets, train_tasks, test_tasks) for sc in schemes for s in subs]
    if a.workers > 1:
        with mp.get_context("fork").Pool(a.workers) as pool:
            results = pool.map(_job, jobs, chunksize=1)
    else:
        results = [_job(j) for j in jobs]
    out = {"schemes": [], "instances": int(len(_DATA.rec)), "subjects": subs}
    for sc in schemes:
        per = {s: r for (scheme, s, r) in results if scheme == sc}
        res = {"cv": sc, "mean_by_k": {}, "fixed": {}, "pca_components": {}, "per_subject": []}
        for name, f in sets:
            ms = [per[s][name][0] for s in subs]
            mean = (float(np.mean(ms)) if a.task == "gr" else
                    {k: float(np.mean([m[k] for m in ms])) for k in ("mdape", "rmse")})
            (res["fixed"] if f is not None else res["mean_by_k"])[name] = mean
            res["pca_components"][name] = float(np.mean([per[s][name][1] for s in subs]))
        for s in subs:
            res["per_subject"].append({"subject": s, "by_set": {k: v[0] for k, v in per[s].items()}})
        out["schemes"].append(res)
    out["seconds"] = time.perf_counter() - t0
    with open(a.json, "w") as f:
        json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except (ValueError, OSError, KeyError) as e:
        print(f"wstudy.py: error: {e}", file=sys.stderr)
        sys.exit(2)
