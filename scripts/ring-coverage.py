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
difference over √3; ranges from 0.33 m; f·R from tests/profiles/accuracy-short.toml). Frames in a chamber are left out. An
evaluation of our own renders, never of a survey.

    python3 scripts/ring-coverage.py OUT TAG SEED [SEED ...]
"""

import collections
import statistics
import sys

import seedruns

BIN_M = 0.1
MATCH = 0.15
# A change of range larger than this between two frames is another ring, m.
MAX_STEP_M = 0.125
# Nearer than this a ring runs off the picture (the step's scatter in pixels is from here).
NEAR_M = 0.33


def robust_sd(v):
    return 1.4826 * statistics.median(abs(x - statistics.median(v)) for x in v)


def frames_in_pipe(out, tag, seed):
    """(frame, camera chainage, distances to the rings ahead, nearest first, what the
    estimator was told) for every pose line with the camera in the pipe and a ring ahead."""
    truth = seedruns.truth(out, seed, "chainage_m", "in_chamber")
    rings = seedruns.rings(out, seed)
    for pose in seedruns.poses(out, tag, seed):
        x, in_chamber = truth.get(pose["frame"], (None, 1.0))
        if x is None or in_chamber:
            continue
        ahead = [r - x for r in rings if r > x]
        if ahead:
            yield pose["frame"], x, ahead, pose.get("seen") or {}


class Coverage:
    """By the nearest ring's distance: frames, ring ranges, and what each range was."""

    def __init__(self):
        self.frames = collections.Counter()
        self.ranged = collections.Counter()
        self.in_band = collections.Counter()
        self.cause = collections.defaultdict(collections.Counter)
        self.ratios = collections.defaultdict(list)
        self.errors = collections.defaultdict(list)

    def add(self, ahead, seen):
        d = ahead[0]
        b = int(d / BIN_M)
        self.frames[b] += 1
        r = seen.get("ring_m")
        if r is None:
            return
        self.ranged[b] += 1
        self.in_band[b] += bool(seen.get("in_band"))
        if abs(r - d) <= MATCH * d:
            self.cause[b]["nearest"] += 1
            self.ratios[b].append(r / d)
            self.errors[b].append(r - d)
        elif len(ahead) > 1 and abs(r - ahead[1]) <= MATCH * ahead[1]:
            self.cause[b]["next"] += 1
        else:
            self.cause[b]["neither"] += 1

    def print(self, tag, seeds):
        print("| nearest ring ahead, m | frames | ring range | in band | nearest / next / neither | range / true (nearest) | range − true, 10–90 % |")
        print("|---|---|---|---|---|---|---|")
        for b in sorted(self.frames):
            n, k = self.frames[b], self.ranged[b]
            c = self.cause[b]
            ratio = f"{statistics.median(self.ratios[b]):.3f}" if self.ratios[b] else "–"
            e = sorted(self.errors[b])
            spread = f"{100 * e[len(e) // 10]:+.1f} … {100 * e[(9 * len(e)) // 10]:+.1f} cm" if len(e) > 9 else "–"
            share = (lambda v: f"{100 * v / k:.0f}") if k else (lambda v: "–")
            print(
                f"| {b * BIN_M:.1f}–{(b + 1) * BIN_M:.1f} | {n} | {100 * k / n:.0f} % | {share(self.in_band[b])} % | "
                f"{share(c['nearest'])} / {share(c['next'])} / {share(c['neither'])} % | {ratio} | {spread} |"
            )
        total, seen_total = sum(self.frames.values()), sum(self.ranged.values())
        print(f"\n{tag}: {len(seeds)} seeds, {total} frames in the pipe, a ring range on {100 * seen_total / max(total, 1):.0f} %")


class Steps:
    """The change of range of one ring between consecutive frames against the true move."""

    def __init__(self, focal_radius):
        self.focal_radius = focal_radius
        self.by_distance = collections.defaultdict(list)
        self.per_seed = []

    def start_seed(self, seed):
        self.seed, self.prev, self.errors_px, self.second_px = seed, None, [], []

    def add(self, frame, x, ahead, seen):
        r = seen.get("ring_m")
        if r is None or abs(r - ahead[0]) > MATCH * ahead[0]:
            self.prev = None
            return
        # (frame, camera, range, the ring's chainage, the step into this frame)
        cur = (frame, x, r, ahead[0] + x, None)
        prev = self.prev
        if prev and prev[0] + 1 == frame and prev[3] == cur[3] and abs(prev[2] - r) <= MAX_STEP_M:
            step = prev[2] - r
            error = step - (x - prev[1])
            d = 0.5 * (prev[2] + r)
            self.by_distance[round(ahead[0], 1)].append(error)
            if min(prev[2], r) >= NEAR_M:
                px_per_m = self.focal_radius / (d * d)
                self.errors_px.append(error * px_per_m)
                if prev[4] is not None:
                    self.second_px.append(abs(step - prev[4]) * px_per_m)
            cur = cur[:4] + (step,)
        self.prev = cur

    def end_seed(self):
        if len(self.errors_px) > 10 and len(self.second_px) > 10:
            self.per_seed.append((self.seed, len(self.errors_px), robust_sd(self.errors_px),
                                  1.4826 * statistics.median(self.second_px) / 3 ** 0.5))

    def print(self):
        print("\n| nearest ring ahead, m | steps | step − true move, median | robust σ |")
        print("|---|---|---|---|")
        for b in sorted(self.by_distance):
            e = self.by_distance[b]
            if len(e) > 5:
                print(f"| {b:.1f} | {len(e)} | {1e3 * statistics.median(e):+.1f} mm | {1e3 * robust_sd(e):.1f} mm |")
        print("\n| seed | steps | σ of the step, px | from the second differences, px |")
        print("|---|---|---|---|")
        for seed, n, actual, learned in self.per_seed:
            print(f"| {seed} | {n} | {actual:.2f} | {learned:.2f} |")


def main(out, tag, seeds):
    coverage, steps = Coverage(), Steps(seedruns.focal_radius(seedruns.renders_profile()))
    for seed in seeds:
        steps.start_seed(seed)
        for frame, x, ahead, seen in frames_in_pipe(out, tag, seed):
            coverage.add(ahead, seen)
            steps.add(frame, x, ahead, seen)
        steps.end_seed()
    coverage.print(tag, seeds)
    steps.print()


if __name__ == "__main__":
    if len(sys.argv) < 4:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2], sys.argv[3:])
