"""Issue 12's robustness table: `python benchmarks/bench_robustness.py [--seed S] [--trials N]
[--envelope-trials N] [--controller slicing|pid ...] [--rows NAME ...] [--jobs J] [--out DIR]`.

Each row is one `autoland bench` run (the same core as `autoland fly`) with one
perturbation of the nominal drone, or a whole drone drawn from docs/envelope.md
(`--randomize envelope`, and its bad corner `pessimistic`). The rows run as separate
processes, `--jobs` at a time, each writing its `--json` report into `--out`; the table
is then printed from the reports (a row whose report is already there is not flown
again, so an interrupted run resumes). The figures are deterministic (virtual time,
seeded); only the wall time depends on the machine. docs/tuning.md shows the table this
printed, and the seed it used.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

# name: (what the row changes, the bench options)
ROWS: dict[str, tuple[str, list[str]]] = {
    "nominal": ("none (nominal)", []),
    "cmd200": ("command latency 200 ms", ["--command-latency-ms", "200"]),
    "cmd300": ("command latency 300 ms", ["--command-latency-ms", "300"]),
    "biasx3": (
        "optical-flow bias x3 (std and bound)",
        ["--sensors-flow-bias-std-m-s", "0.03", "--sensors-flow-bias-max-m-s", "0.15"],
    ),
    "noisex3": ("optical-flow noise x3", ["--sensors-flow-noise-m-s", "0.06"]),
    "nav5hz": ("navdata at 5 Hz", ["--navdata-demo-rate-hz", "5"]),
    "trimx3": ("trim error x3", ["--dynamics-trim-error-std-rad", "0.012"]),
    "fps15": ("video 15 fps", ["--video-fps", "15"]),
    "vlat300": ("video latency 300 ms", ["--video-latency-ms", "300"]),
    "dragx05": ("drag x0.5", ["--dynamics-drag-per-s", "0.29"]),
    "dragx2": ("drag x2", ["--dynamics-drag-per-s", "1.16"]),
    "hoverx05": ("hover gain x0.5", ["--dynamics-hover-gain-per-s", "1.6"]),
    "hoverx2": ("hover gain x2", ["--dynamics-hover-gain-per-s", "6.4"]),
    "attlagx2": ("attitude lag x2", ["--dynamics-attitude-time-constant-s", "0.24"]),
    "climblagx2": ("climb lag x2", ["--dynamics-vz-time-constant-s", "0.6"]),
    "sonarx3": ("sonar noise x3", ["--sensors-sonar-noise-m", "0.03"]),
    "marker10": ("10 cm marker", ["--marker-size-m", "0.10"]),
    "start25": ("start at 2.5 m", ["--min-height-m", "2.5", "--max-height-m", "2.5"]),
    "off15": ("start up to 1.5 m off", ["--max-offset-m", "1.5"]),
    # The knobs docs/envelope.md lists as not yet drawn, each at a plausible bad value.
    "vlag100": ("navdata velocity lag 100 ms", ["--sensors-velocity-lag-s", "0.1"]),
    "vlag200": ("navdata velocity lag 200 ms", ["--sensors-velocity-lag-s", "0.2"]),
    "focal+5": ("focal length 5 % above the calibration", ["--camera-focal-error", "0.05"]),
    "focal-5": ("focal length 5 % below the calibration", ["--camera-focal-error", "-0.05"]),
    "pp15": (
        "principal point 15, 10 px off the calibration",
        ["--camera-principal-point-offset-px", "15", "10"],
    ),
    "tilt2deg": (
        "bottom camera tilted 2 degrees about both axes",
        ["--camera-misalignment-rad", "0.035", "0.035"],
    ),
    "aacalib": (
        "the camera of ardrone_autonomy's calibration (focal +2 %, principal point +4, +33 px)",
        ["--camera-focal-error", "0.02", "--camera-principal-point-offset-px", "4", "33"],
    ),
    "crf35": ("H.264 constant quality crf 35", ["--video-crf", "35"]),
    "kbps500": ("H.264 at 500 kbps", ["--video-bitrate-kbps", "500"]),
    "kbps200": ("H.264 at 200 kbps", ["--video-bitrate-kbps", "200"]),
    "crf45": ("H.264 constant quality crf 45", ["--video-crf", "45"]),
    "envelope": ("`--randomize envelope`", ["--randomize", "envelope"]),
    "pessimistic": ("`--randomize pessimistic`", ["--randomize", "pessimistic"]),
}


def _report_path(out: Path, controller: str, name: str) -> Path:
    return out / f"{controller}_{name}.json"


def _fly(out: Path, controller: str, name: str, trials: int, seed: int) -> Path:
    path = _report_path(out, controller, name)
    if path.exists():
        return path
    cmd = [
        sys.executable, "-m", "ardrone_autoland", "bench", "--no-progress",
        "--controller", controller, "--trials", str(trials), "--seed", str(seed),
        "--workers", "1", "--json", str(path), *ROWS[name][1],
    ]  # fmt: skip
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, env=dict(os.environ))
    return path


def _row(path: Path) -> dict[str, Any]:
    """The row's figures, from the summary the bench wrote into its report."""
    report = json.loads(path.read_text())
    cm = {k: None if v is None else 100 * v for k, v in report["final_error_m"].items()}
    failures = ", ".join(f"{k} {v}" for k, v in sorted(report["failures"].items()))
    return {
        "trials": report["trials"],
        "success": report["successes"],
        "mean": cm["mean"],
        "p95": cm["p95"],
        "max": cm["max"],
        "time": report["landing_time_s"]["mean"],
        "failures": failures or "none",
    }


def _f(v: float | None) -> str:
    return "-" if v is None else f"{v:.2f}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seed", type=int, default=31337)
    ap.add_argument("--trials", type=int, default=20, help="trials per perturbation row")
    ap.add_argument("--envelope-trials", type=int, default=200)
    ap.add_argument("--controller", nargs="+", default=["slicing", "pid"])
    ap.add_argument("--rows", nargs="+", default=list(ROWS), choices=list(ROWS))
    ap.add_argument("--jobs", type=int, default=2, help="rows flown at once (one core each)")
    ap.add_argument("--out", type=Path, default=Path("robustness"))
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    work = [
        (c, name, args.envelope_trials if name == "envelope" else args.trials)
        for c in args.controller
        for name in args.rows
    ]
    with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        paths = list(pool.map(lambda w: _fly(args.out, w[0], w[1], w[2], args.seed), work))
    print(f"seed {args.seed}; error: final horizontal distance of the camera from the marker")
    print(
        "| controller | row | trials | success | error mean / p95 / max (cm) | time (s) "
        "| failures |"
    )
    print("|---|---|---:|---:|---:|---:|---|")
    for (controller, name, _), path in zip(work, paths, strict=True):
        r = _row(path)
        print(
            f"| {controller} | {ROWS[name][0]} | {r['trials']} | {r['success']}/{r['trials']} "
            f"| {_f(r['mean'])} / {_f(r['p95'])} / {_f(r['max'])} | {_f(r['time'])} "
            f"| {r['failures']} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
