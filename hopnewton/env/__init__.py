"""The MDP and its rsl-rl VecEnv: the torch-free env config, observations, rewards, curriculum, the step's
kernels and the env."""
