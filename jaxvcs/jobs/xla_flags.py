"""XLA:CPU settings, read once when JAX starts its backend: call before any JAX work.

* :func:`use_multi_output_fusion`, for programs that run long (Monte-Carlo,
  tuning, the benchmark): the scalar-form closed loop
  shares subexpressions among many outputs; XLA:CPU by default fuses each output's
  expression into its own kernel and recomputes what they share; its multi-output
  fusion pass (off by default, settable only through ``XLA_FLAGS``) lets one kernel
  compute them together. Measured: Monte-Carlo throughput and one rollout ~2x,
  compile ~2x faster, Cf equal to rounding (experiments/PERFORMANCE.md).
* :func:`use_host_devices`, for batches on a CPU: XLA:CPU runs one program on about
  one core; N host devices let a sharded batch use N cores (measured 2.5x on 2 cores).
* :func:`use_fast_compile`, for programs that run once (tests, the reproduction): with
  the fusion emitters off and LLVM optimisation level 0 a single rollout compiles ~2x
  faster and runs about as fast.

They change how XLA compiles every program of the process, so the library never sets
them at import; the commands and the test suite do. Multi-output fusion and the
compile-fast flags are never combined: together XLA:CPU (jaxlib 0.10.2) miscompiles
the Puma 560 mass matrix into a segmentation fault, so each helper refuses (with a
warning) when the other's flags are already set. Equivalent by hand:
``XLA_FLAGS="--xla_backend_extra_options=xla_cpu_use_multi_output_fusion" python ...``.
"""

from __future__ import annotations

import os
import warnings

# the flag and its reading are the core's (the model reads them while it traces);
# multi_output_fusion_on is named here too, beside the setters
from jaxvcs.core.xla_fusion import MULTI_OUTPUT_FUSION_FLAG, multi_output_fusion_on  # noqa: F401

FAST_COMPILE_FLAGS = ("--xla_cpu_use_fusion_emitters=false",
                      "--xla_backend_optimization_level=0")


def _backend_started() -> bool:
    try:
        from jax._src import xla_bridge
    except ImportError:  # pragma: no cover - private module moved: assume not started
        return False
    return bool(getattr(xla_bridge, "_backends", None))


def _append(flags_to_add, who: str, warn: bool = True) -> bool:
    flags = os.environ.get("XLA_FLAGS", "")
    extra = [f for f in flags_to_add if f.split("=")[0] not in flags]
    if not extra:
        return True
    if _backend_started():
        if not warn:
            return False
        warnings.warn(f"{who}(): a JAX backend is already running, too late for XLA_FLAGS; "
                      f"set XLA_FLAGS='{' '.join(extra)}' before JAX starts instead",
                      RuntimeWarning, stacklevel=3)
        return False
    os.environ["XLA_FLAGS"] = " ".join([flags, *extra]).strip()
    return True


def _conflicts(flags_to_check, who: str, warn: bool) -> bool:
    flags = os.environ.get("XLA_FLAGS", "")
    clash = [f for f in flags_to_check if f.split("=")[0] in flags]
    if clash and warn:
        warnings.warn(f"{who}(): not set, XLA_FLAGS already holds {' '.join(clash)}; the "
                      "two together crash XLA:CPU (see jaxvcs.jobs.xla_flags)", RuntimeWarning,
                      stacklevel=3)
    return bool(clash)


def use_multi_output_fusion(warn: bool = True) -> bool:
    """Switch on XLA:CPU's multi-output fusion for this process. Returns True if set
    (now or by the caller); False (with a warning if ``warn``) if JAX's backend already
    started (that process keeps its settings) or the compile-fast flags are set."""
    if _conflicts(FAST_COMPILE_FLAGS, "use_multi_output_fusion", warn):
        return False
    return _append([MULTI_OUTPUT_FUSION_FLAG], "use_multi_output_fusion", warn)


def use_host_devices(n: int | None = None, warn: bool = True) -> bool:
    """Make N CPU devices (default: the cores this process may use), so that a sharded
    batch runs one slice per core (XLA:CPU runs one program on about one core).
    Does nothing if XLA_FLAGS already sets a count; False if the backend started."""
    if n is None:
        n = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (
            os.cpu_count() or 1)
    if n <= 1:
        return True
    return _append([f"--xla_force_host_platform_device_count={int(n)}"], "use_host_devices",
                   warn)


def use_fast_compile(warn: bool = True) -> bool:
    """Append the compile-fast flags to XLA_FLAGS (unless the caller set them); False
    (with a warning if ``warn``) if multi-output fusion is set or the backend started."""
    if _conflicts([MULTI_OUTPUT_FUSION_FLAG], "use_fast_compile", warn):
        return False
    return _append(FAST_COMPILE_FLAGS, "use_fast_compile", warn)
