"""Write record.json and progress.csv of a training call that was killed before it wrote them, from its log.

The call's progress lines hold each iteration's metrics and the ETA; the elapsed time at iteration k (of this call)
is ETA * k / (total - k), known to +-3 s (the ETA's 0.1 min) * k / (total - k). Only the iterations up to the last
checkpoint are part of the training. Usage: python reconstruct.py LOG RUN_DIR COMMAND COMMIT DEVICE_NAME FINISHED
"""

import csv
import json
import re
import sys
from pathlib import Path

log, run_dir, command, commit, device_name, finished = sys.argv[1:7]
run_dir = Path(run_dir)
cfg = json.loads((run_dir / "config.json").read_text())
total = cfg["max_iterations"]
samples = cfg["env"]["num_envs"] * cfg["ppo"]["num_steps_per_env"]
last = max(int(p.stem.split("_")[1]) for p in run_dir.glob("model_*.pt")) + 1  # iterations the checkpoint holds
pat = re.compile(
    r"^it\s+(\d+)/(\d+) \|.*\| reward\s+(\S+) \| power (\S+) W \| vx err (\S+) m/s \| apex err (\S+) m \| "
    r"contact (\S+) \| v_x,cmd <= (\S+) \| ETA (\S+) min"
)


def num(s):
    return None if s == "-" else float(s)


rows = []
for line in Path(log).read_text().splitlines():
    m = pat.match(line)
    if not m or int(m[1]) > last:
        continue
    k = int(m[1])
    wall = float(m[9]) * 60 * k / (total - k)
    rows.append(
        {"iteration": k, "wall_s": round(wall, 1), "env_steps": k * samples, "mean_reward": num(m[3]),
         "power_w": num(m[4]), "vx_error": num(m[5]), "apex_error": num(m[6]), "contact_fraction": num(m[7]),
         "fell": None, "vx_cmd_max": num(m[8])}
    )  # fmt: skip
assert [r["iteration"] for r in rows] == list(range(1, last + 1)), "missing progress lines"
with (run_dir / "progress.csv").open("w", newline="") as f:
    w = csv.DictWriter(f, fieldnames=list(rows[0]))
    w.writeheader()
    w.writerows(rows)
record = {
    "command": command, "task": cfg["task"], "seed": cfg["ppo"]["seed"], "commit": commit,
    "device": cfg["env"]["device"], "device_name": device_name, "num_envs": cfg["env"]["num_envs"],
    "max_iterations": total, "start_iteration": 0,
    "iterations": last, "stopped_by_time_limit": False, "killed": True, "env_steps": last * samples,
    "wall_clock_s": rows[-1]["wall_s"], "finished": finished,
    "reconstructed": f"written afterwards from the call's log ({Path(log).name}): the call was killed by its timeout "
    f"before it wrote record.json and progress.csv; wall-clock from the ETA of the progress lines (+-4 s); the "
    f"iterations after the last checkpoint (model_{last - 1}.pt) are not part of the training",
}  # fmt: skip
(run_dir / "record.json").write_text(json.dumps(record, indent=2))
print(f"{run_dir}: {last} iterations, {rows[-1]['wall_s']} s")
