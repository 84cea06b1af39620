"""The side-by-side harness: the same studies in wristemg and in wstudy.py, on this machine,
in one run, back to back. Started by run.sh (which makes the virtual environment).

For every study it prints both wall times (each side's whole process: start-up, reading the
data set, every scheme) and their ratio, then every scheme and channel set with both
metrics and their difference. A difference above the tolerance prints a FAIL line and the
exit status is 1. Then the per-sample comparison (latency.py) and, when LibEMG installed,
the feature-extraction comparison (libemg_features.py).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
PILOT_TASKS = ["--train-tasks", "neutral,flexion,extension", "--test-tasks", "dynamic"]


def studies(data: Path, quick: bool):
    """(name, task, folder, one list of extra arguments per `study` run)."""
    myo_subjects = ["--subjects", "Male0,Female0,Male1"] if quick else []
    return [
        ("pilot GR", "gr", data / "wrist-effort-pilot",
         [["--cv", "shuffled5,blocked5"], ["--cv", "tasks", *PILOT_TASKS]]),
        ("Myo GR" + (" (3 subjects)" if quick else ""), "gr",
         data / "myo-armband-dataset" / "PreTrainingDataset",
         [["--cv", "shuffled5,loco", *myo_subjects]]),
        ("grip-force FE", "fe", data / "grip-force", [["--cv", "shuffled5,blocked5"]]),
    ]


def run_timed(cmd: list[str], env=None) -> float:
    t0 = time.perf_counter()
    p = subprocess.run(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    dt = time.perf_counter() - t0
    if p.returncode != 0:
        sys.stderr.write(p.stdout + p.stderr)
        raise SystemExit(f"FAIL: command exited with {p.returncode}: {' '.join(cmd)}")
    return dt


def metrics_of(scheme: dict, task: str) -> dict[str, dict[str, float]]:
    """{set: {metric: value in points}} from either side's per-scheme record."""
    out = {}
    for group in ("mean_by_k", "fixed"):
        for name, v in scheme[group].items():
            if task == "gr":
                out[name] = {"accuracy %": 100.0 * v}
            else:
                out[name] = {"MdAPE %": v["mdape"], "RMSE x100": 100.0 * v["rmse"]}
    return out


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="3 Myo subjects instead of 22")
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data"))
    ap.add_argument("--wristemg", default=str(ROOT / "target" / "release" / "wristemg"))
    ap.add_argument("--tolerance", type=float, default=1.0, help="points (default 1)")
    ap.add_argument("--workers", type=int, default=2, help="Python worker processes")
    ap.add_argument("--studies", default="pilot,myo,grip",
                    help="which studies, comma separated: pilot, myo, grip (default all)")
    ap.add_argument("--skip-latency", action="store_true")
    ap.add_argument("--libemg-python", help="python of the LibEMG environment, if it installed")
    a = ap.parse_args()
    data = Path(a.data)
    if not data.is_dir():
        raise SystemExit(f"FAIL: no data folder {data} (the public recordings, see its README)")
    py = sys.executable
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    import numpy, scipy, sklearn  # noqa: E401  (versions for the header)

    print(f"date {time.strftime('%Y-%m-%d %H:%M:%S %Z')}; machine {platform.machine()}, "
          f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} at start")
    print(f"wristemg: {a.wristemg}; Python {platform.python_version()}, numpy {numpy.__version__}, "
          f"scipy {scipy.__version__}, scikit-learn {sklearn.__version__}; "
          f"{a.workers} Python worker processes (1 BLAS thread each)")
    failures = []
    rows = []
    tot_w = tot_p = 0.0
    with tempfile.TemporaryDirectory(prefix="wristemg-compare-") as tmp:
        wanted = set(a.studies.split(","))
        if not wanted <= {"pilot", "myo", "grip"}:
            raise SystemExit(f"FAIL: --studies takes pilot, myo, grip; got {a.studies}")
        for key, (name, task, folder, runs) in zip(["pilot", "myo", "grip"], studies(data, a.quick)):
            if key not in wanted:
                continue
            tw = tp = 0.0
            w_schemes, p_schemes = [], []
            for i, extra in enumerate(runs):
                wj, pj = f"{tmp}/w{len(rows)}_{i}.json", f"{tmp}/p{len(rows)}_{i}.json"
                tw += run_timed([a.wristemg, "study", "--task", task, str(folder), *extra,
                                 "--quiet", "--json", wj])
                tp += run_timed([py, str(HERE / "wstudy.py"), "--task", task, str(folder), *extra,
                                 "--workers", str(a.workers), "--json", pj], env=env)
                w_schemes += json.load(open(wj))["schemes"]
                p_schemes += json.load(open(pj))["schemes"]
            tot_w, tot_p = tot_w + tw, tot_p + tp
            print(f"\n{name}: wristemg {tw:.2f} s, NumPy/SciPy/scikit-learn {tp:.2f} s, "
                  f"ratio {tp / tw:.1f}x")
            p_by = {s["cv"]: s for s in p_schemes}
            print(f"  {'scheme':<10} {'set':<8} {'metric':<11} {'wristemg':>9} {'python':>9} {'diff':>6}")
            for ws in w_schemes:
                ps = p_by[ws["cv"]]
                wm, pm = metrics_of(ws, task), metrics_of(ps, task)
                for set_name in wm:
                    for mname, wv in wm[set_name].items():
                        pv = pm[set_name][mname]
                        d = wv - pv
                        flag = "" if abs(d) <= a.tolerance else "  <-- FAIL"
                        print(f"  {ws['cv']:<10} {set_name:<8} {mname:<11} {wv:9.2f} {pv:9.2f} {d:+6.2f}{flag}")
                        if flag:
                            failures.append(f"{name} {ws['cv']} {set_name} {mname}: "
                                            f"wristemg {wv:.2f}, python {pv:.2f}")
            rows.append((name, tw, tp))
    if not rows:
        raise SystemExit("FAIL: no study was run")
    print(f"\nall studies: wristemg {tot_w:.2f} s, NumPy/SciPy/scikit-learn {tot_p:.2f} s, "
          f"ratio {tot_p / tot_w:.1f}x (load average {os.getloadavg()[0]:.2f} at the end)")
    if not a.skip_latency:
        r = subprocess.run([py, str(HERE / "latency.py"), "--wristemg", a.wristemg,
                            "--data", str(data)], env=env)
        if r.returncode != 0:
            failures.append("per-sample comparison (latency.py) failed")
    if a.libemg_python:
        r = subprocess.run([a.libemg_python, str(HERE / "libemg_features.py"), "--data", str(data)])
        if r.returncode != 0:
            failures.append("LibEMG feature comparison failed")
    else:
        print("\nLibEMG: feature comparison not run (--no-libemg, or LibEMG did not install: "
              "see run.sh's message)")
    for f in failures:
        print(f"FAIL: {f}")
    if failures:
        return 1
    print(f"OK: every metric within {a.tolerance} point(s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
