"""The library's errors: raised by ``transfer``'s modules, turned into one-line exits (code 2)
by the command-line layer (``transfer.cli.run``) and nowhere else."""


class TransferError(ValueError):
    """Input that the library cannot work with: a bad setting, folder or file."""
