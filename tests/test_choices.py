"""Choices are declared once, as Literal annotations, and checked from them for every Config
made in Python (no parser in between); one constant names the evaluation paths."""

import dataclasses
import typing
from dataclasses import dataclass
from typing import Literal

import pytest

from nmpcbench.compute.codegen import PATHS, EvalPath
from nmpcbench.core.errors import ConfigError
from nmpcbench.plugins import registry
from nmpcbench.plugins.params import choices
from nmpcbench.plugins.validation import check_choices


def _configs():
    for kind in ("controller", "estimator"):
        for name in registry.names(kind):
            cls = (registry.controller_class if kind == "controller"
                   else registry.estimator_class)(name)
            yield f"{kind}:{name}", cls.Config


def _pure_literals(cfg):
    """Fields annotated Literal[...] or Literal[...] | None, with their values."""
    hints = typing.get_type_hints(cfg)
    for f in dataclasses.fields(cfg):
        hint = hints[f.name]
        parts = typing.get_args(hint) if typing.get_origin(hint) in (
            typing.Union, type(int | None)) else (hint,)
        if any(typing.get_origin(p) is Literal for p in parts) and all(
                p is type(None) or typing.get_origin(p) is Literal for p in parts):
            yield f.name, choices(cfg)[f.name][0]


@pytest.mark.parametrize(("label", "cfg"), list(_configs()), ids=[x for x, _ in _configs()])
def test_every_literal_field_refuses_a_value_it_does_not_list(label, cfg):
    fields = list(_pure_literals(cfg))
    for name, options in fields:
        with pytest.raises(ConfigError, match=rf": {name} = 'bogus' must be one of "
                           rf"\[{', '.join(repr(o) for o in options)}\]"):
            cfg(**{name: "bogus"})
    cfg()  # the defaults pass


def test_check_choices_reads_the_annotations():
    @dataclass(frozen=True)
    class Config:
        mode: Literal["a", "b"] = "a"
        maybe: Literal["x", "y"] | None = None
        count: int | Literal["auto"] = "auto"  # a mixed union: for the parser, not here
        path: EvalPath = "auto"

    check_choices(Config(), "demo")
    check_choices(Config(count=3), "demo")
    with pytest.raises(ConfigError, match=r"demo: mode = 'c' must be one of \['a', 'b'\]; fix"):
        check_choices(Config(mode="c"), "demo", {"mode": "fix"})
    with pytest.raises(ConfigError, match=r"demo: maybe = 'z' must be one of"):
        check_choices(Config(maybe="z"), "demo")
    with pytest.raises(ConfigError, match=r"path = 'fast' must be one of \['auto', "
                       r"'compiled', 'interpreted'\]"):
        check_choices(Config(path="fast"), "demo")


def test_one_constant_names_the_evaluation_paths():
    assert PATHS == ("auto", "compiled", "interpreted") == typing.get_args(EvalPath)
    for name in ("mppi", "pfmpc", "cacc"):
        cfg = registry.controller_class(name).Config
        assert choices(cfg)["eval_path"][0] == PATHS
