"""nmpcbench: reproducible comparison of non-linear MPC on stochastic plants.

The framework (this package) defines plants and their discretization (:mod:`nmpcbench.model`),
the closed loop (:mod:`nmpcbench.simulate`), metrics, the registry and the CLI. Plants
(``plants/``) and controllers (``controllers/``) plug in through entry points.
"""

__version__ = "0.1.0"
