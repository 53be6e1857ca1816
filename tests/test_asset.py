"""The committed asset is what usd/author_hopper.py writes, and bad assets fail with a clear error."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from hopnewton import DEFAULT_ASSET
from hopnewton.physics.asset import AssetError, read_asset

AUTHOR = Path(__file__).resolve().parent.parent / "usd" / "author_hopper.py"


def _author_module():
    spec = importlib.util.spec_from_file_location("author_hopper", AUTHOR)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_committed_asset_matches_script(tmp_path):
    out = tmp_path / "hopper.usda"
    _author_module().author(out)
    assert out.read_text() == DEFAULT_ASSET.read_text(), "usd/hopper.usda is stale: run python usd/author_hopper.py"


def test_asset_contents():
    asset = read_asset(DEFAULT_ASSET)
    assert asset.total_mass_kg == pytest.approx(0.099, abs=1e-6)
    assert asset.leg_rest_length_m == pytest.approx(0.12, abs=1e-6)
    assert asset.leg_stiffness_n_m == pytest.approx(75.0)
    assert asset.leg_damping_ns_m == pytest.approx(0.05)
    # X configuration at the Crazyflie 2.1 arm length, spins alternating around the frame.
    np.testing.assert_allclose(np.linalg.norm(asset.rotor_pos_b[:, :2], axis=1), 0.046, rtol=1e-6)
    np.testing.assert_allclose(np.abs(asset.rotor_pos_b[:, 0]), np.abs(asset.rotor_pos_b[:, 1]), rtol=1e-6)
    assert asset.rotor_spin.tolist() == [-1, 1, -1, 1]
    # Inertia: box core plus point-mass motors (derivation in usd/author_hopper.py).
    ixx, iyy, izz = _author_module().body_inertia()
    np.testing.assert_allclose(asset.body_inertia_kgm2, [ixx, iyy, izz], rtol=1e-6)


def test_missing_file_names_path(tmp_path):
    with pytest.raises(AssetError, match="not found"):
        read_asset(tmp_path / "nope.usda")


def test_unparsable_file(tmp_path):
    bad = tmp_path / "bad.usda"
    bad.write_text('#usda 1.0\ndef Xform "World" {{{ garbage\n')
    with pytest.raises(AssetError, match="cannot parse"):
        read_asset(bad)


def test_missing_rotor_attribute_is_named(tmp_path):
    text = DEFAULT_ASSET.read_text().replace("custom int hopnewton:spinDirection = 1\n", "", 1)
    bad = tmp_path / "no_spin.usda"
    bad.write_text(text)
    with pytest.raises(AssetError, match="rotor_1.*hopnewton:spinDirection"):
        read_asset(bad)


def test_missing_leg_is_named(tmp_path):
    text = DEFAULT_ASSET.read_text().replace('def PhysicsPrismaticJoint "leg_joint"', 'def Xform "not_a_leg"')
    bad = tmp_path / "no_leg.usda"
    bad.write_text(text)
    with pytest.raises(AssetError, match="missing prim /World/Hopper/leg_joint"):
        read_asset(bad)


def test_newtons_gravity_is_the_one_hopnewton_uses():
    """Rewards, controllers and analytic references take gravity from hopnewton.G; the simulated one comes from
    the asset's physics scene. They must be the same number."""
    from hopnewton import G
    from hopnewton.physics.asset import build_model

    gravity = build_model(read_asset(DEFAULT_ASSET), 2, "cpu").gravity.numpy().reshape(-1, 3)  # one row per world
    np.testing.assert_allclose(gravity, np.tile([0.0, 0.0, -G], (len(gravity), 1)), rtol=1e-6, atol=1e-6)
