"""Where a study's first run spends the CPU time the warm run does not: gcc, per source, and
the slower code of the quick builds.

Usage: ``python benchmarks/bench_cold_breakdown.py [--study quick] [--runs N] [--workers 2]
[--rounds 2] [--functions] [--out PATH | --record]``

Three kinds of run of ``nmpcbench run STUDY --no-plots --quiet --workers W``, each with
``NMPCBENCH_FINAL_BUILD=never`` (no background build, whose CPU a worker may or may not reap,
blurs the count), alternated for ``--rounds`` rounds so that a drifting load hits all alike:

- **cold**: an empty compile cache: the quick (``-Og``) builds are made;
- **warm, quick code**: the cache the first cold run filled (only quick builds);
- **warm**: a cache of the optimized builds (filled once with ``NMPCBENCH_FINAL_BUILD=now``).

CPU seconds of each run (the command, its workers and their gcc calls) split the cold run's
extra time into ``cold - warm_quick`` (the builds: gcc and what goes with it) and
``warm_quick - warm`` (the quick code running slower than the optimized one). Every gcc call
goes through a wrapper (``$CC``) that logs its CPU seconds (the shell's ``times``) and wall
seconds (the time the worker that asked for it waited) per source: the table of what each
generated source costs. With ``--functions``, the largest source's cost is split further by
CasADi Function (each body in turn replaced by ``return 0``, the others kept as global
functions so that gcc still compiles them; best of 3, so the parts sum only roughly).
Says the load. Writes JSON.
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _results import add_output_args, output_path, write_results

from nmpcbench.compute.codegen import find_compiler

WRAPPER = """#!/bin/sh
# logs each compile: CPU s (user + sys of gcc), wall s, exit code, a copy of the source, the
# arguments
src=-
t0=$(date +%s.%N)
for a in "$@"; do case "$a" in *.c)
  src="$NMPCBENCH_GCC_KEEP/$(date +%s%N)-$(basename "$a")"; cp "$a" "$src";; esac; done
{compiler} "$@"
rc=$?
t1=$(date +%s.%N)
times > "$NMPCBENCH_GCC_LOG.$$"  # in this shell: a subshell's times would not see gcc
cpu=$(tail -n 1 "$NMPCBENCH_GCC_LOG.$$")
rm -f "$NMPCBENCH_GCC_LOG.$$"
echo "$t0 $t1 $rc $cpu $src $*" >> "$NMPCBENCH_GCC_LOG"
exit $rc
"""
_TIMES = re.compile(r"(\d+)m([\d.]+)s")
_QUICK_FLAGS = ("-Og", "-fno-semantic-interposition", "-ffp-contract=off", "-fPIC", "-shared")


def _cpu_children() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def _load() -> float:
    return os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")


def _builds(log: Path) -> list[dict]:
    """The logged compiles (``--version`` queries left out)."""
    rows = []
    for line in log.read_text().splitlines() if log.exists() else []:
        t0, t1, rc, user, system, src, *args = line.split()
        if "--version" in args or src == "-":
            continue
        cpu = sum(int(m) * 60 + float(s) for m, s in (_TIMES.fullmatch(user).groups(),
                                                       _TIMES.fullmatch(system).groups()))
        rows.append({"function": Path(src).stem.split("-", 1)[-1], "source": src,
                     "level": next((a for a in args if a.startswith("-O")), "-O0"),
                     "kB": Path(src).stat().st_size / 1e3 if Path(src).exists() else None,
                     "cpu_s": cpu, "wall_s": float(t1) - float(t0), "rc": int(rc)})
    return rows


def _run(args, cache: Path, final: str, cc: Path, log: Path, out: Path) -> dict:
    """One ``nmpcbench run``: its wall and CPU seconds, load, and the gcc calls it made."""
    log.unlink(missing_ok=True)
    env = dict(os.environ, NMPCBENCH_CACHE_DIR=str(cache), CC=str(cc),
               NMPCBENCH_FINAL_BUILD=final, NMPCBENCH_GCC_LOG=str(log),
               NMPCBENCH_GCC_KEEP=str(log.parent / "sources"))
    env.pop("NMPCBENCH_CFLAGS", None)
    env.pop("NMPCBENCH_EVAL_PATH", None)
    here = Path(sys.executable).parent / "nmpcbench"
    argv = [str(here), "run", args.study, "--no-plots", "--quiet", "--workers",
            str(args.workers), "--out", str(out), "--overwrite"]
    if args.runs:
        argv += ["--runs", str(args.runs)]
    load, cpu0, t0 = _load(), _cpu_children(), time.perf_counter()
    res = subprocess.run(argv, env=env, capture_output=True, text=True)
    wall, cpu = time.perf_counter() - t0, _cpu_children() - cpu0
    if res.returncode != 0:
        sys.exit(f"bench_cold_breakdown: {' '.join(argv)} failed:\n{res.stderr[-2000:]}")
    builds = _builds(log)
    return {"wall_s": wall, "cpu_s": cpu, "load": load, "builds": builds,
            "gcc_cpu_s": sum(b["cpu_s"] for b in builds)}


def _function_costs(compiler: str, src: Path, repeat: int = 3) -> dict:
    """gcc CPU seconds of ``src`` at the quick flags and what each Function's body costs."""
    text = src.read_text().replace("static int casadi_f", "int casadi_f")
    work = Path(tempfile.mkdtemp(prefix="bench_cold_fn_"))

    def cost(body: str) -> float:
        c, lib = work / "x.c", work / "x.so"
        c.write_text(body)
        best = float("inf")
        for _ in range(repeat):
            cpu0 = _cpu_children()
            subprocess.run([compiler, *_QUICK_FLAGS, str(c), "-o", str(lib)], check=True,
                           capture_output=True)
            best = min(best, _cpu_children() - cpu0)
        return best

    full = cost(text)
    parts = re.split(r"(?m)^(?=/\* \w+:\()", text)
    rows = []
    for i, part in enumerate(parts):
        name = re.match(r"/\* (\w+):", part)
        lines = part.split("\n")
        if name is None or len(lines) < 3 or not lines[1].endswith("{") or "}" not in lines:
            continue
        end = lines.index("}", 2)
        stub = "\n".join([lines[0], lines[1], "  return 0;", "}", *lines[end + 1:]])
        saved = full - cost("".join(parts[:i]) + stub + "".join(parts[i + 1:]))
        rows.append({"function": name.group(1), "kB": len(part) / 1e3, "cpu_s": saved})
    shutil.rmtree(work, ignore_errors=True)
    rows.sort(key=lambda r: -r["cpu_s"])
    return {"source_kB": len(text) / 1e3, "cpu_s": full, "functions": rows}


def _per_source(builds: list[dict]) -> list[dict]:
    """The builds, costliest first, without the temporary copy's path."""
    return sorted(({k: v for k, v in b.items() if k != "source"} for b in builds),
                  key=lambda b: -b["cpu_s"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--study", default="quick", help="a study file or shipped name")
    ap.add_argument("--runs", type=int, default=None, help="runs per cell (default: the study's)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=2, help="rounds of cold, warm-quick, warm")
    ap.add_argument("--functions", action="store_true",
                    help="split the largest source's gcc time by CasADi Function")
    add_output_args(ap, "bench_cold_breakdown.json")
    args = ap.parse_args()
    compiler = find_compiler()
    if compiler is None:
        sys.exit("bench_cold_breakdown: no C compiler found (gcc, cc, clang or $CC)")
    load0 = _load()
    runs: dict[str, list[dict]] = {"cold": [], "warm_quick": [], "warm": []}
    with tempfile.TemporaryDirectory(prefix="bench_cold_breakdown_") as tmp:
        work = Path(tmp)
        cc, log = work / "cc", work / "gcc.log"
        (work / "sources").mkdir()
        cc.write_text(WRAPPER.format(compiler=compiler))
        cc.chmod(0o755)
        quick, optimized = work / "cache-quick", work / "cache-optimized"
        fill = _run(args, optimized, "now", cc, log, work / "out")
        print(f"optimized cache filled: {len(fill['builds'])} builds, gcc {fill['gcc_cpu_s']:.2f}"
              " CPU s", flush=True)
        for r in range(args.rounds):
            order = ["cold", "warm_quick", "warm"] if r % 2 == 0 else ["warm", "warm_quick",
                                                                       "cold"]
            for kind in order:
                if kind == "cold":
                    cache = work / "cache-cold"
                    shutil.rmtree(cache, ignore_errors=True)
                    res = _run(args, cache, "never", cc, log, work / "out")
                    if not quick.exists():  # the first cold run's cache: the quick builds
                        cache.rename(quick)
                else:
                    res = _run(args, quick if kind == "warm_quick" else optimized, "never",
                               cc, log, work / "out")
                runs[kind].append(res)
                print(f"  round {r + 1} {kind:10s} wall {res['wall_s']:6.2f} s  CPU "
                      f"{res['cpu_s']:6.2f} s  gcc {res['gcc_cpu_s']:5.2f} CPU s  load "
                      f"{res['load']:.1f}", flush=True)
        functions = None
        if args.functions:
            largest = max(runs["cold"][0]["builds"], key=lambda b: b["kB"] or 0)
            functions = _function_costs(compiler, Path(largest["source"]))
            functions["name"] = largest["function"]
    med = {k: statistics.median(r["cpu_s"] for r in v) for k, v in runs.items()}
    med_wall = {k: statistics.median(r["wall_s"] for r in v) for k, v in runs.items()}
    cold_builds = runs["cold"][0]["builds"]
    gcc = statistics.median(r["gcc_cpu_s"] for r in runs["cold"])
    extra = med["cold"] - med["warm"]
    print(f"\nper source, first cold run ({len(cold_builds)} builds; wall = the worker's wait):")
    for b in _per_source(cold_builds):
        print(f"  {b['function']:28s} {b['kB'] or 0:6.1f} kB {b['level']:4s} gcc "
              f"{b['cpu_s']:5.2f} CPU s {b['wall_s']:5.2f} wall s")
    fused = sum(b["cpu_s"] for b in cold_builds if b["function"].startswith("cacc_fused"))
    total = sum(b["cpu_s"] for b in cold_builds)
    print(f"  all {total:.2f} CPU s ({fused / total:.0%} in cacc_fused_*), workers waited "
          f"{sum(b['wall_s'] for b in cold_builds):.2f} s")
    print(f"\nmedian CPU s: cold {med['cold']:.2f}, warm on quick code {med['warm_quick']:.2f},"
          f" warm {med['warm']:.2f}; CPU ratio cold/warm {med['cold'] / med['warm']:.2f} "
          f"(wall {med_wall['cold'] / med_wall['warm']:.2f})")
    print(f"cold - warm = {extra:.2f} CPU s: builds (cold - warm_quick) "
          f"{med['cold'] - med['warm_quick']:.2f} (gcc itself {gcc:.2f}), slower quick code "
          f"(warm_quick - warm) {med['warm_quick'] - med['warm']:.2f}")
    if functions:
        print(f"\nlargest source {functions['name']}, {functions['source_kB']:.1f} kB, "
              f"{functions['cpu_s']:.2f} CPU s at the quick flags; what each Function's body "
              "costs:")
        for f in functions["functions"][:12]:
            print(f"  {f['function']:28s} {f['kB']:6.1f} kB {f['cpu_s']:6.3f} CPU s")
    res = {"study": args.study, "runs": args.runs, "workers": args.workers,
           "rounds": args.rounds, "compiler": compiler, "cores": os.cpu_count(),
           "load_at_start": load0, "load_at_end": _load(),
           "median_cpu_s": med, "median_wall_s": med_wall,
           "cpu_ratio": med["cold"] / med["warm"], "wall_ratio": med_wall["cold"] /
           med_wall["warm"], "extra_cpu_s": extra,
           "extra_builds_cpu_s": med["cold"] - med["warm_quick"],
           "extra_quick_code_cpu_s": med["warm_quick"] - med["warm"],
           "gcc_cpu_s_cold": gcc, "fused_share_of_gcc": fused / total,
           "sources": _per_source(cold_builds), "largest_source_functions": functions,
           "runs_detail": {k: [{kk: vv for kk, vv in r.items() if kk != "builds"} for r in v]
                           for k, v in runs.items()}}
    write_results(output_path(args), res)
    print(f"load {load0:.1f} -> {res['load_at_end']:.1f} on {res['cores']} cores")


if __name__ == "__main__":
    main()
