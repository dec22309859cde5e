"""Click options for every Scenario knob, shared by `autoland sim`, `fly --sim`, `bench`,
and the option types and checks every command uses (finite floats, ports, output paths).

Usage::

    @click.command()
    @scenario_options
    def command(scenario: Scenario, ...) -> None: ...

Each leaf field of :class:`~.scenario.Scenario` (and of its nested ``DynamicsParams`` /
``SensorParams``, prefixed ``--dynamics-`` / ``--sensors-``) becomes one option; options
left unset keep the Scenario default, so the defaults live in one place only.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import types
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import click

from ardrone_autoland.config import field_doc, value_problem
from ardrone_autoland.sim.scenario import Scenario, replace_paths

F = TypeVar("F", bound=Callable[..., Any])

_PREFIX = "scenario__"


@dataclass(frozen=True, slots=True)
class _Leaf:
    path: tuple[str, ...]
    kind: Any  # float, int, str, bool or ("tuple", n)
    optional: bool
    help: str


def _first_sentence(doc: str) -> str:
    text = " ".join(doc.split())
    return text.split(". ")[0].rstrip(".").replace("``", "")


def _leaves(cls: type, path: tuple[str, ...] = ()) -> list[_Leaf]:
    hints = typing.get_type_hints(cls)
    leaves: list[_Leaf] = []
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        optional = False
        args = typing.get_args(tp)
        if isinstance(tp, types.UnionType) or typing.get_origin(tp) is typing.Union:
            non_none = [a for a in args if a is not type(None)]
            if len(non_none) != 1:
                continue
            tp, optional = non_none[0], True
        if dataclasses.is_dataclass(tp) and isinstance(tp, type):
            leaves.extend(_leaves(tp, (*path, f.name)))
            continue
        help_text = f.metadata.get("help") or _first_sentence(field_doc(cls, f.name))
        help_text = help_text or f.name.replace("_", " ")
        if tp in (float, int, str, bool):
            leaves.append(_Leaf((*path, f.name), tp, optional, help_text))
        elif typing.get_origin(tp) is tuple:
            items = typing.get_args(tp)
            if items and Ellipsis not in items and all(i in (float, int) for i in items):
                leaves.append(_Leaf((*path, f.name), ("tuple", len(items)), optional, help_text))
    return leaves


def _option_name(path: tuple[str, ...]) -> str:
    return "--" + "-".join(path).replace("_", "-")


def scenario_options(func: F) -> F:
    """Add one click option per Scenario knob and pass ``scenario=Scenario(...)`` to ``func``.

    Options left unset keep the Scenario default; nested parameter sets get a prefix
    (``--dynamics-<field>``, ``--sensors-<field>``). Optional fields take ``none``.
    """

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        values = {k: kwargs.pop(k) for k in list(kwargs) if k.startswith(_PREFIX)}
        kwargs["scenario"] = checked_scenario(values)
        return func(*args, **kwargs)

    decorated: Any = wrapper
    defaults = Scenario()
    for leaf in reversed(_leaves(Scenario)):
        param = _PREFIX + "__".join(leaf.path)
        name = _option_name(leaf.path)
        value: Any = defaults
        for part in leaf.path:
            value = getattr(value, part)
        shown = " ".join(map(str, value)) if isinstance(value, tuple) else str(value)
        common: dict[str, Any] = {"default": None, "show_default": shown}
        if leaf.kind is bool:
            decorated = click.option(f"{name}/--no-{name[2:]}", param, help=leaf.help, **common)(
                decorated
            )
        elif isinstance(leaf.kind, tuple):
            decorated = click.option(
                name, param, type=FINITE_FLOAT, nargs=leaf.kind[1], help=leaf.help, **common
            )(decorated)
        else:
            kind = FINITE_FLOAT if leaf.kind is float else leaf.kind
            decorated = click.option(
                name,
                param,
                type=_OptionalType(kind) if leaf.optional else kind,
                help=leaf.help + (" (or none)" if leaf.optional else ""),
                **common,
            )(decorated)
    return typing.cast(F, decorated)


def check_output_path(output: Path, param_hint: str = "-o") -> None:
    """Refuse an output file that cannot be written (usage error), before any work."""
    folder = output.parent if str(output.parent) else Path(".")
    problem = None
    if not folder.is_dir():
        problem = f"the folder {folder} does not exist"
    elif not os.access(folder, os.W_OK):
        problem = f"the folder {folder} is not writable"
    elif output.exists() and not os.access(output, os.W_OK):
        problem = "the file is not writable"
    if problem is not None:
        raise click.BadParameter(f"{output}: {problem}", param_hint=param_hint)


class FiniteFloat(click.ParamType[float]):
    """A float that is a number: click's FLOAT (and FloatRange) take ``nan`` and ``inf``,
    which no duration, rate or distance is. ``min_value`` / ``positive`` bound it."""

    name = "float"

    def __init__(self, min_value: float | None = None, *, positive: bool = False) -> None:
        self.min_value = min_value
        self.positive = positive

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        number = float(click.FLOAT.convert(value, param, ctx))
        if not math.isfinite(number):
            self.fail(f"{value!r} is not a finite number", param, ctx)
        if self.positive and number <= 0:
            self.fail(f"must be positive, got {value!r}", param, ctx)
        if self.min_value is not None and number < self.min_value:
            self.fail(f"must be at least {self.min_value:g}, got {value!r}", param, ctx)
        return number


FINITE_FLOAT = FiniteFloat()
NON_NEGATIVE = FiniteFloat(0.0)
POSITIVE = FiniteFloat(positive=True)
# A UDP or TCP port to connect to; 0 (any free port) only where we bind.
PORT = click.IntRange(1, 65535)
BIND_PORT = click.IntRange(0, 65535)


class _OptionalType(click.ParamType[Any]):
    name = "value|none"

    def __init__(self, kind: type | click.ParamType[Any]) -> None:
        self.kind = kind

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        if isinstance(value, str) and value.lower() == "none":
            return _NONE
        if isinstance(self.kind, click.ParamType):
            return self.kind.convert(value, param, ctx)
        try:
            return self.kind(value)
        except ValueError:
            self.fail(f"{value!r} is not a valid {self.kind.__name__} or 'none'", param, ctx)


_NONE = object()  # "none" given on the command line, distinct from "option not given"


def checked_scenario(values: Mapping[str, Any], base: Scenario | None = None) -> Scenario:
    """:func:`scenario_from_options`, with every value checked: a bad one is a usage
    error naming its option (exit 2), before the simulator starts."""
    try:
        scenario = scenario_from_options(values, base)
    except ValueError as exc:  # the Scenario's own checks (probabilities, rates, pad ids)
        message = str(exc)
        leaf = next((x for x in _leaves(Scenario) if message.startswith(x.path[-1])), None)
        hint = _option_name(leaf.path) if leaf is not None else None
        raise click.BadParameter(message, param_hint=hint) from None
    problem = scenario_problem(scenario)
    if problem is not None:
        path, why = problem
        raise click.BadParameter(why, param_hint=_option_name(path))
    return scenario


def scenario_problem(scenario: Scenario) -> tuple[tuple[str, ...], str] | None:
    """The first knob of ``scenario`` with a value the simulator cannot run, and why.

    The landing config's range rules by name and unit (durations, rates and sizes not
    negative, distances bounded), plus the simulator's own: noise levels not negative,
    rates positive, a seed numpy takes, marker ids that exist in the dictionary (an id
    outside it used to crash the fake drone's video task and leave the drone blind).
    """
    for leaf in _leaves(Scenario):
        value: Any = scenario
        for part in leaf.path:
            value = getattr(value, part)
        if value is None:
            continue
        name = leaf.path[-1]
        why = value_problem(".".join(leaf.path), value)
        if why is None and ("noise" in name or "std" in name) and value < 0:
            why = f"must not be negative, got {value!r}"
        if why is None and name in ("seed", "video_gop") and value < (name == "video_gop"):
            why = f"must be {'positive' if name == 'video_gop' else 'non-negative'}, got {value}"
        if why is not None:
            return leaf.path, why
    return _marker_id_problem(scenario)


def _marker_id_problem(scenario: Scenario) -> tuple[tuple[str, ...], str] | None:
    from ardrone_autoland.vision.dictionaries import aruco_dictionary

    try:
        known = int(aruco_dictionary(scenario.marker_dictionary).bytesList.shape[0])
    except ValueError as exc:
        return ("marker_dictionary",), str(exc)
    for name in ("marker_id", "second_marker_id"):
        marker_id = getattr(scenario, name)
        if marker_id is not None and not 0 <= marker_id < known:
            return (name,), (
                f"{scenario.marker_dictionary} has ids 0..{known - 1}, got {marker_id}"
            )
    return None


def scenario_from_options(values: Mapping[str, Any], base: Scenario | None = None) -> Scenario:
    """Build a Scenario from ``scenario__a__b`` keyed option values; None means unset."""
    scenario = base if base is not None else Scenario()
    nested: dict[tuple[str, ...], Any] = {}
    for key, value in values.items():
        if value is None or not key.startswith(_PREFIX):
            continue
        path = tuple(key[len(_PREFIX) :].split("__"))
        nested[path] = None if value is _NONE else value
    built: Scenario = replace_paths(scenario, nested)
    return built
