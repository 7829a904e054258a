"""The one exception that the command line turns into a one-line message and exit status 2, and
the same handling for the example scripts."""

import sys
from collections.abc import Callable
from pathlib import Path


class UserError(Exception):
    """A mistaken input (unknown task, bad number, missing or corrupt file): the user can fix it."""


def run_script(main: Callable[[], object]) -> None:
    """Run an example script's ``main`` as the command line runs a subcommand: a
    ``UserError`` ends it with one line on stderr and exit status 2, not a traceback."""
    try:
        main()
    except UserError as err:
        print(f"{Path(sys.argv[0]).name}: error: {err}", file=sys.stderr)
        sys.exit(2)
