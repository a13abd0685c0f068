"""Safe files for artifacts other people load: atomic writes, safetensors, sha256.

Nothing here unpickles. A tensor file is a safetensors file whose header carries a JSON
document; loading checks the sha256 when one is expected and turns every kind of damage
(truncation, tampering, a foreign file) into one clear ``CorruptFileError``.

Large arrays (replay buffers: GBs) go through ``save_arrays`` and ``load_arrays_into``, which
write and read the same format row by row, hashing as they go: memory stays at the arrays' own
size, where building the file in memory (``save_tensors``) would need two more copies of it.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import os
import struct
import tempfile
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load as load_safetensors
from safetensors.torch import save as save_safetensors

_META_KEY = "json"
Key = str | tuple[str, ...]  # a field of a JSON document: a dotted path, or its parts
JSON_NAMES = {
    dict: "an object",
    list: "a list",
    str: "a string",
    int: "a number",
    float: "a number",
}


class CorruptFileError(ValueError):
    """A file that is truncated, tampered with, or not what it claims to be."""


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def atomic_write_pieces(path: Path, pieces: Iterable[bytes | memoryview]) -> str:
    """Write the concatenated ``pieces`` so that ``path`` holds either its old content or all of
    the new one; returns the new content's sha256 (computed as it is written)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    digest = hashlib.sha256()
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as file:
            for piece in pieces:
                digest.update(piece)
                file.write(piece)
            file.flush()
            os.fsync(file.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return digest.hexdigest()


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` so that ``path`` holds either its old content or all of the new one."""
    atomic_write_pieces(path, [data])


def atomic_write_json(path: Path, document: Any) -> None:
    atomic_write_bytes(path, (json.dumps(document, indent=2, sort_keys=True) + "\n").encode())


def read_json(path: Path, expect: Mapping[Key, type | tuple[type, ...]] | None = None) -> Any:
    """A JSON file's document. With ``expect``: a JSON object holding each key of ``expect``
    with a value of its type (``check_fields``), so that a damaged file is one error here and
    not a traceback where a value is used."""
    try:
        document = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise CorruptFileError(f"{path}: not a readable JSON file ({error})") from None
    if expect is not None:
        check_fields(document, expect, str(path))
    return document


def check_fields(
    document: Any, expect: Mapping[Key, type | tuple[type, ...]], source: str
) -> dict[str, Any]:
    """``document``, a JSON object holding each key of ``expect`` with a value of its type(s);
    a key is a dotted path into nested objects (``"final.step"``), or a tuple of its parts
    where a part may hold a dot. ``CorruptFileError`` naming ``source`` otherwise."""
    if not isinstance(document, dict):
        raise CorruptFileError(f"{source}: not a JSON object")
    for key, kind in expect.items():
        parts = key.split(".") if isinstance(key, str) else key
        value = document
        for part in parts:
            if not isinstance(value, dict) or part not in value:
                raise CorruptFileError(f"{source}: no {'.'.join(parts)}")
            value = value[part]
        kinds = kind if isinstance(kind, tuple) else (kind,)
        if not isinstance(value, kinds) or (isinstance(value, bool) and bool not in kinds):
            wanted = " or ".join(dict.fromkeys(JSON_NAMES.get(k, k.__name__) for k in kinds))
            raise CorruptFileError(f"{source}: {'.'.join(parts)} is not {wanted}")
    return document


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
    return atomic_write_pieces(path, [tensors_to_bytes(tensors, meta)])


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


#: safetensors' names of the numpy dtypes that ``save_arrays`` writes.
_DTYPES = {np.dtype(np.float32): "F32", np.dtype(np.float64): "F64", np.dtype(np.int64): "I64"}
_CHUNK = 1 << 20  # bytes hashed per read when checking a file


def _rows(array: np.ndarray):
    """C-order pieces of ``array`` without copying it whole: the array itself when contiguous,
    else its rows (e.g. of ``buffer[:, :size]``, a prefix of each member's block), recursively."""
    if array.flags.c_contiguous:
        yield memoryview(array).cast("B")
    else:
        for row in array:
            yield from _rows(row)


def save_arrays(path: Path, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> str:
    """Atomically write ``arrays`` as a safetensors file (``meta`` in its header, as
    ``save_tensors`` does), streamed from the arrays without copying them; returns its sha256."""
    path = Path(path)
    header, offset = {}, 0
    for name in sorted(arrays):
        array = arrays[name]
        if array.dtype not in _DTYPES:
            raise ValueError(f"{name}: cannot store dtype {array.dtype}")
        header[name] = {
            "dtype": _DTYPES[array.dtype],
            "shape": list(array.shape),
            "data_offsets": [offset, offset + array.nbytes],
        }
        offset += array.nbytes
    header["__metadata__"] = {_META_KEY: json.dumps(meta, sort_keys=True)}
    encoded = json.dumps(header, separators=(",", ":")).encode()
    encoded += b" " * (-len(encoded) % 8)  # data 8-byte aligned, as safetensors writes it
    data = (piece for name in sorted(arrays) for piece in _rows(arrays[name]))
    return atomic_write_pieces(
        path, itertools.chain((struct.pack("<Q", len(encoded)), encoded), data)
    )


def load_arrays_into(path: Path, sha256: str | None, destinations) -> dict[str, Any]:
    """Read a safetensors file (``save_arrays``'s, or any) straight into existing arrays:
    ``destinations(meta)`` returns, from the header's JSON document, the array to fill for each
    stored name (views, e.g. ``buffer[:, :size]``); their shapes and dtypes must match the
    file's. Checks the sha256 first when given (by chunks); returns the document."""
    path = Path(path)
    try:
        with open(path, "rb") as file:
            if sha256 is not None:
                digest, chunk = hashlib.sha256(), bytearray(_CHUNK)
                while read := file.readinto(chunk):
                    digest.update(memoryview(chunk)[:read])
                if digest.hexdigest() != sha256:
                    raise CorruptFileError(
                        f"{path}: sha256 mismatch (file changed or truncated since it was written)"
                    )
                file.seek(0)
            (length,) = struct.unpack("<Q", file.read(8))
            header = json.loads(file.read(length))
            meta = json.loads(header.pop("__metadata__", {}).get(_META_KEY, "{}"))
            start = 8 + length
            targets = destinations(meta)
            if set(targets) != set(header):
                raise ValueError(f"holds {sorted(header)}, expected {sorted(targets)}")
            for name, target in targets.items():
                entry = header[name]
                begin, end = entry["data_offsets"]
                if (
                    _DTYPES.get(target.dtype) != entry["dtype"]
                    or list(target.shape) != entry["shape"]
                    or end - begin != target.nbytes
                ):
                    raise ValueError(f"{name}: {entry['dtype']} {entry['shape']} does not fit")
                file.seek(start + begin)
                for piece in _rows(target):
                    if file.readinto(piece) != len(piece):
                        raise ValueError(f"{name}: the file ends inside it")
    except CorruptFileError:
        raise
    except (OSError, ValueError, KeyError, TypeError, struct.error) as error:
        raise CorruptFileError(
            f"{path}: not a valid safetensors file ({type(error).__name__}: {error})"
        ) from None
    return meta
