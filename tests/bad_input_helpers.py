"""The bad-input contract, asserted once: a study file that is wrong is refused by
``load_study`` and by ``nmpcbench run`` with exit 2 and one line naming the file, before
anything is written."""

from pathlib import Path

import pytest

import nmpcbench as nb
from nmpcbench.cli import main


def assert_refused_at_load(path: Path, out: Path, capsys, match: str) -> None:
    with pytest.raises(nb.ConfigError, match=match):
        nb.load_study(path)
    assert main(["run", str(path), "--out", str(out), "--quiet", "--no-plots"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and str(path) in err[0], err
    assert "Traceback" not in err[0]
    assert not out.exists(), "nothing may be written before the input is checked"
