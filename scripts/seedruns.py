"""Reading what `scripts/vision-seeds.sh OUT PROFILE SEEDS` left in OUT: each seed's rendered
run (OUT/seed-N: truth.csv, truth_landmarks.csv, as `pipescout synth` writes them) and its
survey log (OUT/seed-N-TAG.jsonl). Shared by the scripts that analyse those runs."""

import csv
import json
import sys


def truth(out, seed, *columns):
    """{frame: (column, ...)} from OUT/seed-N/truth.csv, the columns as floats."""
    path = f"{out}/seed-{seed}/truth.csv"
    with open(path, newline="") as f:
        rows = {}
        for n, r in enumerate(csv.DictReader(f), 2):
            try:
                rows[int(r["frame"])] = tuple(float(r[c]) for c in columns)
            except (KeyError, TypeError, ValueError) as e:
                sys.exit(f"{path} line {n}: {e!r}")
        return rows


def chambers(out, seed):
    """[(start_m, end_m)] of the chambers in OUT/seed-N/truth_landmarks.csv."""
    with open(f"{out}/seed-{seed}/truth_landmarks.csv", newline="") as f:
        return [
            (float(r["chainage_m"]), float(r["end_m"]))
            for r in csv.DictReader(f)
            if r["kind"] == "chamber"
        ]


def poses(out, tag, seed):
    """The pose lines of OUT/seed-N-TAG.jsonl, in order."""
    path = f"{out}/seed-{seed}-{tag}.jsonl"
    found = []
    with open(path) as f:
        for n, line in enumerate(f, 1):
            try:
                j = json.loads(line)
            except json.JSONDecodeError as e:
                sys.exit(f"{path} line {n}: {e}")
            if j.get("type") == "pose":
                found.append(j)
    return found
