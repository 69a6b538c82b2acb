"""The same bits on every x86 CPU: numpy's AVX-512 kernels are turned off before numpy is imported.

On a CPU with AVX-512, numpy computes float64 sin, cos, arctan2, arccos, exp and log1p with its own
SIMD (SVML) kernels, which differ from the C library's in the last bit now and then; without AVX-512
it calls the C library. A lockstep run is a pure function of its inputs only if every machine takes
the same path, so a recording made on one CPU verifies on another: shoal asks numpy (through
NPY_DISABLE_CPU_FEATURES, read once when numpy is imported) to skip those targets everywhere. The
AVX2 kernels numpy keeps (e.g. tanh's) run on any x86-64 CPU since 2013. This module is imported
first by every shoal package; `check()` says whether it came too late (numpy imported before).
"""

from __future__ import annotations

import os
import sys
from importlib.metadata import PackageNotFoundError, version

AVX512_TARGETS_V2_4 = ("X86_V4", "AVX512_ICL", "AVX512_SPR")
"""numpy >= 2.4's names of its AVX-512 dispatch targets."""
AVX512_TARGETS_OLD = ("AVX512F", "AVX512CD", "AVX512_KNL", "AVX512_KNM", "AVX512_SKX", "AVX512_CLX", "AVX512_CNL",
                      "AVX512_ICL", "AVX512_SPR")  # fmt: skip
"""numpy 1.26 to 2.3's."""
ENV = "NPY_DISABLE_CPU_FEATURES"


def avx512_targets() -> tuple[str, ...]:
    """The AVX-512 dispatch targets of the installed numpy, by its version (numpy itself is not imported)."""
    try:
        major, minor = (int(part) for part in version("numpy").split(".")[:2])
    except (PackageNotFoundError, ValueError):
        return AVX512_TARGETS_V2_4
    return AVX512_TARGETS_V2_4 if (major, minor) >= (2, 4) else AVX512_TARGETS_OLD


def disable_avx512() -> None:
    """Ask numpy to skip its AVX-512 targets (kept as they are if the user set NPY_DISABLE_CPU_FEATURES)."""
    if "numpy" not in sys.modules:
        os.environ.setdefault(ENV, " ".join(avx512_targets()))


def check() -> str | None:
    """Why this process's numpy may compute other bits than another CPU's, or None (AVX-512 kernels off)."""
    try:
        from numpy._core._multiarray_umath import __cpu_features__ as features
    except ImportError:  # numpy < 2
        try:
            from numpy.core._multiarray_umath import __cpu_features__ as features
        except ImportError:
            return None
    active = [t for t in avx512_targets() if features.get(t)]
    if not active:
        return None
    return (
        f"numpy uses its AVX-512 kernels ({', '.join(active)}): it was imported before shoal, or {ENV} was set "
        f"without them; results may differ in the last bit from other CPUs' (set {ENV}='{' '.join(active)}')"
    )


disable_avx512()
