#!/usr/bin/env bash
# Time the README's front-door command from a fresh virtualenv and a fresh clone (SPEC §J):
#   bash scripts/time_front_door.sh [NOTE]
# Clones this repository's HEAD into a temporary folder, makes a new venv there, runs the first
# `pip install -e . && ...` line of README.md (package install from the registry included) and
# writes experiments/results/front_door_timing.json: wall seconds, exit status, commit, CPU, NOTE.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
note=${1:-}
tmp=$(mktemp -d /tmp/ebt_front_door.XXXXXX)
git clone -q "$root" "$tmp/ebt-jax"
cd "$tmp/ebt-jax"
cmd=$(grep -m1 '^pip install -e \. &&' README.md)
# no pip cache: every package is downloaded, as on a fresh machine
export PIP_NO_CACHE_DIR=1
# and no compiled programs from earlier commands on this machine (ebt_jax.cli's XLA cache)
export EBT_JAX_CACHE_DIR="$tmp/xla-cache"
python3 -m venv "$tmp/venv"
# shellcheck disable=SC1091
source "$tmp/venv/bin/activate"
start=$(date +%s.%N)
set +e
bash -c "$cmd" > "$tmp/front_door.log" 2>&1
rc=$?
set -e
end=$(date +%s.%N)
tail -n 12 "$tmp/front_door.log"
python3 - "$root/experiments/results/front_door_timing.json" "$cmd" "$rc" "$start" "$end" \
  "$(git -C "$root" rev-parse --short HEAD)" "$note" <<'EOF'
import json, os, platform, sys
path, cmd, rc, start, end, commit, note = sys.argv[1:]
cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")), platform.processor())
out = {"command": cmd, "rc": int(rc), "wall_s": float(end) - float(start), "commit": commit,
       "cpu": cpu, "cores": os.cpu_count(), "fresh": "new clone and new virtualenv, every package downloaded from the registry (no pip cache)",
       "note": note}
json.dump(out, open(path, "w"), indent=1)
print(json.dumps(out, indent=1))
EOF
rm -rf "$tmp"
