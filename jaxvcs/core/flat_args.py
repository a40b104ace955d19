"""Positional values of a flat constructor onto their names (``Config(...)`` and
``Scenario(...)`` take today's flat fields in their table's order, as their flat
predecessors did)."""

from __future__ import annotations


def positional_as_named(kind: str, names, args: tuple, kw: dict) -> dict:
    """kw with args[i] under names[i]; TypeError (as Python's own) for too many values or
    a name given twice. kind: the constructor's name, for the message."""
    names = list(names)
    if len(args) > len(names):
        raise TypeError(f"{kind}() takes at most {len(names)} positional (flat) values, "
                        f"{len(args)} given")
    kw = dict(kw)
    for name, value in zip(names, args):
        if name in kw:
            raise TypeError(f"{kind}() got multiple values for {name!r}")
        kw[name] = value
    return kw
