"""Planners by name: the config's ``mpc_strategy`` -> the planner class, and the config keys the
registered planners declare (each planner's section of the experiment config).

A new planner is one file that defines the class and registers it, and one import of that
file in :mod:`mbrl_lib.planning` (which registers it on import):

    >>> sorted(PLANNERS)
    ['cem', 'icem', 'mppi', 'random']
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Callable
from typing import Any, TypeVar

from mbrl_lib.planning.base import Planner

PLANNERS: dict[str, type[Planner]] = {}
"""``mpc_strategy`` -> planner class, in the order of registration."""

P = TypeVar("P", bound=type[Planner])


def register_planner(name: str) -> Callable[[P], P]:
    """Class decorator: make the planner buildable from configs as ``mpc_strategy: name``."""
    def register(cls: P) -> P:
        if name in PLANNERS and PLANNERS[name] is not cls:
            raise ValueError(f"a planner named {name!r} is registered already ({PLANNERS[name].__name__})")
        cls.name = name
        PLANNERS[name] = cls
        return cls
    return register


def planner_config_fields() -> list[tuple[str, Any, dataclasses.Field]]:
    """The config keys of every registered planner as ``(name, type, field)`` for
    :func:`dataclasses.make_dataclass`, each key once (planners that share a key, as iCEM shares
    CEM's iteration and elite counts, declare it through the same settings class)."""
    seen: dict[str, tuple[str, Any, dataclasses.Field]] = {}
    for cls in PLANNERS.values():
        if cls.Settings is None:
            continue
        hints = typing.get_type_hints(cls.Settings)
        for f in dataclasses.fields(cls.Settings):
            if f.name not in seen:
                seen[f.name] = (f.name, hints[f.name], dataclasses.field(default=f.default))
    return list(seen.values())


def build_planner(cfg: Any, **shared: Any) -> Planner:
    """The planner ``cfg.mpc_strategy`` names, from ``cfg``'s keys and the shared arguments."""
    try:
        cls = PLANNERS[cfg.mpc_strategy]
    except KeyError:
        raise ValueError(f"mpc_strategy {cfg.mpc_strategy!r} is not one of {sorted(PLANNERS)}") from None
    return cls.from_config(cfg, **shared)


__all__ = ["PLANNERS", "build_planner", "planner_config_fields", "register_planner"]
