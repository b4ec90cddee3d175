"""The `mimictouch` command: the parser of every command group, and `main`."""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
from collections.abc import Sequence

from mimictouch_drake.cli import demos, encoders, paper, policy, residual, rollouts, station

# Each command group's module adds its subcommands with `add_commands(commands)`.
COMMAND_GROUPS = (station, demos, encoders, policy, rollouts, residual, paper)

# The signal that is ending the command, once one is (see _end_on_sigterm).
_ending: list[int] = []


def MakeParser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mimictouch", description="MimicTouch on Drake: learning contact-rich insertion "
                                       "from human tactile demonstrations.")
    commands = parser.add_subparsers(dest="command", required=True)
    for group in COMMAND_GROUPS:
        group.add_commands(commands)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    import pydrake.common  # noqa: F401  (sets up Drake's logger, which we then quiet)

    # Drake's notices (e.g. that TAMSI, which a scenario may still pick, is deprecated).
    logging.getLogger("drake").setLevel(logging.ERROR)
    args = MakeParser().parse_args(argv)
    _ending.clear()
    previous = _end_on_sigterm()
    try:
        return args.run(args)
    except (ValueError, RuntimeError, OSError) as e:
        print(f"mimictouch {args.command}: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"mimictouch {args.command}: interrupted; what had finished is kept (running the "
              "same command again continues)", file=sys.stderr)
        return 130
    except SystemExit:
        if not _ending:
            raise
        # Ray's waits turn the SystemExit of our handler into SystemExit(1): the code is ours.
        print(f"mimictouch {args.command}: terminated; what had finished is kept (running the "
              "same command again continues)", file=sys.stderr)
        return 128 + _ending[0]
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _end_on_sigterm():
    """Makes SIGTERM end the command as an exception would, so that what is open is closed on the
    way out (rollout worker pools are terminated, not left running); returns the handler it
    replaced (None when this is not the main thread, where signals cannot be handled)."""
    if threading.current_thread() is not threading.main_thread():
        return None

    def end(signum, frame):
        _ending.append(signum)
        raise SystemExit(128 + signum)

    return signal.signal(signal.SIGTERM, end)
