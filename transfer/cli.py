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


def add_set_option(parser: argparse.ArgumentParser, example: str) -> None:
    """``--set KEY=VALUE``: the one way every command overrides a setting of its configuration
    (dotted paths into nested config dataclasses, values parsed as JSON when they are JSON)."""
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help=f"override any setting, e.g. {example}",
    )


def apply_settings(config, items: list[str], refused: dict[str, str] | None = None) -> set[str]:
    """Apply ``--set`` items to the config dataclass ``config``; a key in ``refused`` is a
    one-line error, ``refused[key]`` saying what sets it instead. Returns the keys set."""
    from transfer.experiments.config import ConfigError, apply_override

    keys = set()
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise UsageError(f"--set {item}: use KEY=VALUE")
        if key in (refused or {}):
            raise UsageError(f"--set {key}: {refused[key]}")
        try:
            apply_override(config, key, value)
        except ConfigError as error:
            raise UsageError(str(error)) from None
        keys.add(key)
    return keys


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
