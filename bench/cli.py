"""Benchmark: how fast the command line starts.

Wall time of ``testbed --help`` and of ``testbed campaign plan campaigns/quick.toml``
(which loads and checks the campaign and its zoo checkpoints), against ``python -c pass``
measured in the same rounds, with bytecode writing on and with ``PYTHONDONTWRITEBYTECODE``
set (as in CI, where only what set-up compiled is cached). Rounds interleave the three
commands; each figure is the median over rounds. Targets on an idle 2-core machine:
``--help`` at most 0.5 s and ``plan`` at most 2 s, in both settings. The last line is
one JSON object (seconds, and each command's ratio to ``python -c pass``).

    python bench/cli.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
COMMANDS = {
    "pass": [sys.executable, "-c", "pass"],
    "help": [str(BIN / "testbed"), "--help"],
    "plan": [str(BIN / "testbed"), "campaign", "plan", "campaigns/quick.toml"],
}
TARGETS = {"help": 0.5, "plan": 2.0}


def wall(command: list[str], env: dict[str, str]) -> float:
    start = time.perf_counter()
    subprocess.run(command, cwd=ROOT, env=env, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="3 rounds instead of 9")
    args = parser.parse_args()
    rounds = 3 if args.quick else 9
    result: dict[str, float] = {}
    for setting, bytecode in (("bytecode", True), ("no_bytecode", False)):
        env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
        if not bytecode:
            env["PYTHONDONTWRITEBYTECODE"] = "1"
        for command in COMMANDS.values():  # a first start of each, not counted
            wall(command, env)
        times: dict[str, list[float]] = {name: [] for name in COMMANDS}
        for _ in range(rounds):
            for name, command in COMMANDS.items():
                times[name].append(wall(command, env))
        medians = {name: float(np.median(t)) for name, t in times.items()}
        for name in TARGETS:
            ratio = medians[name] / medians["pass"]
            print(
                f"{setting}: testbed {name} {medians[name]:.2f} s (min {min(times[name]):.2f}, "
                f"max {max(times[name]):.2f}; target {TARGETS[name]} s), {ratio:.1f}x "
                f"python -c pass ({medians['pass']:.3f} s)"
            )
            result[f"{setting}_{name}_s"] = medians[name]
            result[f"{setting}_{name}_ratio"] = ratio
        result[f"{setting}_pass_s"] = medians["pass"]
    result |= {f"target_{name}_s": target for name, target in TARGETS.items()}
    result["rounds"] = rounds
    print(json.dumps(result))


if __name__ == "__main__":
    main()
