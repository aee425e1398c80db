#!/usr/bin/env bash
# Fuzz the parsers: scripts/fuzz.sh [SECONDS_PER_TARGET] (default 600; `scripts/fuzz.sh 20`
# for a short run). Engine: cargo-fuzz/libFuzzer on the stable toolchain through
# RUSTC_BOOTSTRAP=1 (needs `cargo install cargo-fuzz`). Seeds the corpora from
# tests/bad_inputs/, profiles/ and fuzz/seeds/ at run time (fuzz/corpus is not committed).
# Crashes land in fuzz/artifacts/<target>/; each becomes a test in tests/fuzz_regressions.rs.
# Summary (executions per target) goes to fuzz/last-run.txt.
set -euo pipefail
secs="${1:-600}"
cd "$(dirname "$0")/.."
root="$PWD"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$root/target}"
export RUSTC_BOOTSTRAP=1
# FUZZ_TARGETS="slcan modbus" scripts/fuzz.sh 60 runs only those.
read -r -a targets <<<"${FUZZ_TARGETS:-profile run_csv surveylog slcan modbus modbus_rtu}"

seed() {
    local t="$1" d="fuzz/corpus/$1"
    mkdir -p "$d"
    case "$t" in
    profile)
        cp profiles/*.toml tests/bad_inputs/profiles/*.toml "$d"/ ;;
    run_csv)
        # byte 0 selects the reader: 0 run.csv, 1 labels.csv, 2 truth.csv
        local i=0 f
        for f in tests/bad_inputs/runs/*/*.csv; do
            case "$(basename "$f")" in labels.csv) sel='\001' ;; truth.csv) sel='\002' ;; *) sel='\000' ;; esac
            { printf "$sel"; head -c 4096 "$f"; } >"$d/seed$i"; i=$((i + 1))
        done
        printf '\001frame,joint,manhole\n0,1,\n1,0,MH2\n' >"$d/labels"
        printf '\002frame,chainage_m\n0,0.0\n1,0.5\n' >"$d/truth" ;;
    surveylog)
        cp fuzz/seeds/surveylog/* "$d"/ ;;
    slcan)
        printf 't1418A400640028230000' >"$d/std"
        printf 'T1234567F80102030405060708' >"$d/ext"
        printf 't7FF0' >"$d/empty"
        printf 't14189C00640028230000ABCD' >"$d/timestamp" ;;
    modbus)
        printf '\x01\x03\x00\x10\x00\x02' >"$d/read"
        printf '\x01\x03\x04\x00\x0A\x01\x02\x01\x00\x02\x00\x04\x00' >"$d/answer" ;;
    modbus_rtu)
        cp fuzz/seeds/modbus_rtu/* "$d"/
        # byte 0: driver (0 hub, 1 press, 2 gimbal) + 3 x shape (0 raw, 1 CRC added, 2 well-formed)
        local k
        for k in 0 1 2 3 4 5 6 7 8; do
            { printf "\\x0$k"; head -c 16 /dev/zero | tr '\0' '\021'; } >"$d/shape$k"
        done
        printf '\x01\x01\x83\x02' >"$d/exception" ;;
    esac
}

# CI points the summary elsewhere so a short run does not overwrite the committed record.
summary="${FUZZ_SUMMARY:-fuzz/last-run.txt}"
: >"$summary"
status=0
for t in "${targets[@]}"; do
    seed "$t"
    log="fuzz/$t.log"
    echo "== $t: ${secs}s" | tee -a "$summary"
    # -fork/-jobs are not used: one core per target keeps counts comparable.
    if (cd fuzz && cargo fuzz run "$t" "corpus/$t" -- -max_total_time="$secs" -rss_limit_mb=2048 -max_len=8192) >"$log" 2>&1; then
        :
    else
        status=1
        echo "   CRASH or failure: see $log and fuzz/artifacts/$t/" | tee -a "$summary"
    fi
    grep -E '^Done [0-9]+ runs' "$log" | tail -1 | sed 's/^/   /' | tee -a "$summary" || true
done
exit "$status"
