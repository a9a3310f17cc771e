#!/usr/bin/env bash
# Everything that needs a GPU, in one short run (about 5 minutes on an H100): the CUDA tests, the
# batched task with 64 envs on physx_cuda, and the ops benchmark up to B = 256 (issue target: map
# update + planning <= 10 ms at B = 256). Output goes to ${OUT:-outputs/device}.
set -uo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-python}
OUT=${OUT:-outputs/device}
mkdir -p "$OUT"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee "$OUT/gpu.txt"
$PY -m pytest -q -rs tests/test_gpu_env.py tests/test_ops_*.py 2>&1 | tee "$OUT/pytest_cuda.txt"
$PY scripts/device_check.py --num-envs 64 --steps 20 2>&1 | tee "$OUT/device_check.txt"
$PY benchmarks/bench_ops.py --device cuda --batches 1,16,256 --repeats 7 2>&1 | tee "$OUT/bench_ops_cuda.txt"
