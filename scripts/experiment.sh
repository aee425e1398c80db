#!/usr/bin/env bash
# Accuracy experiment behind docs/accuracy.md. Train on the demo pipe (450 mm) rendered in
# three looks (concrete, clay, brick: never a test pipe, never plastic), test on the three
# pipes modelled on Evans et al. (600/300/150 mm), with odometry and vision only, with the
# ring detector (ours), the paper's keypoint detector (KAZE) and Hough circles.
# Then a held-out set: the same pipes with seeds never looked at while the estimator was
# developed (pipe 3 twice), ring detector only.
#   scripts/experiment.sh OUT_DIR      (about 50 min on 2 cores, most of it rendering and KAZE)
# Renders already in OUT_DIR are reused: use a fresh OUT_DIR after changing the renderer.
set -euo pipefail
out=${1:-/tmp/pipescout-experiment}
bin=${PIPESCOUT:-target/release/pipescout}
mkdir -p "$out"
cp "$bin" "$out/pipescout"; bin="$out/pipescout"
synth() { [ -f "$2/run.csv" ] || "$bin" synth --profile "$1" --out "$2" "${@:3}" 2>>"$out/synth.log"; }
# Training runs: another pipe, other seeds and looks.
synth profiles/demo.toml "$out/train-concrete" --seed 101 --look concrete
synth profiles/demo.toml "$out/train-clay" --seed 102 --look clay
synth profiles/demo.toml "$out/train-brick" --seed 103 --look brick
# Test runs.
synth profiles/pipe1-600mm-90m.toml "$out/pipe1" --seed 21
synth profiles/pipe2-300mm-50m.toml "$out/pipe2" --seed 31
synth profiles/pipe3-150mm-30m.toml "$out/pipe3" --seed 41
synth profiles/pipe1-600mm-90m.toml "$out/pipe1-vo" --seed 22 --odometry none
synth profiles/pipe2-300mm-50m.toml "$out/pipe2-vo" --seed 32 --odometry none
# Held out.
synth profiles/pipe3-150mm-30m.toml "$out/pipe3-s42" --seed 42
synth profiles/pipe3-150mm-30m.toml "$out/pipe3-s43" --seed 43
synth profiles/pipe2-300mm-50m.toml "$out/pipe2-vo-s34" --seed 34 --odometry none
synth profiles/pipe1-600mm-90m.toml "$out/pipe1-vo-s24" --seed 24 --odometry none
synth profiles/pipe2-300mm-50m.toml "$out/pipe2-s35" --seed 35
train_runs=(--run "$out/train-concrete" --run "$out/train-clay" --run "$out/train-brick")
[ -f "$out/model-orb.json" ] || "$bin" train --profile profiles/demo.toml "${train_runs[@]}" --out "$out/model-orb.json" 2>"$out/train-orb.log"
# The paper's detector with KAZE features (closest to its SURF).
kaze() { cp "$1" "$2"; printf '\n[detection.features]\nextractor = "kaze"\n' >> "$2"; }
kaze profiles/demo.toml "$out/demo-kaze.toml"
[ -f "$out/model-kaze.json" ] || "$bin" train --profile "$out/demo-kaze.toml" "${train_runs[@]}" --out "$out/model-kaze.json" 2>"$out/train-kaze.log"
: > "$out/results.jsonl"
run() { # name profile run detector model
  local log="$out/$1.jsonl"; rm -f "$log"
  local t0=$(date +%s.%N)
  "$bin" survey --headless --profile "$2" --source "$3" --detector "$4" --model "$5" --log "$log" 2>>"$out/survey.log"
  local t1=$(date +%s.%N)
  "$bin" eval --profile "$2" --run "$3" --log "$log" --json | python3 -c "import json,sys; d=json.load(sys.stdin); d.update(name='$1', detector='$4', seconds=$t1-$t0); print(json.dumps(d))" >> "$out/results.jsonl"
}
for p in pipe1:profiles/pipe1-600mm-90m.toml pipe2:profiles/pipe2-300mm-50m.toml pipe3:profiles/pipe3-150mm-30m.toml; do
  n=${p%%:*}; f=${p#*:}
  run "$n-ring" "$f" "$out/$n" ring "$out/model-orb.json"
  [ -d "$out/$n-vo" ] && run "$n-vo-ring" "$f" "$out/$n-vo" ring "$out/model-orb.json"
  run "$n-hough" "$f" "$out/$n" hough "$out/model-orb.json"
done
for p in pipe3-s42:profiles/pipe3-150mm-30m.toml pipe3-s43:profiles/pipe3-150mm-30m.toml \
         pipe2-vo-s34:profiles/pipe2-300mm-50m.toml pipe1-vo-s24:profiles/pipe1-600mm-90m.toml \
         pipe2-s35:profiles/pipe2-300mm-50m.toml; do
  n=${p%%:*}; f=${p#*:}
  run "$n-ring" "$f" "$out/$n" ring "$out/model-orb.json"
done
# The paper's detector with KAZE runs at about 5 frames/s: on pipes 2 and 3 only (the paper's
# Table 1 used pipe 2).
for p in pipe2:profiles/pipe2-300mm-50m.toml pipe3:profiles/pipe3-150mm-30m.toml; do
  n=${p%%:*}; f=${p#*:}
  kaze "$f" "$out/$n-kaze.toml"
  run "$n-keypoints" "$out/$n-kaze.toml" "$out/$n" keypoints "$out/model-kaze.json"
done
python3 - "$out/results.jsonl" <<'PY'
import json,sys
print("| run | detector | recall | precision | F1 | MAE (m) | MAE/L | within L (%) | manholes rec/missed/spurious | s |")
print("|---|---|---|---|---|---|---|---|---|---|")
for l in open(sys.argv[1]):
    d=json.loads(l)
    print(f"| {d['name']} | {d['detector']} | {d['recall']:.2f} | {d['precision']:.2f} | {d['f1']:.2f} | {d['mae_m']:.2f} | {d['mae_over_l']:.2f} | {d['within_l_pct']:.1f} | {d['manholes_recognised']}/{len(d['manholes_missed'])}/{d['manholes_spurious']} | {d['seconds']:.0f} |")
PY
