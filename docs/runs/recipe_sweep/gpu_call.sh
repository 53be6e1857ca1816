#!/usr/bin/env bash
# One GPU call of a recipe sweep (scripts/sweep.py), run on the device host from the tree's root once the wheels are
# installed into /tmp/site:
#
#   bash docs/runs/recipe_sweep/gpu_call.sh SPEC CALL_BUDGET_S [scripts/sweep.py options...]
#
# Trains every candidate of SPEC side by side on cuda:0 until CALL_BUDGET_S (from this script's start) less a
# margin, each continuing its run from /tmp/sweep (a warm machine) or from a carried .gpujobs/state.tgz; with EVAL=1
# it then evaluates and ranks them there too. Everything small and each run's last checkpoint come back in
# $OUT/state.tgz (unpack it into the sweep's folder here; KEEP_CKPTS=K keeps each run folder's last K checkpoints,
# 1 by default), the kernel cache in $OUT/warpcache.tgz.
# Write `git rev-parse --short HEAD > .gpujobs/commit` before the call: the host's copy has no .git.
set -uo pipefail
t0=$(date +%s)
spec=$1 budget=$2
shift 2
OUT=${OUT:-/tmp/out}
mkdir -p "$OUT" /tmp/sweep
export PYTHONPATH=/tmp/site:$PWD WARP_CACHE_PATH=/tmp/warpcache
# the commit of the first call that carried .gpujobs/commit holds for the later calls on this machine
[ -f .gpujobs/commit ] && cp .gpujobs/commit /tmp/sweep/.commit
export HOPNEWTON_COMMIT=$(cat /tmp/sweep/.commit 2>/dev/null || echo unknown)
if [ ! -d /tmp/warpcache ] && [ -f .gpujobs/warpcache.tgz ]; then
  mkdir -p /tmp/warpcache && tar -xzf .gpujobs/warpcache.tgz -C /tmp/warpcache
fi
if [ ! -f /tmp/sweep/.restored ] && [ -f .gpujobs/state.tgz ]; then tar -xzf .gpujobs/state.tgz -C /tmp/sweep; fi
touch /tmp/sweep/.restored
device=${DEVICE:-cuda:0}
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader || true
# compile every kernel once (into WARP_CACHE_PATH) before the trainings start their clocks
python - "$device" <<'PY'
import sys, time
t = time.time()
import torch
from hopnewton.env.config import EnvConfig
from hopnewton.env.env import HopEnv
env = HopEnv(EnvConfig(num_envs=64, device=sys.argv[1]))
env.get_observations(); env.step(torch.zeros(64, 4, device=env.device)); torch.cuda.synchronize() if "cuda" in sys.argv[1] else None
print(f"warm-up {time.time() - t:.0f} s", flush=True)
PY
startup=${STARTUP_S:-40} margin=${MARGIN_S:-45}
evals=0
[ "${EVAL:-0}" = 1 ] && evals=${EVAL_S:-60}
limit=$((budget - ($(date +%s) - t0) - startup - margin - evals))
echo "training time limit ${limit} s"
python scripts/sweep.py "$spec" --out /tmp/sweep --device "$device" --parallel 8 --threads 2 --time-limit-s "$limit" \
  --no-eval "$@"
for f in /tmp/sweep/*/train.log; do echo "== $f"; grep -v "^\s*$" "$f" | grep -v "^Module\|^Warp" | tail -2 | cut -c1-230; done
if [ "$evals" -gt 0 ]; then
  python scripts/sweep.py "$spec" --out /tmp/sweep --device "$device" --parallel 8 --threads 2 --no-train "$@"
fi
tar -czf "$OUT/warpcache.tgz" -C /tmp/warpcache .
# the last KEEP_CKPTS (default 1) checkpoints of each run folder, and everything small
keep=$(cd /tmp/sweep && python3 -c "
import glob, re, sys
for d in sorted(glob.glob('*/*/*/')):
    c = sorted(glob.glob(d + 'model_*.pt'), key=lambda p: int(re.findall(r'model_(\\d+)', p)[0]))
    print('\\n'.join(c[-int(sys.argv[1]):]))" "${KEEP_CKPTS:-1}" | grep .)
tar -cf /tmp/state.tar -C /tmp/sweep --exclude='model_*.pt' --exclude=trees --exclude='trajectory.npz' . \
  && tar -rf /tmp/state.tar -C /tmp/sweep $keep && gzip -c /tmp/state.tar > "$OUT/state.tgz"
ls -la "$OUT"
echo "call $(($(date +%s) - t0)) s"
