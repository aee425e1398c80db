#!/usr/bin/env python3
"""How far ahead the ring detector sees the rings, and how well its range reads.

For the runs that `scripts/vision-seeds.sh OUT PROFILE SEEDS` surveyed (OUT/seed-N is the
rendered run, OUT/seed-N-TAG.jsonl its log, TAG the profile's file name without .toml): per
frame, the true distance from the camera to the nearest ring ahead (a joint, partial or
whole, or a chamber mouth drawn with a ring; truth_joints.csv and truth_landmarks.csv, as
`pipescout synth` writes them), binned by 0.1 m, against what the pose line says the
estimator was told (`seen.ring_m`, `seen.in_band`): the share of frames with a ring range,
the share of those whose range is that nearest ring's (within 15 % of it), the next one's,
or neither, and the median range / true distance where it is the nearest (with the 10–90 %
of range − true distance). Then, for
consecutive frames that range the same nearest ring, the change of range against the true
move (its median and robust σ) by distance, and per seed that scatter in radius pixels
beside what the run's own second differences of the ranges say it is (σ of the second
difference over √3; ranges in the band from 0.33 m). Frames in a chamber are left out. An
evaluation of our own renders, never of a survey.

    python3 scripts/ring-coverage.py OUT TAG SEED [SEED ...]
"""

import collections
import csv
import statistics
import sys

import seedruns

BIN_M = 0.1
MATCH = 0.15
# f·R of tests/profiles/accuracy-short.toml's camera and pipe, px·m.
FOCAL_RADIUS = 230.0 * 0.15
# A change of range larger than this between two frames is another ring, m.
MAX_STEP_M = 0.125


def robust_sd(v):
    return 1.4826 * statistics.median(abs(x - statistics.median(v)) for x in v)


def rings(out, seed):
    """Chainages of every ring the render drew: joints and mouths with a visible ring."""
    found = []
    for name, wanted in (
        ("truth_joints.csv", lambda r: True),
        ("truth_landmarks.csv", lambda r: r["kind"] == "mouth" and r["visible"] == "1"),
    ):
        path = f"{out}/seed-{seed}/{name}"
        with open(path, newline="") as f:
            for n, r in enumerate(csv.DictReader(f), 2):
                try:
                    if wanted(r):
                        found.append(float(r["chainage_m"]))
                except (KeyError, TypeError, ValueError) as e:
                    sys.exit(f"{path} line {n}: {e!r}")
    return sorted(found)


def main(out, tag, seeds):
    frames = collections.Counter()
    ranged = collections.Counter()
    in_band = collections.Counter()
    cause = collections.defaultdict(collections.Counter)
    ratios = collections.defaultdict(list)
    errors = collections.defaultdict(list)
    for seed in seeds:
        truth = seedruns.truth(out, seed, "chainage_m", "in_chamber")
        ahead_of = rings(out, seed)
        for pose in seedruns.poses(out, tag, seed):
            x, in_chamber = truth.get(pose["frame"], (None, 1.0))
            if x is None or in_chamber:
                continue
            ahead = [r - x for r in ahead_of if r > x]
            if not ahead:
                continue
            d = ahead[0]
            b = int(d / BIN_M)
            frames[b] += 1
            seen = pose.get("seen") or {}
            r = seen.get("ring_m")
            if r is None:
                continue
            ranged[b] += 1
            in_band[b] += bool(seen.get("in_band"))
            if abs(r - d) <= MATCH * d:
                cause[b]["nearest"] += 1
                ratios[b].append(r / d)
                errors[b].append(r - d)
            elif len(ahead) > 1 and abs(r - ahead[1]) <= MATCH * ahead[1]:
                cause[b]["next"] += 1
            else:
                cause[b]["neither"] += 1
    print("| nearest ring ahead, m | frames | ring range | in band | nearest / next / neither | range / true (nearest) | range − true, 10–90 % |")
    print("|---|---|---|---|---|---|---|")
    for b in sorted(frames):
        n, k = frames[b], ranged[b]
        c = cause[b]
        ratio = f"{statistics.median(ratios[b]):.3f}" if ratios[b] else "–"
        e = sorted(errors[b])
        spread = f"{100 * e[len(e) // 10]:+.1f} … {100 * e[(9 * len(e)) // 10]:+.1f} cm" if len(e) > 9 else "–"
        share = (lambda v: f"{100 * v / k:.0f}") if k else (lambda v: "–")
        print(
            f"| {b * BIN_M:.1f}–{(b + 1) * BIN_M:.1f} | {n} | {100 * k / n:.0f} % | {share(in_band[b])} % | "
            f"{share(c['nearest'])} / {share(c['next'])} / {share(c['neither'])} % | {ratio} | {spread} |"
        )
    total, seen_total = sum(frames.values()), sum(ranged.values())
    print(f"\n{tag}: {len(seeds)} seeds, {total} frames in the pipe, a ring range on {100 * seen_total / max(total, 1):.0f} %")
    steps(out, tag, seeds)


def steps(out, tag, seeds):
    """The change of range of one ring between consecutive frames against the true move."""
    by_distance = collections.defaultdict(list)
    per_seed = []
    for seed in seeds:
        truth = seedruns.truth(out, seed, "chainage_m", "in_chamber")
        ahead_of = rings(out, seed)
        prev = None
        errors_px, second_px = [], []
        for pose in seedruns.poses(out, tag, seed):
            x, in_chamber = truth.get(pose["frame"], (None, 1.0))
            r = (pose.get("seen") or {}).get("ring_m")
            ahead = [z - x for z in ahead_of if z > x] if x is not None and not in_chamber else []
            if r is None or not ahead or abs(r - ahead[0]) > MATCH * ahead[0]:
                prev = None
                continue
            cur = (pose["frame"], x, r, ahead[0] + x, None)
            if prev and prev[0] + 1 == cur[0] and prev[3] == cur[3] and abs(prev[2] - r) <= MAX_STEP_M:
                step = prev[2] - r
                error = step - (x - prev[1])
                d = 0.5 * (prev[2] + r)
                by_distance[round(cur[3] - x, 1)].append(error)
                if min(prev[2], r) >= 0.33:
                    px_per_m = FOCAL_RADIUS / (d * d)
                    errors_px.append(error * px_per_m)
                    if prev[4] is not None:
                        second_px.append(abs(step - prev[4]) * px_per_m)
                cur = cur[:4] + (step,)
            prev = cur
        if len(errors_px) > 10 and len(second_px) > 10:
            per_seed.append((seed, len(errors_px), robust_sd(errors_px),
                             1.4826 * statistics.median(second_px) / 3 ** 0.5))
    print("\n| nearest ring ahead, m | steps | step − true move, median | robust σ |")
    print("|---|---|---|---|")
    for b in sorted(by_distance):
        e = by_distance[b]
        if len(e) > 5:
            print(f"| {b:.1f} | {len(e)} | {1e3 * statistics.median(e):+.1f} mm | {1e3 * robust_sd(e):.1f} mm |")
    print("\n| seed | steps | σ of the step, px | from the second differences, px |")
    print("|---|---|---|---|")
    for seed, n, actual, learned in per_seed:
        print(f"| {seed} | {n} | {actual:.2f} | {learned:.2f} |")


if __name__ == "__main__":
    if len(sys.argv) < 4:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2], sys.argv[3:])
