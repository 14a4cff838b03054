"""Local worker processes for studies that never re-run the caller's script.

``multiprocessing``'s spawn and forkserver start methods re-import the parent's ``__main__``
in every worker, so ``run_study(..., workers=2)`` from a script without an
``if __name__ == "__main__":`` guard re-runs the script in each worker (and ends in
``BrokenProcessPool``); fork is unsafe with threads. These workers instead start as
``python -P -m nmpcbench.study.worker_main``: a clean interpreter with the parent's
``sys.path``, which imports nothing of the caller (``-P``: nor anything of the working
directory before it has the parent's path). They work the same from a script, a notebook or the CLI.

Protocol: the parent listens on a local socket (``multiprocessing.connection``, authenticated
with a random key sent on the worker's stdin); each worker connects, receives the parent's
``sys.path`` and then ``(index, task)`` pairs, evaluates ``fn(task)`` and sends back
``(index, ("ok", result))``, ``(index, ("config", message))`` for a ConfigError (bad input:
the caller stops), or ``(index, ("crash", traceback))``. ``None`` ends a worker. A worker that
dies (a segfault in a native library) is reported for its task and replaced.
"""

from __future__ import annotations

import importlib
import os
import secrets
import subprocess
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from multiprocessing.connection import Client, Connection, Listener, wait
from typing import Any, cast

from nmpcbench.core.errors import ConfigError, NmpcbenchError

_CONNECT_TIMEOUT_S = 120.0
_IN_FLIGHT = 2  # tasks sent ahead to each worker


@dataclass(frozen=True)
class WorkerDied:
    """A task whose worker process ended without answering (exit code, stderr tail)."""

    index: int
    returncode: int | None
    task: Any = None


#: BLAS thread pools of a worker: one thread (unless the caller's environment says otherwise).
#: The workers already fill the cores; a BLAS pool's threads wait spinning after a call and
#: take cycles from the other workers, while the matrices of a run are far too small to gain.
_BLAS_THREADS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def _worker_env() -> dict[str, str]:
    env = dict(os.environ)
    for name in _BLAS_THREADS:
        env.setdefault(name, "1")
    return env


class _Worker:
    def __init__(self, listener: Listener, key: bytes) -> None:
        self.proc = subprocess.Popen(
            # -P: the working directory is not put first on sys.path, so a folder holding
            # another `nmpcbench` cannot shadow the installed package
            [sys.executable, "-P", "-m", "nmpcbench.study.worker_main", repr(listener.address)],
            stdin=subprocess.PIPE, env=_worker_env())
        assert self.proc.stdin is not None
        self.proc.stdin.write(key.hex().encode() + b"\n")
        self.proc.stdin.close()
        self.conn: Connection | None = None
        self.tasks: list[int] = []  # sent to it and not answered yet, in order

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout: float = 5.0) -> None:
        if self.conn is not None:
            try:
                self.conn.send(None)
            except OSError:
                pass
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        if self.conn is not None:
            self.conn.close()


class WorkerPool:
    """``n`` worker processes evaluating ``fn`` (a module-level function, named by its
    module and qualified name) on tasks, results in completion order.

    Use as a context manager; leaving it (also by an exception or Ctrl-C) stops every worker.
    """

    def __init__(self, n: int, fn: Callable[[Any], Any]) -> None:
        if n < 1:
            raise ConfigError(f"workers = {n}: give 1 or more")
        self.n, self.fn = n, f"{fn.__module__}:{fn.__qualname__}"
        self._key = secrets.token_bytes(32)
        self._listener = Listener(authkey=self._key)
        self._workers: list[_Worker] = []

    def __enter__(self) -> WorkerPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        for w in self._workers:
            w.stop()
        self._workers = []
        self._listener.close()

    def _start(self) -> _Worker:
        """A new worker, connected (raises if it does not come up)."""
        w = _Worker(self._listener, self._key)
        accepted: list[Connection] = []
        thread = threading.Thread(target=lambda: accepted.append(self._listener.accept()),
                                  daemon=True)
        thread.start()
        deadline = time.monotonic() + _CONNECT_TIMEOUT_S
        while thread.is_alive() and w.alive() and time.monotonic() < deadline:
            thread.join(0.05)
        if not accepted:
            w.proc.kill()
            raise NmpcbenchError(
                f"a worker process did not start (exit code {w.proc.poll()}); run with "
                "--workers 1 to see the error in this process")
        w.conn = accepted[0]
        w.conn.send((list(sys.path), self.fn))
        return w

    def imap_unordered(self, tasks: Iterable[Any]) -> Iterator[tuple[int, Any]]:
        """``(index, fn(task))`` as they finish, ``index`` counting the tasks of ``tasks`` from
        0; a dead worker yields ``(index, WorkerDied)`` for the task it was running (the next
        one sent to it is run by another). A ConfigError in a task is raised here.

        ``tasks`` is read lazily: only the tasks sent and not answered are held, so an
        iterator of any length runs in constant memory. Every worker has up to
        :data:`_IN_FLIGHT` tasks sent ahead, so it starts its next task while this process is
        still handling (writing) the result of the last one."""
        source = enumerate(tasks)
        retry: list[tuple[int, Any]] = []  # sent to a worker that died before starting them
        held: dict[int, Any] = {}  # sent and not answered: index -> task

        def take() -> tuple[int, Any] | None:
            if retry:
                return retry.pop()
            return next(source, None)

        first = take()
        if first is None:
            return
        retry.append(first)
        while len(self._workers) < self.n:
            self._workers.append(self._start())
        busy: dict[Connection, _Worker] = {}

        def feed(w: _Worker) -> None:
            while w.conn is not None and len(w.tasks) < _IN_FLIGHT:
                item = take()
                if item is None:
                    break
                index, task = item
                held[index] = task
                w.tasks.append(index)
                w.conn.send((index, task))
            if w.tasks and w.conn is not None:
                busy[w.conn] = w

        for w in self._workers:
            feed(w)
        while busy:
            for ready in wait(list(busy)):
                conn = cast(Connection, ready)
                w = busy.pop(conn)
                try:
                    index, (kind, payload) = conn.recv()
                except (EOFError, OSError):
                    w.proc.wait()
                    lost = w.tasks[0] if w.tasks else -1
                    dead = WorkerDied(lost, w.proc.returncode, held.pop(lost, None))
                    retry.extend((i, held.pop(i)) for i in reversed(w.tasks[1:]))
                    self._workers.remove(w)
                    w.stop()
                    replacement = self._start()
                    self._workers.append(replacement)
                    feed(replacement)
                    yield dead.index, dead
                    continue
                w.tasks.remove(index)
                held.pop(index, None)
                feed(w)  # before the caller handles the result: the worker keeps going
                if kind == "config":
                    raise ConfigError(payload)
                if kind == "crash":
                    raise NmpcbenchError(f"a worker failed outside the run it executed:\n"
                                         f"{payload}")
                yield index, payload


def _die_with_parent() -> None:
    """On Linux, ask the kernel to end this worker when its parent dies (even by SIGKILL)."""
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes
        import signal

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def serve(address: Any, key: bytes) -> None:
    """A worker's loop (:mod:`nmpcbench.study.worker_main`): connect, then evaluate tasks."""
    _die_with_parent()
    conn = Client(address, authkey=key)
    path, fn_name = conn.recv()
    sys.path[:] = path
    module, _, qualname = fn_name.partition(":")
    fn: Any = importlib.import_module(module)
    for part in qualname.split("."):
        fn = getattr(fn, part)
    while True:
        msg = conn.recv()
        if msg is None:
            break
        index, task = msg
        try:
            answer: tuple[str, Any] = ("ok", fn(task))
        except ConfigError as exc:
            answer = ("config", str(exc))
        except Exception:
            answer = ("crash", traceback.format_exc())
        conn.send((index, answer))
    conn.close()

