"""Names of the controllers in one run: what the commands' tables, figures, JSON keys and
resume files call them.

A controller is given on the command line by a spec: a registered name (``legendre``) or a
plug-in ``module:Class`` / ``path/to/file.py:Class``. A spec is no file name (it may hold
``/`` and ``:``) and no label (a path says nothing of the law), so a run names each
controller by its ``name`` attribute, or its class name when a plug-in has none, reduced to
letters, digits, ``.``, ``_`` and ``-`` and made unique within the run (``task_pd``,
``task_pd-2``, ...); a plug-in's options follow its name (``OptionsPD-damping_False``).
The spec itself is kept in the results (JSON ``spec``).
"""

from __future__ import annotations

import re

_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")


def safe(text: str) -> str:
    """text with every run of other characters than ``[A-Za-z0-9._-]`` as one ``_``, no
    leading dot or dash (a hidden file, an option), ``controller`` if nothing is left."""
    out = _UNSAFE.sub("_", str(text)).lstrip(".-")
    return out or "controller"


def controller_name(spec) -> str:
    """The file-system-safe name of the controller ``spec`` resolves to (its ``name``, or its
    class name when the attribute is empty or absent)."""
    from jaxvcs.control import controllers
    from jaxvcs.control.controllers.base import plugin_options
    ctrl = controllers.get(spec)
    name = getattr(ctrl, "name", "") or ""
    name = name if isinstance(name, str) and name.strip() else type(ctrl).__name__
    # a law's own options (``FILE.py:Class(order=2)``) are part of its name
    options = plugin_options(spec)[1] if isinstance(spec, str) else {}
    return safe("-".join([name, *(f"{k}={v}" for k, v in options.items())]))


def run_names(specs) -> dict:
    """{spec: name} for the controllers of one run, in order, each name unique (a later
    controller of an already used name gets ``-2``, ``-3``, ...)."""
    out, used = {}, set()
    for spec in specs:
        base = controller_name(spec)
        name, k = base, 1
        while name.lower() in used:   # unique also on case-insensitive file systems
            k += 1
            name = f"{base}-{k}"
        used.add(name.lower())
        out[spec] = name
    return out
