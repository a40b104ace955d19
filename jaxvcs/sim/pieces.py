"""One concrete check of a user's pieces (controller, trajectory, gains) before compiling.

Inside ``jax.jit`` a wrong shape or a non-finite number shows up as a deep traceback
(``List arity mismatch`` inside an integrator, ``... is not a valid JAX array type``) or
not at all (a NaN voltage freezes every scenario). So :func:`jaxvcs.validate`, and with
it every command, calls each piece once on concrete values at t = 0 and then traces it
once (``jax.eval_shape``: no compilation), and names the first thing that is wrong in
one line: the piece (``file:Class``), the field, what it got and what it needs.

Rules:

* controller: ``init(config, params)`` a pytree of finite float arrays;
  ``control(config, params, state, meas, model)`` returns three items
  ``(v_cmd, state_dot, aux)``: v_cmd of shape (n,) (one voltage per joint, V), finite;
  state_dot with the pytree structure and leaf shapes of the state; aux a dict of
  finite numbers (``eta`` a scalar); and the law traces under JAX (no Python ``if``
  on a traced value).
* trajectory: a registered pytree (a NamedTuple, a ``jax.tree_util.register_dataclass``
  dataclass) with ``evaluate(t)`` returning three arrays of shape (m,) (Xd, its rate
  and acceleration; m = 3 for the paper's position task in m, m/s, m/s^2, 2 for a
  planar and 6 for a pose task, docs/task_spaces.md), finite at t = 0 and at the
  horizon, and traceable.
* gains: a pytree whose leaves are numbers (float arrays), not text or objects.
"""

from __future__ import annotations

import inspect
import os

import jax
import jax.numpy as jnp
import numpy as np

from jaxvcs.core.errors import InputError
from jaxvcs.model.scalar_form import from_sf, to_list, to_sf
from jaxvcs.model.task_space import dimension, space_of


def piece_label(obj) -> str:
    """``file:Class`` of an object (or class): the source file relative to the working
    directory when it is below it, else absolute; just the class name if it has none."""
    cls = obj if isinstance(obj, type) else type(obj)
    try:
        path = inspect.getsourcefile(cls) or inspect.getfile(cls)
    except (TypeError, OSError):
        return cls.__qualname__
    rel = os.path.relpath(path)
    return f"{path if rel.startswith('..') else rel}:{cls.__qualname__}"


def _describe(value) -> str:
    """A short account of what a piece returned: its type and shape."""
    if isinstance(value, (tuple, list)):
        kind = "a tuple" if isinstance(value, tuple) else "a list"
        return f"{kind} of {len(value)} item{'s' if len(value) != 1 else ''}"
    if hasattr(value, "shape"):
        return f"an array of shape {tuple(np.shape(value))}"
    return f"a {type(value).__name__}"


def _first_line(e: BaseException) -> str:
    text = str(e).strip().splitlines()
    return f"{type(e).__name__}: {text[0] if text else ''}".rstrip(": ")


def _numbers(value):
    """value as a float ndarray, or None if it is not numbers."""
    if isinstance(value, (str, bytes)):
        return None
    try:
        a = np.asarray(value)
    except Exception:   # noqa: BLE001 - anything that is not array-like
        return None
    if a.dtype.kind not in "fiub":
        return None
    return a.astype(float)


def _paths(tree):
    leaves, _ = jax.tree_util.tree_flatten_with_path(tree)
    return [(jax.tree_util.keystr(p) or "", leaf) for p, leaf in leaves]


def check_gains_leaves(gains, where: str) -> None:
    """Every leaf of a gains pytree is numbers; else InputError naming the leaf."""
    from jaxvcs.core.named import named_leaves
    try:
        leaves = named_leaves(gains)
    except Exception as e:   # noqa: BLE001 - a user's gains object
        raise InputError(f"{where}: the gains {_describe(gains)} are not a pytree "
                         f"({_first_line(e)}); use a NamedTuple of numbers") from None
    if not leaves:
        return
    if len(leaves) == 1 and next(iter(leaves.values())) is gains and _numbers(gains) is None:
        raise InputError(f"{where}: the gains are a plain {type(gains).__name__}, not a "
                         "pytree; make them a typing.NamedTuple (or a registered dataclass) "
                         "of numbers")
    for name, v in leaves.items():
        if _numbers(v) is None:
            raise InputError(f"{where}: gains.{name} = {v!r} ({type(v).__name__}): must be a "
                             "number or an array of numbers (e.g. jnp.asarray(50.0))")


# ----------------------------------------------------------------------------- trajectory

def check_trajectory(task, horizon: float | None = None, where: str | None = None) -> None:
    """The trajectory is a registered pytree whose ``evaluate(t)`` gives three finite (m,)
    arrays (m the task space's coordinates) at t = 0 (and at the horizon) and traces under JAX; else InputError."""
    label = where or f"task {piece_label(task)}"
    if not hasattr(task, "evaluate"):
        raise InputError(f"{label}: a trajectory needs a method evaluate(t) -> (xd, xd_dot, "
                         "xd_ddot); define it, or wrap a function t -> xd in "
                         "jaxvcs.control.reference.FromFunction")
    leaves = jax.tree_util.tree_leaves(task)
    if len(leaves) == 1 and leaves[0] is task:
        raise InputError(
            f"{label}: is a plain class, not a pytree, so JAX cannot trace its numbers; "
            "make it one: derive it from typing.NamedTuple (as jaxvcs.control.reference.Circle) "
            "or decorate a @dataclasses.dataclass with @jax.tree_util.register_dataclass "
            "(its numbers as fields)")
    bad = [(p, v) for p, v in _paths(task) if _numbers(v) is None]
    if bad:
        p, v = bad[0]
        raise InputError(f"{label}: field {p.lstrip('.') or '?'} = {v!r} "
                         f"({type(v).__name__}): a trajectory's fields must be numbers "
                         "(arrays); keep other values out of the pytree")
    times = [0.0] if horizon is None else [0.0, float(horizon)]
    for t in times:
        try:
            out = task.evaluate(jnp.asarray(t))
        except Exception as e:   # noqa: BLE001 - a user's trajectory: say what broke
            raise InputError(f"{label}: evaluate(t={t:g}) raised {_first_line(e)}") from None
        _check_triple(label, out, t, task)
    try:
        jax.eval_shape(task.evaluate, jnp.asarray(0.0))
    except Exception as e:   # noqa: BLE001
        raise InputError(f"{label}: evaluate(t) cannot be traced by JAX ({_first_line(e)}); "
                         "use jnp.where / jax.lax.cond instead of Python if on t") from None


def _check_triple(label, out, t, task=None):
    m = dimension(space_of(task))   # 3; a planar task 2, a pose task 6
    shape = (m,)
    need = f"(xd, xd_dot, xd_ddot), three arrays of shape {shape} (m, m/s, m/s^2)"
    if not isinstance(out, (tuple, list)) or len(out) != 3:
        raise InputError(f"{label}: evaluate(t={t:g}) returned {_describe(out)}; it must "
                         f"return {need}")
    for name, v in zip(("xd", "xd_dot", "xd_ddot"), out):
        a = _numbers(v)
        if a is None:
            raise InputError(f"{label}: evaluate(t={t:g}) {name} is {_describe(v)}; it must "
                             f"be an array of shape {shape}")
        if a.shape != shape:
            raise InputError(f"{label}: evaluate(t={t:g}) {name} has shape {a.shape}; it "
                             f"must have shape {shape}: evaluate must return {need}")
        if not np.all(np.isfinite(a)):
            raise InputError(f"{label}: evaluate(t={t:g}) {name} = {a.tolist()}; it must "
                             "be finite")


# ----------------------------------------------------------------------------- controller

def law_inputs(params, config):
    """(law params, controller state, Measurement, Model) at t = 0 of the closed loop, as
    arrays: the plant at rest at q0 + offset with zero current, the reference
    ``task.evaluate(0)``, the controller's Jhat = jhat_scale J_nominal(q) and Krhat, in
    the task's space (a planar / pose task's m-sized X and (m, n) Jacobians). What the
    law sees there (to rounding; the loop itself works in scalar form)."""
    from jaxvcs.control import controllers
    law_params, meas, model = _law_context(params, config)
    return law_params, controllers.get(config.controller).init(config, params), meas, model


def _law_context(params, config):
    """law_inputs without the controller state: (law params, Measurement, Model).

    Built by the plant's and the own loop's builders (:func:`jaxvcs.measure`,
    :func:`jaxvcs.sim.own_loop.controller_model`), the ones every loop's law inputs come
    from, so the law is checked with the inputs of the task it runs in: a planar or pose
    task's m-sized X, its rate, its (m, n) Jacobians and reference (docs/task_spaces.md),
    the 3-D tip position in the paper's task. Noise off (the check is of the law, not
    of one noise draw); dIa/dt zero (the plant at rest, as the loop's first step sees it).
    """
    from jaxvcs.model.drive_train import initial as drive_initial
    from jaxvcs.sim.nominal_cap import effective_params
    from jaxvcs.sim.own_loop import controller_model
    from jaxvcs.sim.plant import PlantState, measure
    from jaxvcs.sim.prepare import prepare
    sc = params.scenario
    dtype = jnp.asarray(params.q0).dtype
    q = (jnp.asarray(params.q0) + jnp.asarray(sc.q0_offset)).astype(dtype)
    n = q.shape[0]
    zeros = jnp.zeros(n, dtype)
    t = jnp.zeros((), dtype)
    prep = prepare(params)
    state = PlantState(q=q, qd=zeros, ia=zeros,
                       drive=drive_initial(config.drive_train, n, dtype))
    quiet = config.replace(noise=False) if config.noise else config
    meas = measure(params, state, zeros, t, quiet, prep=prep)._replace(ia_dot=zeros)
    model = controller_model(params, meas, prep)
    law_params = params
    if params.kp is not None or config.nominal_cap is not None:
        law_params = effective_params(config, params, to_sf(model, matrices=True),
                                      to_list(meas.x), t)
    return law_params, meas, model


# The same inputs as one compiled program: run op by op, the plant's measurement and the
# controller's model are ~53 one-op programs, each lowered and looked up in the compile
# cache, 0.3-0.4 s of every warm command that runs a plug-in law (experiments/
# PERFORMANCE.md, twelfth step); jitted, one program. Our own code, so the check of the
# user's law below still runs that law on concrete values, op by op, where its errors
# read as its own.
_law_context_compiled = jax.jit(_law_context, static_argnums=1)


def check_controller(params, config) -> None:
    """The controller's init and law on concrete values at t = 0, then traced once;
    InputError naming the piece, the field, what it got and what it needs."""
    from jaxvcs.control import controllers
    from jaxvcs.control.controllers.base import Controller
    ctrl = controllers.get(config.controller)
    cls = type(ctrl)
    label = f"controller {piece_label(ctrl)}"
    n = int(np.shape(params.q0)[0])
    has_law = cls.control is not Controller.control or cls.control_sf is not \
        Controller.control_sf
    if not has_law:
        raise InputError(f"{label}: has no method control(config, params, state, meas, "
                         "model) -> (v_cmd, state_dot, aux); define it (Controller.control "
                         "is abstract)")
    if cls.__module__.startswith("jaxvcs."):
        return   # a built-in law: tested in tests/, not re-checked on every run
    law_params, meas, model = _law_context_compiled(params, config)
    meas_sf, model_sf = to_sf(meas, matrices=True), to_sf(model, matrices=True)
    try:
        state = ctrl.init(config, params)
    except Exception as e:   # noqa: BLE001 - init is the user's code
        raise InputError(f"{label}: init(config, params) raised {_first_line(e)}") from None
    for p, leaf in _paths(state):
        a = _numbers(leaf)
        if a is None:
            raise InputError(f"{label}: init() state{p} is {_describe(leaf)}; the "
                             "controller state must be a pytree of float arrays (() if none)")
        if not np.all(np.isfinite(a)):
            raise InputError(f"{label}: init() state{p} = {a.tolist()}; it must be finite")
    if cls.control is not Controller.control:
        call, form = (lambda: ctrl.control(config, law_params, state, meas, model)), "control"
    else:
        call, form = (lambda: ctrl.control_sf(config, law_params, to_sf(state), meas_sf,
                                              model_sf)), "control_sf"
    try:
        out = call()
    except NotImplementedError:
        raise InputError(f"{label}: has no method {form}(config, params, state, meas, "
                         "model); define it") from None
    except Exception as e:   # noqa: BLE001 - the user's law: one line, not a traceback
        raise InputError(f"{label}: {form}(...) at t = 0 raised {_first_line(e)}") from None
    _check_law_output(label, form, out, state, n)
    try:   # traced once (no compilation): the law must be JAX-traceable
        jax.eval_shape(lambda p, s, m, mo: ctrl.control_sf(config, p, s, m, mo),
                       law_params, to_sf(state), meas_sf, model_sf)
    except InputError:
        raise
    except Exception as e:   # noqa: BLE001
        raise InputError(f"{label}: {form}(...) cannot be traced by JAX ({_first_line(e)}); "
                         "use jnp / jax.lax operations (jnp.where, lax.cond) on traced "
                         "values, no Python if or float() on them") from None


def _check_law_output(label, form, out, state, n):
    need = ("three items (v_cmd, state_dot, aux): v_cmd of shape "
            f"({n},) V, state_dot like the state init() gives, aux a dict")
    if not isinstance(out, (tuple, list)) or len(out) != 3:
        raise InputError(f"{label}: {form}(...) returned {_describe(out)}; it must return "
                         + need)
    v_cmd, state_dot, aux = out
    if form == "control_sf":
        v_cmd, state_dot = from_sf((v_cmd, state_dot))
    v = _numbers(v_cmd)
    if v is None:
        raise InputError(f"{label}: {form}(...) v_cmd is {_describe(v_cmd)}; it must be an "
                         f"array of shape ({n},), one voltage per joint (V)")
    if v.shape != (n,):
        raise InputError(f"{label}: {form}(...) v_cmd has shape {v.shape}; it must have "
                         f"shape ({n},), one voltage per joint (V)")
    if not np.all(np.isfinite(v)):
        raise InputError(f"{label}: {form}(...) v_cmd = {v.tolist()} at t = 0; it must be "
                         "finite (V)")
    want = jax.tree_util.tree_structure(state)
    try:
        got = jax.tree_util.tree_structure(state_dot)
    except Exception:   # noqa: BLE001
        got = None
    if got != want:
        raise InputError(f"{label}: {form}(...) state_dot is {_describe(state_dot)} with "
                         f"structure {got}; it must have the structure of the state init() "
                         f"gives, {want} (() for a law without state)")
    for (p, d), (_, s) in zip(_paths(state_dot), _paths(state)):
        a = _numbers(d)
        if a is None or a.shape != np.shape(s):
            got_shape = "not numbers" if a is None else f"shape {a.shape}"
            raise InputError(f"{label}: {form}(...) state_dot{p} has {got_shape}; it must "
                             f"have the state's shape {tuple(np.shape(s))}")
        if not np.all(np.isfinite(a)):
            raise InputError(f"{label}: {form}(...) state_dot{p} = {a.tolist()} at t = 0; "
                             "it must be finite")
    if not isinstance(aux, dict):
        raise InputError(f"{label}: {form}(...) aux is {_describe(aux)}; it must be a dict "
                         "of extra samples ({} if none; 'eta' in V is recorded)")
    for k, val in aux.items():
        a = _numbers(val)
        if a is None or not np.all(np.isfinite(a)):
            raise InputError(f"{label}: {form}(...) aux[{k!r}] = {val!r}; it must be finite "
                             "numbers")
        if k == "eta" and a.shape != ():
            raise InputError(f"{label}: {form}(...) aux['eta'] has shape {a.shape}; it must "
                             "be a scalar (V)")


__all__ = ["check_controller", "check_gains_leaves", "check_trajectory", "law_inputs",
           "piece_label"]
