"""What ``python -m runtime_py``'s commands share beyond modelgen's
(:mod:`modelgen.cli_common`): the user's mistake, which the command line
prints as one line with exit code 2, whichever command raised it."""
from __future__ import annotations


class UsageError(Exception):
    """A user's mistake: printed as one line, exit code 2."""
