"""A study's first run on a new machine (empty compile cache) against the warm run.

Usage: ``python benchmarks/bench_cold_start.py [--study quick] [--runs N] [--workers 2]
[--rounds R] [--compare NMPCBENCH] [--out PATH | --record]``

For each command (this checkout's ``nmpcbench``, and with ``--compare`` another installation's,
e.g. ``/work/main/.venv/bin/nmpcbench``, measured in the same session, its cold run right after
this one's, so both see the same load), ``nmpcbench run STUDY --no-plots --quiet --workers W``:

1. **cold**: into an empty compile cache (a temporary ``NMPCBENCH_CACHE_DIR``);
2. the optimized builds the cold run left to the background (``compute/libcache.py``) are
   waited for (their time is reported; a run started meanwhile would load the quick builds,
   with the same numbers);
3. **warm**: the same study again on the now full cache, twice (the faster counts: load on a
   shared machine only adds).

4. with ``--rounds R`` (R > 1), R - 1 more rounds of one cold run (a new empty cache, its
   background builds waited for and the cache removed) and one warm run (the full cache),
   alternating which goes first, so that a load that drifts over minutes hits both alike:
   the ratio of each round, and their median and spread, are what a shared machine can
   tell. Each run's CPU seconds (the command, its workers and the gcc builds they waited for;
   a background build a worker happened to reap as well, so an upper bound) and the load
   average at its start are recorded too: CPU seconds do not stretch with the load.

Every gcc call goes through a logging wrapper (``$CC``): the number of builds, their flags and
seconds, and the libraries built twice (by two processes). The cold and the warm records are
compared run by run (every per-run quantity, :func:`nmpcbench.study.baseline_runs.run_values`,
and the trajectories bit for bit). Prints the cold/warm ratio (goal <= 1.5) and writes JSON.
Wall times include Python's start, the study's load and the workers' start: the time a user
waits.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np
from _results import add_output_args, output_path, write_results

from nmpcbench.compute.codegen import find_compiler
from nmpcbench.compute.libcache import pending_builds
from nmpcbench.study.baseline_runs import run_values
from nmpcbench.study.runner import load_records, load_study_dir

GOAL = 1.5
WRAPPER = """#!/bin/sh
# logs every compile: start, end, exit code, a checksum of the C source, the arguments
t0=$(date +%s.%N)
sum="- -"
for a in "$@"; do case "$a" in *.c) sum=$(cksum < "$a");; esac; done
{compiler} "$@"
rc=$?
echo "$t0 $(date +%s.%N) $rc $sum $*" >> {log}
exit $rc
"""


def _wrapper(folder: Path) -> tuple[Path, Path]:
    compiler = find_compiler()
    if compiler is None:
        sys.exit("bench_cold_start: no C compiler found (gcc, cc, clang or $CC)")
    log = folder / "gcc.log"
    cc = folder / "cc"
    cc.write_text(WRAPPER.format(compiler=compiler, log=log))
    cc.chmod(0o755)
    return cc, log


def _builds(log: Path) -> list[dict]:
    """The logged compiles (``--version`` queries left out), in order."""
    rows = []
    for line in log.read_text().splitlines() if log.exists() else []:
        t0, t1, rc, crc, size, *args = line.split()
        if "--version" in args:
            continue
        src = next((a for a in args if a.endswith(".c")), "?")
        level = next((a for a in args if a.startswith("-O")), "-O0")
        rows.append({"seconds": float(t1) - float(t0), "level": level, "rc": int(rc),
                     "background": f"{os.sep}pending{os.sep}" in src,
                     "function": re.sub(r"_[0-9a-f]{20}$", "", Path(src).stem),
                     "source": f"{crc}:{size}"})
    return rows


def _cpu_children() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def _load() -> float:
    return os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")


def _run(cmd: str, study: str, out: Path, cache: Path, cc: Path, args,
         cpu: list[float] | None = None) -> float:
    """Wall seconds of one ``nmpcbench run``; its CPU seconds appended to ``cpu``."""
    env = dict(os.environ, NMPCBENCH_CACHE_DIR=str(cache), CC=str(cc))
    argv = [cmd, "run", study, "--no-plots", "--quiet", "--workers", str(args.workers),
            "--out", str(out), "--overwrite"]
    if args.runs:
        argv += ["--runs", str(args.runs)]
    cpu0, t0 = _cpu_children(), time.perf_counter()
    res = subprocess.run(argv, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if cpu is not None:
        cpu.append(_cpu_children() - cpu0)
    if res.returncode != 0:
        sys.exit(f"bench_cold_start: {' '.join(argv)} failed:\n{res.stderr[-2000:]}")
    return wall


def _wait_background(cache: Path, timeout_s: float = 1800.0) -> float:
    t0 = time.perf_counter()
    while pending_builds(cache) and time.perf_counter() - t0 < timeout_s:
        time.sleep(0.5)
    return time.perf_counter() - t0


def _same_numbers(a: Path, b: Path) -> dict:
    """Run-by-run comparison of two results folders of one study."""
    study = load_study_dir(a)
    ra, rb = load_records(a, study), load_records(b, study)
    va, vb = run_values(ra), run_values(rb)
    moved = [k for k in va if k not in vb or va[k].outcome != vb[k].outcome or not all(
        np.array_equal(va[k].values[q], vb[k].values.get(q, np.nan), equal_nan=True)
        for q in va[k].values)]
    traj_moved = 0
    for npz in sorted(a.glob("runs/**/*.npz")):
        other = b / npz.relative_to(a)
        with np.load(npz) as x, np.load(other) as y:
            traj_moved += any(not np.array_equal(x[n], y[n], equal_nan=True)
                              for n in x.files if "time" not in n)
    return {"runs": len(va), "runs_moved": len(moved), "trajectory_files_moved": traj_moved,
            "identical": not moved and not traj_moved and len(va) == len(vb),
            "moved": [list(map(str, k)) for k in moved[:10]]}


def _rounds(cmd: str, args, work: Path, cache: Path, cc: Path) -> list[dict]:
    """``args.rounds - 1`` more rounds of a cold run (a fresh cache) and a warm run (``cache``,
    full), alternating which goes first."""
    rows = []
    for r in range(1, args.rounds):
        fresh, row = work / f"cache_round{r}", {}
        for kind in ("warm", "cold") if r % 2 else ("cold", "warm"):
            cpu: list[float] = []
            row[f"{kind}_load"] = _load()
            row[f"{kind}_s"] = _run(cmd, args.study, work / f"round_{kind}", fresh
                                    if kind == "cold" else cache, cc, args, cpu)
            row[f"{kind}_cpu_s"] = cpu[0]
            if kind == "cold":
                row["background_wait_s"] = _wait_background(fresh)
                shutil.rmtree(fresh, ignore_errors=True)
        row["ratio"] = row["cold_s"] / row["warm_s"]
        row["cpu_ratio"] = row["cold_cpu_s"] / row["warm_cpu_s"]
        rows.append(row)
    return rows


def measure(cmd: str, args, work: Path) -> dict:
    cache, folders = work / "cache", work / "folders"
    cc, log = _wrapper(work)
    cpu: list[float] = []
    load_cold = _load()
    cold = _run(cmd, args.study, folders / "cold", cache, cc, args, cpu)
    during = len(_builds(log))
    background = _wait_background(cache)
    all_builds = _builds(log)
    cold_builds = [b for b in all_builds if not b["background"]]
    later = [b for b in all_builds if b["background"]]
    load_warm = _load()
    warm = [_run(cmd, args.study, folders / f"warm{i}", cache, cc, args, cpu)
            for i in range(2)]
    twice = [k for k, n in Counter((b["source"], b["level"]) for b in all_builds).items()
             if n > 1]
    levels = Counter(b["level"] for b in cold_builds)
    res = {
        "command": cmd, "cold_s": cold, "warm_s": min(warm), "warm_runs_s": warm,
        "ratio": cold / min(warm),
        "builds_in_cold_run": len(cold_builds),
        "gcc_seconds_in_cold_run": sum(b["seconds"] for b in cold_builds),
        "levels_in_cold_run": dict(levels),
        "slowest_builds": sorted(({k: b[k] for k in ("function", "level", "seconds")}
                                  for b in cold_builds), key=lambda b: -b["seconds"])[:6],
        "background_builds": len(later),
        "background_builds_done_during_cold_run": during - len(cold_builds),
        "background_gcc_seconds": sum(b["seconds"] for b in later),
        "background_levels": dict(Counter(b["level"] for b in later)),
        "background_wait_s": background,
        "libraries_built_twice": len(twice),
        "cold_vs_warm": _same_numbers(folders / "cold", folders / "warm0"),
    }
    first = {"cold_s": cold, "warm_s": min(warm), "ratio": cold / min(warm),
             "cold_cpu_s": cpu[0], "warm_cpu_s": min(cpu[1:]), "cpu_ratio": cpu[0] / min(cpu[1:]),
             "cold_load": load_cold, "warm_load": load_warm, "background_wait_s": background}
    res["rounds"] = [first, *_rounds(cmd, args, work, cache, cc)]
    ratios = [r["ratio"] for r in res["rounds"]]
    res["median_ratio"] = float(np.median(ratios))
    res["ratio_range"] = [min(ratios), max(ratios)]
    res["median_cpu_ratio"] = float(np.median([r["cpu_ratio"] for r in res["rounds"]]))
    return res


def _print(label: str, r: dict) -> None:
    same = r["cold_vs_warm"]
    warm = ", ".join(f"{w:.1f}" for w in r["warm_runs_s"])
    print(f"{label}: {r['command']}\n"
          f"  cold {r['cold_s']:.1f} s, warm {r['warm_s']:.1f} s (runs {warm}): ratio "
          f"{r['ratio']:.2f} (goal <= {GOAL})\n"
          f"  cold run: {r['builds_in_cold_run']} gcc builds waited for "
          f"{r['levels_in_cold_run']}, "
          f"{r['gcc_seconds_in_cold_run']:.1f} s of gcc wall in all; libraries built twice: "
          f"{r['libraries_built_twice']}\n"
          f"  slowest: " + ", ".join(f"{b['function']} {b['level']} {b['seconds']:.1f} s"
                                     for b in r["slowest_builds"][:4]) + "\n"
          f"  background: {r['background_builds']} optimized builds "
          f"{r['background_levels']} ({r['background_builds_done_during_cold_run']} done "
          f"during the cold run), {r['background_gcc_seconds']:.1f} s of gcc, waited "
          f"{r['background_wait_s']:.1f} s after it\n"
          f"  cold vs warm numbers: {same['runs']} runs, {same['runs_moved']} moved, "
          f"{same['trajectory_files_moved']} trajectory files moved")
    for i, row in enumerate(r["rounds"]):
        print(f"  round {i + 1}: cold {row['cold_s']:.1f} s ({row['cold_cpu_s']:.1f} s CPU, "
              f"load {row['cold_load']:.1f}), warm {row['warm_s']:.1f} s "
              f"({row['warm_cpu_s']:.1f} s CPU, load {row['warm_load']:.1f}): ratio "
              f"{row['ratio']:.2f}, CPU ratio {row['cpu_ratio']:.2f}")
    print(f"  median ratio {r['median_ratio']:.2f} (range {r['ratio_range'][0]:.2f}-"
          f"{r['ratio_range'][1]:.2f}), median CPU ratio {r['median_cpu_ratio']:.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--study", default="quick", help="a study file or shipped name")
    ap.add_argument("--runs", type=int, default=None, help="runs per cell (default: the study's)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=1, help="rounds of a cold and a warm run "
                    "(the first as described above; default 1)")
    ap.add_argument("--compare", metavar="NMPCBENCH", help="another installation's nmpcbench "
                    "command, measured the same way right after this one (e.g. main's)")
    add_output_args(ap, "bench_cold_start.json")
    args = ap.parse_args()
    if args.rounds < 1:
        ap.error("--rounds must be at least 1")
    here = shutil.which("nmpcbench", path=str(Path(sys.executable).parent)) or "nmpcbench"
    cmds = [("this checkout", here)] + ([("compared", args.compare)] if args.compare else [])
    load0 = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    out: dict = {"study": args.study, "runs": args.runs, "workers": args.workers,
                 "machine": platform.platform(), "cores": os.cpu_count(),
                 "load_at_start": load0, "results": {}}
    for label, cmd in cmds:
        with tempfile.TemporaryDirectory(prefix="bench_cold_start_") as tmp:
            out["results"][label] = r = measure(cmd, args, Path(tmp))
        _print(label, r)
    out["load_at_end"] = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"load average {out['load_at_start']:.1f} at the start, {out['load_at_end']:.1f} at "
          f"the end ({out['cores']} cores)")
    write_results(output_path(args), out)
    print(json.dumps({k: round(v["median_ratio"], 2) for k, v in out["results"].items()}))


if __name__ == "__main__":
    main()
