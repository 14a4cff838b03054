"""Continuous ant colony controller (CACC), the paper's section "Continuous ant colony
controller", vectorized: every ant of an iteration is evaluated in one batched CasADi call.

Algorithm of one time step k (``CACC.step``), with the paper's equation numbers:

1. Colony at time k. At k = 0 the ants are drawn in the augmented box (the plausible state box
   and the input bounds; "Initialization"). At k >= 1 the final colony of step k-1 is
   propagated by f_a (eqs. 7, 9, 10): each ant's state through the model F with the applied
   input u(k-1) (eq. 10: "initially u(k-1) = u_hat(k-1)") and a process-noise sample; its
   control sequence as a random walk with std sigma_v.
2. Inner loop, l = 1..l_max. Iteration 1 evaluates the propagated colony ("the position of
   ants is propagated using the initial position of them"); iterations 2..l_max first move
   every ant by sampling the Gaussian pheromone centred on the best point found so far in this
   step, width from eq. 18, then evaluate. Evaluating = one call of the shared rollout engine
   (``nmpcbench.compute.rollout``): expected measurement h(x_j(k)) (eq. 12), predicted states over
   the horizon (eq. 11) and the raw terms of eqs. 14-17; each term is divided by its worst value
   over the ants of the iteration (the best point so far takes part, so it stays comparable)
   and weighted (eq. 13).
3. Output (eq. 19): the mean of the N_t best ants of the last iteration gives x_hat(k) and the
   control sequence; u(k) is its first element (plus the stabilizer, below), clipped.

Interpretations where the paper is ambiguous (named options in ``Config``):
- "Propagated using the initial position" (Fig. 1): the colony is propagated once per time
  step, and that propagated colony is the first iteration's ants; later iterations sample
  around the best point. The search space of the inner loop is the augmented state at time k.
- Control propagation, two readings of eqs. 7 and 10. Eq. 7 read element-wise: the new
  sequence's element i is the old element i plus v, with the old element 0 set to u_hat(k-1)
  (eq. 10) -- i.e. each ant keeps its plan, delayed one step by the time relabelling, plus
  noise (``control_propagation="eq7"``, the ``paper`` variant). Eq. 10 read as the recursion
  it is written as, ``u(k+i-1) = u(k+i-2) + v(k+i-2)`` for i = 1..T_p with "initially u(k-1) =
  u_hat(k-1)": every ant's sequence is a random walk from the applied input u_hat(k-1)
  (``"walk"``). The text supports the walk at least as well: the paper adopts the random-walk
  model u(k) = u(k-1) + v(k-1) of Stahl and Hauth for the controls, and f_a's arguments in
  eqs. 7 and 9 are x(k-1), u(k-1) (the current input vector, not a sequence), w(k-1) and
  v(k-1), from which eq. 7's right-hand side u(k-1) + v(k-1), u(k) + v(k), ... can only be
  formed as that chain (only f_a's stated input dimension, (1 + 2 T_p) s, has room for an old
  sequence, and the same sentence gives chi's dimension wrongly as (n + s) T_p). A third
  option, ``"shift"`` (warm start: the plan shifted one step plus v), is not in the text.
- Best point across time steps: eq. 18 and the movement rule are within a time step; the
  paper-faithful variant finds the best point anew each step (the propagated ants compete),
  ``carry_best`` carries the previous best point (propagated like an ant, replacing the worst).
- x_d over the horizon: the set-point schedule at the predicted instants k+1..k+T_p
  (``preview=True``); ``preview=False`` holds the current set point. Only the controlled states
  have a set point, so eq. 15 sums over them.
- Bounds: sampled ants are reflected into the box by default (``bounds``: clip, resample).
- Eq. 18 guard: ants with J_j = J_min (the best ant, ties) are left out of the weighted variance;
  if all costs are equal, the unweighted mean square deviation from the best point is used.
- All-zero terms (e.g. effort when every ant has u = 0) are left unnormalized (contribute 0).
- Table 2 (weights, T_p, sigma_v, N, l_max) holds for the paper's problems only; on any other
  plant they are derived from the plant (``defaults.py``: horizon from the linearization's
  time constant, the walk's std from the input range, the colony from the search dimension,
  the estimation weight from how informative the measurement is).
- N_t is not in the paper: default round(N / 5) (4 ants on the CSTR). Its effect is measured
  in ``benchmarks/study_cacc.py`` (the N_t column of the sensitivity table).
- Control-only mode (quadrotor case 1): the simulator passes the true state; the augmented
  state is the controls alone, w_EE is unused, every ant starts its prediction at x(k).
- Stabilizer (quadrotor case 2, Appendix A): the ants' controls are the tracking part u_tr;
  the applied input is ``u = clip(u_st(x_hat(k), u(k-1)) + u_tr(k))`` and the same law is
  applied at every predicted step inside the rollout. Effort and smoothness penalize u_tr;
  u_tr is searched in the plant's input bounds.
- Process noise in the predictions (eqs. 9, 11): sampled per ant and iteration from the
  plant's noise model in the paper variant (negligible at the paper's noise levels).
- Constraints (not in the paper): the plant's state and output constraints enter eq. 13 as
  one more term, the violation of each ant's prediction summed over the horizon, each
  constraint in its scale (``nmpcbench.core.constraints``), normalized by the worst ant like
  eqs. 14-17 and weighted by ``w_con``: 0 in the ``paper`` variant (its ranking is the
  paper's), w_TE + w_CE + w_CS in ``robust``. Hard and soft constraints alike; nothing
  guarantees that eq. 19's mean keeps them.

Options that are not in the paper (off in ``paper``, ``minimal`` and ``robust``):
- ``T_c``, the control horizon (move blocking, as in GPC and DMC: Rossiter 2013): the ants
  carry u(k..k+T_c-1) and the prediction holds u(k+T_c-1) for the rest of the horizon, so the
  augmented state has n + T_c s dimensions instead of n + T_p s. ``"full"`` (T_c = T_p, eq. 6),
  an integer, or ``"auto"`` (at most ``defaults.CONTROL_DIMS`` searched inputs).
- ``estimator``: ``"colony"`` (the ants estimate the state, eqs. 6-19) or a registered
  estimator whose x_hat(k) the colony's controls predict from (control-only search). It
  separates what the colony's estimate costs from what its control search does. Left out, it
  is the colony on the paper's problems and wherever the colony's one-sample innovation sees
  every state, and an EKF elsewhere (``defaults.colony_estimator``: the rank test of the
  window's observability matrix; the reason is recorded as ``estimator_choice``).

Variants (``Config.variant``): ``"paper"`` (the above, literal; the default, so the paper's
algorithm stays reproducible); ``"minimal"``, the smallest departure the text supports: the
paper plus controls started as a random walk from u(-1) = u0 (``control_init="walk"``: eq. 10
applied at k = 0, where the paper's initialization draws them uniformly in the bounds) and
propagated as the walk from u_hat(k-1) (``control_propagation="walk"``, the recursion reading
above); ``"robust"``, which changes six named options:
- ``control_init="walk"``: controls start as a random walk from u0 (eq. 10 at k = 0) instead of
  uniform in the bounds (read literally, the first applied control is close to a random draw);
- ``control_propagation="shift"``: the previous plan shifted one step (warm start);
- ``carry_best=True``: the previous best point is carried over as ant 0;
- ``state_init="prior"``: states start around the plant's initial estimate, N(x_hat0, P0);
- ``w_prior=1``: an arrival-cost term ``(x - F(x_hat(k-1), u(k-1)))' P0^-1 (...)`` (normalized
  like the others) ties each ant's state to the prediction of the previous estimate;
- ``coupling="sequential"``: the state block is searched first with the estimation terms alone
  (innovation, arrival cost), x_hat(k) is its eq. 19 mean, then the control block is searched
  with tracking, effort and smoothness, every ant predicting from x_hat(k). With the joint cost
  of eq. 13 the tracking term pulls the ants' *states* towards the set point (an ant whose
  state already sits at the set point predicts little tracking error): on the cart and spring
  the position estimate collapsed to 0 within four steps while the cart stayed near 1.6 m.
Prediction noise is off in the robust variant. ``"robust_blocked"`` is ``robust`` with
``T_c = "auto"`` (2 of the quadrotor's 8 steps, 6 of the CSTR's 10, all 4 of the cart's).

Why CACC fails beyond the CSTR (the quadrotor's search, the cart's estimate) is measured in
``benchmarks/cacc_beyond_cstr.py``; the findings are in ``benchmarks/results/cacc_notes.md``.

Evaluation path: the rollout is gcc-compiled when a compiler is present (``eval_path="auto"``,
the default; ``describe()["eval_path_used"]`` records it) and interpreted otherwise; the two
may differ in rounding, and the colony amplifies such differences, so a run is reproducible
bit for bit given the seed on one machine, path and inner loop.

Inner loop (``Config.inner_loop``; both follow the ``InnerLoop`` protocol of ``loops.py``, chosen
once at build): ``"fused"`` (the default) runs the propagation and the l_max iterations of a
time step (steps 1 and 2 above) as ONE call of a compiled CasADi Function (``fused.py``,
pieces in ``fused_graph.py``, compiler flags in ``compiling.py``): propagation, pheromone
sampling, bounds, the rollout engine's batched Function, the normalization, argmin, eq. 18
and eq. 19. ``"numpy"`` is the reference (``loops.NumpyLoop`` on ``colony.py``, a Python
loop over the iterations, ~35 numpy calls each around one rollout call). Both consume the same
random numbers in the same order; every option (variants, carry_best, sequential coupling, the
three bounds methods, control-only mode, stabilizer, prediction noise, sigma_floor, output,
the control horizon T_c, a named estimator) is supported by both. Why ``fused`` is the
default (the same statistics, 2-4x faster): ``benchmarks/results/cacc_notes.md``.
The Function is built per (model, settings) by ``CACC.build`` and cached by
``nmpcbench.compute.codegen`` (first build a few seconds with gcc, then ~0.05 s;
``CACC.reset`` only restarts the episode); the iterations are calls of one generated
per-iteration function, so the C code does not grow with l_max.
"""

from nmpcbench.controllers.cacc.config import VARIANTS, Config
from nmpcbench.controllers.cacc.controller import CACC

__all__ = ["CACC", "VARIANTS", "Config"]
