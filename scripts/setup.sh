#!/usr/bin/env bash
# Installs what telestudy needs, only when it is missing, and says what it does.
#   scripts/setup.sh demo   system packages to build and run telestudy
#   scripts/setup.sh test   the above, plus what the test suite drives (reference tools and
#                           the camera bridge's venv)
#   scripts/setup.sh camera the camera bridge's venv (.venv-camera: MediaPipe, OpenCV,
#                           pyrealsense2, pinned in scripts/camera/requirements.txt) and the
#                           system library pyrealsense2 needs (libusb-1.0-0)
# Debian/Ubuntu: apt-get (via sudo when not root). Elsewhere: checks and explains.
set -euo pipefail
cd "$(dirname "$0")/.."

mode=${1:-demo}
case "$mode" in demo|test|camera) ;; *) echo "usage: $0 demo|test|camera" >&2; exit 2 ;; esac

say() { printf 'setup: %s\n' "$*"; }

if ! command -v cargo >/dev/null 2>&1; then
  say "cargo is not on PATH: install the Rust toolchain first (https://rustup.rs), then rerun." >&2
  exit 1
fi

# Debian packages. liblcm-dev's lcm.pc requires glib-2.0, which liblcm-dev does not pull in.
# procps: kill(1), with which the supervisor sends SIGTERM to its children.
# fonts-dejavu-core: the text of `telestudy report --plots`.
packages=(liblcm-dev liblcm-bin libglib2.0-dev libclang-dev pkg-config iproute2 util-linux procps fonts-dejavu-core)
if [ "$mode" = test ]; then
  # lcm-gen's Java output (what lcm-spy matches) is compiled in the tests; Python's venv holds
  # PyPI's lcm module for the EventLog/UDP interop tests; gcc compiles lcm-gen's C output.
  # tmux: the console's end-to-end test drives it as an experimenter's terminal.
  packages+=(liblcm-java default-jdk-headless python3 python3-venv gcc tmux)
fi
if [ "$mode" = test ] || [ "$mode" = camera ]; then
  # pyrealsense2 links libusb-1.0 (it does not import without it).
  packages+=(libusb-1.0-0 python3 python3-venv)
fi

if command -v dpkg-query >/dev/null 2>&1 && command -v apt-get >/dev/null 2>&1; then
  missing=()
  for p in "${packages[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
  done
  # Java and a venv-capable Python may come from elsewhere (a JDK, pyenv): accept those.
  if [ "$mode" != demo ]; then
    keep=()
    for p in "${missing[@]}"; do
      case "$p" in
        default-jdk-headless) command -v javac >/dev/null 2>&1 || keep+=("$p") ;;
        python3) command -v python3 >/dev/null 2>&1 || keep+=("$p") ;;
        python3-venv) python3 -c 'import ensurepip, venv' >/dev/null 2>&1 || keep+=("$p") ;;
        gcc) command -v cc >/dev/null 2>&1 || keep+=("$p") ;;
        *) keep+=("$p") ;;
      esac
    done
    missing=("${keep[@]+"${keep[@]}"}")
  fi
  if [ "${#missing[@]}" -gt 0 ] && [ -n "${missing[0]}" ]; then
    sudo=()
    if [ "$(id -u)" -ne 0 ]; then
      command -v sudo >/dev/null 2>&1 || { say "need root or sudo to install: ${missing[*]}" >&2; exit 1; }
      sudo=(sudo)
    fi
    say "installing Debian packages: ${missing[*]}"
    "${sudo[@]}" env DEBIAN_FRONTEND=noninteractive apt-get update -qq
    "${sudo[@]}" env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}"
  else
    say "system packages present (${packages[*]})"
  fi
else
  say "not a Debian system: checking by hand (LCM 1.3.1+ built from source works)"
  pkg-config --exists lcm || { say "pkg-config cannot find lcm (install LCM and glib-2.0 development files, set PKG_CONFIG_PATH)" >&2; exit 1; }
  for c in lcm-gen lcm-logplayer unshare ip; do
    command -v "$c" >/dev/null 2>&1 || { say "$c is missing" >&2; exit 1; }
  done
fi

if [ "$mode" = test ]; then
  # PyPI's lcm (1.5.x) for the interop tests; kept in .venv at the repository root.
  if ! .venv/bin/python -c 'import lcm' >/dev/null 2>&1; then
    say "creating .venv with PyPI's lcm==1.5.3 (interop tests)"
    python3 -m venv .venv
    .venv/bin/pip install --quiet --disable-pip-version-check lcm==1.5.3
  else
    say ".venv has Python lcm"
  fi
  # SciPy and statsmodels in a virtualenv of its own (the planner's benchmark peer uses the
  # same): the report's statistics are recomputed with SciPy, `power` is checked against
  # statsmodels' closed form.
  if ! bench/.venv/bin/python -c 'import numpy, scipy, statsmodels' >/dev/null 2>&1; then
    say "installing numpy, scipy and statsmodels into bench/.venv (report and power checks, planner benchmark)"
    [ -x bench/.venv/bin/python ] || python3 -m venv bench/.venv
    bench/.venv/bin/pip install --quiet --disable-pip-version-check numpy scipy statsmodels
  else
    say "bench/.venv has numpy, scipy and statsmodels"
  fi
fi

if [ "$mode" = test ] || [ "$mode" = camera ]; then
  # The camera bridge's own venv, every package pinned (nothing is fetched when it runs).
  if ! .venv-camera/bin/python -c 'import cv2, mediapipe, pyrealsense2' >/dev/null 2>&1 \
      || ! cmp -s scripts/camera/requirements.txt .venv-camera/requirements.txt; then
    say "installing the camera bridge's venv .venv-camera (scripts/camera/requirements.txt)"
    [ -x .venv-camera/bin/python ] || python3 -m venv .venv-camera
    .venv-camera/bin/pip install --quiet --disable-pip-version-check -r scripts/camera/requirements.txt
    cp scripts/camera/requirements.txt .venv-camera/requirements.txt
  else
    say ".venv-camera has the camera bridge's packages"
  fi
fi
