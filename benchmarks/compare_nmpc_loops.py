"""NMPC closed loops of this checkout and of an earlier commit: are they bit-identical?

    python benchmarks/compare_nmpc_loops.py --before REF [--after REF] [--seeds 2]
        [--cases ...] [--settings default,screen-off,...] [--steps N] [--out PATH | --record]

For every case of ``bench_nmpc_cases.CASES`` (or ``--cases``), every setting of
:data:`SETTINGS` that applies to it, and seeds 10000.. (held out), runs the closed loop with
this checkout (or commit ``--after``, which leaves the checkout free to change while it runs)
and with commit ``REF`` (exported with ``git archive``, imported through
``PYTHONPATH`` in a subprocess, as ``bench_nmpc_step.py`` does) and compares the applied input
``u``, the estimate ``x_hat`` and the ``info`` dict of every step exactly (the bytes of the
float arrays, ``==`` of the info). Prints one line per case and setting (with the counts of
``source`` and ``screen`` over its steps: which paths it ran), and exits 1 where any step
differs; the JSON result (per case and setting: identical, steps, the digest of the trace,
the counts) goes to ``benchmarks/results/compare_nmpc_loops.json`` only with ``--record``. A
refactoring of the step's bookkeeping must pass this on every case.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import pickle
import subprocess
import sys
import tempfile
from collections import Counter
from pathlib import Path

import numpy as np
from _results import add_output_args, output_path, write_results
from bench_nmpc_cases import CASES
from bench_nmpc_step import FIRST_SEED, _export

#: label: (NMPC parameters, the cases it runs on: None for every case)
SETTINGS = {
    "default": ({}, None),
    "screen-off": ({"screening": "off"}, None),
    "ipopt": ({"solver": "ipopt"}, ("cstr-6.5", "bio-unst", "quad-2")),
    "fatrop": ({"solver": "fatrop"}, ("cstr-6.5", "bio-unst", "quad-2")),
    "rti": ({"solver": "rti"}, ("cstr-6.5", "bio-unst", "quad-2")),
    "cold": ({"warm_start": "none"}, ("cstr-6.5", "bio-unst", "quad-2")),
    "iter3-plan": ({"max_iter": 3, "fallback": "plan"}, ("cstr-6.5", "bio-unst", "quad-2")),
    "iter3-hold": ({"max_iter": 3, "fallback": "hold"}, ("cstr-6.5", "bio-unst", "quad-2")),
    "exact-retry": ({"retry": "exact-ipopt", "max_iter": 5},
                    ("cstr-6.5", "bio-unst", "quad-2")),
    "robust": ({"robust": {"parameters": {"alpha": [1.0, 1.05, 0.95]}}}, ("vdv",)),
}


def trace(case: str, setting: str, seeds: int, steps: int | None) -> list[tuple]:
    """(u, x_hat, info) of every step of ``seeds`` closed loops (this import's nmpcbench)."""
    from nmpcbench.core.simulate import controller_rng, make_problem, noise_realization
    from nmpcbench.plugins.registry import create_controller, create_plant

    plant_name, plant_case, estimator, params = CASES[case]
    plant = create_plant(plant_name, plant_case)
    problem = make_problem(plant)
    model = problem.model
    out = []
    ctrl = create_controller("nmpc", {**params, **SETTINGS[setting][0], "estimator": estimator})
    ctrl.build(problem)
    for seed in range(FIRST_SEED, FIRST_SEED + seeds):
        ctrl.reset(controller_rng(seed))
        W, V = noise_realization(plant, seed, problem.n_steps)
        x = plant.x0.copy()
        for k in range(problem.n_steps if steps is None else min(steps, problem.n_steps)):
            y = np.asarray(model.H(x, V[k])).ravel()
            st = ctrl.step(k, y)
            out.append((np.asarray(st.u, float).tobytes(), np.asarray(st.x_hat, float).tobytes(),
                        json.dumps(st.info, sort_keys=True, default=str)))
            x = np.asarray(model.F(x, st.u, W[k])).ravel()
    return out


def _child(pkg: Path | None, case: str, setting: str, seeds: int, steps: int | None,
           into: Path) -> list[tuple]:
    env = dict(os.environ)
    if pkg is not None:
        env["PYTHONPATH"] = str(pkg)
    path = into / f"{case}-{setting}-{pkg.parent.name if pkg else 'now'}.pkl"
    cmd = [sys.executable, __file__, "--child", f"{case}:{setting}", "--seeds", str(seeds),
           "--to", str(path)] + ([] if steps is None else ["--steps", str(steps)])
    subprocess.run(cmd, check=True, env=env)
    return pickle.loads(path.read_bytes())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", help="git commit to compare with (e.g. main)")
    ap.add_argument("--after", help="git commit to compare (default: this checkout)")
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--steps", type=int, default=None, help="steps per run (default: all)")
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--settings", default=",".join(SETTINGS))
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--to", type=Path, help=argparse.SUPPRESS)
    add_output_args(ap, "compare_nmpc_loops.json")
    args = ap.parse_args(argv)
    if args.child:
        case, setting = args.child.split(":")
        args.to.write_bytes(pickle.dumps(trace(case, setting, args.seeds, args.steps)))
        return 0
    if not args.before:
        ap.error("give --before REF")
    cases, settings = args.cases.split(","), args.settings.split(",")
    for names, known in ((cases, CASES), (settings, SETTINGS)):
        unknown = sorted(set(names) - set(known))
        if unknown:
            ap.error(f"unknown {', '.join(unknown)}; known: {', '.join(known)}")
    bad = 0
    result: dict = {"before": args.before, "after": args.after or "checkout",
                    "seeds": args.seeds, "first_seed": FIRST_SEED, "steps": args.steps,
                    "runs": []}
    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "before").mkdir()
        pkg = _export(args.before, Path(tmp) / "before")
        after = None
        if args.after:
            (Path(tmp) / "after").mkdir()
            after = _export(args.after, Path(tmp) / "after")
        for setting in settings:
            only = SETTINGS[setting][1]
            for case in cases:
                if only is not None and case not in only:
                    continue
                now = _child(after, case, setting, args.seeds, args.steps, Path(tmp))
                before = _child(pkg, case, setting, args.seeds, args.steps, Path(tmp))
                diff = [i for i, (a, b) in enumerate(zip(now, before, strict=False)) if a != b]
                same = not diff and len(now) == len(before)
                bad += not same
                digest = hashlib.sha256(pickle.dumps(now)).hexdigest()[:10]
                infos = [json.loads(s[2]) for s in now]
                seen = Counter(i["source"] for i in infos) + Counter(
                    f"screen={i['screen']}" for i in infos if "screen" in i)
                print(f"{setting:12s} {case:15s} steps {len(now):5d}  "
                      f"{'identical' if same else f'DIFFERS at step {diff[:1]}'}  "
                      f"{digest}  {dict(sorted(seen.items()))}", flush=True)
                result["runs"].append({"setting": setting, "case": case, "identical": same,
                                       "steps": len(now), "digest": digest,
                                       "first_difference": diff[0] if diff else None,
                                       "counts": dict(sorted(seen.items()))})
    print("all identical" if not bad else f"{bad} differ")
    result["identical"] = not bad
    result["command"] = "python benchmarks/compare_nmpc_loops.py " + " ".join(
        argv if argv is not None else sys.argv[1:])
    write_results(output_path(args), result)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
