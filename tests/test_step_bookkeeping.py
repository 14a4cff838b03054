"""The per-step bookkeeping around the NMPC solver: buffers bound to given arrays, the EKF's
ping-pong state, the chain's finiteness check and rates (each against the plain computation)."""

import casadi as ca
import numpy as np
import pytest

from nmpcbench.controllers.nmpc.bound import X0 as _X0
from nmpcbench.controllers.nmpc.bound import finite as _finite
from nmpcbench.core.buffers import BufferedFunction
from nmpcbench.core.simulate import ClosedLoop, controller_rng, make_problem, noise_realization
from nmpcbench.plugins.registry import create_controller, create_estimator, create_plant


def test_functions_bound_to_shared_arrays_chain_without_copies():
    x = ca.SX.sym("x", 3)
    double = BufferedFunction(ca.Function("double", [x], [2 * x]))
    plus_one = double.bound_to(None, None)  # the same Function on fresh arrays
    assert plus_one.inputs[0] is not double.inputs[0]
    add = ca.Function("add", [x], [x + 1])
    then = BufferedFunction(add, [double.outputs[0]])  # reads what double writes
    double.inputs[0][...] = [1.0, 2.0, 3.0]
    double()
    then()
    np.testing.assert_array_equal(then.outputs[0], [[3.0, 5.0, 7.0]])
    # ping-pong: f reads a, writes b; g (the same Function) reads b, writes a
    f = BufferedFunction(add)
    g = f.bound_to(f.outputs, f.inputs)
    f.inputs[0][...] = 0.0
    for _ in range(3):
        f()
        g()
    np.testing.assert_array_equal(f.inputs[0], [[6.0, 6.0, 6.0]])


@pytest.mark.parametrize("bad", [np.zeros((3, 1)), np.zeros((1, 3), dtype=np.float32),
                                 np.zeros((1, 6))[:, ::2]])
def test_binding_refuses_arrays_of_the_wrong_shape_type_or_layout(bad):
    x = ca.SX.sym("x", 3)
    with pytest.raises(ValueError, match="C-contiguous float64 array of shape"):
        BufferedFunction(ca.Function("f", [x], [x]), [bad])


def test_ekf_estimates_are_kept_and_a_reset_reruns_the_filter_bit_for_bit(cstr):
    problem = make_problem(cstr)
    model = problem.model
    est = create_estimator("ekf")
    est.build(problem)
    W, V = noise_realization(cstr, 0, 12)
    x, ys = cstr.x0.copy(), []
    for k in range(12):
        ys.append(model.measure(x, V[k]))
        x = model.step(x, cstr.u0, W[k])
    runs = []
    for _ in range(2):
        est.reset(controller_rng(0))
        runs.append([(est.update(k, y, cstr.u0), est.P) for k, y in enumerate(ys)])
    first = [x_hat for x_hat, _ in runs[0]]
    assert len({x_hat.ctypes.data for x_hat in first}) == len(first)  # copies, not views
    assert not np.array_equal(first[1], first[2])  # an update does not overwrite the last
    for (xa, Pa), (xb, Pb) in zip(*runs, strict=True):
        np.testing.assert_array_equal(xa, xb)
        np.testing.assert_array_equal(Pa, Pb)
    # a run that starts at k = 1 predicts from x_hat0 and P0: the step Function's plain call
    est.reset(controller_rng(0))
    want = est._step[0].fn(cstr.x_hat0, cstr.P0, cstr.u0, ys[1])[0]
    np.testing.assert_array_equal(est.update(1, ys[1], cstr.u0), np.asarray(want).ravel())


def test_a_refused_measurement_leaves_the_ekf_as_it_was(cstr):
    problem = make_problem(cstr)
    est = create_estimator("ekf")
    est.build(problem)
    y = problem.model.measure(cstr.x0, np.zeros(problem.model.ny))
    est.reset(controller_rng(0))
    est.update(0, y, cstr.u0)
    want = est.update(1, y, cstr.u0)
    est.reset(controller_rng(0))
    est.update(0, y, cstr.u0)
    with pytest.raises(Exception, match="NaN or inf"):
        est.update(1, np.full_like(y, np.nan), cstr.u0)
    np.testing.assert_array_equal(est.update(1, y, cstr.u0), want)


@pytest.mark.filterwarnings("ignore:invalid value encountered in dot:RuntimeWarning")
def test_finite_is_isfinite_all():
    zeros = np.zeros(4)
    for v in ([0.0, -1.0, 1e308, -1e308], [1.0, np.inf, 0.0, 2.0], [np.nan, 0, 0, 0],
              [-np.inf, 1e308, 1e308, 1e308], [5e-324, -0.0, 0.0, 1.0]):
        v = np.asarray(v, dtype=float)
        assert _finite(v, zeros) == bool(np.isfinite(v).all())


@pytest.mark.parametrize("robust", [None, {"parameters": {"alpha": [1.0, 1.05]}, "horizon": 2}])
def test_chain_rates_equal_ocp_make_consistent(robust):
    """The chain's flat gathers give Ocp.make_consistent's rates to the bit (a chain of
    stages and a scenario tree)."""
    plant = create_plant("van_de_vusse", "dompc")
    ctrl = create_controller("nmpc", {"estimator": "true", "horizon": 4, "robust": robust})
    ClosedLoop(plant, ctrl)  # builds it
    chain, ocp = ctrl.chain, ctrl.ocp
    v = np.random.default_rng(1).normal(size=ocp.n_var)
    chain.primary.inp[_X0][:] = v
    chain._make_consistent()
    want = v.copy()
    if ocp.rates is None:
        ocp.make_consistent(want)
    else:
        w, to, frm = ocp.rates
        want[w] = (want[to] - want[frm]) / 2
    np.testing.assert_array_equal(chain.primary.inp[_X0], want)
