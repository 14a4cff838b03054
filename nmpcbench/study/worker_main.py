"""Entry point of a local worker process (:mod:`nmpcbench.study.workers`).

``python -P -m nmpcbench.study.worker_main ADDRESS`` with the authentication key on stdin. A
module of its own, which nothing imports: run as ``-m``, the package's modules are already
imported (``nmpcbench.study`` imports the runner, which imports ``workers``), and ``-m`` of an
imported module makes runpy warn in every worker.
"""

from __future__ import annotations

import ast
import os
import sys

from nmpcbench.study.workers import serve

if __name__ == "__main__":
    _key = bytes.fromhex(sys.stdin.readline().strip())
    try:
        serve(ast.literal_eval(sys.argv[1]), _key)
    except (KeyboardInterrupt, EOFError, BrokenPipeError, ConnectionResetError):
        pass
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)  # skip interpreter teardown (CasADi plugins), nothing is left to flush
