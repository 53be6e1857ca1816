"""The rsl-rl side: training, the runner, resuming, checkpoints, run configs and the exported policy."""
