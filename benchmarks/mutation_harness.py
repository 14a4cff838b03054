"""Real code mutations must fail the regression check (exact tier).

Usage: ``python benchmarks/mutation_harness.py [--runs N] [--only NAME ...] [--workers W]
[--baseline FILE] [--record]``.

Each mutation changes one line of the source (controllers, estimators, plants, metrics, the
simulator). For each, the source tree is staged into a temporary folder in the layout of the
install (``nmpcbench/`` with ``plants/`` and ``controllers/`` inside it, as the
``package-dir`` of ``pyproject.toml`` maps them), the line is patched there, and the quick
study runs in a fresh interpreter whose ``PYTHONPATH`` puts the staged tree first (ahead of
the editable install's finder, which Python consults last; the installed entry points name
modules, so they resolve into the staged tree) and whose working directory is the temporary
folder. The records' source hash (another than the unmutated staged copy's) proves that the
patched tree ran. The run is then checked against the baseline
(``studies/baselines/quick.toml``) in the exact tier: every mutation must move at least one
run. First an unmutated staged copy (``none``) must reproduce every run: the harness itself
moves nothing.

``--runs N`` runs the first N seeds only (the exact tier then compares those runs; default:
the study's 20). Prints mutation -> runs moved, changes, first rows (and, with every run, how
many band rows fail: what the bands alone would say); with ``--record`` writes
``benchmarks/results/mutation_harness.json``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
QUICK = ROOT / "studies" / "quick.toml"
BASELINE = ROOT / "studies" / "baselines" / "quick.toml"

def _layout() -> dict[str, str]:
    """Source folder -> staged package folder, from ``pyproject.toml``'s ``package-dir`` (e.g.
    ``plants`` -> ``nmpcbench/plants``), outer packages first."""
    dirs = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"][
        "package-dir"]
    return {src: pkg.replace(".", "/") for pkg, src in sorted(dirs.items(),
                                                              key=lambda kv: kv[0].count("."))}


LAYOUT = _layout()


@dataclass(frozen=True)
class Mutation:
    name: str
    area: str
    file: str  # relative to the repository root
    old: str  # must occur exactly once in the file
    new: str


MUTATIONS = (
    Mutation("cacc_sigma_v_cstr_halved", "controller", "controllers/data/parameters.csv",
             "cstr,10,5,1,0.1,10,0.01,20,10,", "cstr,10,5,1,0.1,10,0.005,20,10,"),
    Mutation("cacc_kernel_std_halved", "controller", "controllers/cacc/fused_graph.py",
             "sampled = Z * ca.repmat(sigma, 1, N)", "sampled = Z * ca.repmat(0.5 * sigma, 1, N)"),
    Mutation("mppi_temperature_doubled", "controller", "controllers/mppi.py",
             "temperature: float = 0.1", "temperature: float = 0.2"),
    Mutation("pid_derivative_sign", "controller", "controllers/pid.py",
             "+ used + self.kd * self.d_state", "+ used - self.kd * self.d_state"),
    Mutation("pfmpc_particles_minus_one", "controller", "controllers/pfmpc.py",
             "particles: int = 200", "particles: int = 199"),
    Mutation("ekf_q_times_10", "estimator", "controllers/estimators/ekf.py",
             "Sw = plant.process_noise.cov * c.q_scale",
             "Sw = plant.process_noise.cov * c.q_scale * 10"),
    Mutation("ekf_r_halved", "estimator", "controllers/estimators/ekf.py",
             "R = model.R * c.r_scale", "R = model.R * c.r_scale * 0.5"),
    Mutation("cstr_k0_plus_1pct", "plant", "plants/cstr.py",
             "k0: float = 7.2e10", "k0: float = 7.272e10"),
    Mutation("cart_spring_K0_plus_1pct", "plant", "plants/cart_spring.py",
             "K0: float = 0.33", "K0: float = 0.3333"),
    Mutation("itae_weighted_by_t_plus_dt", "metrics", "nmpcbench/core/metrics.py",
             '"ITAE": float(np.sum(t * ab) * scale)',
             '"ITAE": float(np.sum((t + (t[1] - t[0])) * ab) * scale)'),
    Mutation("effort_drops_last_step", "metrics", "nmpcbench/core/metrics.py",
             "return float(np.sum(np.asarray(u) ** 2) *",
             "return float(np.sum(np.asarray(u)[:-1] ** 2) *"),
    Mutation("simulator_measurement_noise_plus_1pct", "simulator", "nmpcbench/core/simulate.py",
             "h_v[:] = V[k]", "h_v[:] = 1.01 * V[k]"),
    Mutation("simulator_noise_stream_shifted", "simulator", "nmpcbench/core/simulate.py",
             "spawn_key=(0, i)))", "spawn_key=(0, i + 2)))"),
)


def stage(tmp: Path, mutation: Mutation | None) -> Path:
    """The source tree staged under ``tmp/pkg`` in the installed layout, ``mutation``
    applied; returns the folder to put on ``PYTHONPATH``."""
    pkg = tmp / "pkg"
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.so", "*.egg-info")
    for src, dst in LAYOUT.items():
        shutil.copytree(ROOT / src, pkg / dst, ignore=ignore, dirs_exist_ok=True)
    if mutation is not None:
        src = mutation.file.split("/", 1)
        target = pkg / LAYOUT[src[0]] / src[1]
        text = target.read_text()
        if text.count(mutation.old) != 1:
            raise SystemExit(f"mutation {mutation.name}: {mutation.old!r} occurs "
                             f"{text.count(mutation.old)} times in {mutation.file} (must be "
                             "once): update the mutation")
        target.write_text(text.replace(mutation.old, mutation.new))
    return pkg


def run_staged(tmp: Path, pkg: Path, runs: int | None, workers: int) -> Path:
    out = tmp / "out"
    args = ["run", str(QUICK), "--out", str(out), "--no-plots", "--quiet", "--workers",
            str(workers)] + (["--runs", str(runs)] if runs else [])
    env = {**os.environ, "PYTHONPATH": str(pkg)}
    code = f"import sys; from nmpcbench.cli import main; sys.exit(main({args!r}))"
    res = subprocess.run([sys.executable, "-c", code], cwd=tmp, env=env, capture_output=True,
                         text=True)
    if res.returncode != 0:
        raise RuntimeError(f"the staged run failed ({res.returncode}): {res.stderr[-2000:]}")
    return out


def check_exact(out: Path, baseline_file: Path, subset: bool) -> dict:
    from nmpcbench.study import baseline
    from nmpcbench.study import baseline_runs as tiers
    from nmpcbench.study.summary import summarize_dir

    base = baseline.load(baseline_file)
    _, records, summary = summarize_dir(out)
    tier, why = baseline.select_tier(tiers.path_of(records), base)
    if tier != "exact":
        raise RuntimeError(f"the staged run is not on the baseline's path: {why}")
    hashes = {r["provenance"]["source_hash"] for r in records}
    moved = tiers.exact(tiers.run_values(records), base.runs_recorded, base.exact_tolerance,
                        subset=subset)
    runs = sorted({(m.comparison, m.controller, m.seed) for m in moved})
    # what the bands alone (the statistical tier's first half) say; not with a subset of runs
    bands = None if subset else len(baseline.check(summary, base)[0])
    return {"runs": len(records), "runs_moved": len(runs), "changes": len(moved),
            "band_failures": bands,
            "cells_moved": sorted({f"{c} / {k}" for c, k, _ in runs}),
            "first": [str(m) for m in moved[:5]], "source_hash": sorted(hashes)}


def _write(args: argparse.Namespace, argv: list[str] | None, results: list[dict],
           complete: bool) -> None:
    sys.path.insert(0, str(Path(__file__).parent))
    from _results import output_path, write_results

    words = argv if argv is not None else sys.argv[1:]
    write_results(output_path(args),
                  {"command": " ".join(["python", "benchmarks/mutation_harness.py", *words]),
                   "baseline": str(args.baseline), "runs": args.runs, "complete": complete,
                   "mutations": results})


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, help="first N seeds only (default: the study's)")
    ap.add_argument("--only", nargs="+", metavar="NAME", help="these mutations only")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--baseline", type=Path, default=BASELINE)
    sys.path.insert(0, str(Path(__file__).parent))
    from _results import add_output_args

    add_output_args(ap, "mutation_harness.json")
    args = ap.parse_args(argv)
    for flag, v in (("--runs", args.runs), ("--workers", args.workers)):
        if v is not None and v < 1:
            print(f"{flag} {v}: give 1 or more", file=sys.stderr)
            return 2
    if not args.baseline.is_file():
        print(f"--baseline {args.baseline}: no such file; record it with `nmpcbench baseline "
              "studies/quick.toml --out FILE`", file=sys.stderr)
        return 2
    names = {m.name for m in MUTATIONS}
    unknown = sorted(set(args.only or ()) - names)
    if unknown:
        print(f"--only {unknown}: not a mutation; give some of {sorted(names)}", file=sys.stderr)
        return 2
    chosen = [m for m in MUTATIONS if not args.only or m.name in args.only]
    results, ok, unmutated = [], True, None
    for m in [None, *chosen]:
        t0 = time.perf_counter()
        with tempfile.TemporaryDirectory(prefix="nmpcbench-mutation-") as tmp:
            pkg = stage(Path(tmp), m)
            res = check_exact(run_staged(Path(tmp), pkg, args.runs, args.workers),
                              args.baseline, subset=bool(args.runs))
        name = "none" if m is None else m.name
        res.update(name=name, area="-" if m is None else m.area,
                   file="" if m is None else m.file, old="" if m is None else m.old,
                   new="" if m is None else m.new, seconds=round(time.perf_counter() - t0, 1))
        # the records' source hash proves that the staged (and patched) tree ran
        if m is None:
            unmutated = res["source_hash"]
            good = res["runs_moved"] == 0 and len(unmutated) == 1
        else:
            good = res["runs_moved"] > 0 and res["source_hash"] != unmutated
        res["caught" if m else "reproduced"] = good
        ok &= good
        results.append(res)
        flag = "ok" if good else "FAILED"
        bands = "" if res["band_failures"] is None else f"; bands alone: {res['band_failures']} " \
            "rows fail"
        print(f"{name:40s} {res['area']:10s} {res['runs_moved']:4d} of {res['runs']} runs "
              f"moved, {res['changes']:5d} changes, {len(res['cells_moved'])} cells  {flag}"
              f"  ({res['seconds']} s){bands}", flush=True)
        for line in res["first"][:3]:
            print(f"    {line}", flush=True)
        if True:  # after every mutation (a run cut short keeps what it measured); the
            # committed benchmarks/results only with --record
            _write(args, argv, results, complete=m is chosen[-1])
    caught = sum(r.get("caught", False) for r in results[1:])
    print(f"\n{caught} of {len(chosen)} mutations failed the exact check; the unmutated copy "
          f"{'reproduced every run' if results[0]['reproduced'] else 'DID NOT reproduce'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
