"""The hopper asset: USD -> Newton builder, plus the rotor layout read from the same stage.

The USD file (``usd/hopper.usda``) is the single source for geometry and mass. This module
checks that the stage has what the simulator relies on, and that its physical values make sense
(finite rotor positions; positive finite masses, inertias, foot radius, rest length, leg stiffness
and compression limit; damping >= 0), and fails with one clear message (:class:`AssetError`)
naming the prim, the attribute and the value.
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
BODIES_PER_WORLD = 2  # body, foot (import order of usd/hopper.usda)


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
        _check_finite(path, str(child.GetPath()), "xformOp:translate", pos)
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
    _check_finite(path, LEG_JOINT_PATH, "physics:localPos0", local_pos0)
    asset = HopperAsset(
        path=path,
        rotor_pos_b=rotor_pos,
        rotor_spin=rotor_spin,
        body_mass_kg=_positive(path, BODY_PATH, "physics:mass", _attr(body, "physics:mass", path)),
        foot_mass_kg=_positive(path, FOOT_PATH, "physics:mass", _attr(foot, "physics:mass", path)),
        foot_radius_m=_positive(path, FOOT_COLLIDER_PATH, "radius", _attr(collider, "radius", path)),
        leg_rest_length_m=_positive(path, LEG_JOINT_PATH, "rest length -physics:localPos0[2]", -local_pos0[2]),
        leg_stiffness_n_m=_positive(path, LEG_JOINT_PATH, "mjc:stiffness", _attr(leg, "mjc:stiffness", path)),
        leg_damping_ns_m=_positive(
            path, LEG_JOINT_PATH, "newton:damping", _attr(leg, "newton:damping", path), allow_zero=True
        ),
        leg_max_compression_m=_positive(
            path, LEG_JOINT_PATH, "physics:upperLimit", _attr(leg, "physics:upperLimit", path)
        ),
        body_inertia_kgm2=np.array(_attr(body, "physics:diagonalInertia", path), dtype=np.float64),
    )
    _check_inertia(path, BODY_PATH, asset.body_inertia_kgm2)
    if foot.GetAttribute("physics:diagonalInertia").HasAuthoredValue():
        _check_inertia(path, FOOT_PATH, np.array(foot.GetAttribute("physics:diagonalInertia").Get(), np.float64))
    lower = leg.GetAttribute("physics:lowerLimit")
    if lower and lower.HasAuthoredValue():
        lo = float(lower.Get())
        if not (np.isfinite(lo) and 0.0 <= lo < asset.leg_max_compression_m):
            raise AssetError(
                f"{path}: {LEG_JOINT_PATH} physics:lowerLimit must be in [0, physics:upperLimit "
                f"{asset.leg_max_compression_m:g}), got {lo:g}"
            )
    if asset.leg_max_compression_m >= asset.leg_rest_length_m:
        raise AssetError(
            f"{path}: {LEG_JOINT_PATH} physics:upperLimit {asset.leg_max_compression_m:g} m must be below the leg's "
            f"rest length {asset.leg_rest_length_m:g} m"
        )
    return asset


def _check_finite(file: Path, prim: str, name: str, value: np.ndarray) -> None:
    if not np.all(np.isfinite(value)):
        text = "(" + ", ".join(f"{v:g}" for v in np.ravel(value)) + ")"
        raise AssetError(f"{file}: {prim} {name} must be finite, got {text}")


def _positive(file: Path, prim: str, name: str, value, allow_zero: bool = False) -> float:
    """``value`` as a float, or AssetError naming the prim, the attribute and the value if not finite and > 0."""
    value = float(value)
    ok = np.isfinite(value) and (value >= 0.0 if allow_zero else value > 0.0)
    if not ok:
        need = "a finite number >= 0" if allow_zero else "a positive finite number"
        raise AssetError(f"{file}: {prim} {name} must be {need}, got {value:g}")
    return value


def _check_inertia(file: Path, prim: str, diag: np.ndarray) -> None:
    """Principal moments positive, finite, and each at most the sum of the other two (a rigid body's inertia)."""
    text = "(" + ", ".join(f"{v:g}" for v in np.ravel(diag)) + ")"
    if diag.shape != (3,) or not np.all(np.isfinite(diag)) or not np.all(diag > 0.0):
        raise AssetError(f"{file}: {prim} physics:diagonalInertia must be 3 positive finite numbers, got {text}")
    if np.any(diag > diag.sum() - diag + 1e-12 * diag.sum()):
        raise AssetError(
            f"{file}: {prim} physics:diagonalInertia {text} violates the triangle inequality "
            "(each moment must be at most the sum of the other two)"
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
