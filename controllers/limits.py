"""Moved to :mod:`nmpcbench.compute.limits` (the framework owns what plugins share); this name
keeps existing imports working."""

from nmpcbench.compute.limits import (
    BUILD_MEMORY_BUDGET,
    GCC_BYTES_PER_INSTRUCTION,
    NLP_BYTES_PER_INSTRUCTION,
    SX_BYTES_PER_INSTRUCTION,
    check_horizon,
    rollout_bytes_per_instruction,
    stage_instructions,
)

__all__ = ["BUILD_MEMORY_BUDGET", "GCC_BYTES_PER_INSTRUCTION", "NLP_BYTES_PER_INSTRUCTION",
           "SX_BYTES_PER_INSTRUCTION", "check_horizon", "rollout_bytes_per_instruction",
           "stage_instructions"]
