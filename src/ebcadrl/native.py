"""The project's C kernels: compiled on first use, cached, loaded with ``ctypes``.

A kernel's C file is compiled with the C compiler that Inductor uses anyway (``$CC``, else ``cc``, else
``gcc``) into ``$EBCADRL_KERNEL_CACHE`` (default ``~/.cache/ebcadrl/kernels``). The library's file name
carries the hash of the source, the compiler and its flags, so an edited source or other flags build
anew, and it is written atomically, so concurrent processes never load half a file.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from collections.abc import Sequence
from pathlib import Path

__all__ = ["build_library", "compiler", "kernel_cache"]


def compiler() -> str | None:
    """The C compiler's path (``$CC``, ``cc`` or ``gcc``), or None when there is none."""
    return shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc")


def kernel_cache() -> Path:
    """Where compiled kernels live: ``$EBCADRL_KERNEL_CACHE``, else ``~/.cache/ebcadrl/kernels``."""
    return Path(os.environ.get("EBCADRL_KERNEL_CACHE", Path.home() / ".cache" / "ebcadrl" / "kernels"))


def build_library(source: Path, flags: Sequence[str], cache: Path | None = None) -> Path:
    """The shared library of the C file ``source`` compiled with ``flags`` into ``cache`` (default
    ``kernel_cache()``), once per source, compiler and flags. Raises ``RuntimeError`` naming the file,
    with the compiler's output, when there is no compiler or compiling fails."""
    cc = compiler()
    if cc is None:
        raise RuntimeError(f"{source.name} needs a C compiler ($CC, cc or gcc)")
    text = Path(source).read_bytes()
    key = hashlib.sha256(text + " ".join([cc, *flags]).encode()).hexdigest()[:16]
    path = Path(cache if cache is not None else kernel_cache()) / f"{Path(source).stem}-{key}.so"
    if path.exists():
        return path
    path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=path.parent) as tmp:
        built = Path(tmp) / path.name
        result = subprocess.run([cc, *flags, str(source), "-o", str(built)], capture_output=True, text=True)
        if result.returncode != 0:
            raise RuntimeError(f"compiling {Path(source).name} failed:\n{result.stderr}")
        os.replace(built, path)
    return path
