import numpy as np
from conftest import ConstantController

from nmpcbench.core.outcome import classify, plateau_errors
from nmpcbench.core.simulate import simulate
from nmpcbench.plugins.registry import create_controller, create_plant


def test_pid_runs_succeed_and_plateaus_are_split():
    plant = create_plant("cstr", "15min")
    run = simulate(plant, create_controller("pid"), 0)
    errs = plateau_errors(run, plant)
    assert len(errs) == 3 and all(e[0] < 1e-3 for e in errs)
    assert classify(run, plant) == "success"
    assert classify(run, plant, band=1e-6) == "off_target"


def test_cstr_failure_modes():
    plant = create_plant("cstr", "6.5min")
    quench = simulate(plant, ConstantController([120.0]), 0, duration=15.0)
    assert quench.x[-1, 0] > 0.5 and classify(quench, plant) == "quench"
    hot = simulate(plant, ConstantController([85.0]), 0)
    assert classify(hot, plant) == "hot_branch"


def test_diverged_run_is_classified(cart):
    run = simulate(cart, ConstantController([4.5]), 0, duration=40.0)
    assert classify(run, cart) == "diverged"


def _held_off_target(plant, offset):
    """A real run whose controlled states sit ``offset`` (state unit) from the set point."""
    from dataclasses import replace

    run = simulate(plant, ConstantController(plant.u0), 0, duration=20 * plant.dt)
    x = run.x.copy()
    x[:, list(plant.reference.indices)] = run.r + offset
    return replace(run, x=x)


def test_default_band_is_the_plants_two_degrees(quad1):
    # the paper's quadrotor band is 2 degrees; the states are in radians
    assert classify(_held_off_target(quad1, np.radians(1.9)), quad1) == "success"
    assert classify(_held_off_target(quad1, np.radians(2.1)), quad1) == "off_target"
    # a study's band replaces it
    assert classify(_held_off_target(quad1, np.radians(1.9)), quad1, band=np.radians(1.8)) \
        == "off_target"


def test_only_the_tail_of_each_plateau_counts(cstr):
    run = _held_off_target(cstr, 0.0)
    x = run.x.copy()
    x[:5, 0] += 0.02  # far outside the 0.005 band, but early in the plateau
    from dataclasses import replace

    assert classify(replace(run, x=x), cstr) == "success"
    x[-1, 0] += 0.02  # the last sample belongs to the last plateau's tail
    assert classify(replace(run, x=x), cstr) == "off_target"


def _held_at(plant, offsets):
    """A real run whose controlled states sit ``offsets`` (per controlled state, its unit)
    from the set point."""
    from dataclasses import replace

    run = simulate(plant, ConstantController(plant.u0, needs_true_state=True), 0,
                   duration=20 * plant.dt)
    x = run.x.copy()
    x[:, list(plant.reference.indices)] = run.r + np.asarray(offsets)
    return replace(run, x=x)


def test_success_tests_only_the_criteria_states():
    """With criteria = ["cB"] the band test ignores T (outcome module docstring): T 2 bands
    off passes, cB 2 bands off still fails; without criteria both count."""
    plant = create_plant("van_de_vusse")
    band = np.asarray(plant.success_band)
    only_cb = plant.with_overrides(criteria=("cB",))
    only_t = plant.with_overrides(criteria=("T",))
    t_off, cb_off = _held_at(plant, [0.5 * band[0], 2 * band[1]]), _held_at(
        plant, [2 * band[0], 0.5 * band[1]])
    assert classify(t_off, plant) == "off_target"
    assert classify(t_off, only_cb) == "success"
    assert classify(cb_off, only_cb) == "off_target"
    assert classify(cb_off, only_t) == "success"
    # a study's band (per controlled state) is cut to the criteria's states as well
    assert classify(t_off, only_cb, band=(0.4 * band[0], 10 * band[1])) == "off_target"
    assert classify(t_off, only_cb, band=(band[0], 1e-9)) == "success"


def test_corridor_before_a_switch_uses_the_criteria_states_too():
    """In a preview window only the criteria's states must stay in the corridor."""
    from dataclasses import replace

    from nmpcbench.core.outcome import windows

    base = create_plant("van_de_vusse")
    ref = replace(base.reference, times=(0.0, 0.25), values=(
        base.reference.values[0], tuple(np.asarray(base.reference.values[0]) * 1.01)))
    plant = replace(base, reference=ref, preview=3, _cache={})
    full = simulate(plant, ConstantController(plant.u0, needs_true_state=True), 0)
    x = full.x.copy()
    idx = list(plant.reference.indices)
    x[:, idx] = full.r
    w = next(w for w in windows(full.t, plant) if np.any(w.preview))
    x[np.flatnonzero(w.preview)[0], idx[1]] += 1e3  # T far outside the corridor there
    held = replace(full, x=x)
    assert classify(held, plant) == "off_target"
    assert classify(held, plant.with_overrides(criteria=("cB",))) == "success"


def test_step_responses_use_the_criteria_states_too():
    """Settling, overshoot and the unsettled count follow the criteria as the success test
    does: T held 2 bands off its set point leaves the step unsettled unless the criteria
    name cB alone."""
    from dataclasses import replace

    from nmpcbench.core.metrics import evaluate

    base = create_plant("van_de_vusse")
    ref = replace(base.reference, times=(0.0, 0.25), values=(
        base.reference.values[0], tuple(np.asarray(base.reference.values[0]) * 1.01)))
    plant = replace(base, reference=ref, _cache={})
    band = np.asarray(plant.success_band)
    idx = list(plant.reference.indices)
    unsettled = {}
    for crit in (None, ("cB",)):
        p = plant if crit is None else plant.with_overrides(criteria=crit)
        full = simulate(p, ConstantController(p.u0, needs_true_state=True), 0)
        x = full.x.copy()
        x[:, idx] = full.r
        x[:, idx[1]] += 2 * band[1]
        m = evaluate(replace(full, x=x), band=band)
        assert m["steps"] >= 1
        unsettled[crit] = m["unsettled_steps"]
    assert unsettled[None] >= 1 and unsettled[("cB",)] == 0
