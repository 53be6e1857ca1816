"""Author ``usd/hopper.usda``: the monopedal hopping quadcopter as UsdPhysics text USD.

Run ``python usd/author_hopper.py`` to rewrite the asset; ``tests/test_asset.py`` regenerates it
and compares it with the committed file, so the script and the file never drift apart.

Units: metres, kilograms, seconds. Z up. The body frame is x forward, y left, z up.

Geometry and mass split (the paper gives only the total mass, 0.099 kg, Table I)
-------------------------------------------------------------------------------
Crazyflie 2.1: 92 mm motor-to-motor diagonal, so each rotor sits ARM_M = 0.046 m from the centre,
at 45 degrees between the body axes (X configuration); 45 mm propellers (radius 0.0225 m).

body (0.089 kg) = core 0.077 kg + 4 motors x 0.003 kg
    core: the frame, PCB, 250 mAh battery and the leg base, taken as a solid box
          CORE_SIZE_M = (0.050, 0.050, 0.030) centred at the body origin;
    motors: 8520 motor + propeller as point masses at the rotor positions (+-a, +-a, 0),
          a = ARM_M / sqrt(2) = 0.03253 m.
    I_xx = I_yy = m_c (b^2 + c^2) / 12 + 4 m_r a^2   (motors at z = 0 add only their in-plane arm)
              = 0.077 (0.05^2 + 0.03^2) / 12 + 4 * 0.003 * 0.03253^2 = 2.182e-5 + 1.270e-5
              = 3.451e-5 kg m^2
    I_zz      = m_c (a_c^2 + b^2) / 12 + 4 m_r (2 a^2)
              = 0.077 (0.05^2 + 0.05^2) / 12 + 4 * 0.003 * 2 * 0.03253^2 = 3.208e-5 + 2.539e-5
              = 5.748e-5 kg m^2
    The body COM is at the body origin by symmetry.
foot (0.010 kg): the sliding lower leg and the rubber foot, taken as a solid sphere of
    FOOT_RADIUS_M = 0.010 m at the leg's end: I = 2/5 m r^2 = 4.0e-7 kg m^2.

Leg: a prismatic joint along body z from the body origin to the foot centre. Its coordinate q is
the compression in metres (q = 0 at the rest length L0 = 0.12 m, q > 0 shortens the leg), limited
to [0, LEG_MAX_COMPRESSION_M]; a passive spring k = 75 N/m with rest at q = 0 and a viscous
damper b = 0.05 N s/m (Table I). The leg length from COM to foot contact point is
L0 - q + FOOT_RADIUS_M... measured to the foot centre it is L0 - q.

Rotors: one Xform per rotor under the body, ``rotor_<i>``, placed at the rotor hub, with
``hopnewton:rotorIndex`` (int, the thrust column it takes) and ``hopnewton:spinDirection`` (+1: the
propeller turns counter-clockwise seen from above, its angular velocity along +z_body; -1:
clockwise). The simulator reads these; nothing in Python repeats them. Crazyflie order:
M1 front-right CW, M2 back-right CCW, M3 back-left CW, M4 front-left CCW.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

from pxr import Gf, Sdf, Usd, UsdGeom, UsdPhysics, UsdShade

ARM_M = 0.046
ROTOR_HUB_Z_M = 0.0
PROP_RADIUS_M = 0.0225
CORE_SIZE_M = (0.050, 0.050, 0.030)
CORE_MASS_KG = 0.077
MOTOR_MASS_KG = 0.003
FOOT_MASS_KG = 0.010
FOOT_RADIUS_M = 0.010
LEG_REST_LENGTH_M = 0.12
LEG_MAX_COMPRESSION_M = 0.10
LEG_STIFFNESS_N_M = 75.0
LEG_DAMPING_NS_M = 0.05
LEG_LIMIT_STIFFNESS = 1.0e4
LEG_LIMIT_DAMPING = 10.0
# MuJoCo contact and limit softness (solref = time constant [s], damping ratio). The default 0.02 s
# lets the 10 g foot sink ~1.5 cm under the leg force. The contact's 4 ms (four physics steps at 1 kHz)
# keeps it at 2-5 mm and, unlike 2 ms, never gives energy back: at 2 ms a damping ratio of 0.2-0.33
# bounced a passive drop above its starting energy, at 4 ms no ratio from 0.2 to 1 does (docs/MODEL.md
# §4). Damping ratio 1: a plastic (non-bouncing) foot impact; the env randomizes it per env.
CONTACT_SOLREF = (0.004, 1.0)
# The leg's end stops keep the stiffest softness MuJoCo allows at 1 kHz (2 ms, two steps); their damping
# ratio stays 1, where 2 ms loses energy.
LIMIT_SOLREF = (0.002, 1.0)
FRICTION = 0.8
RESTITUTION = 0.0
INITIAL_HEIGHT_M = 0.4

# (name, x sign, y sign, spin): Crazyflie M1..M4
ROTORS = (
    ("rotor_0", +1, -1, -1),  # M1 front-right, CW
    ("rotor_1", -1, -1, +1),  # M2 back-right, CCW
    ("rotor_2", -1, +1, -1),  # M3 back-left, CW
    ("rotor_3", +1, +1, +1),  # M4 front-left, CCW
)

HOPPER_PATH = "/World/Hopper"


def body_inertia() -> tuple[float, float, float]:
    """Diagonal inertia of the body [kg m^2] from the box core plus point-mass motors (see module doc)."""
    a = ARM_M / math.sqrt(2.0)
    bx, by, bz = CORE_SIZE_M
    ixx = CORE_MASS_KG * (by**2 + bz**2) / 12.0 + 4.0 * MOTOR_MASS_KG * (a**2 + ROTOR_HUB_Z_M**2)
    iyy = CORE_MASS_KG * (bx**2 + bz**2) / 12.0 + 4.0 * MOTOR_MASS_KG * (a**2 + ROTOR_HUB_Z_M**2)
    izz = CORE_MASS_KG * (bx**2 + by**2) / 12.0 + 4.0 * MOTOR_MASS_KG * 2.0 * a**2
    return ixx, iyy, izz


def _set_mass(prim: Usd.Prim, mass: float, inertia: tuple[float, float, float]) -> None:
    api = UsdPhysics.MassAPI.Apply(prim)
    api.CreateMassAttr(mass)
    api.CreateDiagonalInertiaAttr(Gf.Vec3f(*inertia))
    api.CreateCenterOfMassAttr(Gf.Vec3f(0.0, 0.0, 0.0))
    api.CreatePrincipalAxesAttr(Gf.Quatf(1.0, 0.0, 0.0, 0.0))


def _make_collider(prim: Usd.Prim) -> None:
    UsdPhysics.CollisionAPI.Apply(prim)
    prim.CreateAttribute("mjc:solref", Sdf.ValueTypeNames.Double2).Set(Gf.Vec2d(*CONTACT_SOLREF))
    # Higher priority than the ground plane: MuJoCo then uses this geom's solref for the contact.
    prim.CreateAttribute("mjc:priority", Sdf.ValueTypeNames.Int).Set(1)


def author(path: Path) -> None:
    """Write the hopper stage to ``path`` (.usda)."""
    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    UsdPhysics.SetStageKilogramsPerUnit(stage, 1.0)
    world = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(world.GetPrim())
    stage.SetMetadata("comment", "Generated by usd/author_hopper.py; do not edit by hand.")

    scene = UsdPhysics.Scene.Define(stage, "/World/PhysicsScene")
    scene.CreateGravityDirectionAttr(Gf.Vec3f(0.0, 0.0, -1.0))
    scene.CreateGravityMagnitudeAttr(9.81)

    material = UsdShade.Material.Define(stage, "/World/Looks/FootRubber")
    mat_api = UsdPhysics.MaterialAPI.Apply(material.GetPrim())
    mat_api.CreateStaticFrictionAttr(FRICTION)
    mat_api.CreateDynamicFrictionAttr(FRICTION)
    mat_api.CreateRestitutionAttr(RESTITUTION)

    UsdGeom.Xform.Define(stage, HOPPER_PATH)
    UsdPhysics.ArticulationRootAPI.Apply(stage.GetPrimAtPath(HOPPER_PATH))

    # Body: rigid body with the mass properties derived above.
    body = UsdGeom.Xform.Define(stage, f"{HOPPER_PATH}/body")
    body.AddTranslateOp().Set(Gf.Vec3d(0.0, 0.0, INITIAL_HEIGHT_M))
    UsdPhysics.RigidBodyAPI.Apply(body.GetPrim())
    _set_mass(body.GetPrim(), CORE_MASS_KG + 4 * MOTOR_MASS_KG, body_inertia())

    frame = UsdGeom.Cube.Define(stage, f"{HOPPER_PATH}/body/frame_collider")
    frame.CreateSizeAttr(1.0)
    frame.AddScaleOp().Set(Gf.Vec3f(*CORE_SIZE_M))
    frame.CreateDisplayColorAttr([Gf.Vec3f(0.15, 0.15, 0.18)])
    _make_collider(frame.GetPrim())
    UsdShade.MaterialBindingAPI.Apply(frame.GetPrim()).Bind(material, UsdShade.Tokens.weakerThanDescendants, "physics")

    a = ARM_M / math.sqrt(2.0)
    for index, (name, sx, sy, spin) in enumerate(ROTORS):
        rotor = UsdGeom.Xform.Define(stage, f"{HOPPER_PATH}/body/{name}")
        rotor.AddTranslateOp().Set(Gf.Vec3d(sx * a, sy * a, ROTOR_HUB_Z_M))
        rotor.GetPrim().CreateAttribute("hopnewton:rotorIndex", Sdf.ValueTypeNames.Int).Set(index)
        rotor.GetPrim().CreateAttribute("hopnewton:spinDirection", Sdf.ValueTypeNames.Int).Set(spin)
        disc = UsdGeom.Cylinder.Define(stage, f"{HOPPER_PATH}/body/{name}/disc")
        disc.CreateRadiusAttr(PROP_RADIUS_M)
        disc.CreateHeightAttr(0.002)
        disc.CreateAxisAttr(UsdGeom.Tokens.z)
        disc.AddTranslateOp().Set(Gf.Vec3d(0.0, 0.0, 0.012))
        color = (0.85, 0.35, 0.2) if spin < 0 else (0.2, 0.45, 0.85)
        disc.CreateDisplayColorAttr([Gf.Vec3f(*color)])

    # Foot: a sphere at the end of the leg.
    foot = UsdGeom.Xform.Define(stage, f"{HOPPER_PATH}/foot")
    foot.AddTranslateOp().Set(Gf.Vec3d(0.0, 0.0, INITIAL_HEIGHT_M - LEG_REST_LENGTH_M))
    UsdPhysics.RigidBodyAPI.Apply(foot.GetPrim())
    foot_inertia = 0.4 * FOOT_MASS_KG * FOOT_RADIUS_M**2
    _set_mass(foot.GetPrim(), FOOT_MASS_KG, (foot_inertia,) * 3)
    sphere = UsdGeom.Sphere.Define(stage, f"{HOPPER_PATH}/foot/foot_collider")
    sphere.CreateRadiusAttr(FOOT_RADIUS_M)
    sphere.CreateDisplayColorAttr([Gf.Vec3f(0.1, 0.1, 0.1)])
    _make_collider(sphere.GetPrim())
    UsdShade.MaterialBindingAPI.Apply(sphere.GetPrim()).Bind(material, UsdShade.Tokens.weakerThanDescendants, "physics")
    rod = UsdGeom.Cylinder.Define(stage, f"{HOPPER_PATH}/foot/leg_rod")
    rod.CreateRadiusAttr(0.003)
    rod.CreateHeightAttr(LEG_REST_LENGTH_M - CORE_SIZE_M[2] / 2)
    rod.CreateAxisAttr(UsdGeom.Tokens.z)
    rod.AddTranslateOp().Set(Gf.Vec3d(0.0, 0.0, (LEG_REST_LENGTH_M - CORE_SIZE_M[2] / 2) / 2))
    rod.CreateDisplayColorAttr([Gf.Vec3f(0.7, 0.7, 0.7)])

    # Leg: prismatic along body z; q = compression.
    leg = UsdPhysics.PrismaticJoint.Define(stage, f"{HOPPER_PATH}/leg_joint")
    leg.CreateBody0Rel().SetTargets([body.GetPath()])
    leg.CreateBody1Rel().SetTargets([foot.GetPath()])
    leg.CreateAxisAttr(UsdPhysics.Tokens.z)
    leg.CreateLocalPos0Attr(Gf.Vec3f(0.0, 0.0, -LEG_REST_LENGTH_M))
    leg.CreateLocalRot0Attr(Gf.Quatf(1.0, 0.0, 0.0, 0.0))
    leg.CreateLocalPos1Attr(Gf.Vec3f(0.0, 0.0, 0.0))
    leg.CreateLocalRot1Attr(Gf.Quatf(1.0, 0.0, 0.0, 0.0))
    leg.CreateLowerLimitAttr(0.0)
    leg.CreateUpperLimitAttr(LEG_MAX_COMPRESSION_M)
    prim = leg.GetPrim()
    prim.CreateAttribute("mjc:stiffness", Sdf.ValueTypeNames.Float).Set(LEG_STIFFNESS_N_M)
    prim.CreateAttribute("mjc:springref", Sdf.ValueTypeNames.Float).Set(0.0)
    prim.CreateAttribute("newton:damping", Sdf.ValueTypeNames.Float).Set(LEG_DAMPING_NS_M)
    prim.CreateAttribute("newton:limitStiffness", Sdf.ValueTypeNames.Float).Set(LEG_LIMIT_STIFFNESS)
    prim.CreateAttribute("newton:limitDamping", Sdf.ValueTypeNames.Float).Set(LEG_LIMIT_DAMPING)
    prim.CreateAttribute("mjc:solreflimit", Sdf.ValueTypeNames.Double2).Set(Gf.Vec2d(*LIMIT_SOLREF))

    path.write_text(stage.GetRootLayer().ExportToString())


def main(argv: list[str]) -> None:
    out = Path(argv[1]) if len(argv) > 1 else Path(__file__).with_name("hopper.usda")
    author(out)
    print(f"wrote {out}")


if __name__ == "__main__":
    main(sys.argv)
