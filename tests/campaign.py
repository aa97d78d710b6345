"""The hostile-input campaign: every property test of the hostile suites at a larger budget,
with the number of cases each one ran.

Run: ``.venv/bin/python -m tests.campaign [--examples 400] [-k EXPR]``. Each property test
runs with ``THINK3D_FUZZ_EXAMPLES=EXAMPLES`` (its own scale applies on top); hypothesis's
statistics give the cases each ran (passing, failing, invalid), summed at the end. A failure
is a finding: pytest's report shows the smallest failing case. The exit status is pytest's.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SUITES = [
    "tests/test_hostile_round3.py",
    "tests/test_hostile_round2.py",
    "tests/serve/test_mcp_hostile.py",
    "tests/serve/test_chat_endpoint.py",
    "tests/agent/test_spatial_properties.py",
    "tests/agent/test_hostile_replies.py",
    "tests/agent/test_hostile_pages.py",
    "tests/test_api_hostile.py",
    "tests/test_cli_hostile.py",
    "tests/bench/test_hostile_eval.py",
]
_TEST = re.compile(r"^(tests/\S+::\S+):$")
_CASES = re.compile(r"(\d+) passing, (\d+) failing, and (\d+) invalid")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--examples", type=int, default=400)
    parser.add_argument("-k", default=None, help="pytest's -k: a subset of the tests")
    args = parser.parse_args()
    command = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
               "--hypothesis-show-statistics", *SUITES]  # fmt: skip
    if args.k:
        command += ["-k", args.k]
    env = {**os.environ, "THINK3D_FUZZ_EXAMPLES": str(args.examples)}
    done = subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True)
    counts: dict[str, list[int]] = {}
    current = None
    for line in done.stdout.splitlines():
        test = _TEST.match(line.strip())
        if test:
            current = test.group(1)
            continue
        cases = _CASES.search(line)
        if cases and current is not None:
            total = counts.setdefault(current, [0, 0, 0])
            for k, value in enumerate(cases.groups()):
                total[k] += int(value)
    print(f"{'property test':<100} {'passing':>8} {'failing':>8} {'invalid':>8}")
    for test, (passing, failing, invalid) in sorted(counts.items()):
        print(f"{test[-100:]:<100} {passing:>8} {failing:>8} {invalid:>8}")
    passing, failing, invalid = (sum(c[k] for c in counts.values()) for k in range(3))
    print(f"{len(counts)} property tests, {passing + failing} cases: {passing} clean, "
          f"{failing} failing ({invalid} invalid draws discarded)")  # fmt: skip
    print(done.stdout.strip().splitlines()[-1] if done.stdout.strip() else done.stderr[-2000:])
    return done.returncode


if __name__ == "__main__":
    raise SystemExit(main())
