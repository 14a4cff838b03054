"""Plugins are checked against their protocol when registered or loaded; every shipped class
passes."""

from dataclasses import dataclass

import numpy as np
import pytest

from nmpcbench.core.errors import ConfigError
from nmpcbench.core.interfaces import Controller, Estimator, ParticleEstimator, Step
from nmpcbench.plugins import registry
from nmpcbench.plugins.registry import (
    check_plugin,
    controller_class,
    create_estimator,
    estimator_class,
    register_controller,
    register_estimator,
)


class Good:
    summary = "holds u0"
    needs_true_state = False

    @dataclass(frozen=True)
    class Config:
        pass

    def __init__(self, config=None):
        self.config = config

    def build(self, problem):
        self.u = problem.plant.u0

    def reset(self, rng):
        pass

    def step(self, k, y):
        return Step(u=self.u, x_hat=np.zeros(1))


def _variant(**changes):
    """A subclass of Good with attributes replaced (None deletes by shadowing with None)."""
    return type("Bad", (Good,), dict(changes))


class OldStyle:
    """A controller of the first protocol: reset(model, problem, rng) built everything."""

    summary = "old protocol"
    needs_true_state = False

    @dataclass(frozen=True)
    class Config:
        pass

    def __init__(self, config=None):
        self.config = config

    def reset(self, model, problem, rng):
        pass

    def step(self, k, y):
        pass


@dataclass
class _Mutable:
    x: float = 1.0


@pytest.mark.parametrize(("cls", "match"), [
    (_variant(step=None), r"controller 'bad' \(.*Bad\) has no step\(k, y\) method"),
    (_variant(build=None), r"has no build\(problem\) method"),
    (_variant(reset=None), r"has no reset\(rng\) method"),
    (OldStyle, r"\(.*OldStyle\) has no build\(problem\) method"),
    (_variant(Config=None), "no nested frozen dataclass Config"),
    (_variant(Config=_Mutable), "no nested frozen dataclass Config"),
    (_variant(summary="two\nlines"), "no one-line summary"),
    (_variant(summary=None), "no one-line summary"),
    (Good(), "is not a class"),
])
def test_a_controller_that_breaks_the_protocol_is_refused(cls, match):
    with pytest.raises(ConfigError, match=match):
        register_controller("bad", cls)
    assert "bad" not in registry.names("controller")


def test_a_method_that_cannot_take_the_protocols_arguments_is_refused():
    cls = _variant(reset=lambda self, model, problem, rng: None)
    with pytest.raises(ConfigError, match=r"its reset cannot be called as reset\(rng\)"):
        register_controller("bad", cls)
    register_controller("kw", _variant(step=lambda self, k, y, extra=None: None))  # optional
    registry._extra["controller"].pop("kw")


def test_check_plugin_checks_exactly_what_the_protocols_declare(monkeypatch):
    """The members come from the Protocols (nothing restated): a Protocol that declares one
    more method makes check_plugin require it."""
    from typing import Protocol, runtime_checkable

    from nmpcbench.core import interfaces

    ctrl = registry.members(Controller)
    assert ctrl.class_attributes == ("Config", "summary")
    assert ctrl.instance_attributes == ("needs_true_state",)
    assert ctrl.methods == {"build": ("problem",), "reset": ("rng",), "step": ("k", "y")}
    est = registry.members(Estimator)
    assert est.instance_attributes == ("needs_true_state", "P")
    assert est.methods["update"] == ("k", "y", "u_prev") and "step" not in est.methods

    @runtime_checkable
    class Wider(Controller, Protocol):
        def close(self) -> None: ...

    monkeypatch.setitem(interfaces.PROTOCOLS, "controller", Wider)
    with pytest.raises(ConfigError, match=r"has no close\(\) method"):
        check_plugin("controller", "good", Good)
    check_plugin("controller", "good", _variant(close=lambda self: None))


def test_instance_attributes_of_the_protocol_are_checked_once_built(cstr):
    """``needs_true_state`` (``P`` for an estimator) is valid after build: a class may set it
    in ``__init__`` or ``build``; one that sets it nowhere is refused when the loop is built."""
    from nmpcbench.core.simulate import ClosedLoop

    cls = type("NoFlag", (), {k: v for k, v in vars(Good).items()
                              if k not in ("needs_true_state", "__dict__", "__weakref__")})
    register_controller("noflag", cls)  # not checkable on the class
    late = type("Late", (cls,), {"build": lambda self, problem: (
        Good.build(self, problem), setattr(self, "needs_true_state", False))})
    try:
        with pytest.raises(ConfigError, match=r"NoFlag .* has no \['needs_true_state'\] "
                                              r"after build"):
            ClosedLoop(cstr, registry.create_controller("noflag"))
        assert ClosedLoop(cstr, late()).run(0).status == "ok"  # set in build: fine
    finally:
        registry._extra["controller"].pop("noflag")


def test_an_estimator_without_its_covariance_attribute_is_refused_once_built(cstr):
    from nmpcbench.core.simulate import make_problem
    from nmpcbench.plugins.estimating import Estimating

    class NoP:
        summary = "no covariance"
        needs_true_state = False

        @dataclass(frozen=True)
        class Config:
            pass

        def __init__(self, config=None):
            pass

        def build(self, problem):
            pass

        def reset(self, rng):
            pass

        def update(self, k, y, u_prev):
            return y

    register_estimator("nop", NoP)
    try:
        est = Estimating("demo", "nop", {})
        with pytest.raises(ConfigError, match=r"demo's estimator 'nop' .* has no \['P'\]"):
            est.build(make_problem(cstr))
    finally:
        registry._extra["estimator"].pop("nop")


@pytest.mark.parametrize(("changes", "match"), [
    ({"describe": "not a method"}, r"its describe must be a method describe\(\)"),
    ({"describe": lambda self, extra: {}}, r"its describe must be a method describe\(\)"),
    ({"tune_space": [("kp", 1, 2)]}, "declares tune_space as something other than a mapping"),
])
def test_optional_members_are_checked_when_present(changes, match):
    with pytest.raises(ConfigError, match=match):
        register_controller("bad", _variant(**changes))


def test_describe_and_tune_space_are_read_through_their_protocols():
    from nmpcbench.core.interfaces import declared_space_of, described

    assert described(Good()) == {}
    assert described(_variant(describe=lambda self: {"a": 1})()) == {"a": 1}
    assert declared_space_of(Good) is None
    assert declared_space_of(_variant(tune_space={"kp": (1.0, 2.0)})) == {"kp": (1.0, 2.0)}
    assert declared_space_of(controller_class("pid")) == controller_class("pid").tune_space


def _entry(**changes):
    from nmpcbench.plugins.registry import PlantEntry

    base = {"name": "tank2", "make": lambda case, noise, **p: None,
            "cases": {"default": "step"}, "summary": "a tank"}
    return PlantEntry(**{**base, **changes})


@pytest.mark.parametrize(("entry", "match"), [
    ("not an entry", r"register_plant: 'not an entry' is a str, not a PlantEntry"),
    (_entry(name=""), "name must be a non-empty word"),
    (_entry(name="two words"), "name must be a non-empty word"),
    (_entry(make="make"), "make must be callable"),
    (_entry(cases={}), "cases must map at least one case"),
    (_entry(cases=["default"]), "cases must map at least one case"),
    (_entry(summary="two\nlines"), "summary must be one line"),
    (_entry(make=None, summary=""), r"make must be callable.*; summary must be one line"),
])
def test_register_plant_refuses_a_bad_entry_in_one_line(entry, match):
    from nmpcbench.plugins.registry import register_plant

    with pytest.raises(ConfigError, match=match) as err:
        register_plant(entry)
    assert "\n" not in str(err.value)
    assert "tank2" not in registry.names("plant")


def test_an_estimator_needs_update():
    class NoUpdate(Good):
        step = None

    with pytest.raises(ConfigError, match=r"estimator 'est' .* has no update\(k, y, u_prev\)"):
        register_estimator("est", NoUpdate)


def test_entry_points_are_checked_when_loaded(monkeypatch):
    class FakeEntryPoint:
        name = "broken"

        def load(self):
            return _variant(step=None)

    monkeypatch.setitem(registry._extra["controller"], "broken", FakeEntryPoint())
    with pytest.raises(ConfigError, match="controller 'broken'.*has no step"):
        controller_class("broken")


def test_a_good_plugin_registers_and_runs(cstr):
    from nmpcbench.core.simulate import simulate

    register_controller("good", Good)
    try:
        run = simulate(cstr, registry.create_controller("good"), 0, duration=0.2)
        assert run.status == "ok" and np.all(run.u == cstr.u0)
    finally:
        registry._extra["controller"].pop("good", None)


@pytest.mark.parametrize("name", registry.names("controller"))
def test_every_shipped_controller_follows_the_protocol(name):
    cls = controller_class(name)
    check_plugin("controller", name, cls)
    assert isinstance(registry.create_controller(name), Controller)


@pytest.mark.parametrize("name", registry.names("estimator"))
def test_every_shipped_estimator_follows_the_protocol(name):
    check_plugin("estimator", name, estimator_class(name))
    assert isinstance(create_estimator(name), Estimator)


def test_the_particle_filter_exposes_its_cloud(cstr):
    from nmpcbench.core.simulate import controller_rng, make_problem

    pf = create_estimator("pf", {"n_particles": 50, "resample_threshold": 1e-9})
    ekf = create_estimator("ekf")
    assert isinstance(pf, ParticleEstimator) and not isinstance(ekf, ParticleEstimator)
    pf.build(make_problem(cstr))
    pf.reset(controller_rng(0))
    x_hat = pf.update(0, np.array([440.0]), cstr.u0)
    cloud = pf.cloud()
    assert cloud.X.shape == (50, cstr.n) and cloud.w.shape == (50,)
    assert np.isclose(cloud.w.sum(), 1.0) and np.all(cloud.w >= 0)
    np.testing.assert_allclose(cloud.w @ cloud.X, x_hat, rtol=1e-12)


def _install(folder, dist: str, plant: str) -> None:
    """A distribution's metadata as pip writes it: one plant entry point (``plant``, the
    shipped CSTR's entry under another name)."""
    info = folder / f"{dist}-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text(
        f"[nmpcbench.plants]\n{plant} = nmpcbench.plants.cstr:ENTRY\n")


def test_installed_entry_points_are_read_once_until_an_install_changes_the_path(
        tmp_path, monkeypatch):
    """The installed plugins are scanned once, not at every lookup (a study's dry run looks
    up a plant and a controller per cell); a distribution installed while the process runs,
    into a new folder on sys.path or one already on it, is seen at the next lookup."""
    import time

    scans = []
    real = registry.entry_points
    monkeypatch.setattr(registry, "entry_points", lambda **kw: scans.append(kw) or real(**kw))
    registry._installed.cache_clear()
    for _ in range(3):
        registry.create_plant("cstr")
    assert len(scans) == 1
    _install(tmp_path, "first_plugin", "cstr_again")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert "cstr_again" in registry.names("plant") and len(scans) == 2
    time.sleep(0.05)  # past the file system's clock tick: the folder's time moves
    _install(tmp_path, "second_plugin", "cstr_third")
    assert registry.create_plant("cstr_third").name == registry.create_plant("cstr").name
    assert len(scans) == 3


def test_an_install_that_rewrites_metadata_in_place_is_seen_after_rescan(tmp_path, monkeypatch):
    """Rewriting an existing distribution's entry points in place leaves sys.path's folders
    alone, so the cached scan stands until registry.rescan()."""
    import os

    _install(tmp_path, "inplace_plugin", "cstr_before")
    monkeypatch.syspath_prepend(str(tmp_path))
    registry.rescan()
    assert "cstr_before" in registry.names("plant")
    stamp = os.stat(tmp_path).st_mtime_ns
    entry_file = tmp_path / "inplace_plugin-1.0.dist-info" / "entry_points.txt"
    entry_file.write_text("[nmpcbench.plants]\ncstr_after = nmpcbench.plants.cstr:ENTRY\n")
    os.utime(tmp_path, ns=(stamp, stamp))  # as a coarse clock or an in-place rewrite leaves it
    assert "cstr_after" not in registry.names("plant")
    registry.rescan()
    assert "cstr_after" in registry.names("plant") and "cstr_before" not in registry.names("plant")
