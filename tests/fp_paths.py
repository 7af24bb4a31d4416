"""Run the numerical tests again on another floating-point path of this same machine.

A clinic's or a lab's CPU takes other SIMD kernels in numpy and torch (AVX-512 against AVX2,
say) and so lands on other last bits; a test that holds only on one machine's bits fails
there. This runs the tests marked `numerics` with every numpy SIMD dispatch target above the
build's baseline switched off (`NPY_DISABLE_CPU_FEATURES`), torch on its default kernels
(`ATEN_CPU_CAPABILITY=default`) and one BLAS/OpenMP thread, so such a test fails here first.
`make test` runs it after the main suite; `python tests/fp_paths.py -x` runs it alone.
"""

from __future__ import annotations

import os
import subprocess
import sys


def other_path_env() -> dict[str, str]:
    """This process's environment, moved to the baseline SIMD kernels and one thread."""
    from numpy._core import _multiarray_umath as umath

    found = [f for f in umath.__cpu_dispatch__ if umath.__cpu_features__.get(f)]
    env = dict(os.environ)
    if found:   # naming a feature the CPU lacks is an error in numpy: name only what it has
        env["NPY_DISABLE_CPU_FEATURES"] = " ".join(found)
    env.update(ATEN_CPU_CAPABILITY="default", OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1",
               MKL_NUM_THREADS="1")
    return env


def main(argv: list[str]) -> int:
    env = other_path_env()
    print("numerics on another floating-point path: NPY_DISABLE_CPU_FEATURES="
          f"{env.get('NPY_DISABLE_CPU_FEATURES', '(none above baseline)')!r}, "
          "ATEN_CPU_CAPABILITY=default, 1 BLAS thread", flush=True)
    cmd = [sys.executable, "-m", "pytest", "-m", "numerics", "-p", "no:cacheprovider", "-q",
           *argv]
    return subprocess.call(cmd, env=env)


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
