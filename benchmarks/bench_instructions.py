"""Instructions per pass of the codecs, ours and node-ar-drone's, counted by callgrind:
`python benchmarks/bench_instructions.py [--src DIR] [--no-node]`.

Independent of the machine's load, unlike the timings of bench_protocol.py: each figure
is the difference between a run of N passes and a run of none, both after a warm-up, so
start-up and imports cancel. `--src` points at another tree's `src` (a checkout of an
older commit) to count its codecs the same way. Needs valgrind; node's side needs node
and `npm install` in benchmarks/node. Instructions are not time (an interpreter and a
JIT retire them at different rates); they say where the work is.
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT.parent / "shared" / "fixtures" / "real"
NODE_DIR = ROOT / "benchmarks" / "node"
WORKLOADS = ("nav_all", "whole", "seg")
LABELS = {
    "nav_all": "full navdata packet, parse + every option",
    "whole": "PaVE framing, whole capture",
    "seg": "PaVE framing, 1460 B segments",
}


def worker(src: str, what: str, n: int) -> None:
    """Run `n` passes of one workload (the process callgrind counts)."""
    sys.path.insert(0, src)
    from ardrone_autoland.protocol import navdata, pave

    nav = (FIXTURES / "navdata.bin").read_bytes()
    data = (FIXTURES / "pave.bin").read_bytes()
    pieces = [data[i : i + 1460] for i in range(0, len(data), 1460)]

    def nav_all() -> None:
        navdata.parse_navdata(nav).options  # noqa: B018 (decoding is the point)

    def whole() -> None:
        pave.PaveFramer().feed(data)

    def seg() -> None:
        framer = pave.PaveFramer()
        for piece in pieces:
            framer.feed(piece)

    work = {"nav_all": nav_all, "whole": whole, "seg": seg}[what]
    for _ in range(20):  # warm: the interpreter's specialisation, the codecs' caches
        work()
    for _ in range(n):
        work()


def collected(cmd: list[str]) -> int:
    """Instructions callgrind counted for `cmd`."""
    with tempfile.TemporaryDirectory() as tmp:
        out = subprocess.run(
            ["valgrind", "--tool=callgrind", f"--callgrind-out-file={tmp}/cg.out", *cmd],
            capture_output=True,
            text=True,
            check=True,
        )
    match = re.search(r"Collected : (\d+)", out.stderr)
    if match is None:
        raise RuntimeError(f"no callgrind total in: {out.stderr[-500:]}")
    return int(match.group(1))


def per_pass(cmd: list[str], n: int) -> int:
    return (collected([*cmd, str(n)]) - collected([*cmd, "0"])) // n


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--src", default=str(ROOT / "src"), help="the tree's src to count")
    parser.add_argument("--no-node", action="store_true", help="skip node-ar-drone")
    parser.add_argument("--passes", type=int, default=40)
    parser.add_argument("--worker", nargs=2, metavar=("WHAT", "N"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        worker(args.src, args.worker[0], int(args.worker[1]))
        return 0
    if shutil.which("valgrind") is None:
        print("valgrind is not installed")
        return 1
    node = None if args.no_node else shutil.which("node")
    if node is not None and not (NODE_DIR / "node_modules" / "ar-drone").is_dir():
        print("node-ar-drone: skipped, run npm install in benchmarks/node")
        node = None
    print(f"instructions per pass ({args.src}):")
    for what in WORKLOADS:
        ours = per_pass(
            [sys.executable, __file__, "--src", args.src, "--worker", what], args.passes
        )
        line = f"{LABELS[what]:<44} {ours / 1e3:>9,.0f} K"
        if node is not None:
            theirs = per_pass(
                [node, str(NODE_DIR / "instructions.js"), str(FIXTURES), what], args.passes * 5
            )
            line += f"   node-ar-drone {theirs / 1e3:>9,.0f} K"
        print(line, flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
