"""The Table 5 study's wall time and CPU split, this code beside an earlier commit, in one run.

    python benchmarks/bench_study.py                       # Table 5, 1 and 2 workers
    python benchmarks/bench_study.py --runs 10 --workers 2 # a quicker look
    python benchmarks/bench_study.py --before 6f49c13 --rounds 2 [--out PATH | --record]

What it does:

1. the earlier commit (``--before``, default the last commit before construction was split
   from execution) is checked out into a temporary folder with its own virtual environment
   (kept in ``--cache`` for the next invocation), so both versions are measured in the same
   invocation on the same machine;
2. both versions run the SAME study file (the earlier commit's copy of ``--study``, so the runs
   are the same 4100 runs), once untimed to warm their compiled-code caches, then timed,
   alternating the order per round, for each ``--workers`` value: the command's wall time
   (interpreter start, study load, runs, records, summary and tables; no figures) and the
   runner's own "N runs in X s";
3. the CPU split per controller, for this version from its records: build (closed loops built
   in the workers), reset, controller steps, simulator (the loop without the controller), the
   rest of each run in the worker (classification, metrics, the record), and in the parent the
   record writing and the summary with its tables; for the earlier version what its records
   allow: controller steps and the rest of each run (build, reset and simulator together).

Prints a table and writes ``results/benchmarks/bench_study.json`` (``--out PATH``; the committed
``benchmarks/results/bench_study.json`` only with ``--record``). Run it on a quiet machine:
the ratio is taken side by side, but two workers on two cores are disturbed by anything else.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
from _results import add_output_args, output_path, write_results

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_BEFORE = "6f49c13"  # the recorded Table 5 run's commit, before build/reset
RUNS_LINE = re.compile(r"(\d+) runs in ([0-9.]+) s on (.+?) \(")
WRITE = re.compile(r"records written in ([0-9.]+) s")


def _git(*args: str, cwd: Path = ROOT) -> str:
    return subprocess.run(["git", *args], cwd=cwd, check=True, capture_output=True,
                          text=True).stdout.strip()


def prepare_before(commit: str, cache: Path) -> Path:
    """A checkout of ``commit`` with an installed virtual environment; returns its folder."""
    sha = _git("rev-parse", "--short=12", commit)
    folder = cache / f"nmpcbench-{sha}"
    marker = folder / ".bench-ready"
    if marker.exists():
        return folder
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    archive = subprocess.run(["git", "archive", sha], cwd=ROOT, check=True,
                             capture_output=True).stdout
    subprocess.run(["tar", "-xf", "-", "-C", str(folder)], input=archive, check=True)
    subprocess.run([sys.executable, "-m", "venv", str(folder / ".venv")], check=True)
    print(f"installing {sha} into {folder}/.venv ...", flush=True)
    subprocess.run([str(folder / ".venv/bin/pip"), "install", "-q", str(folder)], check=True,
                   cwd=folder)
    marker.write_text(sha)
    return folder


def run_once(nmpcbench: Path, study: Path, out: Path, workers: int, runs: int | None,
             env: dict[str, str]) -> dict:
    """One timed ``nmpcbench run`` (a fresh output folder); its wall and runner times."""
    if out.exists():
        shutil.rmtree(out)
    cmd = [str(nmpcbench), "run", str(study), "--out", str(out), "--workers", str(workers),
           "--no-plots", "--quiet"]
    if runs is not None:
        cmd += ["--runs", str(runs)]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=out.parent)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{proc.stderr[-2000:]}")
    m = RUNS_LINE.search(proc.stderr)
    w = WRITE.search(proc.stderr)
    return {"wall_s": wall, "runs": int(m.group(1)) if m else None,
            "records_written_s": float(w.group(1)) if w else None,
            "runs_wall_s": float(m.group(2)) if m else None,
            "executor": m.group(3) if m else None}


def cpu_split(out: Path) -> dict:
    """CPU seconds per controller label from the records of a results folder."""
    parts: dict[str, dict[str, float]] = defaultdict(lambda: defaultdict(float))
    for js in (out / "runs").rglob("*.json"):
        rec = json.loads(js.read_text())
        p = parts[rec["controller"]]
        steps = float(np.sum(rec.get("step_time_ms", []))) / 1e3
        wall = float(rec.get("wall_time_s", 0.0))
        p["runs"] += 1
        p["steps"] += steps
        if "loop_time_s" in rec:  # this version: the run's time in pieces
            build, reset = rec.get("build_time_s", 0.0), rec.get("reset_time_s", 0.0)
            loop = rec["loop_time_s"]
            p["build"] += build
            p["reset"] += reset
            p["simulator"] += loop - reset - steps
            p["record"] += wall - build - loop
        else:  # the earlier version: build, reset and simulator are one number
            p["rest_of_run"] += wall - steps
        p["total"] += wall
    return {k: dict(v) for k, v in sorted(parts.items())}


def summary_time(python: Path, out: Path, env: dict[str, str]) -> float:
    """Seconds to summarize a results folder and render its tables (``nmpcbench table``)."""
    t0 = time.perf_counter()
    subprocess.run([str(python.parent / "nmpcbench"), "table", str(out)], check=True,
                   capture_output=True, env=env)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--study", default="studies/paper_table5.toml",
                    help="study file, relative to the repository (the earlier commit's copy "
                         "is run by both versions)")
    ap.add_argument("--before", default=DEFAULT_BEFORE, help="the earlier commit")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--runs", type=int, help="runs per cell (default: the study's)")
    ap.add_argument("--rounds", type=int, default=1, help="timed rounds per setting")
    ap.add_argument("--cache", type=Path, default=Path(tempfile.gettempdir()),
                    help="where the earlier commit's checkout and venv are kept")
    add_output_args(ap, "bench_study.json")
    args = ap.parse_args()

    before_dir = prepare_before(args.before, args.cache)
    study = before_dir / args.study
    versions = {"before": before_dir / ".venv/bin/nmpcbench",
                "now": Path(sys.executable).parent / "nmpcbench"}
    work = Path(tempfile.mkdtemp(prefix="bench-study-"))
    env = {**os.environ, "NMPCBENCH_CACHE_DIR": str(work / "cache"), "PYTHONHASHSEED": "0"}
    results: dict = {"study": args.study, "before": _git("rev-parse", "--short=12",
                                                         args.before),
                     "now": _git("rev-parse", "--short=12", "HEAD"), "runs": args.runs,
                     "cpu_count": os.cpu_count(), "timings": []}
    try:
        for name, exe in versions.items():  # warm each version's compiled-code cache
            run_once(exe, study, work / f"warm-{name}", 1, 1, env)
        for w in args.workers:
            for r in range(args.rounds):
                order = list(versions) if r % 2 == 0 else list(versions)[::-1]
                for name in order:
                    out = work / f"{name}-w{w}"
                    t = run_once(versions[name], study, out, w, args.runs, env)
                    t.update(version=name, workers=w, round=r, cpu=cpu_split(out))
                    py = versions[name].parent / "python"
                    t["summary_tables_s"] = summary_time(py, out, env)
                    results["timings"].append(t)
                    print(f"{name:6s} workers {w}: {t['wall_s']:7.1f} s command, "
                          f"{t['runs_wall_s']} s runs ({t['runs']} runs, {t['executor']})",
                          flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)

    print("\nmedian command wall time (s), before / now = ratio")
    ratios = {}
    for w in args.workers:
        med = {v: float(np.median([t["wall_s"] for t in results["timings"]
                                   if t["version"] == v and t["workers"] == w]))
               for v in versions}
        ratios[w] = med["before"] / med["now"]
        print(f"  {w} worker(s): {med['before']:7.1f} / {med['now']:7.1f} = {ratios[w]:.2f}x")
    results["ratio_wall"] = ratios
    last = {(t["version"], t["workers"]): t for t in results["timings"]}
    for v in versions:
        t = last[(v, max(args.workers))]
        print(f"\nCPU split, {v}, {t['workers']} workers (s, summed over the workers):")
        keys = sorted({k for p in t["cpu"].values() for k in p if k != "runs"})
        print("  " + f"{'controller':18s}" + "".join(f"{k:>12s}" for k in keys))
        for label, p in t["cpu"].items():
            print("  " + f"{label:18s}" + "".join(f"{p.get(k, 0.0):12.2f}" for k in keys))
        print(f"  in the parent: records written {t['records_written_s']} s, summary and "
              f"tables {t['summary_tables_s']:.2f} s")
    write_results(output_path(args), results)


if __name__ == "__main__":
    main()
