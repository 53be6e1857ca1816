"""Build Warp's CUDA kernel cache for the GPU host on this CPU machine, so that a GPU call need not spend its first
two minutes compiling (docs/runs/recipe_sweep/README.md, "The kernel cache").

    python docs/runs/recipe_sweep/aot_cache.py [--arch 90] [--out .gpujobs/warpcache.tgz]

It builds the env on the CPU (which loads every Warp module the env uses, mujoco_warp's per-model kernels included),
compiles each loaded module ahead of time for the GPU architecture (H100 and H200 are both sm_90), as cubin and as
PTX, and packs them with their metadata; batch.sh unpacks a carried .gpujobs/warpcache.tgz into WARP_CACHE_PATH.
"""

import argparse
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import warp as wp


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--arch", type=int, default=90, help="CUDA architecture (default: %(default)s, H100/H200)")
    p.add_argument("--out", type=Path, default=Path(".gpujobs/warpcache.tgz"), help="archive (default: %(default)s)")
    p.add_argument("--num-envs", type=int, default=4, help="envs of the CPU build (default: %(default)s)")
    args = p.parse_args(argv)
    if args.arch < 50:
        p.error(f"--arch {args.arch}: give a CUDA compute capability such as 90")
    return args


def loaded_modules() -> list:
    """Every Warp module that has been loaded on some device. Warp has no public list of them: mujoco_warp makes
    its kernels per model inside functions, so their modules are not Python modules one could name."""
    from warp._src.context import user_modules

    return [m for m in user_modules.values() if m.execs]


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    cache = Path(tempfile.mkdtemp(prefix="warpcache_"))
    wp.config.kernel_cache_dir = str(cache)
    wp.config.quiet = True
    import torch

    from hopnewton.env.config import EnvConfig
    from hopnewton.env.env import HopEnv

    t = time.time()
    env = HopEnv(EnvConfig(num_envs=args.num_envs, device="cpu"))
    env.get_observations()
    env.step(torch.zeros(args.num_envs, 4))
    modules = loaded_modules()
    print(f"CPU build: {time.time() - t:.0f} s, {len(modules)} Warp modules loaded", flush=True)
    t = time.time()
    for m in modules:
        for use_ptx in (False, True):  # which of the two the host loads depends on its driver
            wp.compile_aot_module(m, arch=args.arch, use_ptx=use_ptx)
    suffix = f".sm{args.arch}.cubin"
    files = [f for f in cache.rglob("*") if f.name.endswith((suffix, f".sm{args.arch}.ptx", ".meta"))]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with tarfile.open(args.out, "w:gz") as tar:
        for f in files:
            tar.add(f, arcname=str(f.relative_to(cache)))
    n = sum(f.name.endswith(suffix) for f in files)
    size = args.out.stat().st_size / 1e6
    print(f"sm_{args.arch}: {n} modules compiled in {time.time() - t:.0f} s -> {args.out} ({size:.1f} MB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
