"""Gains files (JSON / TOML): overrides of a controller's gains by name, and the schedule
and nominal cap that ``jaxvcs tune`` writes beside them.

Read by :class:`jaxvcs.studies.spec.StudySpec` (``montecarlo --gains``, ``tune --init``);
the command line re-exports both functions from :mod:`jaxvcs.cli.common`.
"""

from __future__ import annotations


def gains_overrides(path, controller, run_controllers=(), label=None):
    """{gain: value} for controller from a gains file (top-level numbers for all, a table
    named after a controller, by its spec or its run name ``label``, for that one)."""
    if path is None:
        return {}
    from jaxvcs.control import controllers
    from jaxvcs.studies.scenarios import load_table
    data = load_table(path, what="gains")
    out = {}
    known = list(dict.fromkeys(list(run_controllers) + controllers.names()))
    for key, value in data.items():
        if isinstance(value, dict):
            if key not in known:
                raise ValueError(f"gains file {path!r}: table {key!r} is not a controller "
                                 f"{known}")
            continue
        out[key] = value
    out.update(data.get(controller, {}))
    if label is not None and label != controller:
        out.update(data.get(label, {}))
    # [issue 14] what `jaxvcs tune --schedule spline:M --nominal-cap V` writes beside the
    # gains: the schedule's knots and the nominal cap (read by schedule_options)
    out.pop("kp_spline", None)
    out.pop("nominal_cap", None)
    out.pop("v_max", None)   # the motors' limit the gains were tuned under: a record
    for key, value in out.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"gains file {path!r}: {key} = {value!r} must be a number")
    return out


def schedule_options(path, controller, label=None) -> tuple:
    """[issue 14] (MonotoneSpline or None, nominal cap in V or None) of a gains file's
    table (named by the controller's spec or its run name ``label``)."""
    if path is None:
        return None, None
    from jaxvcs.studies.scenarios import load_table
    data = load_table(path, what="gains")
    table = data.get(controller, data.get(label, {}))
    spline, cap = table.get("kp_spline"), table.get("nominal_cap")
    if spline is not None:
        from jaxvcs.control.schedules import MonotoneSpline
        if not (isinstance(spline, dict) and "knots" in spline and "T" in spline):
            raise ValueError(f"gains file {path!r}: kp_spline must be a table with knots "
                             "and T")
        spline = MonotoneSpline.from_knots(spline["knots"], spline["T"])
    if cap is not None and (isinstance(cap, bool) or not isinstance(cap, (int, float))
                            or not cap > 0):
        raise ValueError(f"gains file {path!r}: nominal_cap = {cap!r} must be a number > 0")
    return spline, cap


__all__ = ["gains_overrides", "schedule_options"]
