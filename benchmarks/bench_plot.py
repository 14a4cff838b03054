"""Wall time of ``nmpcbench plot DIR`` on a recorded results folder (goal: Table 5 <= 30 s).

Usage: ``python benchmarks/bench_plot.py RESULTS_DIR [--compare NMPCBENCH] [--repeat 2]
[--out PATH | --record]``

Make the folder with ``nmpcbench run studies/paper_table5.toml --runs 10 --workers 2 --out
/tmp/t5 --no-plots``. Each measured command plots a fresh copy of the folder (no figures in
it): this checkout's ``nmpcbench plot DIR`` (the default figures) and ``nmpcbench plot DIR
--all-trajectories`` (every figure), and with ``--compare`` another installation's ``nmpcbench
plot DIR`` (e.g. main's), interleaved round by round so that load on a shared machine hits all
alike; the fastest of ``--repeat`` rounds counts. Prints the times, the figure counts and the
ratios; writes JSON. The time includes the summary and the study page the command writes; the
CPU seconds (the command and its workers) over the cores bound the wall time on an idle
machine from below, the load of a shared one aside.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _results import add_output_args, output_path, write_results

GOAL_S = 30.0


def _cpu_children() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def _plot(argv: list[str], folder: Path, work: Path) -> tuple[float, float, int]:
    """Wall and CPU seconds (the command and its worker processes) of one plot, and the
    number of PNG figures it wrote."""
    copy = work / "folder"
    shutil.rmtree(copy, ignore_errors=True)
    shutil.copytree(folder, copy, ignore=shutil.ignore_patterns("figures", "index.html"))
    cpu0, t0 = _cpu_children(), time.perf_counter()
    subprocess.run([*argv[:2], str(copy), *argv[2:]], check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    return wall, _cpu_children() - cpu0, len(list((copy / "figures").rglob("*.png")))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dir", type=Path, help="a recorded results folder (study.json, runs/)")
    ap.add_argument("--compare", metavar="NMPCBENCH", help="another installation's nmpcbench")
    ap.add_argument("--repeat", type=int, default=2)
    add_output_args(ap, "bench_plot.json")
    args = ap.parse_args()
    if not (args.dir / "study.json").is_file():
        sys.exit(f"bench_plot: {args.dir} is not a results folder (no study.json)")
    here = shutil.which("nmpcbench", path=str(Path(sys.executable).parent)) or "nmpcbench"
    cases = {"default": [here, "plot"], "all": [here, "plot", "--all-trajectories"]}
    if args.compare:
        cases["compared"] = [args.compare, "plot"]
    times: dict[str, list[float]] = {k: [] for k in cases}
    cpu: dict[str, list[float]] = {k: [] for k in cases}
    figures: dict[str, int] = {}
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="bench_plot_") as tmp:
        for i in range(args.repeat):
            for name in list(cases) if i % 2 == 0 else list(cases)[::-1]:
                wall, used, n = _plot(cases[name], args.dir, Path(tmp))
                times[name].append(wall)
                cpu[name].append(used)
                figures[name] = n
                print(f"  round {i + 1}: {name:9s} {wall:6.1f} s wall, {used:6.1f} s CPU, {n} "
                      "PNG figures", flush=True)
    best = {k: min(v) for k, v in times.items()}
    res = {"dir": str(args.dir), "commands": {k: " ".join(v) for k, v in cases.items()},
           "seconds": times, "cpu_seconds": cpu, "best_s": best, "figures": figures,
           "goal_s": GOAL_S,
           "load_at_start": load0, "load_at_end": os.getloadavg()[0], "cores": os.cpu_count()}
    for k in best:
        print(f"{k:9s} best {best[k]:6.1f} s wall, {min(cpu[k]):6.1f} s CPU ({figures[k]} "
              "figures)")
    if "compared" in best:
        res["speedup_default_vs_compared"] = best["compared"] / best["default"]
        print(f"default vs compared: {res['speedup_default_vs_compared']:.1f}x faster")
    print(f"goal: default <= {GOAL_S:.0f} s -> {'met' if best['default'] <= GOAL_S else 'missed'}"
          f" (load {res['load_at_start']:.1f} -> {res['load_at_end']:.1f} on "
          f"{res['cores']} cores)")
    write_results(output_path(args), res)
    print(json.dumps({k: round(v, 1) for k, v in best.items()}))


if __name__ == "__main__":
    main()
