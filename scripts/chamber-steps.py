#!/usr/bin/env python3
"""How the visual step reads around the chambers, from survey logs and the runs' truth.

For the runs that `scripts/vision-seeds.sh OUT PROFILE SEEDS` surveyed (OUT/seed-N is the
rendered run, OUT/seed-N-TAG.jsonl its log, TAG the profile's file name without .toml):

- the visual step (`seen.vo_m`) against the truth's move, by where the camera is relative
  to each chamber's entry and exit mouth (bins of 0.2 m), and the share of frames with a
  step;
- per chamber past the first, the factor the step falls short by (the true move over the
  step's, from 0.3 m before the entry mouth to 0.7 m past it);
- the change of the estimate's error across the second manhole (the error at 12 m less the
  error at 8 m, the accuracy pipe's A2 at 10 m).

Reads `truth.csv` (frame, chainage_m) and `truth_landmarks.csv` (kind = chamber, chainage_m,
end_m) that `pipescout synth` writes: an evaluation of our own renders, never of a survey.

    python3 scripts/chamber-steps.py OUT TAG SEED [SEED ...]
"""

import collections
import statistics
import sys

import seedruns


def main(argv):
    if len(argv) < 4:
        sys.exit(__doc__)
    out, tag, seeds = argv[1], argv[2], argv[3:]
    # bin -> [step sum, true sum, frames, frames with a step]
    entry = collections.defaultdict(lambda: [0.0, 0.0, 0, 0])
    leave = collections.defaultdict(lambda: [0.0, 0.0, 0, 0])
    factors, changes = [], []
    for seed in seeds:
        truth = {f: x for f, (x,) in seedruns.truth(out, seed, "chainage_m").items()}
        chambers = seedruns.chambers(out, seed)
        poses = seedruns.poses(out, tag, seed)
        stretch = {c: [0.0, 0.0] for c in chambers[1:]}
        estimate = {}
        for p in poses:
            f = p["frame"]
            estimate[f] = p["chainage_m"]
            if f not in truth or f - 1 not in truth:
                continue
            x, move = truth[f], truth[f] - truth[f - 1]
            vo = p["seen"].get("vo_m")
            for a, b in chambers:
                for near, bins, lo, hi in ((a, entry, -1.5, 0.6), (b, leave, -0.6, 1.0)):
                    if near + lo <= x <= near + hi:
                        k = round((x - near) / 0.2) * 0.2
                        bins[k][2] += 1
                        if vo is not None:
                            bins[k][0] += vo
                            bins[k][1] += move
                            bins[k][3] += 1
            for a, b in stretch:
                if vo is not None and a - 0.3 <= truth[f - 1] <= a + 0.7:
                    stretch[(a, b)][0] += vo
                    stretch[(a, b)][1] += move
        for (a, b), (vo, move) in stretch.items():
            if vo > 0.05:
                factors.append(move / vo)
        at = lambda z: min((f for f in truth if truth[f] >= z), default=None)
        fa, fb = at(8.0), at(12.0)
        if fa in estimate and fb in estimate:
            changes.append((estimate[fb] - truth[fb]) - (estimate[fa] - truth[fa]))
    for name, bins in (("entry", entry), ("exit", leave)):
        print(f"camera from the chamber's {name} mouth, m: step / true move, frames with a step")
        for k in sorted(bins):
            s, t, n, m = bins[k]
            ratio = f"{s / t:.2f}" if t else "-"
            print(f"  {k:+.1f}: {ratio}  {100 * m / n:.0f} % of {n}")
    if factors:
        factors.sort()
        q = lambda p: factors[round(p * (len(factors) - 1))]
        print(
            f"factor the step falls short by entering a chamber: median {q(0.5):.2f}, "
            f"10-90 % {q(0.1):.2f}-{q(0.9):.2f}, largest {factors[-1]:.2f} ({len(factors)} chambers)"
        )
    if changes:
        print(
            f"error change across the manhole at 10 m: median {statistics.median(changes):+.3f} m, "
            f"median |change| {statistics.median(abs(c) for c in changes):.3f} m ({len(changes)} runs)"
        )


if __name__ == "__main__":
    main(sys.argv)
