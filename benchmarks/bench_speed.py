"""How fast `autoland bench` runs, and where a trial's time goes:
`python benchmarks/bench_speed.py [--trials N] [--seed S] [--repeats R] [--against SRC]`.

A script, not a test. It runs the trials `autoland bench --trials N --seed S --workers 1`
runs (``bench.runner.run_one``: the full pipeline, every frame rendered with the camera's
effects, H.264 encoded and decoded, detected; every message through the wire codecs) on
one core (one OpenCV thread, as the bench's workers), and reports, as medians over
``--repeats`` runs:

* the real-time factor: virtual seconds flown per second of process CPU time (and of wall
  time, which a shared machine inflates);
* per video frame, the CPU milliseconds of each stage, timed by wrapping the stage's
  function for the run (a few microseconds per call): render (of which floor warp,
  marker region, image effects), the sensor's resolution (``sensor_view``), H.264 + PaVE
  encode, PaVE framing, H.264 decode, marker detection (of which ``detectMarkers`` and
  the edge refinement), and the rest of the trial (physics, navdata and AT codecs, links,
  the ground-station core);
* the ceiling the rest alone allows (virtual seconds per CPU second if every video stage
  were free), and the landing figures, which must not depend on any of this.

``--against SRC`` (a directory with another version's ``src/``, e.g. from
``git archive <commit> src | tar -x -C /tmp/old``; may be repeated) runs every version in
child processes, alternating, one column each, and adds the same-run ratio of this tree
to the first.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import logging
import os
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

clock: Callable[[], float] = time.process_time

# (row name, module, attribute path): the functions whose CPU time is summed per stage.
STAGES: tuple[tuple[str, str, str], ...] = (
    ("render", "ardrone_autoland.sim.render", "Renderer.render"),
    ("  floor warp", "ardrone_autoland.sim.render", "Renderer._warp_floor"),
    ("  markers", "ardrone_autoland.sim.render", "Renderer._draw_marker"),
    ("  markers", "ardrone_autoland.sim.render", "Renderer._draw_marker_region"),  # before
    ("  image effects", "ardrone_autoland.sim.render", "Renderer._effects"),
    ("sensor resolution", "ardrone_autoland.sim.video_out", "sensor_view"),
    ("encode (H.264 + PaVE)", "ardrone_autoland.sim.encoder", "PaveVideoSource.encode"),
    ("PaVE framing", "ardrone_autoland.protocol.pave", "PaveFramer.feed"),
    ("decode (H.264 -> BGR)", "ardrone_autoland.h264.decode", "H264Decoder.decode"),
    ("detect", "ardrone_autoland.vision.markers", "MarkerDetector.detect"),
    ("  detectMarkers", "ardrone_autoland.vision.markers", "MarkerDetector._quads"),
    ("  edge refinement", "ardrone_autoland.vision.markers", "refine_quads_from_edges"),
)
# The top-level stages (the indented ones are parts of these); "rest" is the trial
# minus these.
TOP = tuple(dict.fromkeys(name for name, _, _ in STAGES if not name.startswith(" ")))


def _instrument(spent: dict[str, float], calls: dict[str, int]) -> None:
    """Wrap every stage's function so its CPU time adds up in ``spent`` (a missing one,
    in an older version, is skipped)."""
    import importlib

    for name, module_name, path in STAGES:
        owner: Any = importlib.import_module(module_name)
        *parents, attr = path.split(".")
        for p in parents:
            owner = getattr(owner, p)
        fn = getattr(owner, attr, None)
        if fn is None:
            continue

        def timed(*a: Any, _fn: Any = fn, _name: str = name, **k: Any) -> Any:
            t0 = clock()
            try:
                return _fn(*a, **k)
            finally:
                spent[_name] += clock() - t0
                calls[_name] += 1

        functools.update_wrapper(timed, fn)
        setattr(owner, attr, timed)


def one_run(trials: int, seed: int) -> dict[str, Any]:
    """One in-process run of the trials: CPU and wall time, per-stage CPU, figures."""
    import cv2
    import structlog

    cv2.setNumThreads(1)
    structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(logging.WARNING))
    from ardrone_autoland.bench.runner import BenchSpec, run_one
    from ardrone_autoland.cli.bench import DEFAULT_VIDEO_LATENCY_S
    from ardrone_autoland.sim.scenario import Scenario

    # What `autoland bench` builds when no option is given.
    spec = BenchSpec(base=Scenario(video_latency_s=DEFAULT_VIDEO_LATENCY_S))
    # The floor texture and other per-process set-up happen once per worker process, as in
    # `autoland bench`: a short first trial outside the timing pays them.
    run_one(dataclasses.replace(spec, max_time_s=1.0), seed + 1000, 0)
    spent = dict.fromkeys((name for name, _, _ in STAGES), 0.0)
    calls = dict.fromkeys((name for name, _, _ in STAGES), 0)
    _instrument(spent, calls)
    cpu = wall = 0.0
    virtual_s = 0.0
    results = []
    for index in range(trials):
        t_cpu, t_wall = clock(), time.perf_counter()
        result = run_one(spec, seed, index)
        cpu += clock() - t_cpu
        wall += time.perf_counter() - t_wall
        virtual_s += result.sim_time_s
        results.append(result)
    frames = max(1, calls["render"])
    ok = [r for r in results if r.success]
    return {
        "virtual_s": virtual_s,
        "cpu_s": cpu,
        "wall_s": wall,
        "frames": calls["render"],
        "ms_per_frame": {k: 1000.0 * v / frames for k, v in spent.items()},
        "rest_ms_per_frame": 1000.0 * (cpu - sum(spent[k] for k in TOP)) / frames,
        "figures": {
            "success": len(ok),
            "trials": len(results),
            "final_error_cm": [round(100 * r.final_error_m, 4) for r in results],
            "landing_time_s": [r.landing_time_s for r in results],
        },
    }


def rows(run: dict[str, Any]) -> dict[str, float]:
    """The figures of one run that the table shows (medians are taken over these)."""
    frames = max(1, run["frames"])
    out = {
        "real-time factor (virtual s / CPU s)": run["virtual_s"] / run["cpu_s"],
        "real-time factor (virtual s / wall s)": run["virtual_s"] / run["wall_s"],
        "whole trial, CPU ms per frame": 1000.0 * run["cpu_s"] / frames,
    }
    out.update({f"{k} (ms/frame)": v for k, v in run["ms_per_frame"].items()})
    out["rest: physics, codecs, links, core (ms/frame)"] = run["rest_ms_per_frame"]
    rest_s = run["rest_ms_per_frame"] * frames / 1000.0
    out["ceiling with free video (virtual s / rest CPU s)"] = run["virtual_s"] / rest_s
    return out


def _child(src: Path | None, trials: int, seed: int) -> dict[str, Any]:
    env = dict(os.environ)
    if src is not None:
        env["PYTHONPATH"] = str(src / "src")
    out = subprocess.run(
        [sys.executable, __file__, "--one", "--trials", str(trials), "--seed", str(seed)],
        env=env,
        check=True,
        capture_output=True,
        text=True,
    )
    run: dict[str, Any] = json.loads(out.stdout.strip().splitlines()[-1])
    return run


def _median_rows(runs: list[dict[str, Any]]) -> dict[str, float]:
    table = [rows(r) for r in runs]
    return {k: statistics.median(t[k] for t in table) for k in table[0]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument(
        "--against",
        type=Path,
        action="append",
        default=[],
        help="another version's tree (with src/); may be given several times",
    )
    ap.add_argument("--json", help="also write the runs to this file")
    ap.add_argument("--one", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.one:
        print(json.dumps(one_run(args.trials, args.seed)))
        return 0
    trees: list[Path | None] = [*args.against, None]  # None: this tree, last
    runs: dict[Path | None, list[dict[str, Any]]] = {t: [] for t in trees}
    for _ in range(args.repeats):
        for tree in trees:  # alternating, so slow spells of the machine hit all alike
            runs[tree].append(_child(tree, args.trials, args.seed))
    here = runs[None]
    print(
        f"# bench_speed: {args.trials} trials (seed {args.seed}), {here[0]['frames']} frames, "
        f"{here[0]['virtual_s']:.1f} s of flight per run, medians of {args.repeats} runs, "
        "one core (process CPU time)"
    )
    for tree in trees:
        fig = runs[tree][0]["figures"]
        print(
            f"# {tree or 'this tree'}: {fig['success']}/{fig['trials']} success, final error "
            f"cm {fig['final_error_cm']}, landing time s {fig['landing_time_s']}"
        )
    medians = [_median_rows(runs[t]) for t in trees]
    names = [str(t or "this tree") for t in trees]
    ratio = ["this / first"] if args.against else []
    print("| what | " + " | ".join(names + ratio) + " |")
    print("|---|" + "---:|" * (len(names) + len(ratio)))
    for key in medians[-1]:
        values = [m.get(key, float("nan")) for m in medians]
        cells = [f"{v:.2f}" for v in values]
        if args.against:
            cells.append(f"{values[-1] / values[0]:.2f}" if values[0] else "n/a")
        print(f"| {key} | " + " | ".join(cells) + " |")
    if args.json:
        Path(args.json).write_text(json.dumps({str(t): runs[t] for t in trees}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
