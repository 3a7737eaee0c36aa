"""Generate the EAGLE quadcopter GLBs of the 3D scene (run: python web_assets/make_quadcopter.py).

Body frame as in docs/architecture.md: x forward, y left, z up; X configuration with motors
0 front-left, 1 rear-left, 2 rear-right, 3 front-right at 45 degrees, arm length 0.27 m and
12-inch propellers (the seed's Tables 1-2). Files written next to this script:

- ``quadcopter_body.glb``  body plate, four arms, four motors, landing legs, red front marker
  (the nose points along +x so a user can tell roll from pitch at a glance);
- ``prop_ccw.glb`` / ``prop_cw.glb``  one two-blade propeller each, centred on its hub, blades
  twisted the way a real prop of that hand is, so the scene spins them as separate nodes;
- ``quadcopter_ghost.glb``  a single translucent silhouette (body, arms, prop circles as thin rings) for the
  reference attitude.

The geometry is a script rather than a binary made by hand so that a changed arm length or
colour is one edit and one run; the GLBs are committed so the app never needs trimesh at run time.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import trimesh
from trimesh.visual.material import PBRMaterial

HERE = Path(__file__).resolve().parent
ARM = 0.27  # m, centre to motor axis (seed Table 1)
PROP_D = 0.3048  # m, 12 in (seed Table 2)
MOTOR_Z = 0.035  # height of the motor tops above the arm plane
# Motor directions of core.params (0 FL, 1 RL, 2 RR, 3 FR); kept here so the script has no package import.
MOTOR_XY = ARM / math.sqrt(2.0) * np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])


def _material(rgba, *, metallic=0.1, roughness=0.6, blend=False) -> PBRMaterial:
    return PBRMaterial(
        baseColorFactor=[int(c) for c in rgba],
        metallicFactor=metallic,
        roughnessFactor=roughness,
        alphaMode="BLEND" if blend else "OPAQUE",
        doubleSided=blend,
    )


def _paint(mesh: trimesh.Trimesh, rgba, **kw) -> trimesh.Trimesh:
    mesh.visual = trimesh.visual.TextureVisuals(material=_material(rgba, **kw))
    return mesh


def _arm(xy: np.ndarray) -> trimesh.Trimesh:
    length = float(np.linalg.norm(xy))
    arm = trimesh.creation.box(extents=(length, 0.022, 0.016))
    angle = math.atan2(xy[1], xy[0])
    arm.apply_transform(trimesh.transformations.rotation_matrix(angle, (0, 0, 1)))
    arm.apply_translation((xy[0] / 2.0, xy[1] / 2.0, 0.0))
    return arm


def body_scene() -> trimesh.Scene:
    scene = trimesh.Scene()
    plate = trimesh.creation.box(extents=(0.16, 0.11, 0.03))
    scene.add_geometry(_paint(plate, (45, 50, 60, 255)), node_name="body", geom_name="body")
    top = trimesh.creation.box(extents=(0.10, 0.07, 0.02))
    top.apply_translation((0.0, 0.0, 0.025))
    scene.add_geometry(_paint(top, (30, 110, 200, 255)), node_name="battery", geom_name="battery")
    for i, xy in enumerate(MOTOR_XY):
        front = xy[0] > 0
        arm = _paint(_arm(xy), (200, 60, 40, 255) if front else (70, 70, 75, 255))
        scene.add_geometry(arm, node_name=f"arm{i}", geom_name=f"arm{i}")
        motor = trimesh.creation.cylinder(radius=0.019, height=0.032, sections=24)
        motor.apply_translation((xy[0], xy[1], MOTOR_Z / 2.0))
        scene.add_geometry(
            _paint(motor, (170, 170, 180, 255), metallic=0.8, roughness=0.3),
            node_name=f"motor{i}",
            geom_name=f"motor{i}",
        )
        leg = trimesh.creation.cylinder(radius=0.006, height=0.09, sections=8)
        leg.apply_translation((0.55 * xy[0], 0.55 * xy[1], -0.045))
        scene.add_geometry(_paint(leg, (30, 30, 30, 255)), node_name=f"leg{i}", geom_name=f"leg{i}")
    # Front marker: a red cone pointing along +x.
    nose = trimesh.creation.cone(radius=0.022, height=0.06, sections=24)
    nose.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2.0, (0, 1, 0)))
    nose.apply_translation((0.08, 0.0, 0.0))
    scene.add_geometry(_paint(nose, (230, 30, 30, 255)), node_name="front_marker", geom_name="front_marker")
    return scene


def _blade(hand: int) -> trimesh.Trimesh:
    """One blade along +x, pitched about its own axis; ``hand`` +1 = counter-clockwise prop."""
    blade = trimesh.creation.box(extents=(PROP_D / 2.0 - 0.015, 0.028, 0.003))
    blade.apply_translation((PROP_D / 4.0 + 0.0075, 0.0, 0.0))
    # The leading edge is raised: for a CCW prop (seen from above) the leading edge is on +y.
    blade.apply_transform(trimesh.transformations.rotation_matrix(hand * math.radians(12.0), (1, 0, 0)))
    return blade


def prop_scene(hand: int) -> trimesh.Scene:
    blades = [_blade(hand)]
    second = _blade(hand)
    second.apply_transform(trimesh.transformations.rotation_matrix(math.pi, (0, 0, 1)))
    blades.append(second)
    hub = trimesh.creation.cylinder(radius=0.012, height=0.012, sections=16)
    prop = trimesh.util.concatenate(blades + [hub])
    colour = (20, 20, 20, 255) if hand > 0 else (235, 235, 235, 255)
    scene = trimesh.Scene()
    scene.add_geometry(_paint(prop, colour, roughness=0.4), node_name="prop", geom_name="prop")
    tip = trimesh.creation.box(extents=(0.03, 0.03, 0.004))  # coloured tip makes the spin visible
    tip.apply_translation((PROP_D / 2.0 - 0.02, 0.0, 0.0))
    scene.add_geometry(_paint(tip, (250, 200, 0, 255)), node_name="tip", geom_name="tip")
    return scene


def ghost_scene() -> trimesh.Scene:
    parts = [trimesh.creation.box(extents=(0.16, 0.11, 0.03))]
    for xy in MOTOR_XY:
        parts.append(_arm(xy))
        # A thin ring marks each prop's circle: a full translucent disc per prop was the costliest
        # thing to draw in a browser without a GPU (blended, over a large part of the view).
        ring = trimesh.creation.annulus(
            r_min=PROP_D / 2.0 - 0.008, r_max=PROP_D / 2.0, height=0.004, sections=24
        )
        ring.apply_translation((xy[0], xy[1], MOTOR_Z + 0.01))
        parts.append(ring)
    nose = trimesh.creation.cone(radius=0.022, height=0.06, sections=24)
    nose.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2.0, (0, 1, 0)))
    nose.apply_translation((0.08, 0.0, 0.0))
    parts.append(nose)
    scene = trimesh.Scene()
    scene.add_geometry(
        _paint(trimesh.util.concatenate(parts), (80, 200, 120, 70), blend=True),
        node_name="ghost",
        geom_name="ghost",
    )
    return scene


def write_all(out: Path = HERE) -> dict[str, int]:
    """Write every GLB into ``out``; returns {file name: size in bytes}."""
    files = {
        "quadcopter_body.glb": body_scene(),
        "prop_ccw.glb": prop_scene(+1),
        "prop_cw.glb": prop_scene(-1),
        "quadcopter_ghost.glb": ghost_scene(),
    }
    sizes = {}
    for name, scene in files.items():
        data = scene.export(file_type="glb")
        (out / name).write_bytes(data)
        sizes[name] = len(data)
    return sizes


if __name__ == "__main__":
    for name, size in write_all().items():
        print(f"{name}: {size} bytes")
