"""State estimators usable by any controller by name (``estimator = "ekf"`` in a config).

Each class follows :class:`nmpcbench.core.interfaces.Estimator` (``build(problem)``,
``reset(rng)``, ``update(k, y, u_prev)``) and has a frozen ``Config`` that checks its own
ranges. Controllers compose them through :class:`nmpcbench.plugins.estimating.Estimating`.
"""
