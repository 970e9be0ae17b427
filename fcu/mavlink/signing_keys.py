"""MAVLink 2 signing keys: loading (file or environment variable) and the command-line flags.

Keys (``load_key``): from a file (``--signing-key-file FILE``) or an environment variable whose
*name* is given (``--signing-key-env VAR``), never from the command line itself. The text is 64
hex digits (the raw 32-byte key) or a passphrase, hashed with SHA-256 as MAVProxy's
``signing setup PASSPHRASE`` does. The key is never printed, logged or written to a tlog (only
signatures travel); ``KeyInfo.fingerprint`` (first 8 hex digits of SHA-256 of the key) names
it in logs.

No pymavlink here (fcu.mavlink.signing, which re-exports all of this, packs and checks frames):
a program that only declares the flags (``sitl run`` in-process) does not import it.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import stat
from dataclasses import dataclass
from pathlib import Path


class SigningKeyError(ValueError):
    """A signing key that cannot be loaded; the message is one line (never the key)."""


def key_from_text(text: str) -> bytes:
    """32-byte key from 64 hex digits, else SHA-256 of the passphrase (MAVProxy's rule)."""
    s = text.strip()
    if not s:
        raise SigningKeyError("the signing key is empty")
    if len(s) == 64:
        try:
            return bytes.fromhex(s)
        except ValueError:
            pass
    return hashlib.sha256(s.encode("utf-8")).digest()


def fingerprint(key: bytes) -> str:
    """A name for a key that does not reveal it (8 hex digits)."""
    return hashlib.sha256(b"fingerprint:" + key).hexdigest()[:8]


@dataclass(frozen=True)
class KeyInfo:
    """A loaded key and where it came from (for logs: source and fingerprint only)."""

    key: bytes
    source: str
    warning: str | None = None  # e.g. a key file readable by others

    @property
    def fingerprint(self) -> str:
        return fingerprint(self.key)

    def __repr__(self) -> str:  # never the key
        return f"KeyInfo(source={self.source!r}, fingerprint={self.fingerprint})"


def load_key(file: str | None = None, env: str | None = None) -> KeyInfo | None:
    """The key from a file or a named environment variable (None when neither is given)."""
    if file and env:
        raise SigningKeyError("give either a signing key file or a signing key variable, not both")
    if file:
        p = Path(file)
        try:
            text = p.read_text()
            mode = p.stat().st_mode
        except OSError as exc:
            raise SigningKeyError(f"signing key file {p}: cannot read ({exc.strerror})") from None
        except UnicodeDecodeError:
            raise SigningKeyError(f"signing key file {p}: not a text file") from None
        warn = (f"signing key file {p} is readable by group or others (chmod 600 it)"
                if mode & (stat.S_IRGRP | stat.S_IROTH) else None)
        return KeyInfo(key_from_text(text), f"file {p}", warn)
    if env:
        text = os.environ.get(env)
        if text is None:
            raise SigningKeyError(f"signing key variable {env} is not set")
        return KeyInfo(key_from_text(text), f"environment variable {env}")
    return None


def add_key_arguments(p: argparse.ArgumentParser, who: str) -> None:
    """--signing-key-file / --signing-key-env on a command line."""
    g = p.add_mutually_exclusive_group()
    g.add_argument("--signing-key-file", metavar="FILE",
                   help=f"MAVLink 2 signing: {who} signs what it sends and checks what it "
                   "receives with the key in FILE (64 hex digits, or a passphrase hashed "
                   "with SHA-256 as MAVProxy does)")
    g.add_argument("--signing-key-env", metavar="VAR",
                   help="the same, the key taken from environment variable VAR (the key "
                   "itself never goes on the command line)")


def key_from_args(args: argparse.Namespace) -> KeyInfo | None:
    """The key the --signing-key-* flags name (SigningKeyError when it cannot be loaded)."""
    return load_key(getattr(args, "signing_key_file", None),
                    getattr(args, "signing_key_env", None))
