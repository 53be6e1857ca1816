"""A non-editable install works from any directory: the wheel carries the asset, the committed models and the floor
table, and not the studies."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from hopnewton import REPO_ROOT


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """The project's wheel installed (without its dependencies, which this venv has) into a fresh folder."""
    tmp = tmp_path_factory.mktemp("wheel")
    pip = [sys.executable, "-m", "pip", "-q", "--disable-pip-version-check"]
    subprocess.run([*pip, "wheel", str(REPO_ROOT), "--no-deps", "--no-build-isolation", "-w", str(tmp / "dist")],
                   check=True, capture_output=True)  # fmt: skip
    (wheel,) = (tmp / "dist").glob("hopnewton-*.whl")
    subprocess.run([*pip, "install", "--no-deps", "--target", str(tmp / "site"), str(wheel)], check=True)
    work = tmp / "elsewhere"
    work.mkdir()
    return tmp / "site", work


def _python(installed, code: str) -> dict:
    site, work = installed
    env = {"PYTHONPATH": str(site), "PATH": "/usr/bin:/bin", "OMP_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, "-c", code], cwd=work, env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_the_installed_package_finds_its_asset_models_and_writes_under_the_working_directory(installed):
    site, work = installed
    got = _python(
        installed,
        "import json, hopnewton, tasks\n"
        "from hopnewton.physics.asset import read_asset\n"
        "from hopnewton.apps.train import parse_args\n"
        "from hopnewton.rl.train_args import default_init\n"
        "a = read_asset(hopnewton.DEFAULT_ASSET)\n"
        "init = default_init(parse_args(['--task', 'hop_forward']), 'cpu')\n"
        "print(json.dumps({'pkg': hopnewton.__file__, 'asset': str(hopnewton.DEFAULT_ASSET), 'init': init,\n"
        "    'root': str(hopnewton.REPO_ROOT), 'checkout': hopnewton.IN_CHECKOUT, 'tasks': tasks.__file__,\n"
        "    'mass': a.body_mass_kg}))",
    )
    assert Path(got["pkg"]).is_relative_to(site) and Path(got["tasks"]).is_relative_to(site)
    assert not got["checkout"] and Path(got["root"]) == work
    assert Path(got["asset"]).is_relative_to(site) and not Path(got["asset"]).is_symlink()
    assert Path(got["asset"]).read_bytes() == (REPO_ROOT / "usd" / "hopper.usda").read_bytes()
    assert Path(got["init"]).is_relative_to(site) and Path(got["init"]).is_file()  # the CPU default's start


@pytest.mark.parametrize("recorded", ["usd/hopper.usda", "/another/clone/usd/hopper.usda"])
def test_a_clone_run_config_evaluates_with_the_installed_asset(installed, recorded):
    """A run trained in a clone recorded its asset relative to it (older runs: an absolute path of that clone)."""
    site, _ = installed
    got = _python(
        installed,
        "import json\n"
        "from hopnewton import MODELS_DIR\n"
        "from hopnewton.rl.run_config import run_env_config\n"
        "run = json.loads((MODELS_DIR / 'hop_in_place' / 'config.json').read_text())\n"
        f"run['env']['sim']['asset'] = {recorded!r}\n"
        "cfg = run_env_config('hop_in_place', run['env'])\n"
        "print(json.dumps({'asset': str(cfg.sim.asset)}))",
    )
    assert Path(got["asset"]).is_relative_to(site) and Path(got["asset"]).is_file()


def test_the_installed_package_reports_the_power_floor_and_leaves_the_studies_out(installed):
    """The floor table is the clone's docs/optimal_floor.json, copied (not linked) into the wheel, and evaluation's
    floor column reads it there; studies/ is not installed."""
    site, _ = installed
    got = _python(
        installed,
        "import json, hopnewton\n"
        "from hopnewton.eval.metrics import power_floor\n"
        "print(json.dumps({'table': str(hopnewton.FLOOR_TABLE), 'floor': power_floor(1.5, 0.4)}))",
    )
    table = Path(got["table"])
    assert table.is_relative_to(site) and table.is_file() and not table.is_symlink()
    assert table.read_bytes() == (REPO_ROOT / "docs" / "optimal_floor.json").read_bytes()
    cells = json.loads(table.read_text())["cells"]
    (headline,) = [c for c in cells if (c["vx_cmd_m_s"], c["z_m"]) == (1.5, 0.4)]
    assert headline["feasible"] and got["floor"] == headline["floor_w"]
    assert not (site / "studies").exists()
