#!/usr/bin/env bash
# Install what pipescout needs on Debian 12, build it, and run the demo.
#
#   ./install.sh             install whatever is missing, build, run `pipescout demo`
#   ./install.sh --no-demo   the same without the demo (CI, scripts)
#   ./install.sh --training  also PyTorch, torchvision and onnx in .venv-train/ (only for
#                            retraining the defect model with scripts/train_defects.py;
#                            several GB; the tests never need it)
#
# Safe to run again: packages already installed are left alone, and cargo only rebuilds
# what changed. Run as root, or as a user with sudo.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")"

demo=1
training=0
for arg in "$@"; do
    case "$arg" in
        --no-demo) demo=0 ;;
        --training) training=1 ;;
        -h | --help)
            sed -n '2,11p' "$0" | sed 's/^# \{0,1\}//'
            exit 0
            ;;
        *)
            echo "install.sh: unknown option $arg (try --help)" >&2
            exit 2
            ;;
    esac
done

say() { printf 'install.sh: %s\n' "$*" >&2; }

if [ "$(id -u)" -eq 0 ]; then
    as_root() { "$@"; }
elif command -v sudo >/dev/null 2>&1; then
    as_root() { sudo "$@"; }
else
    as_root() {
        say "need root to run: $*  (run install.sh as root, or install sudo)"
        exit 1
    }
fi

# 1. System packages (OpenCV and clang for the opencv crate's bindings, tmux for the
#    field TUI, Python for the hardware test peers, xmllint and headless Chromium for the
#    report tests: the ISYBAU XSD check's fallback, the HTML report's rendering, GDAL to
#    read the GeoJSON as QGIS does; opencv-doc for the sample chessboards the calibration
#    test uses).
packages=(libopencv-dev opencv-doc clang libclang-dev pkg-config tmux python3 python3-pip libxml2-utils chromium gdal-bin)
# Debian keeps venv apart from python3; only the training tools need it.
[ "$training" -eq 1 ] && packages+=(python3-venv)
missing=()
for p in "${packages[@]}"; do
    if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'install ok installed'; then
        missing+=("$p")
    fi
done
if [ ${#missing[@]} -gt 0 ]; then
    say "installing ${missing[*]}"
    as_root apt-get update
    as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends "${missing[@]}"
else
    say "system packages present"
fi

# 2. Rust. rustup puts cargo in ~/.cargo/bin, which a non-login shell may not have on PATH.
if ! command -v cargo >/dev/null 2>&1 && [ -f "$HOME/.cargo/env" ]; then
    # shellcheck disable=SC1091
    . "$HOME/.cargo/env"
fi
if ! command -v cargo >/dev/null 2>&1; then
    say "cargo not found. Install Rust (stable) with rustup, then run install.sh again:"
    say "  curl --proto '=https' --tlsv1.2 -sSf https://sh.rustup.rs | sh -s -- -y"
    say "  . \"\$HOME/.cargo/env\""
    exit 1
fi
say "using $(cargo --version)"

# 3. Python peers the tests talk to (Modbus RTU, serial, CAN simulators; xmlschema, which
#    validates the report's ISYBAU XML against the official XSD).
if python3 -c 'import pymodbus, serial, can, xmlschema' >/dev/null 2>&1; then
    say "python test peers present"
else
    say "installing python test peers (pymodbus pyserial python-can xmlschema)"
    pip_install() { python3 -m pip install --quiet --disable-pip-version-check "$@" pymodbus pyserial python-can xmlschema; }
    if ! pip_out=$(pip_install 2>&1); then
        if grep -q 'externally-managed-environment' <<<"$pip_out"; then
            pip_install --break-system-packages
        else
            printf '%s\n' "$pip_out" >&2
            exit 1
        fi
    fi
fi

# 3b. Training tools for the defect model (opt-in): a venv, so the system Python is untouched.
if [ "$training" -eq 1 ]; then
    if .venv-train/bin/python -c 'import torch, torchvision, onnx' >/dev/null 2>&1; then
        say "training tools present (.venv-train)"
    else
        say "installing training tools into .venv-train (torch torchvision onnx; large)"
        python3 -m venv .venv-train
        .venv-train/bin/python -m pip install --quiet --disable-pip-version-check torch torchvision onnx
    fi
fi

# 4. Build.
say "building (cargo build --release)"
cargo build --release
bin="${CARGO_TARGET_DIR:-target}/release/pipescout"

# 5. Demo: render the demo pipe, survey it, show the result.
if [ "$demo" -eq 1 ]; then
    say "running $bin demo"
    "$bin" demo
else
    say "built $bin (demo skipped)"
fi
