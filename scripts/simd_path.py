"""The second SIMD path `.ci/run` runs the suite on: the environment assignments, one line, for `eval`/`env`.

    python scripts/simd_path.py            # e.g. NPY_DISABLE_CPU_FEATURES='X86_V3 X86_V4 AVX512_ICL AVX512_SPR' OPENBLAS_CORETYPE=Nehalem
    python scripts/simd_path.py --describe # the same, and which path it is, on stderr

numpy 2.4 picks its SIMD kernels (``sin``, ``exp``, reductions, ...) by the CPU it runs on, and OpenBLAS picks
its kernels likewise, so float64 results move in their last digits from one x86-64 machine to the next. The
suite must pass on each, so CI runs it twice: as the machine is, and on the other common path -- the AVX2
machine (X86_V3, OpenBLAS Haswell) where this one has AVX-512 (X86_V4), else the SSE4.2 baseline (X86_V2,
OpenBLAS Nehalem). The choice reads numpy's own runtime detection (``__cpu_features__``, what
``np.show_runtime()`` prints); run it with ``NPY_DISABLE_CPU_FEATURES`` unset, since disabled features read as
absent. A machine that is not x86-64 gets no line (exit status 0) and CI runs the suite once.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
from collections.abc import Mapping

#: the AVX-512 groups numpy 2.4 dispatches on x86-64 (disabling X86_V4 alone leaves the newer groups enabled)
AVX512_GROUPS = ("X86_V4", "AVX512_ICL", "AVX512_SPR")


def second_path(features: Mapping[str, bool]) -> dict[str, str]:
    """The environment that puts numpy and OpenBLAS on another SIMD path than ``features`` (numpy's dict).

    AVX-512 present: the AVX2 path (the common machine); otherwise the baseline (SSE4.2) path. Not x86-64
    (no ``X86_V2`` key): ``{}``.
    """
    if "X86_V2" not in features:
        return {}
    if features.get("X86_V4") or features.get("AVX512F"):
        return {"NPY_DISABLE_CPU_FEATURES": " ".join(AVX512_GROUPS), "OPENBLAS_CORETYPE": "Haswell"}
    return {"NPY_DISABLE_CPU_FEATURES": " ".join(("X86_V3",) + AVX512_GROUPS), "OPENBLAS_CORETYPE": "Nehalem"}


def describe(env: Mapping[str, str]) -> str:
    """One line naming the path ``env`` selects (for CI's log)."""
    if not env:
        return "not an x86-64 machine: no second SIMD path"
    if "X86_V3" in env["NPY_DISABLE_CPU_FEATURES"].split():
        return "second SIMD path: SSE4.2 baseline (numpy X86_V2, OpenBLAS Nehalem); this machine has no AVX-512"
    return "second SIMD path: AVX2 (numpy X86_V3, OpenBLAS Haswell); this machine has AVX-512"


def shell_line(env: Mapping[str, str]) -> str:
    """``NAME=value`` pairs, quoted for a POSIX shell."""
    return " ".join(f"{k}={shlex.quote(v)}" for k, v in env.items())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--describe", action="store_true", help="also say which path, on stderr")
    args = parser.parse_args(argv)
    if os.environ.get("NPY_DISABLE_CPU_FEATURES"):
        # numpy reports disabled features as absent, so the machine's own path cannot be read from here
        print("error: NPY_DISABLE_CPU_FEATURES is set; run scripts/simd_path.py without it", file=sys.stderr)
        return 2
    from numpy._core._multiarray_umath import __cpu_features__

    env = second_path(__cpu_features__)
    if args.describe:
        print(describe(env), file=sys.stderr)
    if env:
        print(shell_line(env))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
