"""Durable parameter persistence of the fcu: an fsynced journal of whole sets, compacted into
the checksummed QGC .params store.

Layout, beside the store FILE:
- FILE: the checksummed store (fcu.mavlink.paramfile: ``with_checksum``, written atomically:
  temp file, fsync, rename, directory fsync). Other tools read it as a plain .params file.
- FILE.journal: records appended (O_APPEND) and fsynced by a worker thread, one line each:
  ``J1 <crc32 of JSON, 8 hex> {"seq": n, "v": {NAME: value, ...}}``. Every record holds the
  *whole* accepted set, so a record is applied whole or not at all and replay is "the last
  sound record wins" (no dependence between records).

Durability contract (fcu.param_server): an accepted set is ``append``-ed (a constant-time,
non-blocking hand-off); the worker writes and fsyncs every queued record in one batch (group
commit) and then reports each seq in ``results`` (ok or failed). The server sends the
PARAM_VALUE echo only after the result arrives, so an acknowledged value is on disk. When the
worker is idle for ``idle_compact_s`` (or after ``compact_after`` records) it writes the last
set into the store and truncates the journal; a crash between the two replays a journal
whose last record equals the store (idempotent).

After a failed write the worker discards (fails) every queued record until one marked
``resync`` arrives: those records were built on the set the failure lost, and the server,
which rolls back to the last durable set, marks its next record so.

Load (``load``, and ``ParamStore.__init__`` at start): the store, then the last sound journal
record. A torn or damaged record (a write cut short by a kill or a full disk) is never applied;
it is reported in ``notes``. At start the recovered set is compacted into the store at once.
"""

from __future__ import annotations

import collections
import contextlib
import json
import os
import threading
import time
import zlib
from collections.abc import Mapping
from pathlib import Path

from fcu.mavlink import parameters, paramfile

MAGIC = "J1"
HEADER = ("Onboard parameters of the SO(3) attitude fcu: the last accepted set",
          "written atomically by fcu.param_server")


def journal_path(store: str | Path) -> Path:
    """The journal beside a store: FILE.journal."""
    p = Path(store)
    return p.with_name(p.name + ".journal")


def encode(seq: int, values: Mapping[str, float]) -> bytes:
    """One journal record (a whole set), newline-terminated."""
    body = json.dumps({"seq": int(seq), "v": {k: float(v) for k, v in values.items()}},
                      separators=(",", ":"))
    return f"{MAGIC} {zlib.crc32(body.encode()):08x} {body}\n".encode()


def _decode(line: bytes) -> tuple[int, dict[str, float]] | None:
    """(seq, set) of a sound record line (without its newline), or None."""
    try:
        magic, crc, body = line.decode().split(" ", 2)
        if magic != MAGIC or int(crc, 16) != zlib.crc32(body.encode()):
            return None
        obj = json.loads(body)
        values = {str(k): float(v) for k, v in obj["v"].items()}
        return int(obj["seq"]), values
    except (ValueError, KeyError, TypeError, AttributeError, UnicodeDecodeError):
        return None


def read_journal(path: str | Path) -> tuple[list[tuple[int, dict[str, float]]], list[str]]:
    """The sound records of a journal file in file order, and notes on what was not applied
    (a torn last record, a damaged one). A missing journal is ([], [])."""
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        return [], []
    except OSError as exc:
        return [], [f"{path}: cannot be read ({exc.strerror}); not replayed"]
    records, notes = [], []
    lines = data.split(b"\n")
    tail = lines.pop()  # after the last newline: b"" unless the last record is torn
    for n, line in enumerate(lines, 1):
        if not line:
            continue
        rec = _decode(line)
        if rec is None:
            last = n == len(lines) and not tail
            notes.append(f"{path}: {'torn last' if last else 'damaged'} record (line {n}) "
                         "ignored, never applied")
        else:
            records.append(rec)
    if tail:
        notes.append(f"{path}: torn last record (line {len(lines) + 1}, {len(tail)} bytes, "
                     "cut short) ignored, never applied")
    return records, notes


def _sound_set(values: Mapping[str, float]) -> bool:
    if set(values) - set(parameters.BY_NAME):
        return False
    return parameters.check_set(parameters.defaults() | dict(values)) is None


def load(path: str | Path) -> tuple[dict[str, float] | None, list[str]]:
    """What a restart flies from a store: the checked store (defaults under it), then the last
    sound journal record; (None, notes) when neither exists. ParamFileError when the store is
    corrupt (as fcu.cli treats it). No side effects."""
    p = Path(path)
    base = None
    if p.exists():
        base = parameters.defaults() | paramfile.read_checked(p)
    records, notes = read_journal(journal_path(p))
    for _, values in reversed(records):
        if _sound_set(values):
            return parameters.defaults() | values, notes
        notes.append(f"{journal_path(p)}: a record is not a valid set; skipped")
    return base, notes


class ParamStore:
    """Durable persistence of accepted parameter sets (see the module docstring)."""

    HEADER = HEADER

    def __init__(self, path: str | Path, compact_after: int = 32,
                 idle_compact_s: float = 0.2) -> None:
        self.path = Path(path)
        self.journal_path = journal_path(self.path)
        self.compact_after = compact_after
        self.idle_compact_s = idle_compact_s
        self.writes = 0  # store files written (compactions)
        self.appends = 0  # journal records made durable
        self.errors = 0  # failed journal writes (each fails its whole batch)
        self.compact_errors = 0
        self.last_error: str | None = None
        self.notes: list[str] = []  # what recovery found, for the server to report
        self.results: collections.deque[tuple[int, bool, str | None]] = collections.deque()
        self.stale_temps = self.remove_stale_temps(self.path)
        self._pre = parameters.defaults()  # the set fcu.cli loaded: defaults | store file
        with contextlib.suppress(paramfile.ParamFileError, OSError):
            if self.path.exists():
                self._pre |= paramfile.read_checked(self.path)
        self.recovered: dict[str, float] | None = None  # the journal's set, when newer
        self._attached = False
        self._fd: int | None = None
        self._records = 0  # records in the journal since the last compaction
        self._last: dict[str, float] | None = None  # the newest durable set
        self._broken = False
        self._q: collections.deque[tuple[int, dict[str, float], bool]] = collections.deque()
        self._seq = 0
        self._done = 0  # the highest seq processed (written, failed or discarded)
        self._cv = threading.Condition()
        self._stop = False
        self._recover()
        self._done = self._seq
        self.writable_error = self._probe()
        self._thread = threading.Thread(target=self._run, name="param-store", daemon=True)
        self._thread.start()

    # -- start -----------------------------------------------------------------------------

    @staticmethod
    def remove_stale_temps(path: Path) -> int:
        """Delete temporary files a killed writer left beside path; how many."""
        n = 0
        parent = path.parent if str(path.parent) else Path(".")
        for tmp in parent.glob(f".{path.name}.*.tmp"):
            try:
                tmp.unlink()
                n += 1
            except OSError:
                pass
        return n

    def _recover(self) -> None:
        """Replay the journal over the store; compact the result into the store at once."""
        records, self.notes = read_journal(self.journal_path)
        for seq, values in reversed(records):
            if _sound_set(values):
                self.recovered = parameters.defaults() | values
                self._seq = seq
                break
            self.notes.append(f"{self.journal_path}: record {seq} is not a valid set; skipped")
        if self.recovered is not None:
            self.notes.append(f"replayed the journal: {len(records)} record(s), the last "
                              f"(seq {self._seq}) applied over {self.path.name}")
            self._last = dict(self.recovered)
            try:
                self._write([self.recovered])
                self._truncate_journal()
            except OSError as exc:
                self.last_error = f"compaction at start failed: {exc}"
        elif records or self.notes:
            with contextlib.suppress(OSError):
                self._truncate_journal()

    def _probe(self) -> str | None:
        """Why the journal cannot be written (missing or read-only folder, ...), or None."""
        try:
            self._open()
        except OSError as exc:
            return f"{self.journal_path}: {exc.strerror or exc}"
        return None

    def merge_recovered(self, values: Mapping[str, float]) -> dict[str, float]:
        """values (the set fcu.cli built: defaults, store, --params) with the journal's newer
        values where values still holds the store's (so a --params value wins)."""
        out = dict(values)
        if self.recovered is not None:
            for k, v in self.recovered.items():
                if out.get(k) == self._pre.get(k):
                    out[k] = v
        return out

    def attach(self) -> None:
        """The server takes over (``save`` no longer merges the journal)."""
        self._attached = True

    # -- the hand-off ------------------------------------------------------------------------

    def append(self, values: Mapping[str, float], resync: bool = False) -> int:
        """Queue a whole set for the journal without blocking; its seq (``results`` reports
        it). ``resync``: write it even after a failed write (see the module docstring)."""
        with self._cv:
            self._seq += 1
            seq = self._seq
            self._q.append((seq, dict(values), resync))
            self._cv.notify()
        return seq

    def save(self, values: Mapping[str, float]) -> None:
        """Persist a whole set (fcu.cli, with --params, before the loop starts)."""
        v = dict(values) if self._attached else self.merge_recovered(values)
        self.append(v, resync=True)

    def flush(self, timeout_s: float = 5.0) -> bool:
        """Wait (bounded) until everything queued is processed; True when it was. Tests and
        shutdown only: never from the control loop."""
        with self._cv:
            target = self._seq
        end = time.monotonic() + timeout_s
        while self._done < target and time.monotonic() < end:
            time.sleep(0.002)
        return self._done >= target

    def close(self, timeout_s: float = 5.0) -> None:
        """Write what is queued, compact, stop the worker."""
        with self._cv:
            self._stop = True
            self._cv.notify()
        self._thread.join(timeout_s)
        if self._fd is not None:
            with contextlib.suppress(OSError):
                os.close(self._fd)
            self._fd = None

    # -- the worker ----------------------------------------------------------------------------

    def _run(self) -> None:
        while True:
            with self._cv:
                if not self._q and not self._stop:
                    self._cv.wait(self.idle_compact_s if self._records else None)
                batch = list(self._q)
                self._q.clear()
                stop = self._stop
            if batch:
                self._write_batch(batch)
                if self._records >= self.compact_after:
                    self._compact()
            elif self._records:
                self._compact()
            if stop and not batch:
                return

    def _open(self) -> int:
        if self._fd is None:
            existed = self.journal_path.exists()
            self._fd = os.open(self.journal_path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
            if not existed:
                self._fsync_dir()
        return self._fd

    def _fsync_dir(self) -> None:
        paramfile.fsync_dir(self.path.parent if str(self.path.parent) else Path("."))

    def _write_batch(self, batch: list[tuple[int, dict[str, float], bool]]) -> None:
        status: list[tuple[int, bool | None]] = []  # None: to be written
        broken = self._broken
        data = bytearray()
        last = None
        for seq, values, resync in batch:
            if broken and not resync:
                status.append((seq, False))
                continue
            broken = False
            status.append((seq, None))
            data += encode(seq, values)
            last = values
        err = None
        if data:
            size = None
            try:
                fd = self._open()
                size = os.fstat(fd).st_size
                view = memoryview(bytes(data))
                while view:
                    view = view[os.write(fd, view):]
                os.fsync(fd)
            except OSError as exc:
                err = f"{self.journal_path}: {exc.strerror or exc}"
                self.errors += 1
                self.last_error = err
                self._broken = True
                if self._fd is not None:  # take a partial record back out, if we can
                    with contextlib.suppress(OSError):
                        if size is not None:
                            os.ftruncate(self._fd, size)
                    with contextlib.suppress(OSError):
                        os.close(self._fd)
                    self._fd = None
            else:
                self._broken = False
                self._last = last
                n = sum(1 for _, s in status if s is None)
                self.appends += n
                self._records += n
        for seq, s in status:
            ok = (err is None) if s is None else False
            why = (err if s is None else "discarded: an earlier write of the store failed")
            self.results.append((seq, ok, None if ok else why))
            self._done = seq

    def _compact(self) -> None:
        """The newest durable set into the store; then the journal is emptied."""
        if self._last is None:
            self._records = 0
            return
        try:
            self._write([self._last])
            self._truncate_journal()
            self._records = 0
        except OSError as exc:
            self.compact_errors += 1
            self.last_error = f"{self.path}: compaction failed ({exc.strerror or exc})"
            self._records = 0  # the journal still holds the set; retried after the next write

    def _truncate_journal(self) -> None:
        if self._fd is not None:
            os.ftruncate(self._fd, 0)
            os.fsync(self._fd)
        elif self.journal_path.exists():
            with open(self.journal_path, "r+b") as fh:
                fh.truncate(0)
                os.fsync(fh.fileno())

    def _write(self, sets: list[dict[str, float]]) -> None:
        """Write the last of sets into the checksummed store, atomically."""
        text = paramfile.render(sets[-1], "params", self.HEADER)
        paramfile.write_atomic(self.path, paramfile.with_checksum(text))
        self.writes += 1
