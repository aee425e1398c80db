"""Reading what `scripts/vision-seeds.sh OUT PROFILE SEEDS` left in OUT: each seed's rendered
run (OUT/seed-N: truth.csv, truth_joints.csv, truth_landmarks.csv, as `pipescout synth`
writes them) and its
survey log (OUT/seed-N-TAG.jsonl). Shared by the scripts that analyse those runs."""

import csv
import json
import os
import sys
import tomllib

# The profile the renders come from (scripts/vision-seeds.sh renders every seed with it).
PIPE_PROFILE = "tests/profiles/accuracy-short.toml"


def renders_profile():
    """The renders' profile (PIPE_PROFILE, found from the repository), parsed; a bad one
    names its file."""
    path = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), PIPE_PROFILE)
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except (OSError, tomllib.TOMLDecodeError) as e:
        sys.exit(f"{path}: {e!r}")


def focal_radius(profile):
    """f·R of a profile's camera and pipe, px·m: a ring d ahead shows at radius f·R/d."""
    try:
        return profile["camera"]["fy"] * profile["pipe"]["diameter_mm"] / 2000.0
    except (KeyError, TypeError) as e:
        sys.exit(f"{PIPE_PROFILE}: {e!r}")


def truth(out, seed, *columns):
    """{frame: (column, ...)} from OUT/seed-N/truth.csv, the columns as floats."""
    path = f"{out}/seed-{seed}/truth.csv"
    rows = {}
    for n, r in _rows(path):
        try:
            rows[int(r["frame"])] = tuple(float(r[c]) for c in columns)
        except (KeyError, TypeError, ValueError) as e:
            sys.exit(f"{path} line {n}: {e!r}")
    return rows


def _rows(path):
    """(line number, row) of a CSV file, the header being line 1."""
    with open(path, newline="") as f:
        yield from enumerate(csv.DictReader(f), 2)


def _landmarks(out, seed, name, wanted, value):
    """value(row) for every row of OUT/seed-N/NAME that wanted(row) keeps; a bad row names
    its file and line."""
    path = f"{out}/seed-{seed}/{name}"
    found = []
    for n, r in _rows(path):
        try:
            if wanted(r):
                found.append(value(r))
        except (KeyError, TypeError, ValueError) as e:
            sys.exit(f"{path} line {n}: {e!r}")
    return found


def chambers(out, seed):
    """[(start_m, end_m)] of the chambers in OUT/seed-N/truth_landmarks.csv."""
    return _landmarks(
        out, seed, "truth_landmarks.csv",
        lambda r: r["kind"] == "chamber",
        lambda r: (float(r["chainage_m"]), float(r["end_m"])),
    )


def joints(out, seed):
    """(chainage, kind) of every joint in OUT/seed-N/truth_joints.csv, kind "joint" (whole)
    or "partial"."""
    return _landmarks(
        out, seed, "truth_joints.csv",
        lambda r: True,
        lambda r: (float(r["chainage_m"]), r["kind"]),
    )


def mouths(out, seed):
    """Chainages of the chamber mouths OUT/seed-N/truth_landmarks.csv draws with a ring."""
    return _landmarks(
        out, seed, "truth_landmarks.csv",
        lambda r: r["kind"] == "mouth" and r["visible"] == "1",
        lambda r: float(r["chainage_m"]),
    )


def rings(out, seed):
    """Chainages of every ring the render drew, sorted: the joints of truth_joints.csv
    (whole and partial) and the chamber mouths truth_landmarks.csv draws with a ring."""
    return sorted([j for j, _ in joints(out, seed)] + mouths(out, seed))


def lines(out, tag, seed):
    """Every line of the survey log OUT/seed-N-TAG.jsonl, in order; a bad line names its file
    and line."""
    path = f"{out}/seed-{seed}-{tag}.jsonl"
    found = []
    with open(path) as f:
        for n, line in enumerate(f, 1):
            try:
                found.append(json.loads(line))
            except json.JSONDecodeError as e:
                sys.exit(f"{path} line {n}: {e}")
    return found


def poses(out, tag, seed):
    """The pose lines of OUT/seed-N-TAG.jsonl, in order."""
    return [j for j in lines(out, tag, seed) if j.get("type") == "pose"]
