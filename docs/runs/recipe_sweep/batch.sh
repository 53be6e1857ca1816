#!/usr/bin/env bash
# One GPU call of the hop_forward recipe sweep (docs/runs/recipe_sweep/README.md): candidate recipes side by side, each
# `python scripts/train.py --task hop_forward` in a copy of this tree whose tasks/hop_forward.py is the candidate's
# file (candidates/vK_hop_forward.py), started fresh or resumed from its last checkpoint in /tmp/runs (kept on a warm
# machine) or in .gpujobs/state.tgz (carried). Everything comes back in $OUT/state.tgz (and the kernel cache in
# $OUT/warpcache.tgz unless .gpujobs/warpcache.tgz was carried).
#
#   bash docs/runs/recipe_sweep/batch.sh CALL_BUDGET_S [DEVICE]        (VARIANTS="v1 v3" picks candidates)
set -uo pipefail
t0=$(date +%s)
budget=${1:-560} device=${2:-cuda:0}
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
export WARP_CACHE_PATH=/tmp/warpcache OMP_NUM_THREADS=${OMP_NUM_THREADS:-2}
if [ ! -d /tmp/warpcache ] && [ -f .gpujobs/warpcache.tgz ]; then mkdir -p /tmp/warpcache && tar -xzf .gpujobs/warpcache.tgz -C /tmp/warpcache; fi
if [ ! -d /tmp/runs ] && [ -f .gpujobs/state.tgz ]; then mkdir -p /tmp/runs && tar -xzf .gpujobs/state.tgz -C /tmp/runs; fi
mkdir -p /tmp/runs
variants=${VARIANTS:-"v1 v2 v3 v4"}; first=${variants%% *}
here=docs/runs/recipe_sweep
head=$(cat .gpujobs/commit 2>/dev/null || echo unknown)
for v in $variants; do
  rm -rf /tmp/tree_$v && mkdir -p /tmp/tree_$v
  tar -c --exclude=./.gpuwheels --exclude=./.gpujobs --exclude=./.venv --exclude=./logs --exclude=./out . | tar -x -C /tmp/tree_$v
  cp $here/candidates/${v}_hop_forward.py /tmp/tree_$v/tasks/hop_forward.py
done
# compile every kernel once (into WARP_CACHE_PATH) before the trainings start their clocks
(cd /tmp/tree_$first && PYTHONPATH=/tmp/site:$PWD python - "$device" <<'PY') > /tmp/runs/warmup.log 2>&1
import sys, time
t = time.time()
import torch
from hopnewton.env.config import EnvConfig
from hopnewton.env.env import HopEnv
env = HopEnv(EnvConfig(num_envs=64, device=sys.argv[1]))
env.get_observations(); env.step(torch.zeros(64, 4, device=env.device))
if "cuda" in sys.argv[1]: torch.cuda.synchronize()
print(f"warm-up {time.time() - t:.0f} s")
PY
tail -1 /tmp/runs/warmup.log
startup=${STARTUP_S:-35}; margin=${MARGIN_S:-40}
limit=$(( budget - ($(date +%s) - t0) - startup - margin ))
limit=${LIMIT_S:-$limit}; echo "training time limit ${limit} s"
for v in $variants; do
  last=$(python3 -c "import glob,re; c=glob.glob('/tmp/runs/$v/hop_forward/*/model_*.pt'); print(max(c, key=lambda p: int(re.findall(r'model_(\d+)', p)[0])) if c else '')")
  (cd /tmp/tree_$v && PYTHONPATH=/tmp/site:$PWD HOPNEWTON_COMMIT="$head+$here/candidates/${v}_hop_forward.py" \
    python scripts/train.py --task hop_forward --device "$device" --log-root /tmp/runs/$v --run-name $v \
    --time-limit-s "$limit" --no-final-eval ${EXTRA:-} ${last:+--resume $last}) >> /tmp/runs/$v.log 2>&1 &
done
wait
for v in $variants; do echo "== $v"; grep -v "^\s*$" /tmp/runs/$v.log | tail -2 | cut -c1-220; done
[ -f .gpujobs/warpcache.tgz ] || tar -czf "$OUT/warpcache.tgz" -C /tmp/warpcache .
# the last checkpoint of each run folder, and everything small
keep=$(cd /tmp/runs && python3 -c "
import glob, re
for d in sorted(glob.glob('*/hop_forward/*/')):
    c = glob.glob(d + 'model_*.pt')
    if c: print(max(c, key=lambda p: int(re.findall(r'model_(\\d+)', p)[0])))")
tar -cf /tmp/state.tar -C /tmp/runs --exclude='model_*.pt' . && tar -rf /tmp/state.tar -C /tmp/runs $keep && gzip -c /tmp/state.tar > "$OUT/state.tgz"
ls -la "$OUT"; echo "call $(( $(date +%s) - t0 )) s"
