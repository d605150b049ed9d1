"""The CLI's errors and exit codes: engines raise their own errors (ValueError, HilError,
TransportError, ...); the subcommands turn them into a `CliError`, which `main` prints as
one line on stderr.

Exit codes of every command (``friction-hil ...``, ``python -m controller ...``,
``python -m plant_emulator``):

    0  ran, no fault
    1  ran but faulted: a latched controller fault, a drive safe stop, a node that died
       during the run, a controller that received no FEEDBACK; for ``reproduce``, a claim
       that behaved other than documented
    2  could not run: bad input or configuration, no bus, a node that did not start, an
       optional dependency missing (`require_extra`)
"""

from __future__ import annotations

PROG = "friction-hil"
EXIT_OK = 0
EXIT_FAULTED = 1  # ran, but faulted (or a check failed)
EXIT_USAGE = 2  # could not run: nothing ran
EXIT_CODES_HELP = ("exit codes: 0 ran, no fault; 1 ran but faulted (latched controller "
                   "fault, drive safe stop, a node died, no FEEDBACK received; reproduce: a "
                   "claim behaved other than documented); 2 could not run (bad input, no "
                   "bus, a node did not start)")


class CliError(Exception):
    """Bad command-line input: reported as one line on stderr, exit code 2."""


def require_extra(extra: str, what: str) -> None:
    """`what` (an option, an output file) needs the optional `extra`
    (`controller.bench.extras`): a CliError naming the extra when it is not installed."""
    from controller.bench.extras import MissingExtra, require

    try:
        require(extra)
    except MissingExtra as exc:
        raise CliError(f"{what} {exc}") from None


def version() -> str:
    """The installed package's version (``friction-hil X.Y.Z``)."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as dist_version

    try:
        return f"{PROG} {dist_version(PROG)}"
    except PackageNotFoundError:
        return f"{PROG} (not installed: run from a source tree)"
