#!/usr/bin/env bash
# On the offline CUDA host: gathers the parts of pack-site.sh carried so far into /root/gpusite and, once all
# PARTS are there, unpacks them into /tmp/site (put it on PYTHONPATH). Call it in each run that carries a part.
#
#   bash docs/runs/gpu_stage/install-site.sh DEST PARTS       e.g. ... .gpuwheels 4
set -euo pipefail
dest=$1 total=$2 store=/root/gpusite
mkdir -p "$store"
for p in "$dest"/s*/spart*; do [ -f "$p" ] && [ ! -f "$store/${p##*/}" ] && cp "$p" "$store/"; done
have=$(ls "$store"/spart* 2>/dev/null | wc -l)
if [ "$have" -lt "$total" ]; then echo "have $have of $total parts"; exit 0; fi
if [ ! -f /tmp/site/.installed ]; then
  mkdir -p /tmp/site
  # python's lzma, not an xz binary the host may lack
  cat "$store"/spart* | python3 -c "import sys, tarfile; tarfile.open(fileobj=sys.stdin.buffer, mode='r|xz').extractall('/tmp/site', filter='fully_trusted')"
  touch /tmp/site/.installed
fi
echo "installed: add /tmp/site to PYTHONPATH"
