"""Where independent units of work run: in this process, in a local process pool, or as Ray tasks.

A *unit* is a picklable call whose result depends only on its arguments (a sweep point, a training
seed, a batch of tuning trials): the same units give the same results on every backend. The caller
keeps what is finished (a sweep writes each point's file as its result arrives, a training seed its
run directory), so an interrupted command resumes by skipping finished units.

- ``serial``: one after the other, in this process.
- ``local`` (default): a pool of ``workers`` processes on this machine (default: the CPU count). A
  worker that dies (killed, out of memory) breaks the pool; the pool is rebuilt and the units that
  had not finished are submitted again, each at most ``retries`` times.
- ``ray``: Ray tasks (the ``dist`` extra, imported only here). ``ray_address`` ``None`` starts a local
  Ray instance; ``"auto"`` joins the cluster this machine belongs to, ``"ray://HOST:PORT"`` a remote
  one. Ray retries a task whose worker dies (``max_retries = retries``); an exception raised by the
  unit itself is not retried.

One progress bar counts the finished units, whichever backend.
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import os
import sys
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, Final, TypeVar

from ffsm_gym.checks import check_positive_int

T = TypeVar("T")
R = TypeVar("R")

BACKENDS: Final = ("serial", "local", "ray")
#: How Ray is installed when ``--backend ray`` finds it missing.
RAY_HINT: Final = "the ray backend needs Ray: pip install 'ffsm-gym[dist]' (or pip install 'ray>=2.9')"


@dataclass(frozen=True)
class Backend:
    """Where the units run (module docstring)."""

    kind: str = "local"  #: ``serial``, ``local`` or ``ray``
    workers: int | None = None  #: processes (local; default the CPU count) or concurrent tasks (ray)
    ray_address: str | None = None  #: ``None``: a local Ray instance; ``"auto"``; ``"ray://HOST:PORT"``
    retries: int = 2  #: resubmissions of a unit whose worker died

    def __post_init__(self) -> None:
        if self.kind not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {self.kind!r}")
        if self.workers is not None:
            check_positive_int("workers", self.workers)
        if isinstance(self.retries, bool) or not isinstance(self.retries, int) or self.retries < 0:
            raise ValueError(f"retries must be a non-negative integer, got {self.retries!r}")
        if self.ray_address is not None and self.kind != "ray":
            raise ValueError(f"ray_address applies to the ray backend only, got backend {self.kind!r}")


def run_units(function: Callable[[T], R], units: Sequence[T], backend: Backend | None = None,
              label: str = "units", progress: bool | None = None) -> Iterator[tuple[int, R]]:
    """Run ``function(unit)`` for every unit; yield ``(index, result)`` as each finishes (any order).

    Args:
        function: a module-level (picklable) function.
        units: its arguments, one per unit (picklable).
        backend: where to run them (default: ``local``).
        label: the progress bar's label.
        progress: show the bar on stderr (``None``: if stderr is a terminal).

    Raises:
        ImportError: for the ray backend without Ray (with the install hint).
        RuntimeError: if a unit's worker died more than ``retries`` times.
        Exception: whatever a unit raised (the remaining units are cancelled).
    """
    backend = Backend() if backend is None else backend
    show = sys.stderr.isatty() if progress is None else progress
    if not units:
        return
    with _Progress(len(units), label, show) as bar:
        runner = {"serial": _serial, "local": _local, "ray": _ray}[backend.kind]
        for index, result in runner(function, units, backend):
            bar.update()
            yield index, result


def _serial(function: Callable[[T], R], units: Sequence[T], backend: Backend) -> Iterator[tuple[int, R]]:
    for i, unit in enumerate(units):
        yield i, function(unit)


def _local(function: Callable[[T], R], units: Sequence[T], backend: Backend) -> Iterator[tuple[int, R]]:
    workers = min(backend.workers or os.cpu_count() or 1, len(units))
    pending = dict(enumerate(units))
    attempts = dict.fromkeys(pending, 0)
    context = multiprocessing.get_context("spawn")  # no fork of a process holding threads (numba, torch)
    while pending:
        pool = concurrent.futures.ProcessPoolExecutor(max_workers=workers, mp_context=context)
        try:
            futures = {pool.submit(function, unit): i for i, unit in pending.items()}
            for i in futures.values():
                attempts[i] += 1
            broken = False
            for future in concurrent.futures.as_completed(futures):
                i = futures[future]
                try:
                    result = future.result()
                except concurrent.futures.process.BrokenProcessPool:
                    broken = True  # a worker died: rebuild the pool, resubmit what did not finish
                    break
                del pending[i]
                yield i, result
            if broken:
                dead = [i for i, n in attempts.items() if i in pending and n > backend.retries]
                if dead:
                    raise RuntimeError(f"the worker of unit {dead[0]} died {attempts[dead[0]]} times "
                                       f"(retries={backend.retries})")
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


def _ray(function: Callable[[T], R], units: Sequence[T], backend: Backend) -> Iterator[tuple[int, R]]:
    try:
        import ray
    except ImportError as exc:
        raise ImportError(RAY_HINT) from exc
    if not ray.is_initialized():
        options: dict[str, Any] = {"ignore_reinit_error": True, "include_dashboard": False,
                                   "log_to_driver": False}
        if backend.ray_address is None:
            options["num_cpus"] = backend.workers or os.cpu_count()
        ray.init(address=backend.ray_address, **options)
    remote = ray.remote(max_retries=backend.retries, num_cpus=1)(function)
    index = {}
    waiting = []
    limit = backend.workers or len(units)
    queue = list(enumerate(units))
    try:
        while queue or waiting:
            while queue and len(waiting) < limit:
                i, unit = queue.pop(0)
                ref = remote.remote(unit)
                index[ref] = i
                waiting.append(ref)
            done, waiting = ray.wait(waiting, num_returns=1)
            for ref in done:
                yield index[ref], ray.get(ref)
    except BaseException:
        for ref in waiting:
            ray.cancel(ref, force=True)
        raise


class _Progress:
    """One bar over all units: tqdm if installed, else a line on stderr; nothing if not shown."""

    def __init__(self, total: int, label: str, show: bool) -> None:
        self.total, self.label, self.show, self.done, self._bar = total, label, show, 0, None

    def __enter__(self) -> _Progress:
        if self.show:
            try:
                from tqdm import tqdm

                self._bar = tqdm(total=self.total, desc=self.label, unit="unit", file=sys.stderr)
            except ImportError:
                self._bar = None
        return self

    def update(self) -> None:
        self.done += 1
        if not self.show:
            return
        if self._bar is not None:
            self._bar.update(1)
        else:
            print(f"\r{self.label}: {self.done}/{self.total}", end="", file=sys.stderr, flush=True)

    def __exit__(self, *exc: object) -> None:
        if self._bar is not None:
            self._bar.close()
        elif self.show:
            print(file=sys.stderr)
