#!/usr/bin/env python3
"""What lies inside the rings the ring detector reported, by what each ring truly is, on the
logs `scripts/vision-seeds.sh OUT PROFILE SEEDS` wrote (docs/accuracy.md, twenty-first
session): the grey level just inside the ring (0.85 of its radius) over just outside it
(1.15), median over the upper 200°, computed here from the frames and the pose line's ring
the way `perception::ring::inside` does (nearest pixel).

    python3 scripts/ring-inside.py OUT TAG SEED [SEED ...]

Only rings in the counting band; a ring is a pipe's mouth or a joint when the range puts it
within 0.1 m of one (truth_landmarks.csv, truth_joints.csv), and is split by whether the
camera was inside a chamber. Needs numpy and OpenCV's Python bindings
(`pip install opencv-python-headless`), which the product does not."""

import collections
import math
import sys

import cv2
import numpy as np

import seedruns

# A ranged ring this near a landmark is that landmark, m.
SAME_RING_M = 0.1
DARK_INSIDE = 0.35


def inside_ratio(grey, cx, cy, r):
    ratios = []
    h, w = grey.shape
    for i in range(41):
        a = math.radians(-100.0 + 200.0 * i / 40)
        pts = [(cx + k * r * math.sin(a), cy - k * r * math.cos(a)) for k in (0.85, 1.15)]
        if all(0 <= x < w and 0 <= y < h for x, y in pts):
            (xi, yi), (xo, yo) = pts
            ratios.append(grey[int(yi), int(xi)] / max(float(grey[int(yo), int(xo)]), 1.0))
    return float(np.median(ratios)) if len(ratios) >= 10 else None


def main():
    if len(sys.argv) < 4:
        sys.exit(__doc__)
    out, tag, seeds = sys.argv[1], sys.argv[2], sys.argv[3:]
    found = collections.defaultdict(list)
    for seed in seeds:
        truth = seedruns.truth(out, seed, "chainage_m", "in_chamber")
        mouths = seedruns.mouths(out, seed)
        joints = [j for j, _ in seedruns.joints(out, seed)]
        for pose in seedruns.poses(out, tag, seed):
            seen, ring = pose.get("seen", {}), pose.get("ring")
            if not (seen.get("in_band") and ring and seen.get("ring_m")):
                continue
            x, in_chamber = truth[pose["frame"]]
            z = x + seen["ring_m"]
            to_mouth = min((abs(m - z) for m in mouths), default=math.inf)
            to_joint = min((abs(j - z) for j in joints), default=math.inf)
            if min(to_mouth, to_joint) > SAME_RING_M:
                continue
            path = f"{out}/seed-{seed}/frames/{pose['frame']:06d}.jpg"
            grey = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
            if grey is None:
                sys.exit(f"{path}: not an image")
            ratio = inside_ratio(grey, ring["cx"], ring["cy"], ring["r"])
            if ratio is not None:
                what = "mouth" if to_mouth < to_joint else "joint"
                where = "camera in a chamber" if in_chamber else "camera in the pipe"
                found[(what, where)].append(ratio)
    print(f"| ring, camera | rings | inside / outside, 5–25–50–75–95 % | below {DARK_INSIDE} |")
    print("|---|---|---|---|")
    for (what, where), v in sorted(found.items()):
        q = " – ".join(f"{p:.2f}" for p in np.percentile(v, [5, 25, 50, 75, 95]))
        dark = 100.0 * np.mean(np.array(v) < DARK_INSIDE)
        print(f"| {what}, {where} | {len(v)} | {q} | {dark:.0f} % |")


if __name__ == "__main__":
    main()
