"""How many Newton iterations the collocation model needs (nmpcbench.core.collocation).

On every shipped plant and case, at the plant's sampling time (one element per step), for
Radau degree 1-3 and Gauss-Legendre degree 2: states and inputs along open-loop runs of the
plant's true model under random inputs in the bounds (held-out seeds 10000 and up, never a
study's), then for 0..MAX_ITER Newton iterations after the predictor:

- ``newton_err``: max over samples of |x_k - x*|_inf / |x*|_inf, with x* the end state of the
  exact solution of the same collocation equations (casadi rootfinder, tolerance 1e-14);
- ``residual``: max |G(Z_k)|_inf of the collocation equations (state units);

beside the discretization error of the collocation step itself, ``disc_err`` = max
|x* - x_cvodes|_inf / |x*|_inf (CVODES at 1e-12). Also the size of the step's expression
(``n_instructions`` of F) against rk4.

    python benchmarks/bench_collocation.py [--samples 20] [--out FILE | --record]
"""

from __future__ import annotations

import argparse

import casadi as ca
import numpy as np
from _results import add_output_args, output_path, write_results

from nmpcbench.core import collocation
from nmpcbench.plugins.registry import create_plant, names, plant_entry

CONFIGS = (("radau", 1), ("radau", 2), ("radau", 3), ("legendre", 2))
MAX_ITER = 5


def samples(plant, n: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """(x, u) along an open-loop run of the true model with uniform random inputs, stopped
    where the state leaves the plausible box."""
    rng = np.random.default_rng(seed)
    true = plant.discretize(None, plant.true_method, plant.true_substeps)
    x, out = plant.x0.copy(), []
    lo, hi = plant.u_min, plant.u_max
    lo, hi = np.where(np.isfinite(lo), lo, -1.0), np.where(np.isfinite(hi), hi, 1.0)
    for _ in range(n):
        u = rng.uniform(lo, hi)
        out.append((x.copy(), u))
        x = true.step(x, u)
        if not (np.all(np.isfinite(x)) and np.all(x >= plant.x_min) and np.all(x <= plant.x_max)):
            break
    return out


def measure(plant, scheme: str, degree: int, pts) -> dict:
    n, s, h = plant.n, plant.nu, plant.dt
    xs, us = ca.SX.sym("x", n), ca.SX.sym("u", s)
    iters = []
    for k in range(MAX_ITER + 1):
        Z, x_end = collocation.newton(plant.f, xs, us, h, degree, scheme, k)
        G, _ = collocation.equations(plant.f, xs, us, h, degree, scheme, Z)
        iters.append(ca.Function("it", [xs, us], [x_end, G]))
    Zm, xm, um = ca.MX.sym("Z", n * degree), ca.MX.sym("x", n), ca.MX.sym("u", s)
    G, x_end = collocation.equations(plant.f, xm, um, h, degree, scheme, Zm)
    rf = ca.rootfinder("rf", "newton", ca.Function("g", [Zm, ca.vertcat(xm, um)], [G]),
                       {"abstol": 1e-14, "max_iter": 200})
    end = ca.Function("end", [Zm, xm], [x_end])
    ode = ca.integrator("I", "cvodes", {"x": xs, "p": us, "ode": plant.f(xs, us)}, 0, h,
                        {"abstol": 1e-12, "reltol": 1e-12})
    err, res, disc = np.zeros(MAX_ITER + 1), np.zeros(MAX_ITER + 1), 0.0
    for x, u in pts:
        z0 = np.asarray(ca.Function("p", [xs, us], [collocation.predictor(
            plant.f, xs, us, h, degree, scheme)])(x, u)).ravel()
        exact = np.asarray(end(rf(z0, np.append(x, u)), x)).ravel()
        scale = max(np.abs(exact).max(), 1e-12)
        disc = max(disc, np.abs(exact - np.asarray(ode(x0=x, p=u)["xf"]).ravel()).max() / scale)
        for k, fn in enumerate(iters):
            xk, gk = (np.asarray(v).ravel() for v in fn(x, u))
            err[k] = max(err[k], np.abs(xk - exact).max() / scale)
            res[k] = max(res[k], np.abs(gk).max())
    F = plant.discretize(None, "collocation", 1, degree=degree, scheme=scheme).F
    return {"scheme": scheme, "degree": degree, "samples": len(pts), "disc_err": disc,
            "newton_err": err.tolist(), "residual": res.tolist(),
            "n_instructions": F.n_instructions(),
            "n_instructions_rk4": plant.discretize(None, "rk4", 1).F.n_instructions()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--samples", type=int, default=20, help="states per plant case")
    add_output_args(ap, "bench_collocation.json")
    args = ap.parse_args()
    rows = []
    for i, name in enumerate(sorted(names("plant"))):
        for j, case in enumerate(plant_entry(name).cases):
            plant = create_plant(name, case)
            pts = samples(plant, args.samples, 10000 + 100 * i + j)
            for scheme, degree in CONFIGS:
                r = {"plant": name, "case": case, "dt": plant.dt,
                     **measure(plant, scheme, degree, pts)}
                rows.append(r)
                print(f"{name:15s} {case:10s} {scheme:8s} d={degree} disc {r['disc_err']:.1e} "
                      "newton " + " ".join(f"{e:.0e}" for e in r["newton_err"])
                      + f"  instr {r['n_instructions']} (rk4 {r['n_instructions_rk4']})",
                      flush=True)
    worst = {k: max(r["newton_err"][k] / max(r["disc_err"], 1e-16) for r in rows)
             for k in range(MAX_ITER + 1)}
    print("worst newton_err / disc_err per iteration count:",
          {k: f"{v:.1e}" for k, v in worst.items()})
    write_results(output_path(args), {"configs": rows, "worst_ratio": worst,
                                      "newton_iter": collocation.NEWTON_ITER})


if __name__ == "__main__":
    main()
