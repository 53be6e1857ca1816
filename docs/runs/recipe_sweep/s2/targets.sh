#!/usr/bin/env bash
# The targets for one policy, on the CPU (16 envs x 10 s each, randomization off unless named):
#   bash docs/runs/recipe_sweep/s2/targets.sh CHECKPOINT OUT_DIR [what...]
# what: headline grid step mass0.9 mass1.1 rest0 rest0.3 random (default: all). Each evaluation's metrics.json
# and log go to OUT_DIR/<what>/; the one-line summaries to OUT_DIR/summary.txt.
set -uo pipefail
ckpt=$1 out=$2
shift 2
what=${*:-headline grid step mass0.9 mass1.1 rest0 rest0.3 random}
mkdir -p "$out"
for w in $what; do
  case $w in
    headline) a="--vx 1.5 --z 0.4 --num-envs 16" ;;
    grid) a="--grid --trials 8" ;;
    step) a="--step 0.5 1.5 --z 0.4 --num-envs 16" ;;
    mass0.9) a="--vx 1.5 --z 0.4 --num-envs 16 --mass-scale 0.9" ;;
    mass1.1) a="--vx 1.5 --z 0.4 --num-envs 16 --mass-scale 1.1" ;;
    rest0) a="--vx 1.5 --z 0.4 --num-envs 16 --restitution 0" ;;
    rest0.3) a="--vx 1.5 --z 0.4 --num-envs 16 --restitution 0.3" ;;
    random) a="--vx 1.5 --z 0.4 --num-envs 16 --randomize" ;;
    *) echo "error: unknown target '$w'" >&2; exit 2 ;;
  esac
  cmd="python scripts/evaluate.py --checkpoint $ckpt $a --duration 10 --no-progress --overwrite --out $out/$w"
  [ "$w" = grid ] || [ "$w" = step ] || cmd="$cmd --no-figures"
  echo "\$ $cmd" > "$out/$w.log"
  $cmd >> "$out/$w.log" 2>&1
  rm -f "$out/$w/trajectory.npz"  # the recorded arrays (tens of MB); metrics.json and the figures stay
  { echo "== $w: $cmd"; grep "^\[hopnewton\]" "$out/$w.log" | grep -v wrote; } >> "$out/summary.txt"
done
