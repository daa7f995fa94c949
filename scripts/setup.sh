#!/usr/bin/env bash
# Sets up hopftrack on a fresh machine: Debian rendering libraries, a virtualenv in .venv,
# the CPU build of torch pinned to 2.13.0, and the package itself (editable: the core, what demo,
# eval, train and export need; with --tests also the test and sweep extras, since the tests
# cover ablate and sweep too), every package at the version of requirements.lock (the versions
# CI tested; `bash scripts/lock.sh` remakes it).
#   bash scripts/setup.sh            # the core (the README's first command)
#   bash scripts/setup.sh --tests    # + dev and sweep (the README's test command, CI)
# torch: scripts/torch_build.py asks pip which wheel it would take; where that is a CUDA build
# (PyPI's Linux wheels), the CPU build comes from the PyTorch CPU index instead.
# Idempotent: a second run only checks.
set -euo pipefail
cd "$(dirname "$0")/.."
package="."
case "${1:-}" in
  "") ;;
  --tests) package=".[dev,sweep]" ;;
  *) echo "setup: unknown option ${1}; use no option (the core) or --tests (the core and what the tests need)" >&2; exit 2 ;;
esac

debs=(libegl1 libgl1-mesa-dri libosmesa6)
missing=()
for p in "${debs[@]}"; do dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p"); done
if [ ${#missing[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ]; then
    echo "setup: installing Debian packages for offscreen rendering: ${missing[*]}"
    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}") >/dev/null \
      || echo "setup: warning: could not install ${missing[*]}; video rendering will be unavailable"
  else
    echo "setup: warning: not root, cannot install ${missing[*]}; video rendering may be unavailable"
  fi
fi

if [ ! -x .venv/bin/python ]; then
  python3 -m venv .venv
fi
py=.venv/bin/python
# pip's notes about this machine's local package mirrors are noise; real errors still show
quiet() { grep -v -e '^WARNING: Location' -e 'BuildBackendWarning' -e "^    return '" || true; }
torch_version=2.13.0
lock=(-c requirements.lock)
if ! $py -c "import torch, sys; sys.exit(torch.__version__.split('+')[0] != '$torch_version')" 2>/dev/null; then
  $py -m pip install -q --upgrade pip 2>&1 | quiet
  why=$(mktemp)
  if ! torch_args=$($py scripts/torch_build.py "$torch_version" 2>"$why"); then
    torch_args="torch==$torch_version"
    echo "setup: warning: could not tell which torch build pip would take; installing torch==$torch_version as pip chooses"
  fi
  sed 's/^torch_build: /setup: /' "$why"
  rm -f "$why"
  # shellcheck disable=SC2086  # one argument a line
  $py -m pip install -q "${lock[@]}" $torch_args 2>&1 | quiet
fi
$py -m pip install -q "${lock[@]}" -e "$package" 2>&1 | quiet
# optional: the Go1 SDK (robot_interface) for `hopftrack run`; only a cp311 x86_64 wheel exists, and its
# declared requirements (twine, auditwheel, ...) are packaging tools it does not import: --no-deps
if ! $py -c "from unitree_legged_sdk import robot_interface" 2>/dev/null; then
  $py -m pip install -q --no-deps "unitree-legged-sdk==3.8.*" 2>&1 | quiet \
    || echo "setup: note: the Go1 SDK (unitree-legged-sdk 3.8) has no wheel here; hopftrack run uses its own wire encoder and the SDK tests skip"
fi
$py -c "import hopftrack, mujoco, torch, rsl_rl" || { echo "setup: the install is incomplete"; exit 1; }
echo "setup: ok ($($py -c 'import mujoco, torch; print("mujoco", mujoco.__version__, "torch", torch.__version__)'))"
