#!/usr/bin/env bash
# Everything that needs a GPU, in one run under 10 minutes (about 8 for the check, 2 for the CUDA tests):
# the staged smoke test scripts/device_check.py (preflight, two envs, depth against the CPU reference, step /
# partial reset / render / reconfigure, 64 envs and the B = 256 ops benchmark), then the CUDA tests. It uses
# the Python it is given (PY, default `python`) with the torch already installed there and never reinstalls
# torch. Output goes to ${OUT:-outputs/device}. Extra arguments go to device_check.py (e.g. --physx-zip
# linux-so.zip on a machine without internet).
set -uo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-python}
OUT=${OUT:-outputs/device}
mkdir -p "$OUT"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee "$OUT/gpu.txt"
if ! "$PY" -c "import gleam_ms.tasks" 2>/dev/null; then
    # The package only: its dependencies (torch above all) stay as they are.
    "$PY" -m pip install --no-deps --no-build-isolation -e . >"$OUT/pip.txt" 2>&1 || {
        echo "device_check.sh: could not install gleam_ms with --no-deps (see $OUT/pip.txt)" >&2; exit 1; }
fi
"$PY" scripts/device_check.py "$@" 2>&1 | tee "$OUT/device_check.txt"
rc=${PIPESTATUS[0]}
if [ "$rc" -ne 0 ]; then
    echo "device_check.sh: stopped at stage $rc (see $OUT/device_check.txt)" >&2
    exit "$rc"
fi
timeout 110 "$PY" -m pytest -q -rs tests/test_gpu_env.py tests/test_ops_*.py -k "cuda or gpu_env" 2>&1 | tee "$OUT/pytest_cuda.txt"
exit "${PIPESTATUS[0]}"
