#!/usr/bin/env bash
# Writes requirements.lock: every package that pyproject's core dependencies and the dev, sweep
# and wandb extras pull in, at the version a tested venv holds (default: .venv, the one CI's
# `bash scripts/setup.sh` made), resolved by uv (`uv pip compile`, installed into a scratch venv
# under /tmp, not into the project's). scripts/setup.sh installs with `pip install -c
# requirements.lock`, so a fresh machine gets these versions.
#
#   bash scripts/lock.sh [VENV]
#
# The venv's versions are constraints; pyproject's own exact pins (mujoco==4.0.1, torch==2.13.0)
# win over a venv that predates them. torch resolves to its CPU build (a +cpu wheel from pip's
# find-links if configured, else the PyTorch CPU index) and is written as torch==VERSION, which
# the CPU build satisfies. The lock is for CPython 3.11 on Linux x86_64 (CI's machine).
set -euo pipefail
cd "$(dirname "$0")/.."
venv=${1:-.venv}
[ -x "$venv/bin/python" ] || { echo "lock: no venv at $venv (run scripts/setup.sh first)" >&2; exit 2; }
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

"$venv/bin/python" -m pip freeze --exclude-editable 2>/dev/null \
  | grep -v -i -E '^(#|-e |hopftrack==|mujoco(-core|-studio|-studio-wasm)?==)' > "$tmp/tested.txt"
python3 -m venv "$tmp/uv"
"$tmp/uv/bin/python" -m pip install -q uv 2>&1 | grep -v '^WARNING: Location' || true
links=$("$venv/bin/python" -m pip config get global.find-links 2>/dev/null || true)
if [ -n "$links" ]; then
  source_args=(--find-links "$links")
else
  source_args=(--extra-index-url https://download.pytorch.org/whl/cpu --index-strategy unsafe-best-match)
fi
"$tmp/uv/bin/uv" pip compile pyproject.toml --extra dev --extra sweep --extra wandb -c "$tmp/tested.txt" \
  --python-version 3.11 --python-platform x86_64-manylinux_2_28 "${source_args[@]}" \
  --custom-compile-command "bash scripts/lock.sh" --no-header --annotation-style line -o "$tmp/lock.txt" --quiet
{
  echo "# The versions CI tested: pyproject's core + dev + sweep + wandb, for CPython 3.11 on Linux x86_64."
  echo "# Made by \`bash scripts/lock.sh\` (uv pip compile, constrained by the tested venv's pip freeze);"
  echo "# scripts/setup.sh installs with \`pip install -c requirements.lock\`. torch: the CPU build (setup.sh)."
  sed -E -e 's/^torch==([0-9.]+)\+cpu( |$)/torch==\1      \2/' -e "s|$tmp/tested.txt|the tested venv|" "$tmp/lock.txt"
} > requirements.lock
echo "lock: wrote requirements.lock ($(grep -c '==' requirements.lock) packages)"
