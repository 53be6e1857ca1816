"""The paper's engine on the same model: MuJoCo C through ``mujoco.rollout``, one core and all cores."""

from __future__ import annotations

import statistics
import time
import traceback

from hopnewton.tools.benchmark.measure import _error_text


def measure_mujoco_c(
    snapshot: dict, physics_dt_s: float, substeps: int, steps: int, repeats: int, batch: int, threads: list[int]
) -> list[dict]:
    """MuJoCo C env-steps/s through ``mujoco.rollout`` with 1 and with all threads."""
    import mujoco
    import numpy as np
    from mujoco import rollout

    mj = snapshot["model"]
    mj.opt.timestep = physics_dt_s
    k = snapshot["states"].shape[0]
    idx = np.arange(batch) % k
    init = snapshot["states"][idx]
    control = snapshot["xfrc"][idx][:, None, :]  # (batch, 1, nbody*6): the same wrench every step
    spec = int(mujoco.mjtState.mjSTATE_XFRC_APPLIED)
    nstep = steps * substeps
    nstate = init.shape[1]
    out = np.empty((batch, nstep, nstate))
    rows = []
    for nthread in threads:
        label = "1 core" if nthread == 1 else f"{nthread} threads (all cores)"
        try:
            datas = [mujoco.MjData(mj) for _ in range(nthread)]
            rollout.rollout(mj, datas, init, control, control_spec=spec, nstep=substeps)  # warm-up
            seconds = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                rollout.rollout(mj, datas, init, control, control_spec=spec, nstep=nstep, state=out)
                seconds.append(time.perf_counter() - t0)
            rate = statistics.median(batch * steps / t for t in seconds)
            finite = bool(np.isfinite(out[:, -1]).all())
            rows.append(
                {
                    "threads": nthread,
                    "label": label,
                    "batch": batch,
                    "steps": steps,
                    "env_steps_per_s": rate,
                    "substeps_per_s": rate * substeps,
                    "seconds": seconds,
                    "finite": finite,
                    "error": None,
                }
            )
        except Exception as exc:  # noqa: BLE001 - a failed row is recorded, the run goes on
            traceback.print_exc()
            rows.append({"threads": nthread, "label": label, "env_steps_per_s": None, "error": _error_text(exc)})
        r = rows[-1]
        msg = r["error"] or f"{r['env_steps_per_s']:.4g} env-steps/s"
        print(f"[bench] MuJoCo C {label}: {msg}", flush=True)
    return rows
