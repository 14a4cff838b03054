"""Controllers and estimators that plug into nmpcbench (entry points in pyproject.toml)."""
