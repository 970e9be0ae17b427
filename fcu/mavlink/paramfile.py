"""Parameter files: QGroundControl .params (read/write), NAME VALUE and NAME,VALUE .parm
(read/write), and YAML (read/write).

QGC .params: ``#`` header lines, then tab-separated ``sysid compid name value type`` with type
a MAV_PARAM_TYPE (9 REAL32, 6 INT32); on read the type must be one of those two and, for a
parameter of the table, its declared type (refused with the line number otherwise). Writes
are atomic: a temporary file in the same directory, flushed and fsynced, then renamed over the
target, so a reader (or a crash) sees the old file or the new one, never a torn one.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import tempfile
from collections.abc import Iterable, Mapping
from pathlib import Path

import yaml

from fcu.mavlink.parameters import BY_NAME, NAME_RE, ParamType
from fcu.mavlink.textfiles import TextFileError, load_yaml, read_text

FORMATS = ("params", "parm", "yaml")


class ParamFileError(ValueError):
    """A parameter file that cannot be read; the message is one line naming file and line."""


def _typed(name: str, value: float) -> int | float:
    """The value as the declared type of the parameter (REAL32 when undeclared)."""
    spec = BY_NAME.get(name)
    if spec is not None and spec.ptype is ParamType.INT32:
        return int(value)
    return float(value)


def _fmt_value(name: str, value: float) -> str:
    return repr(_typed(name, value))


def render(values: Mapping[str, float], fmt: str = "params", header: Iterable[str] = (),
           sysid: int = 1, compid: int = 1) -> str:
    """The text of a parameter file in format ``fmt`` ("params", "parm" or "yaml")."""
    for name in values:
        if not NAME_RE.match(name):
            raise ValueError(f"parameter name {name!r} is not 1-16 chars of A-Z, 0-9, _")
    head = [f"# {h}" if h else "#" for h in header]
    if fmt == "params":
        lines = head + ["# Vehicle-Id\tComponent-Id\tName\tValue\tType"]
        for name, value in values.items():
            spec = BY_NAME.get(name)
            ptype = int(spec.ptype) if spec is not None else int(ParamType.REAL32)
            lines.append(f"{sysid}\t{compid}\t{name}\t{_fmt_value(name, value)}\t{ptype}")
        return "\n".join(lines) + "\n"
    if fmt == "parm":
        lines = head + [f"{name},{_fmt_value(name, value)}" for name, value in values.items()]
        return "\n".join(lines) + "\n"
    if fmt == "yaml":
        body = yaml.safe_dump({k: _typed(k, v) for k, v in values.items()}, sort_keys=False)
        return "\n".join(head) + ("\n" if head else "") + body
    raise ValueError(f"unknown parameter file format {fmt!r}; expected one of {FORMATS}")


def write_atomic(path: str | Path, text: str) -> None:
    """Write text to path atomically (temp file + fsync + rename + directory fsync)."""
    p = Path(path)
    directory = p.parent if str(p.parent) else Path(".")
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=directory)
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, p)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    fsync_dir(directory)


def fsync_dir(directory: str | Path) -> None:
    """fsync a directory, so that a file created or renamed in it survives a power loss;
    a directory that cannot be opened is left as it is (the file's own fsync still holds)."""
    try:
        dfd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(dfd)
    finally:
        os.close(dfd)


def write(path: str | Path, values: Mapping[str, float], fmt: str = "params",
          header: Iterable[str] = ()) -> None:
    """Write a parameter file atomically."""
    write_atomic(path, render(values, fmt, header))


CHECKSUM_PREFIX = "# checksum sha256:"


def with_checksum(text: str) -> str:
    """text followed by a last line ``# checksum sha256:HEX`` over every byte before it (a
    comment: other readers skip it)."""
    if not text.endswith("\n"):
        text += "\n"
    return f"{text}{CHECKSUM_PREFIX}{hashlib.sha256(text.encode()).hexdigest()}\n"


def verify_checksum(text: str, source: str = "<params>") -> None:
    """ParamFileError unless text ends with a checksum line that matches what precedes it
    (so a cut, torn or edited file is detected)."""
    body, sep, last = text.rstrip("\n").rpartition("\n")
    if not last.startswith(CHECKSUM_PREFIX):
        raise ParamFileError(f"{source}: no checksum line at the end (cut short, or not "
                             "written by the fcu)")
    want = last[len(CHECKSUM_PREFIX):].strip()
    got = hashlib.sha256((body + sep).encode()).hexdigest()
    if want != got:
        raise ParamFileError(f"{source}: checksum mismatch (the file was altered or damaged)")


def read_checked(path: str | Path) -> dict[str, float]:
    """Read a file written with ``with_checksum`` (the fcu's parameter store); ParamFileError
    when it cannot be read, its checksum does not match, or it does not parse."""
    text = _read_text(path)
    verify_checksum(text, str(path))
    return parse(text, str(path))


def _number(text: str, where: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise ParamFileError(f"{where}: value {text!r} is not a number") from None


_TYPES = {int(t): t.name for t in ParamType}


def _check_type(name: str, text: str, where: str) -> None:
    """The Type column of a QGC line: a MAV_PARAM_TYPE we carry (6 INT32, 9 REAL32), and the
    table's type for a parameter of the table (a REAL32 given as 6 would be C-cast wrongly
    by a ground station that trusts the column)."""
    try:
        code = int(text)
    except ValueError:
        raise ParamFileError(f"{where}: type {text!r} is not a MAV_PARAM_TYPE number") from None
    if code not in _TYPES:
        raise ParamFileError(f"{where}: {name}: type {code} is not supported (expected "
                             f"{', '.join(f'{k} {v}' for k, v in sorted(_TYPES.items()))})")
    spec = BY_NAME.get(name)
    if spec is not None and code != int(spec.ptype):
        raise ParamFileError(f"{where}: {name} is {spec.ptype.name} (type {int(spec.ptype)}), "
                             f"the file says type {code} ({_TYPES[code]})")


def parse(text: str, source: str = "<params>") -> dict[str, float]:
    """Parse any supported format (detected from the content). Names are checked for form
    only; whether they are known is for the caller to decide."""
    stripped = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if stripped and ":" in stripped[0] and "\t" not in stripped[0] and "," not in stripped[0]:
        try:
            data = load_yaml(text, source)
        except TextFileError as exc:
            raise ParamFileError(str(exc)) from None
        if not isinstance(data, dict):
            raise ParamFileError(f"{source}: expected a mapping of NAME: value")
        out: dict[str, float] = {}
        for k, v in data.items():
            if not isinstance(k, str) or not NAME_RE.match(k):
                raise ParamFileError(f"{source}: bad parameter name {k!r}")
            if isinstance(v, bool) or not isinstance(v, int | float):
                raise ParamFileError(f"{source}: {k} = {v!r} is not a number")
            out[k] = float(v)
        return out
    out = {}
    for lineno, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        where = f"{source}:{lineno}"
        if "\t" in s:
            fields = s.split("\t")
            if len(fields) != 5:
                raise ParamFileError(f"{where}: expected 5 tab-separated fields "
                                     "(sysid compid name value type)")
            name, value = fields[2].strip(), fields[3].strip()
            _check_type(name, fields[4].strip(), where)
        elif "," in s:
            parts = [x.strip() for x in s.split(",")]
            if len(parts) != 2:
                raise ParamFileError(f"{where}: expected NAME,VALUE")
            name, value = parts
        else:
            parts = s.split()
            if len(parts) == 5:  # space-separated QGC line
                name, value = parts[2], parts[3]
                _check_type(name, parts[4], where)
            elif len(parts) == 2:
                name, value = parts
            else:
                raise ParamFileError(f"{where}: expected NAME VALUE, NAME,VALUE or a QGC line")
        if not NAME_RE.match(name):
            raise ParamFileError(f"{where}: bad parameter name {name!r} (1-16 chars of A-Z, "
                                 "0-9, _)")
        if name in out:
            raise ParamFileError(f"{where}: {name} appears twice")
        out[name] = _number(value, where)
    return out


def _read_text(path: str | Path) -> str:
    try:
        return read_text(path, "parameter file")
    except TextFileError as exc:
        raise ParamFileError(str(exc)) from None


def read(path: str | Path) -> dict[str, float]:
    """Read a parameter file of any supported format."""
    return parse(_read_text(path), str(path))
