#!/usr/bin/env python3
"""How often the ring detector misses a joint altogether, and why a joint went uncounted,
on the logs `scripts/vision-seeds.sh OUT PROFILE SEEDS` wrote (docs/accuracy.md, twenty-first
session).

    python3 scripts/joint-passages.py OUT TAG SEED [SEED ...]

A passage is a true joint (truth_joints.csv) the camera had in the counting band on at least
three frames in the pipe; it is missed when no frame of it ranged a ring in the band within
0.15 m of the joint (what `estimator.joint_miss_prob` models). Then, for every true joint
with no joint line while it was in the band (or up to L/4 past it), what the log says
instead: the reasons of the `joint_rejected` lines then, or that the ring was in the band
without the windowed flag, or never in the band. The band's edges are read from
tests/profiles/accuracy-short.toml, as the renders were made from it."""

import collections
import sys

import seedruns

# A ranged ring this near the joint is that joint, m.
SAME_RING_M = 0.15


def band_m():
    """(near, far) edges of the counting band, m ahead, and the joint spacing L, from the
    renders' profile (the band's fractions of the half-height default as the profile's do)."""
    p = seedruns.renders_profile()
    fr = seedruns.focal_radius(p)
    half_h = p["camera"]["height"] / 2.0
    lo, hi = p.get("detection", {}).get("ring", {}).get("band_frac", [0.45, 0.95])
    return fr / (hi * half_h), fr / (lo * half_h), p["pipe"]["joint_spacing_m"]


def main():
    if len(sys.argv) < 4:
        sys.exit(__doc__)
    out, tag, seeds = sys.argv[1], sys.argv[2], sys.argv[3:]
    near, far, spacing = band_m()
    passages = collections.Counter()
    missed = collections.Counter()
    why = collections.Counter()
    for seed in seeds:
        truth = seedruns.truth(out, seed, "chainage_m", "in_chamber")
        ranged, flagged, counted, rejected = {}, set(), set(), collections.defaultdict(list)
        for r in seedruns.lines(out, tag, seed):
            kind, frame = r.get("type"), r.get("frame")
            if kind == "pose":
                seen = r.get("seen", {})
                if seen.get("in_band") and seen.get("ring_m") is not None:
                    ranged[frame] = seen["ring_m"]
                if seen.get("joint_flag"):
                    flagged.add(frame)
            elif kind == "joint":
                counted.add(frame)
            elif kind == "joint_rejected":
                rejected[frame].append(r["reason"])
        for joint, kind in seedruns.joints(out, seed):
            in_band = [
                f for f, (x, chamber) in truth.items() if near <= joint - x <= far and not chamber
            ]
            if len(in_band) >= 3:
                passages[kind] += 1
                if not any(
                    f in ranged and abs(truth[f][0] + ranged[f] - joint) < SAME_RING_M
                    for f in in_band
                ):
                    missed[kind] += 1
            slack = 0.25 * spacing
            window = [f for f, (x, _) in truth.items() if -slack <= joint - x <= far + slack]
            if not window or any(f in counted for f in window):
                continue
            reasons = sorted({r for f in window for r in rejected.get(f, [])})
            if reasons:
                why["rejected: " + ", ".join(reasons)] += 1
            elif any(f in flagged for f in window):
                why["flag rose, no edge counted"] += 1
            elif any(f in ranged for f in window):
                why["ring in the band, no flag"] += 1
            else:
                why["never ranged in the band"] += 1
    print("| joints | passages | no ring ranged on any frame of it |")
    print("|---|---|---|")
    for kind in sorted(passages):
        share = 100.0 * missed[kind] / passages[kind]
        print(f"| {kind} | {passages[kind]} | {missed[kind]} ({share:.1f} %) |")
    print()
    print("| uncounted joint: what the log says | joints |")
    print("|---|---|")
    for reason, n in why.most_common():
        print(f"| {reason} | {n} |")


if __name__ == "__main__":
    main()
