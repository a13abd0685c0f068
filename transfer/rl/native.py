"""Build and load small self-contained C++ kernels.

A kernel is one C++ source file with ``extern "C"`` entry points, called through ctypes with
raw pointers of contiguous tensors. It is compiled on first use with the system's ``g++`` for
this very CPU (``-march=native``; the same requirement as ``torch.compile`` on a CPU) and cached
under ``$TRANSFER_CACHE`` (default ``~/.cache/transfer``) by the hash of its source, the flags,
the compiler and the CPU, so later processes load it in milliseconds.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
from functools import cache
from pathlib import Path

COMPILE_FLAGS = ("-O3", "-march=native", "-ffast-math", "-fopenmp", "-std=c++17", "-fPIC")
"""``-ffast-math`` lets the compiler vectorize tanh/exp/log1p with glibc's vector math. It is
given to the compile step only: linked with it, the library would switch the whole process
to flush-to-zero arithmetic when it is loaded."""


def _cpu_signature() -> str:
    try:
        info = Path("/proc/cpuinfo").read_text()
    except OSError:
        return platform.processor() or platform.machine()
    lines = [line for line in info.splitlines() if line.startswith(("model name", "flags"))]
    return "\n".join(sorted(set(lines)))


def cache_dir() -> Path:
    return Path(os.environ.get("TRANSFER_CACHE", Path.home() / ".cache" / "transfer")) / "native"


@cache
def load(source: Path) -> ctypes.CDLL:
    """Compile ``source`` (once per machine and version) and load it; RuntimeError if it cannot."""
    compiler = shutil.which(os.environ.get("CXX", "g++"))
    if compiler is None:
        raise RuntimeError("no C++ compiler found (set CXX or install g++)")
    text = Path(source).read_bytes()
    key = hashlib.sha256(
        b"\0".join(
            [
                text,
                " ".join(COMPILE_FLAGS).encode(),
                _cpu_signature().encode(),
                compiler.encode(),
            ]
        )
    ).hexdigest()[:16]
    target = cache_dir() / f"{Path(source).stem}-{key}.so"
    if not target.exists():
        target.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
            obj, lib = Path(tmp) / "kernel.o", Path(tmp) / "kernel.so"
            commands = [
                [compiler, *COMPILE_FLAGS, "-c", str(source), "-o", str(obj)],
                [compiler, "-shared", "-fopenmp", str(obj), "-o", str(lib)],
            ]
            for command in commands:
                done = subprocess.run(command, capture_output=True, text=True)
                if done.returncode != 0:
                    raise RuntimeError(f"building {Path(source).name} failed:\n{done.stderr}")
            os.replace(lib, target)  # atomic: concurrent builders leave one complete file
    try:
        return ctypes.CDLL(str(target))
    except OSError as error:  # e.g. a library the compiler linked is missing here
        raise RuntimeError(f"loading {target.name} failed: {error}") from error
