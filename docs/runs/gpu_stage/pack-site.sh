#!/usr/bin/env bash
# Packs the GPU host's Python packages as one unpacked site folder in xz parts small enough to travel beside the
# tree (148 MB against 216 MB of wheels: 4 parts of 36 MiB instead of 7 of 34 MiB). Run from the repo root after
# ../shared/gpu/pack-wheels.sh has filled DEST (default .gpuwheels) with its wheel parts, the command lines' parser
# among them (pack-wheels.sh's list lacks it: ../shared/gpu/pack-wheels.sh .gpuwheels tyro==1.0.17
# docstring-parser==0.18.0 typeguard==4.7.0, pure-Python wheels; typing-extensions is on the host with torch):
#
#   bash docs/runs/gpu_stage/pack-site.sh [DEST] [PART_SIZE]     (MiB, or split's SIZE with its unit: 33024K)
#
# The wheels are unzipped (what `pip install --target` does for these, which have no .data folders), their test
# suites, examples and MuJoCo's experimental studio dropped (nothing at run time imports them), the folder packed
# with xz -9 and split into DEST/s0, DEST/s1, ... On the host, install-site.sh unpacks the parts into /tmp/site.
set -euo pipefail
dest=${1:-.gpuwheels} size=${2:-36}
[[ $size =~ ^[0-9]+$ ]] && size=${size}M
work=$(mktemp -d)
mkdir -p "$work/whl" "$work/site"
cat "$dest"/p*/part* | tar -x -C "$work/whl"
for w in "$work"/whl/*.whl; do (cd "$work/site" && unzip -q -o "$w"); done
if ls -d "$work"/site/*.data >/dev/null 2>&1; then echo "a wheel has a .data folder: use pip install --target" >&2; exit 1; fi
rm -rf "$work"/site/{mujoco/experimental,warp/tests,warp/examples,newton/tests,mujoco_warp/test_data}
rm -rf "$dest"/s[0-9]*
tar -C "$work/site" -c . | xz -T2 -9 > "$work/site.tar.xz"
split -b "$size" -d -a 1 "$work/site.tar.xz" "$dest/spart"
n=0
for p in "$dest"/spart*; do mkdir -p "$dest/s$n"; mv "$p" "$dest/s$n/"; n=$((n + 1)); done
rm -rf "$work"
echo "packed $n parts under $dest:"; du -sh "$dest"/s[0-9]*
