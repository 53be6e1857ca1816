#!/usr/bin/env bash
# One GPU call of `python scripts/reproduce.py` on the device host (packages in /tmp/site), from the tree's root:
#
#   bash docs/runs/gpu_stage/reproduce_call.sh CALL_BUDGET_S [bench] [fuzz]
#
# The first call starts the run in /tmp/rep, a later one on the same machine continues it (--continue); a fresh
# machine restores it from a carried .gpujobs/rep.tgz. Every training gets the time guard that keeps the call
# inside CALL_BUDGET_S (a stopped training continues from its last checkpoint in the next call), and the whole run
# is stopped at the budget all the same, so the state always comes back: $OUT/rep.tgz (unpack it into out/ here
# and finish with `scripts/reproduce.py --report-only --update-repo --out out/rep`), the kernel cache in
# $OUT/warpcache.tgz. `bench` then runs scripts/benchmark.py (the PERFORMANCE.md command, $OUT/bench.tgz), `fuzz`
# scripts/fuzz.py at 1e8 env-steps ($OUT/fuzz.json). Write `git rev-parse --short HEAD > .gpujobs/commit` before
# the first call: the host's copy has no .git. REPRO_ARGS adds reproduce.py options (a CPU smoke test: --quick).
set -uo pipefail
t0=$(date +%s)
budget=$1
shift
OUT=${OUT:-/tmp/out}
mkdir -p "$OUT" /tmp/repstate
export PYTHONPATH=/tmp/site:$PWD WARP_CACHE_PATH=/tmp/warpcache PYTHONUNBUFFERED=1
[ -f .gpujobs/commit ] && [ ! -f /tmp/repstate/commit ] && cp .gpujobs/commit /tmp/repstate/commit
export HOPNEWTON_COMMIT=$(cat /tmp/repstate/commit 2>/dev/null || echo unknown)
if [ ! -d /tmp/warpcache ] && [ -f .gpujobs/warpcache.tgz ]; then
  mkdir -p /tmp/warpcache && tar -xzf .gpujobs/warpcache.tgz -C /tmp/warpcache
fi
if [ ! -d /tmp/rep ] && [ -f .gpujobs/rep.tgz ]; then mkdir -p /tmp/rep && tar -xzf .gpujobs/rep.tgz -C /tmp/rep; fi
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader || true
left() { echo $((budget - ($(date +%s) - t0))); }
pack() {
  # everything small of the run and the last checkpoint of each training
  (cd /tmp/rep && find . -name 'model_*.pt' | python3 -c "
import re, sys, collections
best = collections.defaultdict(lambda: (-1, ''))
for p in sys.stdin.read().split():
    d, n = p.rsplit('/', 1)[0], int(re.findall(r'model_(\d+)', p)[0])
    best[d] = max(best[d], (n, p))
print('\n'.join(p for _, p in best.values()))" > /tmp/repstate/keep)
  tar -czf "$OUT/rep.tgz" -C /tmp/rep --exclude='model_*.pt' --exclude=trajectory.npz --exclude='events.out.tfevents*' \
    --exclude=reproduce.tar.gz .
  tar -czf "$OUT/rep_ckpt.tgz" -C /tmp/rep -T /tmp/repstate/keep
  tar -czf "$OUT/warpcache.tgz" -C /tmp/warpcache .
}
stage=$(cat /tmp/repstate/stage 2>/dev/null || echo train)
if [ "$stage" = train ]; then
  cont=()
  [ -d /tmp/rep/tasks ] && cont=(--continue)
  # the guard: the call's budget less the start-up, the evaluations after a training, packing and a margin
  guard=$(($(left) - ${EVAL_S:-120} - ${MARGIN_S:-40}))
  echo "reproduce ${cont[*]} with --time-limit-s $guard"
  timeout -k 10 $(($(left) - 25)) python scripts/reproduce.py --out /tmp/rep "${cont[@]}" --time-limit-s "$guard" ${REPRO_ARGS:-}
  rc=$?
  echo "reproduce rc $rc"
  [ "$rc" = 0 ] && echo done > /tmp/repstate/stage
  for f in /tmp/rep/tasks/*/status.json; do python3 -c "
import json, sys; s = json.load(open(sys.argv[1]))
print(s['task'], s['stage'], s.get('iterations'), s.get('train_s'), {k: v['rc'] for k, v in s['evaluations'].items()})" "$f"; done
fi
pack
for job in "$@"; do
  case $job in
    bench)
      timeout $(($(left) - 15)) python scripts/benchmark.py --device cuda:0 --num-envs 1024 4096 16384 65536 \
        --steps 30 --repeats 3 --out /tmp/bench --overwrite > "$OUT/bench.log" 2>&1
      echo "benchmark rc $?"; tail -30 "$OUT/bench.log"
      tar -czf "$OUT/bench.tgz" -C /tmp/bench . ;;
    fuzz)
      timeout $(($(left) - 15)) python scripts/fuzz.py --device cuda:0 --num-envs 65536 --steps 1526 \
        --json "$OUT/fuzz.json" --overwrite > "$OUT/fuzz.log" 2>&1
      echo "fuzz rc $?"; tail -30 "$OUT/fuzz.log" ;;
  esac
done
ls -la "$OUT"
echo "call $(($(date +%s) - t0)) s"
