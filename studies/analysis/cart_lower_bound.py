"""The smallest criteria any controller can reach on the cart and spring (Table 5 rows 7-12).

    python studies/analysis/cart_lower_bound.py          # the table and the proof, JSON (~20 min)
    python studies/analysis/cart_lower_bound.py --proof  # the proof only (seconds), JSON updated

Noise-free, with full knowledge of the state, the best input sequence for each criterion is an
optimal-control problem: minimize the criterion of x1 (the regulated position) over the inputs
u_0..u_{K-1} with |u| <= u_max, from the paper's x(0) = (2 m, 1.7 m/s). Any controller facing
noise and estimating x1 from the velocity does worse, so these are lower bounds of what Table 5
can report for the same plant, sampling time and convention.

Setups (rows):
- ``euler 0.4 s``: the paper's discretization (Euler-Maruyama at dt = 0.4 s, our plant module),
  criteria at the samples k = 0..K in the ``sum`` convention (Table 5's) and the ``integral``
  one (the sums times dt);
- ``exact``: the continuous plant integrated finely (RK4, 40 substeps per 0.4 s) with the
  criteria as integrals over continuous time (accumulated as quadrature states of the same
  integration): what a continuous-time study would report;
- both with the paper's bound (|u| <= 4.5 N, ours) and with a much larger one (30 N), to see
  which setup could produce the paper's numbers at all.

Every criterion is minimized on its own (IPOPT from several starts; the best kept); the row
also gives the other criteria at the ISE-optimal input. Durations 6 s and 16 s (the two cases).
A ``mean`` convention (each sum divided by its K + 1 samples, a time average) has the same
optimum as ``sum``; its rows are the sum rows divided.

Ratios: ITSE/ISE and ITAE/IAE are the error's weighted mean time, the same in the sum, mean
and integral conventions of one time grid (each scales numerator and denominator alike). Their
smallest value over all inputs with |u| <= u_max (Dinkelbach's iteration: c <- ITSE(u)/ISE(u),
u <- argmin ITSE - c ISE, from several starts) bounds what any setup with that bound and
discretization can report, whatever it divides by. They are computed for 6 s: a 16 s run adds
samples at t >= 6 s, each with its own ratio t above any 6 s value, so its minimum is at least
the 6 s one.

Why the Euler ``sum`` bounds are global, not local optima of IPOPT (``proof``):
- *Input-independent part.* With explicit Euler, x1(1) = x1(0) + dt x2(0) = 2 + 0.4 * 1.7 =
  2.68 m whatever u_0, so the samples k = 0, 1 alone give ISE >= 2^2 + 2.68^2 = 11.18 (IAE >=
  4.68) for any input and any force bound.
- *Monotone envelope.* One Euler step is x1+ = x1 + dt x2, x2+ = a x2 + (dt/M)(g(x1) + u) with
  a = 1 - dt hd/M = 0.56 >= 0 and g(x1) = -K0 exp(-x1) x1, whose slope K0 exp(-x1)(x1 - 1) is
  >= 0 for x1 >= 1. So where x1 >= 1 the step is order-preserving in (x1, x2) and increasing in u.
  Let l(k) be the trajectory under u = -u_max at every step. If x(k) >= l(k) componentwise and
  l1(k) >= 1 (hence x1(k) >= 1 too), then x(k+1) >= l(k+1). By induction from x(0) = l(0), every
  admissible input gives x(k) >= l(k) up to one step past the last k of the unbroken run with
  l1 >= 1. Where also l1(k) >= 0, e_k = x1(k) >= l1(k) >= 0, so each criterion is bounded below
  by its sum over those samples of l1 (ISE: l1^2, ITSE: t l1^2, ...), for every input sequence.
  At 4.5 N this bound (samples 0-4) equals IPOPT's optimum to 4 digits: that optimum is global.
  At 30 N the envelope leaves x1 >= 1 after k = 1 and the bound is the input-independent 11.18,
  which IPOPT's optimum also equals.
  The script checks each premise numerically (a >= 0, g' >= 0 on [1, 4], and 20000 random input
  sequences that never fall below the envelope). The continuous ``exact`` setup has no such
  argument; its rows remain IPOPT's best over several starts.
"""

from __future__ import annotations

import json
from pathlib import Path

import casadi as ca
import numpy as np

import nmpcbench as nb

OUT = Path(__file__).resolve().parents[1] / "recorded" / "cart_lower_bound.json"
CRITERIA = ("ISE", "IAE", "ITSE", "ITAE")
PAPER = {  # Table 5, CACC and PID rows (sum convention: m^2, m, s m^2, s m)
    6: {"CACC": (2.8231, 2.071, 1.1435, 1.7240), "PID": (3.1694, 2.2786, 1.2268, 1.9352)},
    16: {"CACC": (1.8930, 1.6970, 0.7648, 1.4347), "PID": (2.9530, 3.5057, 3.2760, 8.8451)},
}


def _criteria_expr(x1: ca.MX, t: np.ndarray, weights: np.ndarray) -> dict[str, ca.MX]:
    """ISE, IAE, ITSE, ITAE of the samples x1 at times t with quadrature weights."""
    sq, ab = x1**2, ca.sqrt(x1**2 + 1e-12)  # smooth |x| for the optimizer
    return {"ISE": ca.dot(weights, sq), "IAE": ca.dot(weights, ab),
            "ITSE": ca.dot(weights * t, sq), "ITAE": ca.dot(weights * t, ab)}


def _trajectory(f: ca.Function, x0: np.ndarray, U: ca.MX, dt: float, setup: str
                ) -> tuple[ca.MX, np.ndarray, np.ndarray] | dict[str, ca.MX]:
    """``euler``: x1 at the samples, their times and unit weights. ``exact``: the four
    criteria as integrals, accumulated as quadrature states of the RK4-integrated plant."""
    K = U.numel()
    if setup == "euler":
        x = ca.MX(x0)
        xs = [x[0]]
        for k in range(K):
            x = x + dt * f(x, U[k])
            xs.append(x[0])
        return ca.vertcat(*xs), dt * np.arange(K + 1), np.ones(K + 1)
    z, uu, tau = ca.SX.sym("z", 6), ca.SX.sym("u"), ca.SX.sym("t")
    x1 = z[0]
    ab = ca.sqrt(x1**2 + 1e-12)
    dz = ca.vertcat(f(z[:2], uu), x1**2, ab, tau * x1**2, tau * ab)
    g = ca.Function("g", [z, uu, tau], [dz])
    sub = 40  # RK4 substeps per sample interval
    h = dt / sub
    zk, tk = ca.SX.sym("zk", 6), ca.SX.sym("tk")
    zz = zk
    for j in range(sub):
        tj = tk + j * h
        k1 = g(zz, uu, tj)
        k2 = g(zz + h / 2 * k1, uu, tj + h / 2)
        k3 = g(zz + h / 2 * k2, uu, tj + h / 2)
        k4 = g(zz + h * k3, uu, tj + h)
        zz = zz + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    step = ca.Function("step", [zk, uu, tk], [zz])
    z = ca.MX(np.concatenate([x0, np.zeros(4)]))
    for k in range(K):
        z = step(z, U[k], k * dt)
    return dict(zip(CRITERIA, (z[2], z[3], z[4], z[5]), strict=True))


def bounds(duration: float, setup: str, u_max: float, convention: str) -> dict:
    if setup == "euler" and convention == "integral":  # the same problem, every term times dt
        row = bounds(duration, setup, u_max, "sum")
        dt = 0.4
        return {**row, "convention": "integral", **{c: row[c] * dt for c in CRITERIA},
                "at_ISE_optimum": {c: v * dt for c, v in row["at_ISE_optimum"].items()}}
    plant = nb.create_plant("cart_spring", "6s", force_max=max(u_max, 4.5),
                            u_min=[-u_max], u_max=[u_max])
    dt, K = plant.dt, int(round(duration / plant.dt))
    x, u = ca.MX.sym("x", 2), ca.MX.sym("u", 1)
    f = ca.Function("f", [x, u], [plant.f(x, u)])
    U = ca.MX.sym("U", K)
    traj = _trajectory(f, plant.x0, U, dt, setup)
    if isinstance(traj, dict):
        crit = traj
    else:
        x1, t, w = traj
        crit = _criteria_expr(x1, t, w * dt if convention == "integral" else w)
    value = ca.Function("crit", [U], [ca.vertcat(*(crit[c] for c in CRITERIA))])
    row: dict = {"setup": setup, "duration_s": duration, "u_max_N": u_max,
                 "convention": convention}
    rng = np.random.default_rng(0)
    ise_opt = None  # the ISE optimum starts the other criteria's searches too (|e| is not
    for c in CRITERIA:  # smooth, and from constant starts IPOPT can stall in a poor optimum)
        solver = ca.nlpsol("lb", "ipopt", {"x": U, "f": crit[c]},
                           {"ipopt": {"print_level": 0, "sb": "yes", "max_iter": 3000,
                                      "tol": 1e-10}, "print_time": False, "expand": True})
        best = None
        starts = [np.full(K, plant.u0[0])] + [rng.uniform(-u_max, u_max, K) for _ in range(2)]
        for start in starts + ([ise_opt] if ise_opt is not None else []):
            sol = solver(x0=start, lbx=-u_max, ubx=u_max)
            val = float(sol["f"])
            if best is None or val < best[0]:
                best = (val, np.asarray(sol["x"]).ravel())
        row[c] = best[0]
        if c == "ISE":
            ise_opt = best[1]
            at = np.asarray(value(best[1])).ravel()
            row["at_ISE_optimum"] = dict(zip(CRITERIA, at.tolist(), strict=True))
            row["u_ISE_optimal"] = best[1].tolist()
    return row


def ratio_bound(duration: float, setup: str, u_max: float, num: str, den: str) -> dict:
    """The smallest num/den (e.g. ITSE/ISE) over all inputs |u| <= u_max (module docstring)."""
    plant = nb.create_plant("cart_spring", "6s", force_max=max(u_max, 4.5),
                            u_min=[-u_max], u_max=[u_max])
    dt, K = plant.dt, int(round(duration / plant.dt))
    x, u = ca.MX.sym("x", 2), ca.MX.sym("u", 1)
    f = ca.Function("f", [x, u], [plant.f(x, u)])
    U, c = ca.MX.sym("U", K), ca.MX.sym("c")
    traj = _trajectory(f, plant.x0, U, dt, setup)
    crit = traj if isinstance(traj, dict) else _criteria_expr(*traj)
    ratio = ca.Function("ratio", [U], [crit[num] / crit[den]])
    solver = ca.nlpsol("rb", "ipopt", {"x": U, "p": c, "f": crit[num] - c * crit[den]},
                       {"ipopt": {"print_level": 0, "sb": "yes", "max_iter": 3000,
                                  "tol": 1e-10}, "print_time": False, "expand": True})
    rng = np.random.default_rng(1)
    best = None
    for start in [np.full(K, plant.u0[0]), np.full(K, -u_max)] + [
            rng.uniform(-u_max, u_max, K) for _ in range(2)]:
        uk = start
        ck = float(ratio(uk))
        for _ in range(30):
            uk = np.asarray(solver(x0=uk, p=ck, lbx=-u_max, ubx=u_max)["x"]).ravel()
            cn = float(ratio(uk))
            if abs(cn - ck) < 1e-9:
                break
            ck = min(ck, cn)
        if best is None or ck < best[0]:
            best = (ck, uk)
    return {"setup": setup, "duration_s": duration, "u_max_N": u_max,
            "ratio": f"{num}/{den}", "min_s": best[0], "u": best[1].tolist()}


def proof(duration: float, u_max: float, n_random: int = 20000) -> dict:
    """The global lower bounds of the Euler ``sum`` criteria by the monotone envelope (module
    docstring), with its premises checked numerically."""
    p = nb.create_plant("cart_spring", "6s")
    M, K0, hd, dt = 1.0, 0.33, 1.1, p.dt
    assert abs(float(p.f([1.3, 0.2], [0.7])[1]) - (-K0 / M * np.exp(-1.3) * 1.3 - hd / M * 0.2
                                                    + 0.7 / M)) < 1e-12, "plant differs"
    K = int(round(duration / dt))
    a = 1.0 - dt * hd / M
    g = lambda x1: -K0 * np.exp(-x1) * x1  # noqa: E731
    grid = np.linspace(1.0, 4.0, 3001)
    slope_min = float(np.min(np.diff(g(grid))))

    def step(x: np.ndarray, u: np.ndarray | float) -> np.ndarray:
        return np.stack([x[0] + dt * x[1], a * x[1] + dt / M * (g(x[0]) + u)])

    env = [np.array(p.x0, float)]
    for _ in range(K):
        env.append(step(env[-1], -u_max))
    l1 = np.array([e[0] for e in env])
    ok = np.cumprod(l1 >= 1.0).astype(bool)  # the unbroken run of l1 >= 1 from k = 0
    valid = np.zeros(K + 1, bool)  # x(k) >= l(k) holds there and one step past it
    valid[: min(K + 1, int(ok.sum()) + 1)] = True
    valid &= l1 >= 0.0
    t = dt * np.arange(K + 1)
    e = np.where(valid, l1, 0.0)
    bound = {"ISE": float(np.sum(e**2)), "IAE": float(np.sum(e)),
             "ITSE": float(np.sum(t * e**2)), "ITAE": float(np.sum(t * e))}
    rng = np.random.default_rng(10_000)
    x = np.repeat(np.asarray(p.x0, float)[:, None], n_random, axis=1)
    worst = np.inf
    for k in range(K):  # random admissible inputs (uniform, and bang-bang) never beat l
        u = np.where(rng.random(n_random) < 0.5, rng.uniform(-u_max, u_max, n_random),
                     u_max * np.sign(rng.standard_normal(n_random)))
        x = step(x, u)
        if valid[k + 1]:
            worst = min(worst, float(np.min(x[0] - l1[k + 1])))
    fixed = float(p.x0[0] ** 2 + (p.x0[0] + dt * p.x0[1]) ** 2)
    return {"duration_s": duration, "u_max_N": u_max, "convention": "sum",
            "a": a, "min_slope_of_g_on_1_4": slope_min, "envelope_x1": l1.tolist(),
            "samples_used": np.flatnonzero(valid).tolist(), "bound": bound,
            "input_independent_ISE": fixed,
            "random_sequences": n_random, "min_x1_minus_envelope": worst,
            "premises_hold": bool(a >= 0 and slope_min >= 0 and worst >= -1e-12)}


def print_proof(proofs: list[dict]) -> None:
    print("Global lower bounds (Euler, sum convention) by the monotone envelope u = -u_max:")
    for r in proofs:
        b = r["bound"]
        print(f"{r['duration_s']:8.0f} s {r['u_max_N']:5.1f} N  samples {r['samples_used']}: "
              + "  ".join(f"{c} >= {b[c]:.4f}" for c in CRITERIA)
              + f"  (input-independent ISE >= {r['input_independent_ISE']:.4f}; premises "
              + ("hold" if r["premises_hold"] else "FAIL") + ")")


def main() -> None:
    import sys
    proofs = [proof(d, u) for d in (6.0, 16.0) for u in (4.5, 30.0)]
    print_proof(proofs)
    if "--proof" in sys.argv[1:]:
        old = json.loads(OUT.read_text()) if OUT.exists() else {}
        OUT.write_text(json.dumps({**old, "proof": proofs}, indent=1))
        print(f"written to {OUT}")
        return
    rows = []
    for duration in (6.0, 16.0):
        for setup, conventions in (("euler", ("sum", "integral")), ("exact", ("integral",))):
            for u_max in (4.5, 30.0):
                for conv in conventions:
                    rows.append(bounds(duration, setup, u_max, conv))
    print("Lower bounds of the cart-and-spring criteria (noise-free, state known), each "
          "criterion minimized on its own:")
    print(f"{'duration':>8s} {'setup':>6s} {'|u|max':>7s} {'convention':>10s}  "
          + "  ".join(f"{c:>8s}" for c in CRITERIA))
    for r in rows:
        print(f"{r['duration_s']:8.0f} {r['setup']:>6s} {r['u_max_N']:7.1f} "
              f"{r['convention']:>10s}  " + "  ".join(f"{r[c]:8.4g}" for c in CRITERIA))
    for d, p in PAPER.items():
        for who, vals in p.items():
            print(f"{d:8d}  paper {who:>5s} (sum)          "
                  + "  ".join(f"{v:8.4g}" for v in vals))
    for r in [r for r in rows if r["convention"] == "sum"]:
        n = int(round(r["duration_s"] / 0.4)) + 1
        rows.append({**r, "convention": "mean", "samples": n,
                     **{c: r[c] / n for c in CRITERIA},
                     "at_ISE_optimum": {c: v / n for c, v in r["at_ISE_optimum"].items()}})
        print(f"{r['duration_s']:8.0f} {r['setup']:>6s} {r['u_max_N']:7.1f} "
              f"{'mean':>10s}  " + "  ".join(f"{rows[-1][c]:8.4g}" for c in CRITERIA))
    ratios = []  # 6 s only: a longer run only adds samples at t >= 6 s, whose own ratio t is
    for duration in (6.0,):  # above any 6 s ratio, so the 16 s minimum is at least the 6 s one
        for setup in ("euler", "exact"):
            for u_max in (4.5, 30.0):
                for num, den in (("ITSE", "ISE"), ("ITAE", "IAE")):
                    ratios.append(ratio_bound(duration, setup, u_max, num, den))
    print("Smallest weighted mean time of the error over all inputs (s; any convention):")
    for r in ratios:
        print(f"{r['duration_s']:8.0f} {r['setup']:>6s} {r['u_max_N']:7.1f} "
              f"{r['ratio']:>10s}  {r['min_s']:8.4g}")
    for d, p in PAPER.items():
        for who, (ise, iae, itse, itae) in p.items():
            print(f"{d:8d}  paper {who:>5s}: ITSE/ISE {itse / ise:.4g}, ITAE/IAE {itae / iae:.4g}")
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps({"rows": rows, "ratios": ratios, "paper": PAPER, "proof": proofs,
                               "command": "python studies/analysis/cart_lower_bound.py"},
                              indent=1))
    print(f"written to {OUT}")


if __name__ == "__main__":
    main()
