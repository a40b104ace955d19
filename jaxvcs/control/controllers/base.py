"""The one interface of a task-space voltage controller, and its registry.

A controller is a class deriving from :class:`Controller`, decorated with
:func:`register` (or named on the command line as ``module:Class`` / ``FILE.py:Class``,
which registers it on first use). It owns:

* its **gains**: a pytree (e.g. a NamedTuple) of traced numbers, ``params.gains``; the
  tuner and gains files address its leaves by name (:mod:`jaxvcs.core.named`);
* its **state**: a pytree integrated with the plant (``init`` gives the value at t = 0,
  ``control`` its time derivative); ``()`` for a static law.

The closed loop calls, at every right-hand-side evaluation::

    v_cmd, state_dot, aux = controller.control(config, params, state, meas, model)

with :class:`~jaxvcs.control.controllers.common.Measurement` (sensors, noise included) and
:class:`~jaxvcs.control.controllers.common.Model` (the controller's knowledge and the reference
xd, xd_dot, xd_ddot from the trajectory's ``evaluate``). Shapes: v_cmd (n,) V; aux a dict
of extra samples (``eta``, the uncertainty bound or its estimate in V, is recorded when
present). The closed loop's hot path works in scalar form (lists of scalars, see
:mod:`jaxvcs.model.smallmat`); ``control_sf`` is that form, and by default it stacks the lists
into arrays and calls ``control``. Built-in controllers override ``control_sf`` for speed
- an implementation detail, not a second interface.
"""

from __future__ import annotations

import ast
import re
from typing import Any, ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from jaxvcs.model.scalar_form import from_sf, to_sf
from jaxvcs.model.smallmat import materialize


class Controller:
    """Base class of the controllers (override ``default_gains`` and ``control``).

    Class attributes:
      name: the registry name (``Config.controller``).
      needs_ia_dot: True if the law reads meas.ia_dot (dIa/dt), which closes an
        algebraic loop through the motors' electrical equation (Config.ia_dot).
      default_dt: integration step (s) when Config.dt is None; default_dt_etdrk4 the
        one with the exponential integrator (the motors' -R/L mode solved exactly).
      montecarlo_steps: None, or the Config fields of the grid ``jaxvcs montecarlo
        --integrator auto`` uses for this controller instead of its rule (etdrk4 where
        default_dt_etdrk4 > default_dt, else rk4), e.g. a graded grid (Config's
        transient_time, transient_integrator, transient_dt); the etdrk4 dt is fitted
        to what follows the transient.
      tunable: gain names the tuner varies by default (``jaxvcs tune``).
      gain_bounds: {name: (lower, upper)} tuning boxes for gains the tuner's defaults lack.
    """

    name: ClassVar[str] = ""
    needs_ia_dot: ClassVar[bool] = False
    default_dt: ClassVar[float] = 1e-3
    default_dt_etdrk4: ClassVar[float] = 3e-3   # with Config(integrator="etdrk4")
    montecarlo_steps: ClassVar[dict | None] = None
    tunable: ClassVar[tuple] = ()
    gain_bounds: ClassVar[dict] = {}

    # -- gains and state -------------------------------------------------------------
    def default_gains(self, robot, motors) -> Any:
        """The controller's gains pytree for a robot and its motors (all leaves float)."""
        raise NotImplementedError(f"{type(self).__name__}.default_gains")

    def init(self, config, params) -> Any:
        """Controller state at t = 0 (a pytree of arrays; () if the law has none)."""
        return ()

    def check(self, params, config) -> None:
        """Raise ValueError for gains that break the law's rules (concrete values).

        Default: every gain is finite.
        """
        for name, v in _named(params.gains).items():
            a = np.asarray(v, float)
            if not np.all(np.isfinite(a)):
                raise ValueError(f"gains.{name} = {a.tolist()}: must be finite")

    # -- the law ---------------------------------------------------------------------
    def control(self, config, params, state, meas, model):
        """(v_cmd (n,) V, d state/dt (like state), aux dict) at meas.t, arrays."""
        raise NotImplementedError(f"{type(self).__name__}.control")

    def control_sf(self, config, params, state, meas, model):
        """Scalar form of :meth:`control` (lists in, lists out); default via arrays."""
        dtype = jnp.result_type(meas.t)
        v_cmd, state_dot, aux = self.control(config, params, *from_sf((state, meas, model), dtype))
        return to_sf(jnp.asarray(v_cmd)), to_sf(state_dot), aux

    def solve_algebraic_sf(self, config, params, state, meas, model, response,
                           ia_dot_guess: list, ia_dot_noise):
        """Close the dIa/dt loop for a law that reads meas.ia_dot (scalar form).

        response(v_cmd) -> (v, dIa/dt) is the motors' electrical equation. Default: a
        fixed-point iteration on dIa/dt (Config.ia_dot_iterations), warm-started from the
        previous step's value. Returns (v_cmd, v, state_dot, aux, ia_dot), lists.
        """
        dtype = jnp.result_type(meas.t)

        def close_loop(seen):
            seen_n = seen if ia_dot_noise is None else [a + b for a, b in
                                                         zip(seen, ia_dot_noise)]
            v_cmd, state_dot, aux = self.control_sf(config, params, state,
                                                    meas._replace(ia_dot=seen_n), model)
            v, ia_dot = response(v_cmd)
            return v_cmd, v, state_dot, aux, ia_dot

        r = jax.lax.fori_loop(0, config.ia_dot_iterations,
                              lambda _, r: to_sf(materialize(close_loop(r)[-1]), dtype),
                              to_sf(ia_dot_guess, dtype))
        return close_loop(r)


def _named(gains):
    from jaxvcs.core.named import named_leaves
    return named_leaves(gains)


REGISTRY: dict[str, Controller] = {}


def register(cls):
    """Class decorator: add a Controller subclass to the registry under ``cls.name``."""
    if not (isinstance(cls, type) and issubclass(cls, Controller)):
        raise TypeError(f"register: {cls!r} is not a subclass of jaxvcs.control.controllers.Controller")
    if not cls.name:
        raise ValueError(f"register: {cls.__name__}.name is empty")
    REGISTRY[cls.name] = cls()
    return cls


_OPTIONS = re.compile(r"^(?P<cls>.*:[A-Za-z_][A-Za-z0-9_]*)\((?P<args>.*)\)$", re.DOTALL)


def plugin_options(spec: str) -> tuple[str, dict]:
    """Split ``module:Class(key=value, ...)`` into ("module:Class", {key: value}).

    The options are keyword arguments of the class's constructor: a law's own static
    options (a frozen dataclass field, say), so that a law with options needs no edit
    outside its file and the command line can still name it. Values are Python literals
    (numbers, strings, booleans, None, tuples); anything else is one ValueError.
    """
    m = _OPTIONS.match(str(spec).strip())
    if m is None:
        return str(spec), {}
    try:
        call = ast.parse(f"f({m.group('args')})", mode="eval").body
    except SyntaxError:
        raise ValueError(f"controller {spec!r}: the options in (...) must be key=value "
                         "pairs, e.g. 'FILE.py:Class(order=2, damping=True)'") from None
    if call.args:
        raise ValueError(f"controller {spec!r}: options must be named (key=value), "
                         "not positional")
    options = {}
    for kw in call.keywords:
        if kw.arg is None:
            raise ValueError(f"controller {spec!r}: options must be key=value pairs")
        try:
            options[kw.arg] = ast.literal_eval(kw.value)
        except (ValueError, TypeError, SyntaxError, RecursionError):
            raise ValueError(f"controller {spec!r}: option {kw.arg} = "
                             f"{ast.unparse(kw.value)} is not a literal (a number, a "
                             "string, True / False / None or a tuple of them)") from None
    return m.group("cls"), options


def _load_plugin(spec: str) -> Controller:
    """``module.path:Class`` or ``path/to/file.py:Class``, optionally with the class's
    options ``...:Class(key=value, ...)`` (:func:`plugin_options`) -> an instance,
    registered under the spec itself (so Config.controller = spec works everywhere)."""
    from jaxvcs.core.plugins import load_object
    target, options = plugin_options(spec)
    cls = load_object(target, what="controller")
    if not (isinstance(cls, type) and issubclass(cls, Controller)):
        raise ValueError(f"controller {spec!r}: {target.rpartition(':')[0]} has no Controller "
                         f"subclass {target.rpartition(':')[2]!r}")
    try:
        inst = cls(**options)
    except Exception as e:  # noqa: BLE001 - the user's constructor: one line
        args = ", ".join(f"{k}={v!r}" for k, v in options.items())
        raise ValueError(f"controller {spec!r}: {cls.__name__}({args}) raised "
                         f"{type(e).__name__}: {e}") from None
    REGISTRY[spec] = inst
    return inst


def get(name: str) -> Controller:
    """The controller registered as name (a plug-in spec 'module:Class' loads it)."""
    if isinstance(name, Controller):
        return name
    if name in REGISTRY:
        return REGISTRY[name]
    if ":" in str(name):
        return _load_plugin(str(name))
    raise ValueError(f"controller {name!r}: must be one of {names()} or a plug-in "
                     "'module:Class' / 'FILE.py:Class'")


def names() -> list[str]:
    """The built-in and registered controllers' names (plug-ins loaded so far included)."""
    return list(REGISTRY)
