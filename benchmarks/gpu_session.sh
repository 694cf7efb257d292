#!/usr/bin/env bash
# Every GPU step of a session in one call, on a machine prepared as ../shared/GPU.md describes (wheels
# staged into /tmp/site, /tmp/wh/env.sh written). Logs and result lines go to $OUT (or ./gpu-out).
#
#   bash benchmarks/gpu_session.sh [tests|bench|settings|envbench|train|eval|all]   (default: all = tests + bench)
#
# One mode per device call (each stays under the 10-minute limit of a call): tests (CUDA kernel tests), bench
# (β → capsules, retarget FK, raw physics with the nv_humanoid anchor), settings (tracking cost vs speed of
# physics settings at 8192 worlds), envbench (full env step vs raw, PPO samples/s), train (time-to-quality,
# resumes across calls), eval (success and MPJPE per body of the latest time-to-quality checkpoint).
#
# Notes for that machine: it has no package index, and an editable install through its own setuptools does
# not map kernels/ onto shapeverse_warp.kernels, so the script puts the source tree on PYTHONPATH with a
# symlink instead. hydra 1.3 needs antlr4-python3-runtime 4.9.3, which PyPI has only as an sdist, so the
# binary-only staging brings 4.13: build one here (`pip wheel --no-deps antlr4-python3-runtime==4.9.3
# -w .whl/antlr`) and carry ".whl/antlr" in this call; the script installs it into /tmp/site. hydra's pytest
# plugin is disabled for the tests either way.
set -u
cd "$(dirname "$0")/.."
out=${OUT:-gpu-out}
mkdir -p "$out"
what=${1:-all}
# shellcheck disable=SC1091
source /tmp/wh/env.sh
ln -sfn ../kernels shapeverse_warp/kernels
if compgen -G ".whl/antlr/antlr4_python3_runtime-4.9.3*.whl" > /dev/null; then
  pip install -q --no-deps --upgrade --target /tmp/site .whl/antlr/antlr4_python3_runtime-4.9.3*.whl
fi
export PYTHONPATH=$PWD:${PYTHONPATH:-}
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee "$out/gpu.txt"
python -m shapeverse_warp info > "$out/info.txt" 2>&1

if [[ $what == tests || $what == all ]]; then
  timeout 420 python -m pytest -q -p no:cacheprovider -p no:hydra_pytest -k cuda \
    tests/test_math.py tests/test_pd.py tests/test_body_kernel.py tests/test_retarget.py tests/test_sim_state.py \
    tests/test_toy_env.py tests/test_imitation_kernels.py tests/test_gravity_compensation.py > "$out/pytest_cuda.txt" 2>&1
  tail -3 "$out/pytest_cuda.txt"
fi

if [[ $what == bench || $what == all ]]; then
  timeout 120 python benchmarks/body_batch.py > "$out/body_batch.txt" 2>&1
  timeout 120 python benchmarks/retarget_fk.py > "$out/retarget_fk.txt" 2>&1
  timeout 300 python benchmarks/sim_throughput.py --device cuda:0 > "$out/sim_throughput.txt" 2>&1
  grep -h '^{' "$out"/*.txt | cut -c1-200
fi

if [[ $what == settings ]]; then
  timeout 540 python benchmarks/physics_settings.py --device cuda:0 --envs 8192 \
    --settings substeps4 substeps2 substeps2_no_self_collision > "$out/physics_settings.txt" 2>&1
  grep -h '^{' "$out/physics_settings.txt" | cut -c1-300
fi

if [[ $what == envbench ]]; then
  timeout 300 python benchmarks/env_throughput.py --device cuda:0 > "$out/env_throughput.txt" 2>&1
  timeout 240 python benchmarks/train_throughput.py --envs 4096 8192 --iterations 5 > "$out/train_throughput.txt" 2>&1
  grep -h '^{' "$out/env_throughput.txt" "$out/train_throughput.txt" | cut -c1-200
fi

if [[ $what == train ]]; then
  # Time-to-quality: ~9 minutes of training per call; call again to resume in the same directory.
  run=/tmp/ttq
  resume=false
  [[ -f $run/checkpoints/latest ]] && resume=true
  timeout 560 python train.py +experiment=population train.device=cuda:0 train.progress_bar=false \
    train.evaluate_at_end=false train.resume=$resume hydra.run.dir=$run > "$out/train.txt" 2>&1
  cp $run/metrics.csv "$out/" 2>/dev/null
  tail -2 "$out/train.txt"
fi
if [[ $what == eval ]]; then
  # Success and MPJPE per body over 10-s deterministic rollouts of the latest time-to-quality checkpoint.
  timeout 500 python evaluate.py +experiment=population train.device=cuda:0 checkpoint=/tmp/ttq/checkpoints \
    export.seconds=10 hydra.run.dir=/tmp/ttq/eval > "$out/eval.txt" 2>&1
  cp /tmp/ttq/eval/report.md /tmp/ttq/eval/metrics.json "$out/" 2>/dev/null
  tail -2 "$out/eval.txt"
fi
cp benchmarks/results/*.jsonl "$out/" 2>/dev/null
exit 0
