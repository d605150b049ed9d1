"""The CLI's errors and exit codes: engines raise their own errors (ValueError, HilError,
TransportError, ...); the subcommands turn them into a `CliError`, which `main` prints as
one line on stderr."""

from __future__ import annotations

PROG = "friction-hil"
EXIT_OK = 0
EXIT_USAGE = 2  # bad input: nothing ran


class CliError(Exception):
    """Bad command-line input: reported as one line on stderr, exit code 2."""
