"""CACC's one parameter description: ``Settings`` is the user's ``Config`` resolved for a plant
(no field restated), recorded as the same keys in the same order, and each resolution step
refuses what it cannot resolve with one line."""

from dataclasses import fields

import pytest

from nmpcbench.controllers.cacc.config import VARIANTS, Config, Settings, resolve
from nmpcbench.core.errors import ConfigError
from nmpcbench.plugins.registry import create_plant


def test_settings_are_the_config_resolved_with_the_same_keys(cstr):
    user = [f.name for f in fields(Config)]
    st = resolve(Config(variant="robust_blocked"), cstr)
    assert isinstance(st, Settings) and isinstance(st, Config)
    # every user key resolved, in the user's order; the objective (always tracking) is not
    # recorded, why the estimator was chosen and where the defaults came from are
    record = st.record()
    assert list(record) == [k for k in user if k != "objective"] + ["estimator_choice",
                                                                    "defaults_source"]
    assert record["defaults_source"] == "Table 2 (the paper's problem)"
    assert None not in (record[k] for k in record if k != "init_box")
    assert record["mode"] == "joint" and record["estimator_choice"] == "the paper's problem"
    assert record["stabilizer"] is False  # the CSTR has none: "auto" resolves to off
    # the preset's T_c = "auto" became an integer in 1..T_p; the other presets as given
    assert VARIANTS["robust_blocked"]["T_c"] == "auto" and 1 <= st.T_c <= st.T_p
    assert all(getattr(st, k) == v for k, v in VARIANTS["robust_blocked"].items() if k != "T_c")
    # an explicit value always wins over Table 2 and the preset
    assert resolve(Config(variant="robust", N=7, T_c=3, carry_best=False), cstr).record()[
        "N"] == 7


def test_w_con_and_top_ants_derive_from_the_resolved_values(cstr):
    st = resolve(Config(variant="robust", w_TE=2, w_CE=3, w_CS=0.5, N=12), cstr)
    assert st.w_con == pytest.approx(5.5) and isinstance(st.w_con, float)
    assert st.N_t == 2  # round(12 / 5)
    assert resolve(Config(N=2), cstr).N_t == 1  # at least one
    assert resolve(Config(variant="paper"), cstr).w_con == 0.0


@pytest.mark.parametrize("params, message", [
    ({"T_c": "x"}, "cacc: T_c = 'x' must be an integer >= 1; give the control horizon"),
    ({"T_c": 6, "T_p": 5}, r"cacc: T_c = 6 must be an integer in 1..T_p = 5"),
    ({"N": 10, "N_t": 11}, r"cacc: N_t = 11 must lie in 1..N = 10"),
    ({"estimator": "ekf", "mode": "joint"}, "cacc: estimator = 'ekf' estimates the state"),
    ({"estimator_params": {"n_particles": 5}}, "cacc: estimator_params given with estimator "
                                                "= 'colony'"),
    ({"stabilizer": "on"}, "cacc: stabilizer = 'on' but plant cstr"),
    ({"sigma_v": (0.1, 0.2)}, "cacc: sigma_v needs 1 or 1 finite values"),
])
def test_each_resolution_step_refuses_with_one_line(cstr, params, message):
    with pytest.raises(ConfigError, match=message) as err:
        resolve(Config(**params), cstr)
    assert "\n" not in str(err.value)


def test_a_plant_without_a_table2_row_gets_derived_values():
    tank = create_plant("quadruple_tank")
    st = resolve(Config(), tank)
    assert st.estimator_choice != "given" and st.mode in ("joint", "control_only")
    assert isinstance(st.T_p, int) and isinstance(st.N, int) and isinstance(st.sigma_v, tuple)
    assert len(st.sigma_v) == tank.nu
