#!/usr/bin/env bash
# Every GPU step of a session in one call, on a machine prepared as ../shared/GPU.md describes (wheels
# staged into /tmp/site, /tmp/wh/env.sh written). Logs and result lines go to $OUT (or ./gpu-out).
#
#   bash benchmarks/gpu_session.sh [tests|bench|settings|envbench|levers|learner|ttq|theta|theta_eval|physio|
#                                   physio_theta|physio_ablation|shape|walkrun|library|startup|all]
#   (default: all = tests + bench)
#
# One mode per device call (each stays under the 10-minute limit of a call): tests (CUDA kernel tests), bench
# (β → capsules, retarget FK, raw physics with the nv_humanoid anchor), settings (tracking cost vs speed of
# physics settings at 8192 worlds), envbench (full env step vs raw, PPO samples/s), ttq (time-to-quality of
# the population from scratch, resumes across calls), levers (physics settings side by side at 8192 envs: env
# step, raw physics, contacts, per-kernel breakdown, the nv_humanoid anchor; plus an earlier commit's env step
# when its export is carried in .whl/before), learner (PPO samples/s per learner setting at 8192 envs, and the
# earlier commit's), theta (θ-conditioned training from the shipped policy,
# the policy returned in $OUT), theta_eval (that policy on 50 unseen random bodies; needs theta first),
# physio (the population from scratch with the shipped physiology, docs/PHYSIOLOGY.md; resumes across calls;
# the stripped policy and the metrics come back), physio_theta (the θ-conditioned population warm-started
# from physio's policy), physio_ablation (ABLATION="control.strength=similar" ... from scratch, TAG names it),
# shape (the shape physiology on the supported range from scratch; resumes across calls; a policy every 200
# iterations comes back), walkrun (one policy for the motion library [walk, run], warm-started from the shipped walk with the full
# PPO step; resumes across calls; the stripped policy comes back), library (env step at 8192 envs with
# motion libraries of 1, 2 and 10 clips, and the learner's CUDA tests).
#
# Staging: each device call carries one wheel part plus the project's tree (64 MiB in all); after
# ../shared/tools/gpu-wheels.sh, `python benchmarks/wheel_parts.py` moves and cuts files so every part fits
# beside the tree (the shipped policies make it ~9 MB) and prints the order to stage them in.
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
site_path=${PYTHONPATH:-}
export PYTHONPATH=$PWD:$site_path
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee "$out/gpu.txt"
python -m shapeverse_warp info > "$out/info.txt" 2>&1

if [[ $what == tests || $what == all ]]; then
  timeout 420 python -m pytest -q -p no:cacheprovider -p no:hydra_pytest -k cuda \
    tests/test_math.py tests/test_pd.py tests/test_body_kernel.py tests/test_retarget.py tests/test_sim_state.py \
    tests/test_toy_env.py tests/test_imitation_kernels.py tests/test_gravity_compensation.py \
    tests/test_motion_library.py tests/test_warmup.py > "$out/pytest_cuda.txt" 2>&1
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

before_tree() {
  # An earlier commit exported to .whl/before (git archive <commit> shapeverse_warp kernels benchmarks conf ...),
  # carried in this call; BEFORE_COMMIT names it in the records; BEFORE=0 skips it.
  [[ ${BEFORE:-1} == 1 && -d .whl/before/shapeverse_warp ]] || return 1
  ln -sfn ../kernels .whl/before/shapeverse_warp/kernels
}
if [[ $what == levers ]]; then
  if before_tree; then
    (cd .whl/before && PYTHONPATH=$PWD:$site_path timeout 150 python benchmarks/env_throughput.py --device cuda:0 \
      --envs 8192 --populations presets --no-save) 2>&1 | sed "s/^{/{\"commit\": \"${BEFORE_COMMIT:-before}\", /" \
      > "$out/env_before.txt"
  fi
  # shellcheck disable=SC2086
  timeout 420 python benchmarks/env_throughput.py --device cuda:0 --envs 8192 --populations presets --anchor --profile \
    --variants ${LEVERS:-all_pairs default all_pairs_sized limbs_large iter5 sparse substeps2} > "$out/levers.txt" 2>&1
  if [[ ${SCALE:-1} == 1 ]]; then
    timeout 120 python benchmarks/env_throughput.py --device cuda:0 --envs 4096 16384 --populations presets \
      --variants default > "$out/levers_scale.txt" 2>&1
  fi
  grep -h '^{' "$out/env_before.txt" "$out/levers.txt" "$out/levers_scale.txt" 2>/dev/null | python benchmarks/summarize.py
fi
if [[ $what == learner ]]; then
  timeout 120 python -m pytest -q -p no:cacheprovider -p no:hydra_pytest -k cuda tests/test_learner_levers.py \
    > "$out/pytest_learner.txt" 2>&1
  tail -1 "$out/pytest_learner.txt"
  if before_tree; then
    # The earlier commit's benchmark uses PPOConfig's defaults and every self-collision pair: so does the row
    # compared with it.
    (cd .whl/before && PYTHONPATH=$PWD:$site_path timeout 100 python benchmarks/train_throughput.py \
      --envs 8192 --iterations 5) 2>&1 | sed "s/^{/{\"commit\": \"${BEFORE_COMMIT:-before}\", /" \
      > "$out/train_before.txt"
    timeout 100 python benchmarks/train_throughput.py --envs 8192 --iterations 5 --variants baseline \
      --ppo-base defaults --sim self_collision_pairs=all > "$out/train_all_pairs.txt" 2>&1
  fi
  # shellcheck disable=SC2086
  timeout 300 python benchmarks/train_throughput.py --envs 8192 --iterations 5 \
    --variants ${LEARNER:-baseline fused tf32 graph all all_minibatch2} > "$out/learner.txt" 2>&1
  grep -h '^{' "$out/train_before.txt" "$out/train_all_pairs.txt" "$out/learner.txt" 2>/dev/null \
    | python benchmarks/summarize.py
fi
if [[ $what == ttq ]]; then
  # Time-to-quality of the main job (population, from scratch on CUDA): evaluated every 60 s of training over
  # 3 start phases per body, until all five walk; ~8 minutes. Call again to resume (same run directory).
  # TTQ_ARGS: extra overrides of the run (e.g. the learner settings measured by `learner`).
  # shellcheck disable=SC2086
  timeout ${TTQ_TIMEOUT:-570} python benchmarks/time_to_quality.py --run-dir /tmp/ttq --mark-s ${TTQ_MARK:-60} \
    --max-wall-s ${TTQ_WALL:-420} --until ${TTQ_UNTIL:-walk} --tag ${TTQ_TAG:-population} +experiment=population \
    train.device=cuda:0 ${TTQ_ARGS:-} > "$out/ttq.txt" 2>&1
  grep -h '^{' "$out/ttq.txt" | cut -c1-400
  tail -2 "$out/ttq.txt"
fi
if [[ $what == theta ]]; then
  # The θ-conditioned population (theta_population: presets + 3000 random bodies, θ sampled and observed),
  # warm-started from the shipped policy; evaluated every 120 s; the stripped policy comes back in $out.
  timeout 570 python benchmarks/time_to_quality.py --run-dir /tmp/theta --mark-s 120 --max-wall-s 400 --until never \
    --tag theta_population --export /tmp/theta/walk_theta.pt +experiment=theta_population train.device=cuda:0 \
    > "$out/theta.txt" 2>&1
  cp /tmp/theta/walk_theta.pt "$out/" 2>/dev/null
  grep -h '^{' "$out/theta.txt" | cut -c1-400
  tail -2 "$out/theta.txt"
fi
if [[ $what == theta_eval ]]; then
  # The θ-conditioned policy on 50 random bodies it never saw (seed 1) and the presets, 9 start phases each.
  timeout 400 python evaluate.py +experiment=theta_population train.device=cuda:0 checkpoint=/tmp/theta/walk_theta.pt \
    export.random_bodies=50 export.start_phases=8 export.seconds=10 export.usd=false export.preview=false \
    hydra.run.dir=/tmp/theta_eval > "$out/theta_eval.txt" 2>&1
  cp /tmp/theta_eval/evaluation.json "$out/theta_eval.json" 2>/dev/null
  tail -2 "$out/theta_eval.txt" | cut -c1-600
fi
if [[ $what == physio ]]; then
  # PHYSIO_WALL seconds of training in this call (per call; the first call on a fresh machine also compiles,
  # ~130-190 s; keep start-up + PHYSIO_WALL + the marks' evaluations inside the device call's own limit).
  timeout 585 python benchmarks/time_to_quality.py --run-dir /tmp/physio --mark-s ${PHYSIO_MARK:-120} \
    --max-wall-s ${PHYSIO_WALL:-300} --until never --tag physiology --export /tmp/physio/walk_physiology.pt \
    +experiment=population train.device=cuda:0 train.init=scratch > "$out/physio.txt" 2>&1
  cp /tmp/physio/walk_physiology.pt "$out/" 2>/dev/null
  cp /tmp/physio/metrics.csv "$out/physio_metrics.csv" 2>/dev/null
  grep -h '^{' "$out/physio.txt" | cut -c1-600
  tail -2 "$out/physio.txt"
fi
if [[ $what == physio_theta ]]; then
  timeout 585 python benchmarks/time_to_quality.py --run-dir /tmp/physio_theta --mark-s 150 \
    --max-wall-s ${THETA_WALL:-420} --until never --tag physiology_theta --export /tmp/physio_theta/walk_theta.pt \
    +experiment=theta_population train.device=cuda:0 train.init=/tmp/physio/walk_physiology.pt \
    > "$out/physio_theta.txt" 2>&1
  cp /tmp/physio_theta/walk_theta.pt "$out/walk_physiology_theta.pt" 2>/dev/null
  grep -h '^{' "$out/physio_theta.txt" | cut -c1-600
  tail -2 "$out/physio_theta.txt"
fi
if [[ $what == physio_ablation ]]; then
  # shellcheck disable=SC2086
  timeout 585 python benchmarks/time_to_quality.py --run-dir "/tmp/ablation_${TAG:-ablation}" --mark-s 120 \
    --max-wall-s ${ABLATION_WALL:-420} --until never --tag "${TAG:-ablation}" \
    --export "/tmp/ablation_${TAG:-ablation}/policy.pt" +experiment=population train.device=cuda:0 \
    train.init=scratch ${ABLATION:-} > "$out/ablation_${TAG:-ablation}.txt" 2>&1
  cp "/tmp/ablation_${TAG:-ablation}/policy.pt" "$out/ablation_${TAG:-ablation}.pt" 2>/dev/null
  grep -h '^{' "$out/ablation_${TAG:-ablation}.txt" | cut -c1-600
  tail -2 "$out/ablation_${TAG:-ablation}.txt"
fi
if [[ $what == shape ]]; then
  # The shape physiology (the default) on the supported range (conf/experiment/range.yaml); SHAPE_INIT (scratch,
  # or e.g. pretrained:walk_population with SHAPE_ARGS='train.kl_bounded=false' for the full PPO step); SHAPE_WALL
  # seconds of training per call (resumes across calls, same run directory); a policy every 200 iterations (to
  # follow the gait directions on the CPU afterwards, benchmarks/direction_history.py) comes back in tars of
  # at most 4 (a file of $OUT is at most 16 MiB). SHAPE_TAG names an ablation: its own run directory, with
  # SHAPE_ARGS switching one part off (docs/TRAINING.md, Shape ablation). SHAPE_PHYSIOLOGY: the physiology
  # group (default shape; stride: the stride pace, docs/PHYSIOLOGY.md §9).
  tag=${SHAPE_TAG:-range}
  dir=/tmp/shape_$tag
  # shellcheck disable=SC2086
  timeout 585 python benchmarks/time_to_quality.py --run-dir $dir --mark-s ${SHAPE_MARK:-150} \
    --max-wall-s ${SHAPE_WALL:-330} --until never --tag shape_$tag --snapshot-every 200 \
    --export $dir/walk_shape.pt +experiment=range physiology=${SHAPE_PHYSIOLOGY:-shape} train.device=cuda:0 \
    train.init=${SHAPE_INIT:-scratch} ${SHAPE_ARGS:-} > "$out/shape_$tag.txt" 2>&1
  cp $dir/walk_shape.pt "$out/shape_$tag.pt" 2>/dev/null
  cp $dir/metrics.csv "$out/shape_${tag}_metrics.csv" 2>/dev/null
  mkdir -p $dir/sent
  mapfile -t snaps < <(cd $dir/snapshots 2>/dev/null && ls it_*.pt)
  for ((i = 0; i < ${#snaps[@]}; i += 4)); do
    (cd $dir/snapshots && tar -cf "$out/shape_${tag}_snapshots_$(date +%H%M%S)_$((i / 4)).tar" "${snaps[@]:i:4}" \
      && mv "${snaps[@]:i:4}" ../sent/)
  done
  grep -h '^{' "$out/shape_$tag.txt" | cut -c1-700
  tail -2 "$out/shape_$tag.txt"
fi
if [[ $what == walkrun ]]; then
  # WALKRUN_WALL seconds of training in this call (the first call on a fresh machine also compiles).
  # WALKRUN_INIT=scratch trains from scratch (the warm start keeps the walk's small action noise: measured,
  # the run is then never found); its run directory is /tmp/walkrun_scratch.
  init=${WALKRUN_INIT:-pretrained:walk_population}
  dir=/tmp/walkrun; [[ $init == scratch ]] && dir=/tmp/walkrun_scratch
  # WALKRUN_INIT=pretrained:walk_run continues the shipped walk_run (run directory /tmp/walkrun_more);
  # WALKRUN_PHASES/WALKRUN_SECONDS size the evaluation at each mark, WALKRUN_UNTIL=never trains the whole wall.
  [[ $init == pretrained:walk_run ]] && dir=/tmp/walkrun_more
  timeout 585 python benchmarks/time_to_quality.py --run-dir $dir --mark-s ${WALKRUN_MARK:-120} \
    --max-wall-s ${WALKRUN_WALL:-330} --until ${WALKRUN_UNTIL:-walk} --tag "walk_run_${init%%:*}" \
    --start-phases ${WALKRUN_PHASES:-2} --seconds ${WALKRUN_SECONDS:-5} --export $dir/walk_run.pt \
    +experiment=population 'motion.clips=[walk,run]' train.device=cuda:0 train.init=$init \
    train.kl_bounded=false > "$out/walkrun.txt" 2>&1
  cp $dir/walk_run.pt "$out/" 2>/dev/null
  cp $dir/metrics.csv "$out/walkrun_metrics.csv" 2>/dev/null
  grep -h '^{' "$out/walkrun.txt" | cut -c1-900
  tail -2 "$out/walkrun.txt"
fi
if [[ $what == library ]]; then
  timeout 200 python -m pytest -q -p no:cacheprovider -p no:hydra_pytest -k cuda tests/test_learner_levers.py \
    tests/test_motion_library.py tests/test_imitation_kernels.py > "$out/pytest_library.txt" 2>&1
  tail -3 "$out/pytest_library.txt"
  timeout 300 python benchmarks/env_throughput.py --device cuda:0 --envs 8192 --populations presets \
    --clips 1 2 10 1 > "$out/library.txt" 2>&1
  grep -h '^{' "$out/library.txt" | cut -c1-300
fi
if [[ $what == startup ]]; then
  # Launch -> first iteration of the main job, each output line stamped with seconds since launch: first on
  # this machine's kernel cache as it is (a fresh machine: empty), then again (warm). Warp's module load lines
  # ("Module ... took N ms (compiled|cached)") say where the compile time goes. STARTUP_WORKERS sets
  # sim.compile_workers (default: the setting's default, os.cpu_count(); 1: no parallel compile);
  # STARTUP_FRESH_CACHE=1 gives the cold pass an empty kernel cache of its own (a second cold row on a machine
  # that already compiled: e.g. STARTUP_WORKERS=1 STARTUP_FRESH_CACHE=1 after the default pass).
  # STARTUP_COLD_START=1 adds benchmarks/cold_start.py on cuda:0 with 1 worker and the default.
  # One row per pass ({"benchmark": "startup", ...}) goes to benchmarks/results/<date>-cuda0.jsonl.
  workers=${STARTUP_WORKERS:-}
  workers_arg=()
  [[ -n $workers ]] && workers_arg=("sim.compile_workers=$workers")
  cache_env=()
  if [[ ${STARTUP_FRESH_CACHE:-0} == 1 ]]; then
    fresh_cache=$(mktemp -d /tmp/warp-cache-XXXX)
    cache_env=("WARP_CACHE_PATH=$fresh_cache")
  fi
  stamp='import datetime, json, os, re, subprocess, sys, time
t0, rest, built = float(sys.argv[1]), b"", None
while chunk := sys.stdin.buffer.raw.read(65536):
    *lines, rest = re.split(rb"[\r\n]", rest + chunk)
    for line in lines:
        text = line.decode(errors="replace")
        if built is None and "start-up:" in text:
            built = time.time() - t0
        print("%7.2f %s" % (time.time() - t0, text), flush=True)
total = time.time() - t0
commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
row = {"benchmark": "startup", "device": "cuda:0", "pass": sys.argv[2], "compile_workers": sys.argv[3] or "default",
       "cpus": os.cpu_count(), "command": "train.py +experiment=population train.max_iterations=1 "
       "train.evaluate_at_end=false", "launch_to_env_built_s": None if built is None else round(built, 1),
       "launch_to_exit_s": round(total, 1), "commit": os.environ.get("SHAPEVERSE_COMMIT") or commit or "unknown",
       "date": datetime.date.today().isoformat()}
print(json.dumps(row), flush=True)
os.makedirs("benchmarks/results", exist_ok=True)
with open("benchmarks/results/%s-cuda0.jsonl" % row["date"], "a") as f:
    f.write(json.dumps(row) + "\n")'
  for pass in cold warm; do
    python -c "import time; t = time.time(); import torch, warp, newton, mujoco_warp, shapeverse_warp.env.factory; \
print('{\"startup_imports_s\": %.2f, \"pass\": \"$pass\"}' % (time.time() - t))" 2>&1 | tail -1
    t0=$(python -c "import time; print(time.time())")
    env "${cache_env[@]}" timeout 280 python -u train.py +experiment=population train.device=cuda:0 \
      train.max_iterations=1 train.evaluate_at_end=false "${workers_arg[@]}" hydra.run.dir=/tmp/startup_$pass \
      2>&1 | python -c "$stamp" "$t0" "$pass" "$workers" > "$out/startup_$pass${workers:+_w$workers}.txt"
    tail -1 "$out/startup_$pass${workers:+_w$workers}.txt"
    grep -m4 "start-up:\|took\|Iteration\|iteration" "$out/startup_$pass${workers:+_w$workers}.txt" | cut -c1-160
    rm -rf /tmp/startup_$pass
  done
  if [[ ${STARTUP_COLD_START:-0} == 1 ]]; then
    timeout 250 python benchmarks/cold_start.py --device cuda:0 --workers 1 | cut -c1-400
    timeout 150 python benchmarks/cold_start.py --device cuda:0 | cut -c1-400
  fi
fi
# Only the result files this call wrote (a call brings back at most 8 files).
find benchmarks/results -name '*.jsonl' -newer "$out/gpu.txt" -exec cp {} "$out/" \; 2>/dev/null
exit 0
