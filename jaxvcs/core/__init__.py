"""Core: what every layer may use and that knows nothing of robots or runs.

Holds the error type of bad input (:mod:`~jaxvcs.core.errors`), names of pytree leaves
(:mod:`~jaxvcs.core.named`), forward-mode value-and-Jacobian (:mod:`~jaxvcs.core.autodiff`),
concrete values to JAX arrays without a compiled conversion
(:mod:`~jaxvcs.core.host_arrays`), whether the process compiles with XLA's multi-output
fusion (:mod:`~jaxvcs.core.xla_fusion`) and the package version. Imports nothing of jaxvcs.
"""
