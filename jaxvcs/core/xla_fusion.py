"""Whether this process compiles with XLA:CPU's multi-output fusion.

Programs are traced differently for the two fusions (:mod:`jaxvcs.model.fusion`), so the
physics reads the setting while it traces; the job machinery sets it
(:func:`jaxvcs.jobs.xla_flags.use_multi_output_fusion`, which says why the commands do).
Both read the one flag here: the model and the jobs know nothing of each other.
"""

from __future__ import annotations

import os

MULTI_OUTPUT_FUSION_FLAG = "--xla_backend_extra_options=xla_cpu_use_multi_output_fusion"


def multi_output_fusion_on() -> bool:
    """Whether this process's XLA_FLAGS hold multi-output fusion (read when a program is
    traced: the backend reads the same variable when it starts). Programs that XLA's
    default fusion would inflate materialize shared values at a few places
    (:func:`jaxvcs.model.fusion.materialize_for_default_fusion`); with multi-output
    fusion XLA shares them itself and those barriers only cost run time."""
    return MULTI_OUTPUT_FUSION_FLAG.split("=", 1)[1] in os.environ.get("XLA_FLAGS", "")


__all__ = ["MULTI_OUTPUT_FUSION_FLAG", "multi_output_fusion_on"]
