"""The optimization level of the quick first build (``compute/libcache.py``): gcc's CPU seconds
and the speed of the code at each level, on the libraries a study compiles.

Usage: ``python benchmarks/bench_quick_build.py [--study quick] [--levels=-O0,-Og,-O1,-O2]
[--repeat 2] [--out PATH | --record]``

1. The study runs once (``--runs 1``, one worker) into an empty compile cache, with a compiler
   wrapper that keeps every generated C source and its flags (``NMPCBENCH_FINAL_BUILD=never``:
   no background builds).
2. Every kept source is compiled at each level (its own flags with the ``-O`` flag replaced);
   gcc's CPU seconds (user + system of the child, best of ``--repeat``) count, not its wall
   time, so a loaded machine stretches them little.
3. Each library's exported Functions are evaluated on seeded random inputs for about
   ``--eval-s`` CPU seconds each: CPU milliseconds per call, and whether the outputs equal
   those of the optimized level (the last of ``--levels``) bit for bit.

Prints per level the gcc CPU seconds of all sources (and of the largest) and the geometric
mean of the call times relative to the optimized level; writes JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np
from _results import add_output_args, output_path, write_results

from nmpcbench.compute.codegen import find_compiler

WRAPPER = """#!/bin/sh
# keeps each C source (a unique name) and its arguments, then compiles
for a in "$@"; do case "$a" in *.c)
  n=$(date +%s%N); cp "$a" {keep}/$n.c; echo "$n $*" >> {keep}/args.log;; esac; done
exec {compiler} "$@"
"""
EXPORT = re.compile(r"CASADI_SYMBOL_EXPORT int (\w+)\(const casadi_real\*\* arg")


def _cpu_children() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def _sources(study: str, work: Path) -> list[tuple[Path, list[str]]]:
    """The C sources the study compiles, with their flags (``-o`` and the source left out)."""
    compiler = find_compiler()
    if compiler is None:
        sys.exit("bench_quick_build: no C compiler found (gcc, cc, clang or $CC)")
    keep = work / "sources"
    keep.mkdir()
    cc = work / "cc"
    cc.write_text(WRAPPER.format(keep=keep, compiler=compiler))
    cc.chmod(0o755)
    here = Path(sys.executable).parent / "nmpcbench"
    env = dict(os.environ, NMPCBENCH_CACHE_DIR=str(work / "cache"), CC=str(cc),
               NMPCBENCH_FINAL_BUILD="never")
    env.pop("NMPCBENCH_CFLAGS", None)
    subprocess.run([str(here), "run", study, "--runs", "1", "--workers", "1", "--no-plots",
                    "--quiet", "--out", str(work / "out")], env=env, check=True,
                   capture_output=True)
    out, seen = [], set()
    for line in (keep / "args.log").read_text().splitlines():
        stamp, *args = line.split()
        src = keep / f"{stamp}.c"
        text = src.read_bytes()
        if text in seen:
            continue
        seen.add(text)
        flags, skip = [], False
        for a in args:
            if skip or a.endswith(".c"):
                skip = False
                continue
            if a == "-o":
                skip = True
                continue
            flags.append(a)
        out.append((src, flags))
    return out


def _compile(compiler: str, src: Path, flags: list[str], level: str, lib: Path,
             repeat: int) -> float:
    argv = [compiler, *(level if f.startswith("-O") else f for f in flags), str(src), "-o",
            str(lib)]
    best = float("inf")
    for _ in range(repeat):
        cpu0 = _cpu_children()
        subprocess.run(argv, check=True, capture_output=True)
        best = min(best, _cpu_children() - cpu0)
    return best


def _evaluate(lib: Path, names: list[str], eval_s: float) -> tuple[float, list[np.ndarray]]:
    """CPU ms per call (summed over the library's Functions) and the outputs."""
    total, outs = 0.0, []
    for name in names:
        fn = ca.external(name, str(lib))
        rng = np.random.default_rng(0)
        args = [ca.DM(fn.sparsity_in(i), 0.1 * rng.standard_normal(fn.nnz_in(i)))
                for i in range(fn.n_in())]
        res = fn.call(args)
        n, t0 = 0, time.process_time()
        while time.process_time() - t0 < eval_s:
            fn.call(args)
            n += 1
        total += (time.process_time() - t0) / n * 1e3
        outs += [np.asarray(r) for r in res]
    return total, outs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--study", default="quick", help="a study file or shipped name")
    ap.add_argument("--levels", default="-O0,-Og,-O1,-O2", help="optimization levels, comma "
                    "separated (--levels=-Og,-O2); the last is the reference of the call times")
    ap.add_argument("--repeat", type=int, default=2, help="compiles per source and level")
    ap.add_argument("--eval-s", type=float, default=0.3, help="CPU seconds per evaluation")
    add_output_args(ap, "bench_quick_build.json")
    args = ap.parse_args()
    args.levels = args.levels.split(",")
    compiler = find_compiler()
    load0 = os.getloadavg()[0]
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_quick_build_") as tmp:
        work = Path(tmp)
        for src, flags in _sources(args.study, work):
            names = EXPORT.findall(src.read_text())
            row = {"source": src.name, "name": re.sub(r"_[0-9a-f]{20}$", "", names[0]),
                   "bytes": src.stat().st_size, "flags": flags, "gcc_cpu_s": {}, "call_ms": {},
                   "identical": {}}
            outputs = {}
            for level in args.levels:
                lib = work / f"{src.stem}{level}.so"
                row["gcc_cpu_s"][level] = _compile(compiler, src, flags, level, lib,
                                                   args.repeat)
                row["call_ms"][level], outputs[level] = _evaluate(lib, names, args.eval_s)
            ref = outputs[args.levels[-1]]
            for level in args.levels:
                row["identical"][level] = all(
                    np.array_equal(a, b, equal_nan=True)
                    for a, b in zip(outputs[level], ref, strict=True))
            rows.append(row)
            print(f"  {row['name']:28s} {row['bytes'] / 1e3:6.1f} kB  gcc CPU s " + " ".join(
                f"{lv} {row['gcc_cpu_s'][lv]:5.2f}" for lv in args.levels) + "  call ms " +
                " ".join(f"{lv} {row['call_ms'][lv]:.3f}" for lv in args.levels), flush=True)
    ref = args.levels[-1]
    largest = max(rows, key=lambda r: r["bytes"])
    per_level = {}
    for level in args.levels:
        per_level[level] = {
            "gcc_cpu_s": sum(r["gcc_cpu_s"][level] for r in rows),
            "gcc_cpu_s_largest": largest["gcc_cpu_s"][level],
            "call_time_vs_ref_geomean": float(np.exp(np.mean(
                [np.log(r["call_ms"][level] / r["call_ms"][ref]) for r in rows]))),
            "identical_to_ref": all(r["identical"][level] for r in rows)}
        p = per_level[level]
        print(f"{level:4s} gcc {p['gcc_cpu_s']:6.2f} CPU s ({largest['name']}: "
              f"{p['gcc_cpu_s_largest']:.2f}), call time x{p['call_time_vs_ref_geomean']:.2f} "
              f"of {ref}, bit-identical to {ref}: {p['identical_to_ref']}")
    res = {"study": args.study, "compiler": compiler, "levels": args.levels, "reference": ref,
           "sources": len(rows), "per_level": per_level, "libraries": rows,
           "load_at_start": load0, "load_at_end": os.getloadavg()[0], "cores": os.cpu_count()}
    print(f"{len(rows)} distinct sources; load {load0:.1f} -> {res['load_at_end']:.1f} on "
          f"{res['cores']} cores")
    write_results(output_path(args), res)
    print(json.dumps({lv: round(p["gcc_cpu_s"], 2) for lv, p in per_level.items()}))


if __name__ == "__main__":
    main()
