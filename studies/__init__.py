"""The studies that ship with nmpcbench (package data ``nmpcbench.studies``): the TOML files,
the paper's values (``paper/``) and the regression baselines (``baselines/``). Run one by name
from any folder: ``nmpcbench run quick`` or ``nb.run_study("quick", out)``."""
