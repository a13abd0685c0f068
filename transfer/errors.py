"""The library's errors: raised by ``transfer``'s modules, turned into one-line exits (code 2)
by the command-line layer (``transfer.cli.run``) and nowhere else."""


class TransferError(ValueError):
    """Input that the library cannot work with: a bad setting, folder or file."""


class ConfigError(TransferError):
    """A setting that does not exist, a value of the wrong type, or one out of its range."""


def check_settings(prefix: str, problems: dict[str, bool], config: object) -> None:
    """Raise ``ConfigError`` for the first setting whose check failed: ``problems`` maps
    ``"field: what it must be"`` to True where ``config.field`` breaks it."""
    for text, failed in problems.items():
        if failed:
            name, _, rule = text.partition(": ")
            raise ConfigError(f"{prefix}{name}={getattr(config, name)!r}: {rule}")
