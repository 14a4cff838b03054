"""Carry the cells of a ``tuned.toml`` written by tuner 1 over to the current tuner, where the
current tuner would tune them identically; the rest are left to be tuned again.

    python studies/analysis/carry_over_tuned.py STUDY.toml OLD/tuned.toml OUT/tuned.toml

Tuner 1 (before ``nmpcbench.study.tuning.TUNER_VERSION`` 2) hashed a cell's run, space and
settings, not its start point, and gave a cell whose key is automatic (NMPC's horizon) no
start point. Tuner 2 starts such a cell from the resolved default. A tuner-1 cell is carried
over when (a) its tuner-1 hash still matches the study (same run, space and settings) and
(b) no searched key of its start point is an automatic one (its start point is the one tuner
1 used): the search is deterministic, so tuner 2 would return the same parameters. It is
written with its tuner-2 hash, start point and space; every other cell is left out, so
``nmpcbench run`` tunes it again. Used once, for studies/recorded/paper_table5_tuned.md
(checked there: re-tuning a carried cell reproduces its parameters exactly).
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
from pathlib import Path

import nmpcbench as nb
from nmpcbench.plugins import registry
from nmpcbench.study import runner
from nmpcbench.study.tuning import (
    cell_basis,
    cell_dims,
    read_tuned,
    tuned_cells,
    untuned_point,
    write_tuned,
)


def tuner1_hash(study, v, label: str) -> str:
    """The hash tuner 1 wrote: run, space and settings, without the start point."""
    d = {"run": runner.cell_run(study, v, label, 0, 0).hash,
         "space": list(study.controller(label).tune),
         "tuning": dataclasses.asdict(study.tuning)}
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def automatic_keys(study, v, label: str) -> list[str]:
    """Searched keys that neither the cell nor the built controller's ``describe()`` gives a
    value (automatic, None): the keys tuner 1 could not start from."""
    from nmpcbench.core.checking import checking
    from nmpcbench.core.simulate import ClosedLoop

    spec = runner.cell_run(study, v, label, 0, 0)
    params = spec.controller_params()
    with checking():
        loop = ClosedLoop(runner.plant_of(spec),
                          registry.create_controller(spec.controller_name, params))
    described = dict(loop.controller.describe())
    return [d.name for d in cell_dims(study, label)
            if params.get(d.name, described.get(d.name)) is None]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("study")
    ap.add_argument("old", type=Path)
    ap.add_argument("out", type=Path)
    a = ap.parse_args()
    study = nb.load_study(a.study)
    old = read_tuned(a.old)
    kept, again = [], []
    for v, label in tuned_cells(study):
        cell = old.get((v.label, label))
        auto = automatic_keys(study, v, label)
        if cell is None or cell[0] != tuner1_hash(study, v, label) or auto:
            why = ("not in the file" if cell is None else
                   f"automatic {auto}" if auto else "run, space or settings changed")
            again.append(f"{v.label} / {label}: {why}")
            continue
        start = untuned_point(study, v, label, cell_dims(study, label))
        kept.append((cell_basis(study, v, label, start), cell[1]))
    write_tuned(a.out, study, kept)
    print(f"carried over {len(kept)} cells to {a.out}; to tune again ({len(again)}):")
    for line in again:
        print("  " + line)


if __name__ == "__main__":
    main()
