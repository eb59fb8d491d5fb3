#!/usr/bin/env bash
# What only a GPU can show, a few steps of each (README, "What only a GPU can show"):
#   1. bf16-mixed on CUDA (trainer=gpu), 2. the compiled kernels under CUDA (speed.compile=true vs false),
#   3. ddp_gpu over every visible device, 4. the SLURM launcher (hydra/launcher=slurm) composed, and checked by
#   `sbatch --test-only` where sbatch exists (nothing is submitted).
# Usage: scripts/gpu_smoke.sh [WORK_DIR]   (default: a fresh folder under /tmp; run from anywhere)
# Prints one line of figures per check; fails at the first check that fails, and at once without a CUDA GPU.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PY="${PYTHON:-$ROOT/.venv/bin/python}"
STEPS="${SMOKE_STEPS:-8}"
cd "$ROOT"

gpus="$("$PY" -c 'import torch; print(torch.cuda.device_count() if torch.cuda.is_available() else 0)')"
if [ "$gpus" -lt 1 ]; then
    echo "error: no CUDA GPU visible (torch.cuda.is_available() is False); scripts/gpu_smoke.sh checks the GPU-only" \
         "paths and needs one" >&2
    exit 1
fi
WORK="${1:-$(mktemp -d /tmp/arma-gpu-smoke.XXXXXX)}"
mkdir -p "$WORK"
"$PY" -c 'import torch; print(f"gpu: {torch.cuda.device_count()} x {torch.cuda.get_device_name(0)}, torch {torch.__version__}, CUDA {torch.version.cuda}")'
echo "work dir: $WORK"

"$PY" prepare.py data=sumo_tiny "paths.data_dir=$WORK/data" "hydra.run.dir=$WORK/prepare" > "$WORK/prepare.log" 2>&1 \
    || { echo "error: prepare.py data=sumo_tiny failed (see $WORK/prepare.log)" >&2; exit 1; }

# train NAME OVERRIDES...: a few steps of the tiny experiment on the GPU; prints its figures from metrics.json.
train() {
    local name="$1"; shift
    local run="$WORK/$name"
    if ! "$PY" train.py experiment=tiny "paths.data_dir=$WORK/data" "hydra.run.dir=$run" "trainer.max_steps=$STEPS" \
            "trainer.limit_train_batches=$STEPS" trainer.limit_val_batches=2 "callbacks.rich_progress_bar=null" \
            "$@" > "$run.log" 2>&1; then
        echo "error: $name failed (see $run.log)" >&2; tail -5 "$run.log" >&2; exit 1
    fi
    "$PY" - "$name" "$run" "$run.log" <<'EOF'
import json, sys
name, run, log = sys.argv[1:]
m = json.load(open(f"{run}/metrics.json"))
fit = m["fit"]
compiled = "compiled rotary kernels active" in open(log).read()
print(f"{name}: world_size {m.get('world_size')}, {m.get('global_step')} steps in {fit['train/epoch_seconds']:.2f} s "
      f"({fit['train/agent_frames_per_s']:.0f} agent-frames/s), train loss {fit['train/loss']:.3f}, "
      f"val loss {fit['val/loss']:.3f}, compiled kernels {'on' if compiled else 'off'}")
EOF
}

train bf16_eager trainer=gpu trainer.precision=bf16-mixed speed.compile=false
train bf16_compiled trainer=gpu trainer.precision=bf16-mixed speed.compile=true
grep -q "compiled rotary kernels active" "$WORK/bf16_compiled.log" \
    || { echo "error: speed.compile=true fell back to the eager kernels under CUDA (see $WORK/bf16_compiled.log)" >&2; exit 1; }
train "ddp_gpu_x$gpus" trainer=ddp_gpu speed.compile=false

nodes=2
launcher="$("$PY" - "$ROOT" "$nodes" 2> "$WORK/slurm.log" <<'EOF'
import sys
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
root, nodes = sys.argv[1], int(sys.argv[2])
with initialize_config_dir(config_dir=f"{root}/conf", version_base="1.3"):
    cfg = compose("train", overrides=["hydra/launcher=slurm", "trainer=ddp_gpu", f"trainer.num_nodes={nodes}"],
                  return_hydra_config=True)
keys = ("nodes", "tasks_per_node", "gpus_per_node", "cpus_per_task", "mem_gb", "timeout_min")
values = {k: OmegaConf.select(cfg, f"hydra.launcher.{k}") for k in keys}
assert cfg.hydra.launcher._target_.endswith("SlurmLauncher"), cfg.hydra.launcher._target_
assert values["nodes"] == nodes and cfg.trainer.strategy == "ddp", (values, cfg.trainer.strategy)
print(" ".join(str(values[k]) for k in keys))
EOF
)" || { echo "error: hydra/launcher=slurm does not compose (see $WORK/slurm.log)" >&2; exit 1; }
read -r nodes tasks per_node cpus mem minutes <<< "$launcher"
echo "slurm launcher: composes (nodes $nodes; per node $tasks tasks, $per_node GPUs, ${mem} GB; $cpus CPUs per task;" \
     "$minutes min)"
if command -v sbatch > /dev/null; then
    sbatch --test-only --nodes="$nodes" --ntasks-per-node="$tasks" --gpus-per-node="$per_node" \
        --cpus-per-task="$cpus" --mem="${mem}G" --time="$minutes" --wrap=true \
        || { echo "error: sbatch --test-only refused the launcher's resources" >&2; exit 1; }
else
    echo "slurm launcher: no sbatch on this machine, not tested against a scheduler"
fi
echo "gpu smoke done: $WORK"
