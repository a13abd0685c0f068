"""Command-line conventions shared by every ``python -m transfer.*`` command.

Bad input is one line on stderr and exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import sys
from typing import NoReturn

import envs
from transfer.errors import TransferError


class UsageError(Exception):
    """Bad input found after parsing (a missing file, an incompatible artifact...)."""


class ArgumentParser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", argparse.ArgumentDefaultsHelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


def env_name(value: str) -> str:
    """argparse type: a short name or a registered Gymnasium id."""
    try:
        envs.resolve_env_id(value)
    except envs.UnknownEnvironmentError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    return value


def run(main, parser: ArgumentParser, argv: list[str] | None = None) -> int:
    """Parse, call ``main(args)``, and turn ``UsageError`` and the library's errors
    (``TransferError``) into a one-line exit 2."""
    args = parser.parse_args(argv)
    args.prog = parser.prog
    try:
        return main(args) or 0
    except (UsageError, TransferError) as error:
        print(f"{parser.prog}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{parser.prog}: interrupted; progress so far is checkpointed", file=sys.stderr)
        return 130
