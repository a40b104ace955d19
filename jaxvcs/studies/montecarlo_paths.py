"""Paths of a few representative scenarios of a Monte-Carlo batch, for the workspace
panels of its figure (:mod:`jaxvcs.studies.montecarlo_figure`).

The batch itself keeps only per-scenario metrics (``record="summary"``). After it,
``jaxvcs montecarlo`` re-runs a few of its scenarios per controller with a full record
(:func:`representative`: the first, the median-Cf and the worst-Cf scenario among those
that did not fail) and keeps their paths, decimated to a few hundred points, in the
results file under the key ``paths`` (:func:`paths_record`)::

    "paths": {
      "space": "planar_xz",               # the task space (jaxvcs.model.task_space)
      "coordinates": ["x", "z"],          # names of the task coordinates, in order
      "desired": {"t": [...], "xd": [[...], ...]},   # the task over the horizon
      "controllers": {
        "legendre": [
          {"label": "first", "scenario": 0, "cf": 0.0021,
           "t": [...], "x": [[...], ...], "xd": [[...], ...]},
          ...]}}

t in s; x and xd in the task's natural coordinates, the record's (``task_point_sf``):
planar the plane's two coordinates (m), position the tip's origin (m), pose the tip's
origin (m) and the rotation vector of its rotation (rad), xd = (p_d, r_d). ``desired``
is the task sampled uniformly over [0, horizon] (it does not depend on the scenario);
a path's points are the record's samples nearest to a uniform grid of its horizon
(:func:`decimate`), so x at a stored time is exactly the full record's x there (a
float32 run's values are written as the shortest decimals of their float32,
:func:`compact`). cf (m s; for the pose m s and rad s together) is the re-run's Cf, the
batch's for that scenario to rounding (the batch runs the same rollout under vmap).
"""

from __future__ import annotations

import numpy as np

from jaxvcs.model.task_space import resolve, space_of
from jaxvcs.sim.params import Config, Params, Scenario, tree_astype

PATH_POINTS = 300      # points per stored path: smooth at figure size, small in JSON
DESIRED_POINTS = 400   # points of the desired path over the horizon
LABELS = ("first", "median Cf", "worst Cf")


def coordinate_names(space: str) -> list[str]:
    """Names of the task coordinates of a space, in the record's order: planar the
    plane's two axes (x, y / x, z / y, z), position x, y, z, pose x, y, z and rx, ry, rz
    (the rotation vector's components)."""
    return resolve(space).coordinate_names()


def representative(cf, failed) -> list[tuple[str, int]]:
    """[(label, scenario index)] of the scenarios to re-run: the first, the median-Cf and
    the worst-Cf one among those that did not fail and have a finite Cf (the median: the
    lower middle one of an even count). A scenario picked twice is kept once, its labels
    joined ("first = median Cf"); [] when every scenario failed."""
    cf = np.asarray([np.nan if v is None else v for v in cf], float)
    ok = np.flatnonzero(~np.asarray(failed, bool) & np.isfinite(cf))
    if ok.size == 0:
        return []
    by_cf = ok[np.argsort(cf[ok], kind="stable")]
    picks = [int(ok[0]), int(by_cf[(by_cf.size - 1) // 2]), int(by_cf[-1])]
    labels: dict[int, list[str]] = {}
    for label, i in zip(LABELS, picks):
        labels.setdefault(i, []).append(label)
    return [(" = ".join(names), i) for i, names in labels.items()]


def decimate(t, n_points: int = PATH_POINTS) -> np.ndarray:
    """Indices into the record times t (increasing, s) of the samples nearest to n_points
    uniform times from t[0] to t[-1] (each once, in order; first and last included).
    On a graded grid (a short step first) this keeps the points uniform in time."""
    t = np.asarray(t, float)
    if t.size <= n_points:
        return np.arange(t.size)
    grid = np.linspace(t[0], t[-1], n_points)
    right = np.searchsorted(t, grid).clip(1, t.size - 1)
    nearest = np.where(grid - t[right - 1] <= t[right] - grid, right - 1, right)
    return np.unique(nearest)


def compact(a) -> np.ndarray:
    """a as float64 NumPy values; a float32 array as the shortest decimals that read back
    to the same float32 (0.45, not 0.45000001788139343): half the JSON text, no value
    changed at its own precision."""
    a = np.asarray(a)
    if a.dtype == np.float32:
        return a.astype(str).astype(float)
    return a.astype(float) if np.issubdtype(a.dtype, np.floating) else a


def desired_path(task, horizon: float, n_points: int = DESIRED_POINTS, dtype=float) -> dict:
    """The task's desired coordinates xd at n_points uniform times over [0, horizon] (s):
    {"t": (N,), "xd": (N, m)} as NumPy arrays, in the record's coordinates (the pose:
    (p_d, r_d)). What the figure's axis ranges are taken from."""
    import jax
    import jax.numpy as jnp

    t = jnp.linspace(0.0, horizon, n_points, dtype=dtype)
    # lax.map: the task evaluated at one traced time after another, as the rollout's scan
    # does (a user's task need not be vmappable)
    xd = jax.jit(lambda ts: jax.lax.map(lambda s: task.evaluate(s)[0], ts))(t)
    return dict(t=compact(t), xd=compact(xd))


def scenario_params(template: Params, scenarios: Scenario, index: int) -> Params:
    """The Params of scenario ``index`` of a batch as the batch runs it: template's
    dtype, its scenario replaced by the batch's (as
    :func:`jaxvcs.studies.montecarlo.run_batch` runs it)."""
    import jax.numpy as jnp

    from jaxvcs.studies.scenarios import take

    dtype = jnp.asarray(template.q0).dtype
    return template._replace(scenario=tree_astype(take(scenarios, index), dtype))


def full_config(config: Config) -> Config:
    """config with a full record (the batch's is ``summary``) and the batch's dynamics
    form (:func:`jaxvcs.studies.montecarlo.batch_config`: ``auto`` is ``unrolled``
    there), so a re-run replays the batch's scenario with the same operations."""
    from jaxvcs.studies.montecarlo import batch_config
    return batch_config(config).replace(record="full")


def record_fn(config: Config):
    """params -> {"t" (K,) s, "x" (K, m), "xd" (K, m), "cf" m s}: the rollout of params
    with a full record (``full_config(config)``), K its steps; pure, for jax.jit (a dict
    of arrays: a program that the compile cache can save)."""
    from jaxvcs.sim.closed_loop import rollout

    cfg = full_config(config)

    def record(params):
        r = rollout(params, cfg)
        return dict(t=r.trajectory.t, x=r.trajectory.x, xd=r.trajectory.xd, cf=r.cf)
    return record


def scenario_path(params: Params, config: Config, n_points: int = PATH_POINTS,
                  run=None) -> dict:
    """One scenario re-run with a full record: {"t", "x", "xd"} decimated to n_points
    (:func:`decimate`; NumPy arrays, s and the task's coordinates) and "cf" (m s).
    run: a compiled :func:`record_fn` of config (default: jax.jit of it)."""
    if run is None:
        import jax
        run = jax.jit(record_fn(config))
    r = run(params)
    t = np.asarray(r["t"])
    keep = decimate(t, n_points)
    return dict(t=compact(t[keep]), x=compact(np.asarray(r["x"])[keep]),
                xd=compact(np.asarray(r["xd"])[keep]), cf=float(r["cf"]))


def controller_paths(template: Params, scenarios: Scenario, config: Config, cf, failed,
                     n_points: int = PATH_POINTS, run=None) -> list[dict]:
    """The paths of one controller's :func:`representative` scenarios, each
    :func:`scenario_path` with its "label" and "scenario" (index in the batch)."""
    out = []
    for label, i in representative(cf, failed):
        path = scenario_path(scenario_params(template, scenarios, i), config, n_points, run)
        out.append(dict(label=label, scenario=i, **path))
    return out


def paths_record(task, horizon: float, controllers: dict, dtype=float) -> dict:
    """The results file's ``paths`` entry (see the module docstring) from the task, the
    horizon (s) and {controller: :func:`controller_paths`}."""
    space = space_of(task)
    return dict(space=space, coordinates=coordinate_names(space),
                desired=desired_path(task, horizon, dtype=dtype), controllers=controllers)


__all__ = ["DESIRED_POINTS", "LABELS", "PATH_POINTS", "compact", "controller_paths",
           "coordinate_names", "decimate", "desired_path", "full_config", "paths_record",
           "record_fn", "representative", "scenario_params", "scenario_path"]
