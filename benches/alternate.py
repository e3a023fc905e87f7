#!/usr/bin/env python3
"""Same-sitting ratios of `cssc bench` rows between binaries.

Runs `BIN bench --filter F --runs R` for every binary in turn, `--rounds` times (A, B, A, B, ...),
and prints per row and pass the minimum and median of the `ms` column over the rounds for each
binary, and the ratio of the first binary's minimum to the last's (> 1: the last is faster).
The minimum is the figure to compare on a shared VM, where other tenants slow single runs by up
to a half (docs/benchmarks.md). The Vulkan driver is whatever the environment selects
(`VK_ICD_FILENAMES`), the same for every binary.

    python3 benches/alternate.py --filter train_ --rounds 4 /tmp/cssc_old target/release/cssc
"""

import argparse
import collections
import os
import statistics
import subprocess


def rows(out):
    """(row, pass) -> ms from a `cssc bench` table."""
    got = {}
    for line in out.splitlines():
        c = [x.strip() for x in line.split("|")]
        if len(c) < 5 or not c[1] or c[1] == "kernel" or c[1].startswith("-"):
            continue
        try:
            got[(c[1], c[2])] = float(c[3])
        except ValueError:
            pass
    return got


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--filter", required=True)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("binaries", nargs="+")
    a = ap.parse_args()
    ms = collections.defaultdict(list)
    for _ in range(a.rounds):
        for b in a.binaries:
            out = subprocess.run(
                [b, "bench", "--filter", a.filter, "--runs", str(a.runs)],
                capture_output=True,
                text=True,
                check=True,
            ).stdout
            for k, v in rows(out).items():
                ms[k + (b,)].append(v)
    for row, pas in sorted({k[:2] for k in ms}):
        cells, mins = [], []
        for b in a.binaries:
            v = ms.get((row, pas, b))
            if not v:
                cells.append(f"{os.path.basename(b)} -")
                mins.append(float("nan"))
                continue
            mins.append(min(v))
            cells.append(f"{os.path.basename(b)} min {min(v):.1f} median {statistics.median(v):.1f}")
        print(f"{row} {pas}: " + "; ".join(cells) + f"; ratio of minima {mins[0] / mins[-1]:.2f}")


if __name__ == "__main__":
    main()
