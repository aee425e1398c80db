#!/usr/bin/env python3
"""Where a survey's position error is made: while the robot drives, stands or backs.

For the runs that `scripts/vision-seeds.sh OUT PROFILE SEEDS` surveyed (OUT/seed-N is the
rendered run, OUT/seed-N-TAG.jsonl its log, TAG the profile's file name without .toml), the
frame-to-frame change of the estimate's error (estimate − truth) summed by what the robot
truly did (truth.csv's speed_m_s: 0 stands, < 0 backs, > 0 drives), all frames and those
without a visual step, and the share of frames the visual step came on (and read |step| <
2 σ, "standing"), summed by the wall's look that `pipescout synth` printed into
OUT/synth.log. Reads truth.csv, which `pipescout synth` writes: an evaluation of our own
renders, never of a survey.

    python3 scripts/error-by-motion.py OUT TAG SEED [SEED ...]
"""

import collections
import re
import sys

import seedruns

MOTIONS = ("drives", "stands", "backs")


def motion(speed):
    return "stands" if speed == 0 else ("backs" if speed < 0 else "drives")


def looks(out):
    found = {}
    try:
        with open(f"{out}/synth.log") as f:
            for line in f:
                m = re.search(r"seed-(\d+): .*\((\w+) look", line)
                if m:
                    found[m.group(1)] = m.group(2)
    except FileNotFoundError:
        pass
    return found


def one_run(out, tag, seed):
    truth = seedruns.truth(out, seed, "chainage_m", "speed_m_s")
    c = collections.Counter()
    last = None
    for p in seedruns.poses(out, tag, seed):
        if p["frame"] not in truth:
            continue
        x, speed = truth[p["frame"]]
        k = motion(speed)
        error = p["chainage_m"] - x
        step = p["seen"].get("vo_m")
        c[k] += 1
        if step is not None:
            c[k + " step"] += 1
            if abs(step) < 2.0 * p["seen"].get("vo_sd_m", 0.002):
                c[k + " still"] += 1
        if last is not None and last[0] == p["frame"] - 1:
            c[k + " error"] += error - last[1]
            if step is None:
                c[k + " error, no step"] += error - last[1]
        last = (p["frame"], error)
    return c


def row(name, c):
    parts = []
    for k in MOTIONS:
        frames = max(c[k], 1)
        parts.append(
            f"{k} {c[k]} fr: error {c[k + ' error']:+.2f} m "
            f"(no step {c[k + ' error, no step']:+.2f}), step {100 * c[k + ' step'] / frames:.0f} % "
            f"(still {100 * c[k + ' still'] / max(c[k + ' step'], 1):.0f} %)"
        )
    return f"{name}: " + "; ".join(parts)


def main(argv):
    if len(argv) < 4:
        sys.exit(__doc__)
    out, tag, seeds = argv[1], argv[2], argv[3:]
    look_of = looks(out)
    by_look = collections.defaultdict(collections.Counter)
    for seed in seeds:
        c = one_run(out, tag, seed)
        print(row(f"seed {seed} ({look_of.get(seed, '?')})", c))
        by_look[look_of.get(seed, "?")].update(c)
    for look, c in sorted(by_look.items()):
        print(row(f"all {look}", c))


if __name__ == "__main__":
    main(sys.argv)
