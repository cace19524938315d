"""A user's T1 MJCF as the robot of the scene: sim-to-sim on the maker's model (`sim.robot_mjcf`).

Booster checks a policy in MuJoCo on its own `T1_serial.xml` (`play_mujoco`); `robot_spec(path)` makes
that file the robot that `warpkick.sim.scene` puts on the field, so the same trials run on it. What is
the file's stays as written: its bodies, joints (ranges, damping, armature, force ranges), inertials
(a body without one gets the mass MuJoCo infers from its geoms, as the file does) and collision geoms.
What the scene owns is replaced: the file's actuators (by warpkick's torque motors, which the PD law
drives), its contact `<pair>`s and `<exclude>`s and every geom's contype / conaffinity (by the scene's
explicit pairs, the self-contacts included, `sim.self_collisions`). Visual meshes whose files are not
there are dropped (they have no physics: contype 0, density 0); the IMU and head camera are added.
"""

from __future__ import annotations

from pathlib import Path

import mujoco

from warpkick.sim import t1


class MjcfError(ValueError):
    """The file cannot stand in for the T1: what is missing, and what to give instead."""


def robot_spec(path: str | Path) -> mujoco.MjSpec:
    """The T1 of the MJCF at `path` as an `MjSpec` to compose into the scene (see the module docstring)."""
    path = Path(path)
    if not path.is_file():
        raise MjcfError(f"{path} is no file: give a T1 MJCF (the maker's T1_serial.xml) or '' for warpkick's model")
    try:
        spec = mujoco.MjSpec.from_file(str(path))
    except ValueError as e:
        raise MjcfError(f"{path} is no MJCF MuJoCo can read: {e}") from None
    _check_names(spec, path)
    dropped = _drop_missing_meshes(spec, path)
    if dropped:
        print(f"note: {path}: {dropped} visual geoms whose mesh files are not there were dropped (no physics)")
    for element in (*spec.actuators, *spec.pairs, *spec.excludes, *spec.sensors):
        spec.delete(element)
    for geom in spec.geoms:
        geom.contype = geom.conaffinity = 0
    free = [j for j in spec.joints if j.type == mujoco.mjtJoint.mjJNT_FREE]
    if len(free) != 1 or free[0].parent.name != t1.TRUNK:
        raise MjcfError(f"{path}: the T1's trunk must be a free body with one free joint; it has {len(free)}")
    free[0].name = "root"
    t1.add_sensors_and_motors(spec)
    spec.modelname = "booster_t1"
    return spec


def _check_names(spec: mujoco.MjSpec, path: Path) -> None:
    """Everything the env finds by name: the SDK's 23 hinges, the trunk, head and feet, the collision geoms."""
    hinges = {j.name for j in spec.joints if j.type == mujoco.mjtJoint.mjJNT_HINGE}
    bodies = {b.name for b in spec.bodies}
    geoms = {g.name for g in spec.geoms}
    missing = ([f"joint {n}" for n in t1.JOINT_NAMES if n not in hinges]
               + [f"body {n}" for n in (t1.TRUNK, t1.HEAD, *t1.FEET) if n not in bodies]
               + [f"geom {n}" for n in t1.COLLISION_GEOMS if n not in geoms])
    if missing:
        raise MjcfError(f"{path} is not a T1 as warpkick names it: it lacks {', '.join(missing)} (the names of "
                        "Booster's T1_serial.xml)")
    if len(hinges) != t1.NUM_JOINTS:
        raise MjcfError(f"{path} has {len(hinges)} hinge joints; the T1 policies drive {t1.NUM_JOINTS}")


def _drop_missing_meshes(spec: mujoco.MjSpec, path: Path) -> int:
    """Delete the geoms (and assets) of meshes whose files are not on disk; refuse one that has physics."""
    meshdir = path.parent / (spec.meshdir or "")
    missing = {m.name for m in spec.meshes if m.file and not (meshdir / m.file).is_file()}
    geoms = [g for g in spec.geoms if g.type == mujoco.mjtGeom.mjGEOM_MESH and g.meshname in missing]
    for g in geoms:
        if g.contype or g.conaffinity or g.density > 0:
            raise MjcfError(f"{path}: geom {g.name or g.meshname!r} collides or has mass, and its mesh file is not "
                            f"in {meshdir}: give the meshes, or use the file's primitive collision geoms")
        spec.delete(g)
    for m in [m for m in spec.meshes if m.name in missing]:
        spec.delete(m)
    return len(geoms)
