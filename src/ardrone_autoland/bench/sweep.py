"""``autoland bench --sweep``: one bench run per point of a grid over one or two parameters.

A key is a :class:`~ardrone_autoland.sim.scenario.Scenario` field path
(``video_fps``, ``dynamics.command_latency_s``, ``sensors.flow_noise_m_s``) or one of the
bench's own knobs (:data:`SWEEP_SPEC_KEYS`). Every point runs the same seeds, so two
points differ by the swept parameter only.
"""

from __future__ import annotations

import itertools
import tomllib
from dataclasses import replace
from pathlib import Path
from typing import Any

import click

from ardrone_autoland.bench.envelope import ENVELOPE, apply_paths
from ardrone_autoland.bench.runner import BenchSpec
from ardrone_autoland.bench.trial import START_FIELDS

SWEEP_SPEC_KEYS = ("controller", "marker_error_m", "max_offset_m", "wind_m_s", "max_time_s")


def _current(spec: BenchSpec, key: str) -> Any:
    if key in SWEEP_SPEC_KEYS:
        return getattr(spec, key)
    value: Any = spec.base
    for part in key.split("."):
        if not hasattr(value, part) or part.startswith("_"):
            raise click.BadParameter(f"--sweep: no parameter {key!r}")
        value = getattr(value, part)
    if hasattr(value, "__dataclass_fields__") or isinstance(value, tuple):
        raise click.BadParameter(f"--sweep: {key!r} is not a single number or name")
    return value


def _convert(spec: BenchSpec, key: str, raw: Any) -> Any:
    current = _current(spec, key)
    try:
        if isinstance(current, bool):
            if isinstance(raw, bool):
                return raw
            if str(raw).lower() not in ("true", "false"):
                raise ValueError(raw)
            return str(raw).lower() == "true"
        if isinstance(current, int):
            return int(raw)
        if isinstance(current, float):
            return float(raw)
        return str(raw)
    except ValueError as exc:
        raise click.BadParameter(
            f"--sweep {key}: {raw!r} is not a {type(current).__name__}"
        ) from exc


def parse_sweeps(items: tuple[str, ...], spec: BenchSpec) -> list[dict[str, Any]]:
    """The grid points (key -> value) of ``--sweep`` items (``key=v1,v2`` or a TOML file)."""
    axes: dict[str, list[Any]] = {}
    for item in items:
        if "=" in item:
            key, _, joined = item.partition("=")
            axes[key.strip()] = [v.strip() for v in joined.split(",") if v.strip()]
        else:
            try:
                table = tomllib.loads(Path(item).read_text(encoding="utf-8"))["sweep"]
            except (OSError, ValueError, KeyError) as exc:
                raise click.BadParameter(
                    f"--sweep {item}: not KEY=V1,V2 nor a TOML file with a [sweep] table ({exc})"
                ) from exc
            for key, values in table.items():
                if not isinstance(values, list):
                    raise click.BadParameter(f"--sweep {item}: {key} must be a list")
                axes[key] = values
    if not 1 <= len(axes) <= 2:
        raise click.BadParameter(f"--sweep takes one or two parameters, got {len(axes)}")
    drawn = {r.path for r in ENVELOPE} if spec.randomize else set()
    converted: dict[str, list[Any]] = {}
    for key, values in axes.items():
        if key in drawn:
            raise click.BadParameter(f"--sweep {key}: --randomize {spec.randomize} draws it")
        if not values:
            raise click.BadParameter(f"--sweep {key}: no values")
        converted[key] = [_convert(spec, key, v) for v in values]
    keys = list(converted)
    return [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*converted.values())]


def sweep_spec(spec: BenchSpec, point: dict[str, Any]) -> BenchSpec:
    """``spec`` at one grid point."""
    own = {k: v for k, v in point.items() if k in SWEEP_SPEC_KEYS}
    paths = {k: v for k, v in point.items() if k not in SWEEP_SPEC_KEYS}
    keep = tuple(dict.fromkeys((*spec.keep_start, *(k for k in paths if k in START_FIELDS))))
    return replace(spec, base=apply_paths(spec.base, paths), keep_start=keep, **own)


def _cm(v: float | None) -> str:
    return "-" if v is None else f"{100 * v:.2f}"


def format_sweep(points: list[dict[str, Any]]) -> str:
    """One row per grid point: the point, success, final error mean / p95, landing time."""
    keys = list(points[0]["point"]) if points else []
    header = [*keys, "success", "error mean cm", "error p95 cm", "time s"]
    rows = []
    for p in points:
        fe, lt = p["final_error_m"], p["landing_time_s"]
        rows.append(
            [
                *(str(p["point"][k]) for k in keys),
                f"{100 * p['success_rate']:.1f} % ({p['successes']}/{p['trials']})",
                _cm(fe["mean"]),
                _cm(fe["p95"]),
                "-" if lt["mean"] is None else f"{lt['mean']:.2f}",
            ]
        )
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(header)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True))]
    lines += ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
    return "\n".join(lines)


def plot_sweep(points: list[dict[str, Any]], path: Path) -> None:
    """Success rate and mean final error against the first key (one line per second key)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:
        raise click.UsageError(
            "--plot needs matplotlib: pip install 'ardrone-autoland[plot]'"
        ) from exc
    keys = list(points[0]["point"])
    x_key = keys[0]
    groups: dict[Any, list[dict[str, Any]]] = {}
    for p in points:
        groups.setdefault(p["point"].get(keys[1]) if len(keys) > 1 else None, []).append(p)
    fig, (ax_ok, ax_err) = plt.subplots(1, 2, figsize=(10, 4))
    for label, group in groups.items():
        xs = [p["point"][x_key] for p in group]
        numeric = all(isinstance(x, int | float) and not isinstance(x, bool) for x in xs)
        at = xs if numeric else list(range(len(xs)))
        name = None if label is None else f"{keys[1]} = {label}"
        ax_ok.plot(at, [100 * p["success_rate"] for p in group], "o-", label=name)
        errors = [p["final_error_m"]["mean"] for p in group]
        ax_err.plot(at, [float("nan") if e is None else 100 * e for e in errors], "o-", label=name)
        if not numeric:
            for ax in (ax_ok, ax_err):
                ax.set_xticks(at, [str(x) for x in xs])
    ax_ok.set(xlabel=x_key, ylabel="success %", ylim=(0, 105))
    ax_err.set(xlabel=x_key, ylabel="final error mean (cm)")
    if len(keys) > 1:
        ax_ok.legend()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
