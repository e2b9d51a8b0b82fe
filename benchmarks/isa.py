"""The vector instruction set this machine's compiled kernels run on, detected at run time, for every benchmark figure.

``isa()`` is "AVX-512" when the CPU reports avx512f, "AVX2" with avx2, else "SSE"; with LLVM's name for the host
CPU (what numba compiles for), e.g. ``AVX2 (znver3)``.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["isa"]


def isa() -> str:
    """The instruction set and host CPU the kernels are compiled for (module docstring)."""
    try:
        flags = set(Path("/proc/cpuinfo").read_text().split())
    except OSError:
        flags = set()
    kind = "AVX-512" if "avx512f" in flags else "AVX2" if "avx2" in flags else "SSE"
    try:
        import llvmlite.binding as llvm

        return f"{kind} ({llvm.get_host_cpu_name()})"
    except Exception:
        return kind
