"""Safe files for artifacts other people load: atomic writes, safetensors, sha256.

Nothing here unpickles. A tensor file is a safetensors file whose header carries a JSON
document; loading checks the sha256 when one is expected and turns every kind of damage
(truncation, tampering, a foreign file) into one clear ``CorruptFileError``.
"""

from __future__ import annotations

import hashlib
import json
import os
import struct
import tempfile
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load as load_safetensors
from safetensors.torch import save as save_safetensors

_META_KEY = "json"


class CorruptFileError(ValueError):
    """A file that is truncated, tampered with, or not what it claims to be."""


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` so that ``path`` holds either its old content or all of the new one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as file:
            file.write(data)
            file.flush()
            os.fsync(file.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_json(path: Path, document: Any) -> None:
    atomic_write_bytes(path, (json.dumps(document, indent=2, sort_keys=True) + "\n").encode())


def read_json(path: Path) -> Any:
    try:
        return json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise CorruptFileError(f"{path}: not a readable JSON file ({error})") from None


def tensors_to_bytes(tensors: dict[str, torch.Tensor], meta: dict[str, Any] | None = None) -> bytes:
    contiguous = {name: t.detach().cpu().contiguous() for name, t in tensors.items()}
    return save_safetensors(
        contiguous, metadata={_META_KEY: json.dumps(meta or {}, sort_keys=True)}
    )


def tensors_from_bytes(
    data: bytes, source: str = "<bytes>"
) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    try:
        (header_len,) = struct.unpack("<Q", data[:8])
        header = json.loads(data[8 : 8 + header_len])
        meta = json.loads(header.get("__metadata__", {}).get(_META_KEY, "{}"))
        tensors = load_safetensors(data)
    except Exception as error:  # safetensors raises several exception types for bad input
        raise CorruptFileError(
            f"{source}: not a valid safetensors file ({type(error).__name__}: {error})"
        ) from None
    return tensors, meta


def save_tensors(
    path: Path, tensors: dict[str, torch.Tensor], meta: dict[str, Any] | None = None
) -> str:
    """Atomically write a safetensors file; returns its sha256."""
    data = tensors_to_bytes(tensors, meta)
    atomic_write_bytes(path, data)
    return sha256_bytes(data)


def load_tensors(
    path: Path, sha256: str | None = None
) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """Read a file written by ``save_tensors``, checking its sha256 when given."""
    try:
        data = Path(path).read_bytes()
    except OSError as error:
        raise CorruptFileError(f"{path}: cannot read ({error.strerror})") from None
    if sha256 is not None and sha256_bytes(data) != sha256:
        raise CorruptFileError(
            f"{path}: sha256 mismatch (file changed or truncated since it was written)"
        )
    return tensors_from_bytes(data, str(path))
