"""The typed description of a plant that travels with its runs.

What a reader of a run needs to know about its plant -- names and units of the states, inputs
and outputs, which states are controlled and how their errors are scaled for the report, the
success band, the preview, the sampling time, the initial state and input, the constraints --
without the plant's CasADi Functions. :attr:`Plant.info <nmpcbench.core.model.Plant.info>`
builds it once per plant; :class:`~nmpcbench.core.simulate.RunResult` carries it, the metrics
read it, and a study writes it into every run record (``"plant"``), so that a results folder
(summary, tables, trajectories with units) reads with no plant plugin installed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from typing import TYPE_CHECKING, Any

import numpy as np

from nmpcbench.core.model import Signal, measured_states

if TYPE_CHECKING:
    from nmpcbench.core.model import Plant


def _floats(values: Any) -> tuple[float, ...]:
    return tuple(float(v) for v in np.asarray(values, dtype=float).reshape(-1))


def _scalar(value: Any) -> Any:
    return value.item() if isinstance(value, np.generic) else value


@dataclass(frozen=True)
class PlantInfo:
    """A plant's description for records (units: the plant's own; times in ``time_unit``).

    Attributes:
        name, case, problem_id: registry name, case and the paper's problem key.
        states, inputs, outputs: name, unit and description of x (nx), u (nu) and y (ny).
        time_unit: unit of ``dt``, ``duration`` and of every time in the run.
        dt, duration: sampling time and simulated time.
        controlled: indices of the controlled states (into x).
        report_scale: per controlled state, the factor the tracking error is multiplied by
            before the criteria (:mod:`nmpcbench.core.metrics`); ``report_unit`` its unit.
        success_band: allowed |error| per controlled state, state units (inf: no band).
        preview: samples of future reference shown to every controller (None: not declared).
        noise: the noise kind; process_noise_std (nw), measurement_noise_std (ny).
        x0, x_hat0: true initial state and initial estimate (nx); u0: the input before t = 0
            (nu); u_min, u_max: the input bounds (nu).
        unmeasured: indices of the states no output measures directly (empty for a full-state
            measurement).
        constraints: the plant's state and output constraints, each as its
            ``Constraint.describe()`` dict (key, label, kind, unit, scale, bounds; infinite
            bounds as None), in the order of the violation columns.
        params: the plant's scalar physical parameters.
    """

    name: str
    case: str
    problem_id: str
    states: tuple[Signal, ...]
    inputs: tuple[Signal, ...]
    outputs: tuple[Signal, ...]
    time_unit: str
    dt: float
    duration: float
    controlled: tuple[int, ...]
    report_scale: tuple[float, ...]
    report_unit: str
    success_band: tuple[float, ...]
    preview: int | None
    noise: str
    process_noise_std: tuple[float, ...]
    measurement_noise_std: tuple[float, ...]
    x0: tuple[float, ...]
    x_hat0: tuple[float, ...]
    u0: tuple[float, ...]
    u_min: tuple[float, ...]
    u_max: tuple[float, ...]
    unmeasured: tuple[int, ...]
    constraints: tuple[dict[str, Any], ...]
    params: Mapping[str, Any]

    @staticmethod
    def of(plant: Plant) -> PlantInfo:
        """The description of ``plant`` (use :attr:`Plant.info`, which builds it once)."""
        seen = range(plant.n) if plant.full_state else measured_states(plant)
        return PlantInfo(
            name=plant.name, case=plant.case, problem_id=plant.problem_id,
            states=tuple(plant.states), inputs=tuple(plant.inputs),
            outputs=tuple(plant.outputs), time_unit=plant.time_unit, dt=float(plant.dt),
            duration=float(plant.duration), controlled=tuple(plant.reference.indices),
            report_scale=tuple(plant.reference.report_scale),
            report_unit=plant.reference.report_unit,
            success_band=tuple(plant.success_band), preview=plant.preview,
            noise=plant.process_noise.kind,
            process_noise_std=_floats(plant.process_noise.std),
            measurement_noise_std=_floats(plant.measurement_noise.std),
            x0=_floats(plant.x0), x_hat0=_floats(plant.x_hat0), u0=_floats(plant.u0),
            u_min=_floats(plant.u_min), u_max=_floats(plant.u_max),
            unmeasured=tuple(i for i in range(plant.n) if i not in seen),
            constraints=tuple(c.describe() for c in plant.constraints),
            params={k: _scalar(v) for k, v in plant.params.items()
                    if np.isscalar(v) or isinstance(v, str)},
        )

    # sizes and names -----------------------------------------------------------------------
    @property
    def nx(self) -> int:
        return len(self.states)

    @property
    def nu(self) -> int:
        return len(self.inputs)

    @property
    def ny(self) -> int:
        return len(self.outputs)

    @property
    def state_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.states)

    @property
    def state_units(self) -> tuple[str, ...]:
        return tuple(s.unit for s in self.states)

    @property
    def input_units(self) -> tuple[str, ...]:
        return tuple(s.unit for s in self.inputs)

    # JSON ----------------------------------------------------------------------------------
    def to_json(self) -> dict[str, Any]:
        """A JSON-friendly dict (infinite bands as None); ``from_json(to_json())`` equals
        ``self``."""
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        for key in ("states", "inputs", "outputs"):
            d[key] = [asdict(s) for s in d[key]]
        d["success_band"] = [b if math.isfinite(b) else None for b in self.success_band]
        d["constraints"] = [dict(c) for c in self.constraints]
        d["params"] = dict(self.params)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}

    @staticmethod
    def from_json(data: Mapping[str, Any]) -> PlantInfo:
        """The description :meth:`to_json` wrote."""
        d = dict(data)
        for key in ("states", "inputs", "outputs"):
            d[key] = tuple(Signal(**s) for s in d[key])
        d["success_band"] = tuple(math.inf if b is None else float(b)
                                  for b in d["success_band"])
        for key in ("report_scale", "process_noise_std", "measurement_noise_std", "x0",
                    "x_hat0", "u0", "u_min", "u_max"):
            d[key] = tuple(float(v) for v in d[key])
        for key in ("controlled", "unmeasured"):
            d[key] = tuple(int(v) for v in d[key])
        d["constraints"] = tuple(dict(c) for c in d["constraints"])
        d["params"] = dict(d["params"])
        return PlantInfo(**{f.name: d[f.name] for f in fields(PlantInfo)})
