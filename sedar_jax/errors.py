"""The project's one input-error type.

Every problem with a file or value a *user* supplied (a map, a sequence, a TUM file, a
config) is raised as :class:`InputError`, whose message reads ``FILE: FIELD: problem``.
The CLI turns it into one line on stderr and exit code 2. Any other exception is a bug
and keeps its traceback (exit 1).
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path


class InputError(ValueError):
    """A user-supplied file or value is invalid.

    Args:
        source: the file (or "config", "argument", ...) the problem is in.
        field: the key, column or parameter at fault ("" when the whole file is bad).
        problem: what is wrong, in plain words.
    """

    def __init__(self, source: str | Path, field: str, problem: str) -> None:
        self.source = str(source)
        self.field = field
        self.problem = problem
        parts = [self.source]
        if field:
            parts.append(field)
        parts.append(problem)
        super().__init__(": ".join(parts))


def run_main(main: Callable[[], object], prog: str) -> None:
    """Run a ``python -m`` entry point as the CLI runs a subcommand: an
    :class:`InputError` becomes one line on stderr and exit code 2."""
    try:
        main()
    except InputError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
