"""Command-line conventions shared by every ``python -m transfer.*`` command.

Bad input is one line on stderr and exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

import envs
import envs.cli
from rewards.registry import RegistryError
from rewards.storage import CorruptFileError
from rewards.wrappers import IncompatibleRewardError
from transfer.errors import TransferError


class UsageError(Exception):
    """Bad input found after parsing (a missing file, an incompatible artifact...)."""


def say(message: str) -> None:
    """A command's progress message, on stderr."""
    print(message, file=sys.stderr, flush=True)


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows an option's default where it has one that its help does not already state."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.default in (None, False, []) or "default" in (action.help or ""):
            return action.help
        return super()._get_help_string(action)


class ArgumentParser(envs.cli.ArgumentParser):
    """The envs commands' one-line errors, with defaults shown in ``--help``."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)


def count(minimum: int):
    """argparse type: an integer of at least ``minimum``."""

    def parse(value: str) -> int:
        try:
            number = int(value)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{value!r} is not an integer") from None
        if number < minimum:
            raise argparse.ArgumentTypeError(f"{value}: at least {minimum}")
        return number

    parse.__name__ = f"integer of at least {minimum}"
    return parse


positive, non_negative = count(1), count(0)


def check_output_file(path: Path | None, option: str, suffix: str | None = None) -> None:
    """Refuse, before any work, an output file that cannot be written where it is named."""
    if path is None:
        return
    if path.is_dir():
        raise UsageError(f"{option} {path}: a folder, not a file")
    if not path.parent.is_dir():
        raise UsageError(f"{option} {path}: no folder {path.parent}")
    if suffix is not None and path.suffix != suffix:
        raise UsageError(f"{option} {path}: a {suffix} file")
    _check_writable(path.parent, f"{option} {path}")


def check_output_folder(path: Path | None, option: str) -> None:
    """Refuse, before any work, an output folder that is a file or cannot be made where it is
    named (a read-only or special file system: /sys, /proc); nothing is left behind."""
    if path is None:
        return
    if path.exists() and not path.is_dir():
        raise UsageError(f"{option} {path}: a file, not a folder")
    ancestor = path
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise UsageError(f"{option} {path}: {ancestor} is a file, not a folder")
    _check_writable(ancestor, f"{option} {path}")


def _check_writable(folder: Path, what: str) -> None:
    """``UsageError`` unless a folder can be made in ``folder``: tried, not inferred from its
    permission bits, which a root user or a special file system ignores."""
    try:
        Path(tempfile.mkdtemp(dir=folder, prefix=".transfer-check-")).rmdir()
    except OSError as error:
        raise UsageError(f"{what}: cannot write in {folder} ({error.strerror})") from None


def env_name(value: str) -> str:
    """argparse type: a short name, a registered Gymnasium id or a variant spec file (its
    absolute path, so that a run's other processes find it from any folder)."""
    try:
        envs.resolve_env_id(value)
    except (envs.UnknownEnvironmentError, envs.VariantError) as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    return str(Path(value).resolve()) if envs.is_spec_path(value) else value


def env_names(value: str) -> str:
    """argparse type: one environment name, or several separated by commas (each checked)."""
    for name in value.split(","):
        env_name(name)
    return value


def add_method_option(parser: argparse.ArgumentParser, reward_only: bool) -> None:
    """``--method``: a learner by its name (``transfer.learners.METHODS``) or, for one outside
    the package, ``MODULE:CLASS``; with ``reward_only``, only a method that learns a reward."""
    from transfer.learners.registry import learner, names

    known = names(learns_reward=True if reward_only else None)

    def parse(value: str) -> str:
        try:
            method = learner(value)
        except TransferError as error:
            if ":" in value:
                raise argparse.ArgumentTypeError(str(error)) from None
            raise argparse.ArgumentTypeError(
                f"invalid choice: {value!r} (one of {', '.join(known)}, or MODULE:CLASS)"
            ) from None
        if reward_only and not method.learns_reward:
            raise argparse.ArgumentTypeError(
                f"invalid choice: {value!r} ({method.method} learns no reward)"
            )
        return value

    parse.__name__ = "method"
    parser.add_argument(
        "--method",
        type=parse,
        default="ml_irl",
        metavar="METHOD",
        help=f"the learner: {', '.join(known)}, or MODULE:CLASS for a learner of your own "
        "(docs/adding-a-learner.md)",
    )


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
    from transfer.experiments.config import apply_override

    keys = set()
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise UsageError(f"--set {item}: use KEY=VALUE")
        if key in (refused or {}):
            raise UsageError(f"--set {key}: {refused[key]}")
        try:
            apply_override(config, key, value)
        except TransferError as error:
            raise UsageError(str(error)) from None
        keys.add(key)
    return keys


#: What bad input raises: ours, the library's and those of the packages it builds on.
INPUT_ERRORS = (
    UsageError,
    TransferError,
    RegistryError,
    CorruptFileError,
    IncompatibleRewardError,
    envs.UnknownEnvironmentError,
    envs.UnavailableEnvironmentError,
    envs.VariantError,
)


def run(main, parser: ArgumentParser, argv: list[str] | None = None) -> int:
    """Parse, call ``main(args)``, and turn bad input (``INPUT_ERRORS``) into a one-line exit 2.
    ``args.given`` names the options given a value other than their default."""
    args = parser.parse_args(argv)
    args.prog = parser.prog
    args.given = {
        action.dest
        for action in parser._actions  # argparse keeps no other record of what was given
        if action.dest not in ("help", "prog")
        and getattr(args, action.dest, None) != action.default
    }
    try:
        code = main(args) or 0
        sys.stdout.flush()  # a reader that left shows here, not at exit (buffered stdout)
        return code
    except INPUT_ERRORS as error:
        print(f"{parser.prog}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{parser.prog}: interrupted; progress so far is checkpointed", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader left (``| head``): stop quietly, as a shell tool does
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no error at exit's flush
        return 141
