"""Where things are: every default folder of every command, in one place.

From a source checkout (the repository, an editable install) the defaults are
the checkout's own folders: ``generated/``, ``runtime_c/``, ``build/``, ``out/``.

Installed from a wheel, the package carries the default platform's generated
code and the C runtime's sources inside itself (``modelgen/shipped/``, only
ever read), and everything a command writes goes to the current directory
(``generated/``, ``out/``) or to the per-user build cache: ``$STEWART_CACHE_DIR``
if set, else ``$XDG_CACHE_HOME/stewart-codegen``, else
``~/.cache/stewart-codegen``. Nothing is written into site-packages.
"""
from __future__ import annotations

import os
from pathlib import Path

from .version import __version__

PACKAGE_DIR = Path(__file__).resolve().parent
SHIPPED = PACKAGE_DIR / "shipped"


def _checkout_root() -> Path | None:
    root = PACKAGE_DIR.parent
    if ((root / "pyproject.toml").is_file() and (root / "runtime_c" / "CMakeLists.txt").is_file()
            and (root / "generated" / "manifest.json").is_file()):
        return root
    return None


#: the repository when running from a source checkout, else None
CHECKOUT = _checkout_root()


def shipped_generated() -> Path:
    """The committed generated code of the default platform."""
    return CHECKOUT / "generated" if CHECKOUT else SHIPPED / "generated"


def runtime_c_source() -> Path:
    """The C runtime's CMake project."""
    return CHECKOUT / "runtime_c" if CHECKOUT else SHIPPED / "runtime_c"


def generate_out() -> Path:
    """Where ``modelgen generate`` writes by default."""
    return CHECKOUT / "generated" if CHECKOUT else Path("generated")


def default_generated() -> Path:
    """The generated code a runtime command reads by default: the checkout's;
    installed, ``./generated`` if it holds generated code, else the shipped copy."""
    if CHECKOUT:
        return CHECKOUT / "generated"
    local = Path("generated")
    return local if (local / "manifest.json").is_file() else SHIPPED / "generated"


def out_root() -> Path:
    """Parent of the run outputs (``out/<scenario>``)."""
    return CHECKOUT / "out" if CHECKOUT else Path("out")


def build_root() -> Path:
    """Compiled libraries and CMake builds (cached, safe to delete)."""
    if CHECKOUT:
        return CHECKOUT / "build"
    env = os.environ.get("STEWART_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "stewart-codegen" / __version__
