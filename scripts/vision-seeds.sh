#!/usr/bin/env bash
# Localization (vision only unless ODOMETRY says) over many seeds of the accuracy suite's
# short pipe, as docs/accuracy.md reports it: render each seed (once; renders are reused),
# survey it headless without defects under PROFILE, score the live log and the smoothed one
# (`relocalize`), and print one markdown row per seed and the medians.
#   scripts/vision-seeds.sh OUT_DIR PROFILE SEED [SEED ...]
# Renders always come from tests/profiles/accuracy-short.toml (the pipe), whatever PROFILE's
# estimator says, so two profiles compare on the same frames. PIPESCOUT names the binary
# (default target/release/pipescout); JOBS how many seeds run at once (default 1); MODEL a
# trained model (`pipescout train`: the manhole classifier) to survey with (default none);
# ODOMETRY the renders' odometry (`synth --odometry`, default none: vision only; renders
# with another one belong in another OUT_DIR).
set -euo pipefail
[ $# -ge 3 ] || { sed -n '2,12p' "$0" | sed 's/^# \{0,1\}//'; exit 2; }
out=$1; profile=$2; shift 2
bin=${PIPESCOUT:-target/release/pipescout}
jobs=${JOBS:-1}
pipe=tests/profiles/accuracy-short.toml
tag=$(basename "$profile" .toml)
mkdir -p "$out"

one_seed() {
    # Under xargs' bash -c the script's `set -e` does not hold: without it a survey that
    # refused an existing log would leave the old log to be scored.
    set -euo pipefail
    local seed=$1 run="$out/seed-$1" log="$out/seed-$1-$tag.jsonl" smoothed="$out/seed-$1-$tag-s.jsonl"
    [ -f "$run/run.csv" ] || "$bin" synth --profile "$pipe" --out "$run" --seed "$seed" --odometry "${ODOMETRY:-none}" 2>>"$out/synth.log"
    "$bin" survey --headless --no-defects --profile "$profile" ${MODEL:+--model "$MODEL"} --source "$run" --log "$log" 2>>"$out/survey-$tag.log" >/dev/null
    "$bin" eval --profile "$profile" --run "$run" --log "$log" --json >"$log.eval.json"
    "$bin" relocalize --profile "$profile" --log "$log" --out "$smoothed" 2>>"$out/survey-$tag.log" >/dev/null
    "$bin" eval --profile "$profile" --run "$run" --log "$smoothed" --json >"$smoothed.eval.json"
}
export -f one_seed
export out profile bin pipe tag MODEL ODOMETRY
printf '%s\n' "$@" | xargs -P "$jobs" -I{} bash -c 'one_seed {}' ||
    { echo "vision-seeds: a seed failed (an existing log is never overwritten: another OUT_DIR or profile name)" >&2; exit 1; }

python3 - "$out" "$tag" "$@" <<'EOF'
import json, statistics, sys
out, tag, seeds = sys.argv[1], sys.argv[2], sys.argv[3:]
print(f"| seed | MAE / L | within L | F1 | manholes f/m/s | within 1σ / 2σ | smoothed MAE / L (within L, 1σ) |")
print("|---|---|---|---|---|---|---|")
maes, smaes, f1s, missed, spurious, one = [], [], [], 0, 0, []
for s in seeds:
    live = json.load(open(f"{out}/seed-{s}-{tag}.jsonl.eval.json"))
    sm = json.load(open(f"{out}/seed-{s}-{tag}-s.jsonl.eval.json"))
    found = live["manholes_recognised"]
    m = len(live["manholes_missed"])
    maes.append(live["mae_over_l"]); smaes.append(sm["mae_over_l"]); f1s.append(live["f1"])
    missed += m; spurious += live["manholes_spurious"]; one.append(live["within_1sigma_pct"] or 0)
    print(f"| {s} | {live['mae_over_l']:.2f} | {live['within_l_pct']:.1f} % | {live['f1']:.2f} | "
          f"{found}/{m}/{live['manholes_spurious']} | {live['within_1sigma_pct'] or 0:.0f} / {live['within_2sigma_pct'] or 0:.0f} % | "
          f"{sm['mae_over_l']:.2f} ({sm['within_l_pct']:.1f} %, {sm['within_1sigma_pct'] or 0:.0f} %) |")
print(f"\n{tag}: median MAE {statistics.median(maes):.3f} L (smoothed {statistics.median(smaes):.3f}), "
      f"mean MAE {statistics.mean(maes):.3f} L, runs <= 0.3 L {sum(m <= 0.3 for m in maes)}/{len(maes)}, "
      f"median F1 {statistics.median(f1s):.3f}, manholes missed {missed}, spurious {spurious}, "
      f"mean within 1 sigma {statistics.mean(one):.0f} %")
EOF
