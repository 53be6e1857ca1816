"""The hopper asset: USD -> Newton builder, plus the rotor layout read from the same stage.

The USD file (``usd/hopper.usda``) is the single source for geometry and mass. This module
checks that the stage has what the simulator relies on and fails with one clear message
(:class:`AssetError`) naming what is missing.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

HOPPER_PATH = "/World/Hopper"
BODY_PATH = f"{HOPPER_PATH}/body"
FOOT_PATH = f"{HOPPER_PATH}/foot"
LEG_JOINT_PATH = f"{HOPPER_PATH}/leg_joint"
FOOT_COLLIDER_PATH = f"{FOOT_PATH}/foot_collider"
NUM_ROTORS = 4


class AssetError(ValueError):
    """The hopper USD file is missing, unreadable, or lacks a prim or attribute the simulator needs."""


@dataclass(frozen=True)
class HopperAsset:
    """What the simulator reads from the USD stage, besides what Newton's importer loads.

    Attributes:
        path: the USD file.
        rotor_pos_b: (4, 3) rotor hub positions in the body frame [m], row = thrust column.
        rotor_spin: (4,) +1 if the propeller turns counter-clockwise seen from above (angular
            velocity along +z_body), -1 if clockwise. The reaction torque on the body is
            ``-spin * K_m * omega^2`` about z_body.
        body_mass_kg, foot_mass_kg: authored masses.
        foot_radius_m: radius of the foot sphere.
        leg_rest_length_m: body origin to foot centre at zero compression.
        leg_stiffness_n_m, leg_damping_ns_m: the passive leg spring and damper.
        leg_max_compression_m: the compression limit.
        body_inertia_kgm2: (3,) diagonal body inertia.
    """

    path: Path
    rotor_pos_b: np.ndarray
    rotor_spin: np.ndarray
    body_mass_kg: float
    foot_mass_kg: float
    foot_radius_m: float
    leg_rest_length_m: float
    leg_stiffness_n_m: float
    leg_damping_ns_m: float
    leg_max_compression_m: float
    body_inertia_kgm2: np.ndarray

    @property
    def total_mass_kg(self) -> float:
        return self.body_mass_kg + self.foot_mass_kg


def _open_stage(path: Path):
    from pxr import Usd

    if not path.is_file():
        raise AssetError(f"hopper USD not found: {path}")
    try:
        stage = Usd.Stage.Open(str(path))
    except Exception as exc:  # pxr raises Tf.ErrorException with a multi-line message
        first = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
        raise AssetError(f"cannot parse hopper USD {path}: {first}") from None
    if stage is None:
        raise AssetError(f"cannot open hopper USD {path}")
    return stage


def _prim(stage, path: str, file: Path):
    prim = stage.GetPrimAtPath(path)
    if not prim or not prim.IsValid():
        raise AssetError(f"{file}: missing prim {path}")
    return prim


def _attr(prim, name: str, file: Path):
    attr = prim.GetAttribute(name)
    if not attr or not attr.HasAuthoredValue():
        raise AssetError(f"{file}: prim {prim.GetPath()} lacks attribute '{name}'")
    return attr.Get()


def read_asset(path: str | Path) -> HopperAsset:
    """Read and check the hopper stage; raises :class:`AssetError` with a one-line reason."""
    from pxr import Gf, UsdGeom

    path = Path(path)
    stage = _open_stage(path)
    body = _prim(stage, BODY_PATH, path)
    foot = _prim(stage, FOOT_PATH, path)
    leg = _prim(stage, LEG_JOINT_PATH, path)
    collider = _prim(stage, FOOT_COLLIDER_PATH, path)

    rotors: dict[int, tuple[np.ndarray, int]] = {}
    for child in body.GetChildren():
        if not child.GetAttribute("hopnewton:rotorIndex"):
            continue
        index = int(_attr(child, "hopnewton:rotorIndex", path))
        spin = int(_attr(child, "hopnewton:spinDirection", path))
        if spin not in (-1, 1):
            raise AssetError(f"{path}: {child.GetPath()} hopnewton:spinDirection must be +1 or -1, got {spin}")
        local = UsdGeom.Xformable(child).GetLocalTransformation()
        pos = np.array(Gf.Vec3d(local.ExtractTranslation()), dtype=np.float64)
        rotors[index] = (pos, spin)
    if sorted(rotors) != list(range(NUM_ROTORS)):
        raise AssetError(
            f"{path}: expected rotors with hopnewton:rotorIndex 0..{NUM_ROTORS - 1} under {BODY_PATH}, "
            f"found {sorted(rotors)}"
        )
    rotor_pos = np.stack([rotors[i][0] for i in range(NUM_ROTORS)])
    rotor_spin = np.array([rotors[i][1] for i in range(NUM_ROTORS)], dtype=np.int32)
    if rotor_spin.sum() != 0:
        raise AssetError(f"{path}: rotor spins {rotor_spin.tolist()} do not cancel (need two of each sign)")

    local_pos0 = np.array(_attr(leg, "physics:localPos0", path), dtype=np.float64)
    return HopperAsset(
        path=path,
        rotor_pos_b=rotor_pos,
        rotor_spin=rotor_spin,
        body_mass_kg=float(_attr(body, "physics:mass", path)),
        foot_mass_kg=float(_attr(foot, "physics:mass", path)),
        foot_radius_m=float(_attr(collider, "radius", path)),
        leg_rest_length_m=float(-local_pos0[2]),
        leg_stiffness_n_m=float(_attr(leg, "mjc:stiffness", path)),
        leg_damping_ns_m=float(_attr(leg, "newton:damping", path)),
        leg_max_compression_m=float(_attr(leg, "physics:upperLimit", path)),
        body_inertia_kgm2=np.array(_attr(body, "physics:diagonalInertia", path), dtype=np.float64),
    )


def build_model(asset: HopperAsset, num_envs: int, device: str, requires_grad: bool = False):
    """Import the asset with Newton, replicate it into ``num_envs`` worlds on a shared ground plane.

    Returns the finalized ``newton.Model``. Each world holds two bodies (body, foot) and one
    articulation: joint_q per world is ``[x, y, z, qx, qy, qz, qw, leg_q]``, joint_qd is
    ``[v_x, v_y, v_z, w_x, w_y, w_z, leg_qd]``.
    """
    import newton

    if num_envs <= 0:
        raise ValueError(f"num_envs must be positive, got {num_envs}")
    hopper = newton.ModelBuilder()
    newton.solvers.SolverMuJoCo.register_custom_attributes(hopper)
    try:
        hopper.add_usd(str(asset.path))
    except Exception as exc:
        raise AssetError(f"Newton could not import {asset.path}: {exc}") from None
    if hopper.body_count != 2 or hopper.joint_count != 2:
        raise AssetError(
            f"{asset.path}: expected 2 bodies and 2 joints (free root + leg), got {hopper.body_count} and "
            f"{hopper.joint_count}"
        )
    scene = newton.ModelBuilder()
    newton.solvers.SolverMuJoCo.register_custom_attributes(scene)
    scene.replicate(hopper, copy_count=num_envs)
    scene.add_ground_plane()
    return scene.finalize(device=device, requires_grad=requires_grad)
