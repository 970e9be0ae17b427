"""Running a campaign's cases: work units, the runners, the backends, the progress bar.

Work units ("chunks") are lists of cases. A chunk runs in one place, with one of two runners:

- ``reference``: sitl.runner.run, one case after the other (the SITL's own runner);
- ``batched`` and ``auto`` (default): the compiled kernels (sitl.campaign.batch.run_batch,
  sitl.kernels.compiled), all the chunk's cases at once, one lane each, on every core of a
  serial run (one thread per pool or dask worker: the workers are the parallelism there).
  The same bits as the reference runner; cases the kernels cannot run (``batch.unsupported``:
  faults, --nav estimator, 6 DOF, gusts, ...) go to the reference runner, and ``execute``
  says so on stderr.

Rows come from the same statistics whichever runner flew the case (sitl.kernels.trace:
``batch.row_of_result`` for reference runs), so the table does not depend on the runner.

Backends: ``serial`` (this process), ``processes`` (a pool of local processes, one per core
by default; concurrent.futures with the forkserver start method) and ``dask`` (dask.distributed,
a scheduler at ``tcp://HOST:PORT`` whose workers can import this project). Every case's
result depends only on the case, so every backend, runner and chunking gives the same table.
Results are appended to the store as each chunk returns; an interrupt (Ctrl-C) cancels what
has not started and leaves the finished rows for the next run.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from typing import Any

from fcu.vehicle import Vehicle
from sitl.campaign import batch as campaign_batch
from sitl.campaign.cases import Case
from sitl.runner import run
from sitl.scenarios import problem_for

RUNNERS = ("auto", "batched", "reference")
BACKENDS = ("serial", "processes", "dask")
#: Lanes per batched chunk: enough to fill the kernels' blocks of lanes on every core and to
#: amortise a batch's set-up (sitl.campaign.batch), few enough to keep the cores busy, the
#: memory small and the progress bar moving.
BATCH_MAX = 512
BATCH_MIN = 32


def fallback_note(vehicle: Vehicle, cases: Sequence[Case]) -> str:
    """One line naming the cases the kernels cannot run, and why ("" when there are none)."""
    why: dict[str, int] = {}
    for c in cases:
        r = campaign_batch.unsupported(c.spec(vehicle))
        if r is not None:
            why[r] = why.get(r, 0) + 1
    if not why:
        return ""
    n = sum(why.values())
    reasons = ", ".join(f"{k} ({v})" for k, v in sorted(why.items()))
    return (f"campaign: {n} of {len(cases)} cases run on the reference runner, which the "
            f"compiled kernels do not replace for: {reasons}")


class BackendError(RuntimeError):
    """A backend that cannot start (say, no dask.distributed); the message is one line."""


def run_chunk(vehicle: Vehicle, cases: Sequence[Case], runner: str, threads: int = 0
              ) -> list[tuple[str, dict[str, Any]]]:
    """Run cases; return (case_id, result columns) for each, in order. ``threads``: for the
    kernels, 0 every core, 1 this thread only (a pool or dask worker)."""
    problems: dict[str, Any] = {}  # one design problem per flight mode of the chunk
    specs = []
    for c in cases:
        mode = c.design.mode
        if mode not in problems:
            problems[mode] = problem_for(vehicle, mode)
        specs.append(c.spec(vehicle, problems[mode]))
    row_of = campaign_batch.row_of_result
    if runner == "reference":
        return [(c.case_id, row_of(run(sp))) for c, sp in zip(cases, specs, strict=True)]
    rows_of: list[dict[str, Any] | None] = [None] * len(cases)
    groups: dict[Any, list[int]] = {}
    for i, sp in enumerate(specs):
        if campaign_batch.unsupported(sp) is None:
            groups.setdefault(campaign_batch.batch_key(sp), []).append(i)
        else:
            rows_of[i] = row_of(run(sp))
    for idx in groups.values():
        rows = campaign_batch.run_batch([specs[i] for i in idx], threads=threads)
        for i, row in zip(idx, rows, strict=True):
            rows_of[i] = row
    return [(c.case_id, row) for c, row in zip(cases, rows_of, strict=True)]


def chunks(cases: Sequence[Case], runner: str, workers: int,
           batch: int | None = None) -> list[list[Case]]:
    """Work units. Reference runner: a few cases each. Batched: cases of one Ts together
    (they update together), one chunk per worker within [BATCH_MIN, BATCH_MAX] lanes (or
    ``batch``). Chunks come smallest Ts first: the costliest first, so the pool ends evenly."""
    if not cases:
        return []
    if runner == "reference":
        size = batch or (1 if workers <= 1 else max(1, min(8, len(cases) // (4 * workers))))
        return [list(cases[i:i + size]) for i in range(0, len(cases), size)]
    order = sorted(cases, key=lambda c: (c.ts_us, c.case_id))
    size = batch or max(BATCH_MIN, min(BATCH_MAX, math.ceil(len(cases) / workers)))
    return [order[i:i + size] for i in range(0, len(order), size)]


@dataclass
class Executor:
    """Where chunks run: 'serial', 'processes' (``workers`` local processes) or 'dask'
    (``scheduler`` address)."""

    backend: str = "processes"
    workers: int = 0  # 0: every core (processes) / the cluster's threads (dask)
    scheduler: str | None = None
    connect_timeout_s: float = 30.0

    def n_workers(self) -> int:
        if self.backend == "serial":
            return 1
        if self.backend == "processes":
            return self.workers or os.cpu_count() or 1
        return self.workers or 2

    def map(self, vehicle: Vehicle, work: list[list[Case]], runner: str
            ) -> Iterator[list[tuple[str, dict[str, Any]]]]:
        """Results of the chunks as they complete (in any order)."""
        if self.backend == "serial":
            for ch in work:
                yield run_chunk(vehicle, ch, runner, 0 if self.workers <= 1 else self.workers)
        elif self.backend == "processes":
            yield from self._processes(vehicle, work, runner)
        elif self.backend == "dask":
            yield from self._dask(vehicle, work, runner)
        else:
            raise BackendError(f"unknown backend {self.backend!r}; expected "
                               f"{', '.join(BACKENDS)}")

    def _processes(self, vehicle: Vehicle, work: list[list[Case]], runner: str
                   ) -> Iterator[list[tuple[str, dict[str, Any]]]]:
        # forkserver: workers fork from a clean server that has imported this module once
        # (no thread of this process is inherited, no per-worker import cost).
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(["sitl.campaign.execute", "sitl.kernels.compiled"])
        pool = ProcessPoolExecutor(max_workers=min(self.n_workers(), max(1, len(work))),
                                   mp_context=ctx)
        try:
            pending: set[Future] = {pool.submit(run_chunk, vehicle, ch, runner, 1)
                                    for ch in work}
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for f in done:
                    yield f.result()
        finally:
            pool.shutdown(wait=True, cancel_futures=True)

    def _dask(self, vehicle: Vehicle, work: list[list[Case]], runner: str
              ) -> Iterator[list[tuple[str, dict[str, Any]]]]:
        dd = import_distributed()
        try:
            client = dd.Client(self.scheduler, timeout=self.connect_timeout_s,
                               set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise BackendError(f"cannot reach the dask scheduler {self.scheduler}: "
                               f"{str(exc).splitlines()[0] if str(exc) else exc!r}") from None
        try:
            vfut = client.scatter(vehicle, broadcast=True)
            futs = [client.submit(run_chunk, vfut, ch, runner, 1, pure=False) for ch in work]
            try:
                for f in dd.as_completed(futs, loop=client.loop):
                    yield f.result()
            finally:
                client.cancel(futs)
        finally:
            client.close()


def import_distributed() -> Any:
    """The dask.distributed module, or BackendError (one line) when it is not installed."""
    try:
        import distributed
    except ImportError:
        raise BackendError("--scheduler needs dask.distributed, which is not installed "
                           "(pip install 'dask[distributed]', or '.[dev]')") from None
    return distributed


class Progress:
    """A rich progress bar on stderr (cases done of the total, cases/s, time left)."""

    def __init__(self, total: int, done: int, label: str, quiet: bool = False) -> None:
        self.quiet = quiet
        self.t0 = time.perf_counter()
        self.new = 0
        if quiet:
            return
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )
        from rich.progress import Progress as RichProgress

        self._p = RichProgress(TextColumn("{task.description}"), BarColumn(),
                               MofNCompleteColumn(), TextColumn("{task.fields[rate]}"),
                               TimeElapsedColumn(), TimeRemainingColumn(),
                               console=Console(stderr=True))
        self._task = self._p.add_task(label, total=total, completed=done, rate="")
        self._p.start()

    def advance(self, n: int) -> None:
        self.new += n
        if self.quiet:
            return
        dt = time.perf_counter() - self.t0
        self._p.update(self._task, advance=n,
                       rate=f"{self.new / dt:.1f} cases/s" if dt > 0 else "")

    def close(self) -> None:
        if not self.quiet:
            self._p.stop()


def execute(vehicle: Vehicle, pending: Sequence[Case], executor: Executor, runner: str,
            on_rows: Callable[[list[tuple[str, dict[str, Any]]]], None],
            batch: int | None = None) -> None:
    """Run pending cases on the executor; ``on_rows`` gets each chunk's results. Cases the
    kernels cannot run are named on stderr (one line) when the runner is not 'reference'."""
    if runner != "reference" and pending:
        note = fallback_note(vehicle, pending)
        if note:
            print(note, file=sys.stderr)
    work = chunks(pending, runner, executor.n_workers(), batch)
    for rows in executor.map(vehicle, work, runner):
        on_rows(rows)
