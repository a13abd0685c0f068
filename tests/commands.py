"""Commands run in the test's own process, as ``python -m module`` runs them."""

import contextlib
import importlib
import io

from transfer.cli import run


def in_process(module: str, *args: str, progress_flag: bool = True) -> tuple[int, str]:
    """A command's exit code and stderr, run through ``transfer.cli.run`` (a fraction of a
    second instead of a fresh interpreter); ``--no-progress`` first where the command has it."""
    commands = importlib.import_module(module)
    stderr = io.StringIO()
    argv = ["--no-progress", *args] if progress_flag else list(args)
    with contextlib.redirect_stderr(stderr), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = run(commands.main, commands.build_parser(), argv)
        except SystemExit as error:  # argparse's own errors
            code = error.code
    return code, stderr.getvalue()
