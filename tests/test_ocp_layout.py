"""The layouts of the NMPC decision and constraint vectors (controllers/nmpc/layout.py): every
position is covered exactly once, packing round-trips, the warm-start shift moves whole stages
(nodes), and the built OCPs (the chain and the scenario tree) are laid out as the layouts say:
the gap rows of a stage depend only on that stage's variables."""

import casadi as ca
import numpy as np
import pytest
from plants_testonly import oscillator

from nmpcbench.controllers.nmpc.layout import StageLayout, Tree, TreeLayout, indices
from nmpcbench.core.constraints import Constraint
from nmpcbench.core.simulate import ClosedLoop
from nmpcbench.plugins.registry import create_controller, create_plant

LAYOUTS = [StageLayout(1, 2, 1), StageLayout(4, 3, 2, n_slack=2, n_rows=3),
           StageLayout(5, 2, 1, n_slack=1, n_terminal_slack=2, n_rows=2, n_terminal_rows=3)]
TREES = [TreeLayout(Tree(3, 1, 4), 2, 1), TreeLayout(Tree(2, 2, 3), 3, 2, n_slack=2, n_rows=3)]


def _positions(parts):
    return np.concatenate([np.arange(p.start, p.stop) for p in parts])


def _assert_partition(parts, size):
    """The slices cover 0..size-1 exactly once."""
    pos = _positions(parts)
    assert pos.size == size and np.array_equal(np.sort(pos), np.arange(size))


@pytest.mark.parametrize("lay", LAYOUTS)
def test_stage_layout_covers_each_variable_and_row_once(lay):
    N = lay.horizon
    _assert_partition([lay.z(i) for i in range(N + 1)] + [lay.w(i) for i in range(N)],
                      lay.n_var)
    _assert_partition([lay.x(i) for i in range(N + 1)] + [lay.u(i) for i in range(N + 1)]
                      + [p for i in range(N) for p in (lay.rate(i), lay.slack(i),
                                                       lay.terminal_slack(i))], lay.n_var)
    for i in range(N):  # the slacks of w_i are its path then its terminal slacks
        assert _positions([lay.slacks(i)]).tolist() == _positions(
            [lay.slack(i), lay.terminal_slack(i)]).tolist()
    _assert_partition([p for i in range(N) for p in (lay.gap(i), lay.rows(i))]
                      + [lay.terminal_rows()], lay.n_g)
    assert lay.n_var == (N + 1) * lay.nz + N * lay.n_stage
    st = lay.structure()  # HPIPM's stage sizes add up to the vectors
    assert sum(st["nx"]) + sum(st["nu"]) == lay.n_var
    assert sum(st["nx"][1:]) + sum(st["ng"]) == lay.n_g


@pytest.mark.parametrize("lay", LAYOUTS)
def test_stage_layout_pack_unpack_round_trip(lay):
    rng = np.random.default_rng(10000)
    N = lay.horizon
    z, w = rng.normal(size=(N + 1, lay.nz)), rng.normal(size=(N, lay.n_stage))
    v = lay.pack(z, w)
    for i in range(N + 1):
        np.testing.assert_array_equal(v[lay.z(i)], z[i])
    for i in range(N):
        np.testing.assert_array_equal(v[lay.w(i)], w[i])
        np.testing.assert_array_equal(v[lay.rate(i)], w[i, :lay.nu])
    z2, w2 = lay.unpack(v)
    np.testing.assert_array_equal(z2, z)
    np.testing.assert_array_equal(w2, w)
    u = rng.normal(size=lay.n_var)
    np.testing.assert_array_equal(lay.pack(*lay.unpack(u)), u)
    held = lay.hold(z[0])
    assert all(np.array_equal(held[lay.z(i)], z[0]) for i in range(N + 1))
    assert not held[_positions([lay.w(i) for i in range(N)])].any()


def test_stage_layout_refuses_positions_outside_the_horizon():
    lay = LAYOUTS[1]
    with pytest.raises(IndexError):
        lay.z(lay.horizon + 1)
    with pytest.raises(IndexError):
        lay.w(lay.horizon)
    with pytest.raises(IndexError):
        lay.gap(-1)
    with pytest.raises(ValueError, match="pack"):
        lay.pack(np.zeros((lay.horizon, lay.nz)), np.zeros((lay.horizon, lay.n_stage)))
    with pytest.raises(ValueError, match="unpack"):
        lay.unpack(np.zeros(lay.n_var - 1))


@pytest.mark.parametrize("lay", LAYOUTS)
def test_stage_shift_moves_whole_stages_and_holds_the_input(lay):
    rng = np.random.default_rng(10001)
    N = lay.horizon
    z, w = rng.normal(size=(N + 1, lay.nz)), rng.normal(size=(N, lay.n_stage))
    shift_idx, keep = lay.shift()
    z2, w2 = lay.unpack(lay.pack(z, w)[shift_idx] * keep)
    np.testing.assert_array_equal(z2[:N], z[1:])
    np.testing.assert_array_equal(z2[N], z[N])
    w_ref = np.vstack([w[1:], np.zeros((1, lay.n_stage))])
    last = slice(lay.nu + lay.n_slack, lay.n_stage)
    w_ref[:N - 1, last] = 0.0  # terminal slacks before the last stage are fixed at 0
    np.testing.assert_array_equal(w2, w_ref)
    g = rng.normal(size=lay.n_g)
    g2 = g[lay.shift_rows()]
    for i in range(N - 1):
        np.testing.assert_array_equal(g2[lay.gap(i)], g[lay.gap(i + 1)])
        np.testing.assert_array_equal(g2[lay.rows(i)], g[lay.rows(i + 1)])


@pytest.mark.parametrize("lay", TREES)
def test_tree_layout_covers_each_variable_and_row_once(lay):
    N = lay.horizon
    parts = [lay.z(k, c) for k, c in lay.nodes()]
    parts += [lay.slack(k, c) for k, c in lay.nodes(range(1, N + 1))]
    parts += [lay.rate(k, c) for k, c in lay.nodes(range(N))]
    _assert_partition(parts, lay.n_var)
    _assert_partition([lay.row_block(k, c) for k, c in lay.nodes(range(1, N + 1))], lay.n_g)
    assert lay.n_g == sum(lay.tree.nodes(k) for k in range(1, N + 1)) * (lay.nz + lay.n_rows)
    assert lay.slack(0, 0).start == lay.slack(0, 0).stop  # the root has no slacks
    with pytest.raises(IndexError):
        lay.rate(N, 0)


@pytest.mark.parametrize("lay", TREES)
def test_tree_shift_moves_every_node_to_its_successor_and_rates_pair_the_u_parts(lay):
    rng = np.random.default_rng(10002)
    N = lay.horizon
    v = rng.normal(size=lay.n_var)
    shift_idx, keep, shift_g = lay.shift()
    v2 = v[shift_idx] * keep
    g = rng.normal(size=lay.n_g)
    for k, c in lay.nodes(range(1, N)):
        np.testing.assert_array_equal(g[shift_g][lay.row_block(k, c)],
                                      g[lay.row_block(k + 1, c)])
    for k, c in lay.nodes(range(N)):
        np.testing.assert_array_equal(v2[lay.z(k, c)], v[lay.z(k + 1, c)])
        if k:
            np.testing.assert_array_equal(v2[lay.slack(k, c)], v[lay.slack(k + 1, c)])
        rate = v[lay.rate(k + 1, c)] if k + 1 < N else np.zeros(lay.nu)
        np.testing.assert_array_equal(v2[lay.rate(k, c)], rate)
    w, to, frm = lay.rates()
    assert w.size == to.size == frm.size == lay.nu * len(lay.nodes(range(N)))
    for (k, c), row in zip(lay.nodes(range(N)), w.reshape(-1, lay.nu), strict=True):
        assert row.tolist() == _positions([lay.rate(k, c)]).tolist()
    u_parts = set(_positions([lay.u(k, c) for k, c in lay.nodes()]).tolist())
    assert set(to.tolist()) <= u_parts and set(frm.tolist()) <= u_parts
    np.testing.assert_array_equal(lay.nominal_inputs()[1:, 0] - lay.nx,
                                  [z[0] for z in lay.z_nodes()[1:]])


def _gap_support(ocp, gaps):
    """The decision variables each gap block depends on (structural Jacobian)."""
    jac = ca.Function("j", [ocp.nlp["x"]], [ca.jacobian(ocp.nlp["g"], ocp.nlp["x"])])
    sp = jac.sparsity_out(0)
    rows, cols = np.array(sp.get_triplet()[0]), np.array(sp.get_triplet()[1])
    return [set(cols[(rows >= g.start) & (rows < g.stop)].tolist()) for g in gaps]


def test_built_ocp_is_laid_out_as_its_layout_says():
    plant = oscillator().with_constraints((
        Constraint("g", upper=0.28, on="expression", expr="p + 0.05 * u"),
        Constraint("v", upper=0.5), Constraint("p", upper=0.26, terminal=True)))
    ctrl = create_controller("nmpc", {"estimator": "true", "horizon": 5, "constraints": "soft"})
    ClosedLoop(plant, ctrl)
    ocp, lay = ctrl.ocp, ctrl.ocp.layout
    assert isinstance(lay, StageLayout)
    assert (lay.n_var, lay.n_g, lay.n_terminal_slack) == (ocp.n_var, ocp.lbg.size, 1)
    N = lay.horizon
    for i, support in enumerate(_gap_support(ocp, [lay.gap(i) for i in range(N)])):
        own = set(range(lay.z(i).start, lay.z(i + 1).stop))  # z_i, w_i, z_{i+1}
        assert support <= own and set(_positions([lay.z(i + 1)]).tolist()) <= support
    np.testing.assert_array_equal(ocp.u_idx, indices(lay.u(i) for i in range(1, N + 1)))
    assert not ocp.lbx[_positions([lay.slacks(i) for i in range(N)])].any()
    fixed = lay.fixed_terminal_slacks()
    assert fixed.size == N - 1 and not ocp.ubx[fixed].any()
    assert np.isinf(ocp.ubx[_positions([lay.terminal_slack(N - 1)])]).all()
    np.testing.assert_array_equal(lay.unpack(ctrl.chain.solution)[0][:, :plant.n],
                                  (ctrl.chain.plan_states - ocp.z_offset[:plant.n])
                                  / ocp.z_scale[:plant.n])


def test_built_tree_is_laid_out_as_its_layout_says():
    plant = create_plant("van_de_vusse", "dompc")
    ctrl = create_controller("nmpc", {"estimator": "true", "horizon": 3, "constraints":
                                      "as_declared", "robust": {"parameters": {
                                          "alpha": [1.0, 1.05]}, "horizon": 2}})
    ClosedLoop(plant, ctrl)
    ocp, lay = ctrl.ocp, ctrl.ocp.layout
    assert isinstance(lay, TreeLayout) and (lay.n_var, lay.n_g) == (ocp.n_var, ocp.lbg.size)
    later = lay.nodes(range(1, lay.horizon + 1))
    for (k, c), support in zip(later, _gap_support(ocp, [lay.gap(k, c) for k, c in later]),
                               strict=True):
        p = lay.tree.parent(k, c)
        parent = set(_positions([lay.z(k - 1, p), lay.rate(k - 1, p)]).tolist())
        assert support <= parent | set(_positions([lay.z(k, c)]).tolist())
        assert parent & support  # the edge starts at the parent
