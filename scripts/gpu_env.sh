# Sourced by the GPU scripts (from the project root): installs the wheels the device image lacks
# from .whl/ (the wheels of mujoco, mujoco-mjx, brax, py_trees, tyro and their dependencies)
# unless they import already, sets
# PYTHONPATH, makes $OUT (default /tmp/out) and writes the card's name to $OUT/gpu.txt ("cpu"
# without one, for dry runs).
if ls .whl/*.whl > /dev/null 2>&1 && ! python3 -c "import mujoco" 2> /dev/null; then
  # installed once per machine: a later call on the same (warm) machine finds them in /tmp/site
  PYTHONPATH=/tmp/site python3 -c "import mujoco, brax, py_trees, tyro" 2> /dev/null \
    || python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl
  export PYTHONPATH=/tmp/site:$PWD
fi
export PYTHONPATH=${PYTHONPATH:-$PWD} PYTHONUNBUFFERED=1
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
nvidia-smi --query-gpu=name,memory.total --format=csv > "$OUT/gpu.txt" 2>&1 || echo cpu > "$OUT/gpu.txt"
