"""The link's message authentication and its key file (docs/link.md,
"Authentication"): HMAC-SHA256 (RFC 2104, Python's ``hmac``) with a
pre-shared 32-byte key, the tag truncated to :data:`TAG_BYTES`, compared in
constant time (``hmac.compare_digest``). The board's end is
runtime_c/apps/board/link/link_mac.c (libsodium's HMAC); both are checked against
RFC 4231's vectors (runtime_c/tests/board/link/rfc4231_hmac_sha256.txt).

A key file is the key in hex (64 digits) and a newline, mode 0600:
``runtime_py keygen`` writes one (:func:`write_key`), and the board, the HMI
and the link tools read one (:func:`read_key`, which refuses a file readable
by group or others).
"""
from __future__ import annotations

import hashlib
import hmac
import os
import secrets
import stat
from pathlib import Path

from runtime_py.contracts import LINK_KEY_BYTES as KEY_BYTES, LINK_TAG_BYTES as TAG_BYTES

KEY_FILE_NAME = "link.key"


class KeyError_(Exception):
    """A key file that cannot be used: the message names it and why (one line)."""


def hmac_sha256(key: bytes, data: bytes) -> bytes:
    """The whole HMAC-SHA256 of ``data`` (32 bytes), for a key of any length."""
    return hmac.new(key, data, hashlib.sha256).digest()


def tag(key: bytes, data: bytes) -> bytes:
    """The link's tag of ``data``: HMAC-SHA256 with the 32-byte key, truncated."""
    if len(key) != KEY_BYTES:
        raise ValueError(f"a link key is {KEY_BYTES} bytes, not {len(key)}")
    return hmac_sha256(key, data)[:TAG_BYTES]


def verify(key: bytes, data: bytes, mac: bytes) -> bool:
    """True if ``mac`` is ``data``'s tag under ``key`` (constant time)."""
    return hmac.compare_digest(tag(key, data), bytes(mac))


def default_key_path() -> Path:
    """The user's key file: ``$XDG_CONFIG_HOME/stewart/link.key`` (default
    ``~/.config/stewart/link.key``)."""
    base = os.environ.get("XDG_CONFIG_HOME") or str(Path.home() / ".config")
    return Path(base) / "stewart" / KEY_FILE_NAME


def new_key() -> bytes:
    """32 bytes from the operating system's CSPRNG (``secrets``)."""
    return secrets.token_bytes(KEY_BYTES)


def write_key(path: Path, key: bytes | None = None, force: bool = False) -> Path:
    """Write a key file (mode 0600, created so: never readable by others, not
    even for an instant), atomically (a temporary file renamed over it); an
    existing file is kept unless ``force`` (KeyError_ names it)."""
    path = Path(path)
    key = new_key() if key is None else key
    if len(key) != KEY_BYTES:
        raise ValueError(f"a link key is {KEY_BYTES} bytes, not {len(key)}")
    if path.exists() and not force:
        raise KeyError_(f"{path} exists: keep it, or replace it with --force (the board and "
                        "every PC need the new one then)")
    path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(key.hex() + "\n")
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def read_key(path: Path) -> bytes:
    """The key of a key file; KeyError_ (one line naming the file) if it is
    missing, not a regular file, readable by group or others, or not 64 hex
    digits on one line."""
    path = Path(path)
    try:
        st = path.stat()
    except OSError as exc:
        raise KeyError_(f"key file {path}: {exc.strerror or exc}") from None
    if not stat.S_ISREG(st.st_mode):
        raise KeyError_(f"key file {path}: not a regular file")
    if st.st_mode & 0o077:
        raise KeyError_(f"key file {path}: readable by others (mode {st.st_mode & 0o777:03o}): "
                        "chmod 600 it")
    try:
        text = path.read_bytes()[:200].decode("ascii").rstrip("\r\n")
        key = bytes.fromhex(text) if len(text) == 2 * KEY_BYTES else b""
    except (OSError, UnicodeDecodeError, ValueError):
        key = b""
    if len(key) != KEY_BYTES:
        raise KeyError_(f"key file {path}: not a key (64 hex digits on one line; "
                        "runtime_py keygen writes one)")
    return key
