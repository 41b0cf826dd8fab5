"""Declared parameters, without ROS: name, shipped default, description, admissible values.

Every tunable of every elbow node is one ``Param`` in the ROS-free module of the package
that owns the concept (``elbow_fk.fk_config``, ``elbow_control.config``,
``elbow_plant_sim.hydraulics``, ...). That declaration is the one home of the value:

* the node declares it to rclpy from there (``elbow_common.ros_parameters``), so
  ``ros2 param describe`` shows the description and range;
* the core classes and the offline tools read the same defaults (``defaults``) and the
  same parameter files (``overlay``), so a bare ``ros2 run``, the launch file and the
  offline loop all run on one set of numbers. Parameter files only override.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass
from typing import Iterable, Mapping

Value = 'float | int | bool | str | list'

TYPE_WORDS = {float: 'a number (e.g. 1.0 or 1)', int: 'an integer', bool: 'true or false',
              str: 'a string', list: 'a list of numbers'}


class ConfigError(Exception):
    """A start-up problem with a file or parameter: the node exits with one clear line."""


class ParameterValueError(ConfigError):
    """A parameter value refused at start-up; ``parameter`` names it so the caller can say
    which file or ``-p`` argument it came from."""

    def __init__(self, name: str, problem: str):
        super().__init__(f'parameter {name}: {problem}')
        self.parameter = name


@dataclass(frozen=True)
class Param:
    """A declared parameter.

    ``read_only``: settable only at start-up (files, rates, QoS, anything that sizes the node).
    ``tighten_only``: a safety limit (a timeout, a stamp or FK tolerance): at run time it may
    only be lowered, never loosened; a larger value needs a restart with the new value in a
    parameter file, where it is visible and reviewed.
    """

    name: str
    default: float | int | bool | str | list
    description: str
    range: tuple[float, float] | None = None
    choices: tuple[str, ...] | None = None
    read_only: bool = False
    tighten_only: bool = False

    def __post_init__(self):
        if self.read_only and self.tighten_only:
            raise ValueError(f'{self.name}: read_only and tighten_only exclude each other')
        problem = self.problem(self.default)
        if problem:
            raise ValueError(f'{self.name}: shipped default {self.default!r}: {problem}')

    @property
    def kind(self) -> type:
        return type(self.default)

    def coerce(self, value):
        """``value`` as this parameter's type where that loses nothing (an integer for a
        float parameter: users type ``kp 300``); otherwise ``value`` unchanged."""
        if self.kind is float and isinstance(value, int) and not isinstance(value, bool):
            return float(value)
        if self.kind is list and isinstance(value, (list, tuple)):
            return [float(v) if isinstance(v, int) and not isinstance(v, bool) else v for v in value]
        return value

    def problem(self, value) -> str | None:
        """Why ``value`` is not admissible for this parameter (None if it is). Integers are
        admissible for float parameters (see ``coerce``)."""
        value = self.coerce(value)
        kind = self.kind
        if kind is list:
            if not isinstance(value, list) or not all(
                    isinstance(v, float) and math.isfinite(v) for v in value):
                return f'expected {TYPE_WORDS[list]}, got {value!r}'
            if len(value) != len(self.default):
                return f'expected {len(self.default)} numbers, got {len(value)}'
            return None
        if type(value) is not kind:
            return f'expected {TYPE_WORDS[kind]}, got {value!r} ({type(value).__name__})'
        if kind is float and not math.isfinite(value):
            return f'{value!r}: must be finite'
        if self.range is not None and not (self.range[0] <= value <= self.range[1]):
            return f'{value!r} is outside its range [{self.range[0]}, {self.range[1]}]'
        if self.choices is not None and value not in self.choices:
            return f'{value!r} is not one of {", ".join(self.choices)}'
        return None

    def change_problem(self, old, new) -> str | None:
        """Why a run-time change from ``old`` to ``new`` is refused (None if allowed)."""
        if self.read_only:
            return f'{self.name} is read-only at run time (set it at start-up)'
        problem = self.problem(new)
        if problem:
            return f'{self.name}: {problem}'
        if self.tighten_only and self.coerce(new) > old:
            return (f'{self.name} is a safety limit: at run time it can only be lowered '
                    f'(now {old!r}); restart the node with {new!r} in a parameter file to loosen it')
        return None


def by_name(params: Iterable[Param]) -> dict[str, Param]:
    out: dict[str, Param] = {}
    for p in params:
        if p.name in out:
            raise ValueError(f'parameter {p.name} declared twice')
        out[p.name] = p
    return out


def defaults(params: Iterable[Param]) -> dict:
    """{name: shipped default}."""
    return {p.name: p.default for p in params}


def close_match(name: str, known: Iterable[str]) -> str:
    """' (did you mean X?)' for the closest of ``known``, or ''."""
    match = difflib.get_close_matches(name, list(known), n=1, cutoff=0.75)
    return f' (did you mean {match[0]}?)' if match else ''


def overlay(params: Iterable[Param], values: Mapping, where: str = 'parameters') -> dict:
    """The defaults of ``params`` with ``values`` (a ``ros__parameters`` mapping) on top,
    each checked; ConfigError naming ``where`` on an unknown name or a bad value."""
    spec = by_name(params)
    out = defaults(spec.values())
    for name, value in values.items():
        p = spec.get(name)
        if p is None:
            if name == 'use_sim_time':  # rclpy's own
                continue
            raise ConfigError(f'{where}: unknown parameter {name}{close_match(name, spec)}')
        problem = p.problem(value)
        if problem:
            raise ParameterValueError(name, f'{where}: {problem}')
        out[name] = p.coerce(value)
    return out
