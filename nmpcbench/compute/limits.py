"""How long a horizon a controller may build for a plant: a memory estimate, checked at build.

Everything a predictive controller builds grows with its horizon: the NLP of the NMPC (its
expression graph, derivatives and IPOPT's workspace), the rollout engine's unrolled horizon
(and, on the compiled path, gcc compiling it), the buffers of the batch. Before building, the
controller estimates the memory from the problem size and refuses a horizon whose estimate
exceeds :data:`BUILD_MEMORY_BUDGET`, naming the longest horizon that fits, instead of filling
the machine's memory (a horizon of 100000 steps once grew a CSTR NMPC past 4 GB).

The estimate is ``horizon * instructions per stage * bytes per instruction + buffers``, with
the instructions per stage of the model (``F`` and ``H`` plus a few per input and controlled
state) and bytes per instruction measured on the shipped plants (resident memory after build,
horizons 100 to 3000, CasADi 3.8, gcc 12 at -O2):

- :data:`NLP_BYTES_PER_INSTRUCTION`: NMPC (CSTR ~0.8 kB, quadrotor ~0.9 kB);
- :data:`SX_BYTES_PER_INSTRUCTION`: an interpreted rollout (~0.5 kB);
- :data:`GCC_BYTES_PER_INSTRUCTION`: compiling a rollout with gcc -O2 (~20 kB: a 1000-step CSTR
  MPPI rollout took gcc 0.9 GB and 18 s).
"""

from __future__ import annotations

from nmpcbench.compute.codegen import find_compiler
from nmpcbench.core.errors import ConfigError
from nmpcbench.core.interfaces import Problem

#: memory one controller build may take, bytes
BUILD_MEMORY_BUDGET = 2_000_000_000
NLP_BYTES_PER_INSTRUCTION = 1_000
SX_BYTES_PER_INSTRUCTION = 600
GCC_BYTES_PER_INSTRUCTION = 20_000


def stage_instructions(problem: Problem) -> int:
    """CasADi instructions of one predicted step: the model's ``F`` and ``H`` and the cost
    terms (a few per input and controlled state)."""
    model = problem.model
    return (model.F.n_instructions() + model.H.n_instructions()
            + 2 * (model.nu + len(problem.controlled)))


def rollout_bytes_per_instruction(path: str) -> int:
    """Bytes per instruction of a rollout built on evaluation ``path`` (``"auto"`` compiles
    when a C compiler is found)."""
    compiled = path == "compiled" or (path == "auto" and find_compiler() is not None)
    return GCC_BYTES_PER_INSTRUCTION if compiled else SX_BYTES_PER_INSTRUCTION


def check_horizon(who: str, key: str, horizon: int, problem: Problem, *,
                  bytes_per_instruction: int, batch_floats_per_step: int = 0,
                  what: str = "its prediction") -> None:
    """Refuse ``horizon`` if building it would take more than the budget (module docstring).

    Args:
        who, key: controller name and parameter, for the message.
        horizon: steps.
        problem: the problem the controller is built for.
        bytes_per_instruction: one of the module's constants.
        batch_floats_per_step: floats the controller's buffers hold per step of horizon
            (batch size times the per-sample inputs and outputs).
        what: what is being built, for the message.
    """
    per_step = stage_instructions(problem) * bytes_per_instruction + 8 * batch_floats_per_step
    estimate = horizon * per_step
    if estimate <= BUILD_MEMORY_BUDGET:
        return
    cap = max(1, BUILD_MEMORY_BUDGET // per_step)
    plant = problem.plant
    raise ConfigError(
        f"{who}: {key} = {horizon} would build {what} in about {estimate / 1e9:.1f} GB "
        f"(~{per_step / 1e3:.0f} kB per step of horizon on {plant.name} {plant.case}), above "
        f"the {BUILD_MEMORY_BUDGET / 1e9:.1f} GB build budget; give a horizon of at most {cap} "
        "steps"
    )
