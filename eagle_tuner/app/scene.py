"""The 3D view of one tab: the quadcopter (body, spinning props, body axes), the reference ghost,
a rotation gizmo for the reference, the ground grid and the camera; and, when the Vehicle tab asks
for it, a second labelled quadcopter beside the first posed from a vehicle's telemetry
(`VehicleQuad`), so the tab's own simulation is never silently replaced by the vehicle.

The vehicle hovers at a fixed point: the model is attitude only (seed section 2), so only the
orientation moves. Props spin at a visual fraction of the simulated speed, since the real 60-90
rps would alias at 30-60 fps; faster motors still visibly spin faster.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from ..core import quaternion as quat
from ..core.params import MOTOR_SPIN
from .assets import read_asset

if TYPE_CHECKING:
    import viser

__all__ = ["QuadScene", "VehicleQuad", "HOVER_Z", "VISUAL_SPIN", "VEHICLE_OFFSET", "grid_mesh"]

HOVER_Z = 0.6  # m above the grid
VISUAL_SPIN = 1.0 / 25.0  # displayed rev/s per simulated rps
_ARM = 0.27 / math.sqrt(2.0)
_MOTOR_XY = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]]) * _ARM
_PROP_Z = 0.038
#: m from the simulation's quad to the vehicle's: to the right of it from the default camera, far
#: enough that the props do not overlap.
VEHICLE_OFFSET = (0.55, 0.55)
_LABEL_DZ = 0.3  # m above a quad's centre


class _Quad:
    """Body GLB and four spinning props under `root`."""

    def _build(
        self,
        scene: viser.SceneApi,
        path: str,
        position: tuple[float, float, float],
        *,
        axes_length: float,
        visible: bool = True,
    ) -> None:
        self._angles = np.zeros(4)
        self.root = scene.add_frame(
            path,
            show_axes=True,
            axes_length=axes_length,
            axes_radius=0.008,
            position=position,
            visible=visible,
        )
        scene.add_glb(
            f"{path}/body", read_asset("quadcopter_body.glb"), cast_shadow=False, receive_shadow=False
        )
        self.props = []
        for i, (x, y) in enumerate(_MOTOR_XY):
            frame = scene.add_frame(f"{path}/prop{i}", show_axes=False, position=(x, y, _PROP_Z))
            hand = "prop_ccw.glb" if MOTOR_SPIN[i] > 0 else "prop_cw.glb"
            scene.add_glb(f"{path}/prop{i}/blades", read_asset(hand), cast_shadow=False, receive_shadow=False)
            self.props.append(frame)

    def update(self, q: np.ndarray, motor_rps: np.ndarray, dt: float) -> None:
        """Attitude q (w, x, y, z) and the four absolute motor speeds (rps) of the last sample."""
        self.root.wxyz = np.asarray(q, dtype=float)
        self._angles = (
            self._angles + MOTOR_SPIN * 2.0 * math.pi * VISUAL_SPIN * np.asarray(motor_rps) * dt
        ) % (2 * math.pi)
        for frame, a in zip(self.props, self._angles):
            frame.wxyz = quat.from_axis_angle(np.array([0.0, 0.0, 1.0]), float(a))


def grid_mesh(half: float = 2.0, cell: float = 0.5, width: float = 0.006) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and faces of a square ground grid (2 m either side, a line every `cell`) as thin
    flat strips: a few hundred opaque pixels to draw, where viser's shader grid computes every pixel
    of its plane and cost about a third of a frame in a browser without a GPU (bench_app.py)."""
    ticks = np.arange(-half, half + 1e-9, cell)
    verts: list[tuple[float, float, float]] = []
    faces: list[tuple[int, int, int]] = []
    for v in ticks:
        for a, b in (
            ((v - width / 2, -half), (v + width / 2, half)),
            ((-half, v - width / 2), (half, v + width / 2)),
        ):
            k = len(verts)
            verts += [(a[0], a[1], 0.0), (b[0], a[1], 0.0), (b[0], b[1], 0.0), (a[0], b[1], 0.0)]
            faces += [(k, k + 1, k + 2), (k, k + 2, k + 3)]
    return np.array(verts, dtype=np.float32), np.array(faces, dtype=np.uint32)


class QuadScene(_Quad):
    """Scene nodes of one tab (client.scene); `update` is called by the tab's render loop."""

    def __init__(
        self,
        scene: viser.SceneApi,
        *,
        on_gizmo: Callable[[viser.TransformControlsEvent], None] | None = None,
    ) -> None:
        self._scene = scene
        scene.set_up_direction("+z")
        # No shadow maps: they roughly double the cost of every frame, which is what decides the
        # page's frame rate in a software-rendered browser (benchmarks/bench_app.py).
        scene.configure_default_lights(cast_shadow=False)
        # No image-based lighting either (viser's default HDRI costs a quarter of a software frame);
        # an ambient light fills in the sides the two directional lights leave dark.
        scene.configure_environment_map(hdri=None)
        scene.add_light_ambient("/ambient", intensity=1.2)
        verts, faces = grid_mesh()
        scene.add_mesh_simple(
            "/grid",
            verts,
            faces,
            color=(150, 150, 150),
            side="double",
            cast_shadow=False,
            receive_shadow=False,
        )
        self._build(scene, "/quad", (0.0, 0.0, HOVER_Z), axes_length=0.35)
        # Shown only while a vehicle's quad is beside it: then each says what it is.
        self.label = scene.add_label(
            "/quad_label",
            "your simulation (Fly tab)",
            position=(0.0, 0.0, HOVER_Z + _LABEL_DZ),
            visible=False,
            anchor="bottom-center",
        )
        self.vehicle: VehicleQuad | None = None  # built on first use: no cost for a tab that never asks
        self.ghost = scene.add_glb(
            "/ghost",
            read_asset("quadcopter_ghost.glb"),
            position=(0.0, 0.0, HOVER_Z),
            cast_shadow=False,
            receive_shadow=False,
        )
        self.gizmo = scene.add_transform_controls(
            "/ref_gizmo",
            scale=0.45,
            disable_axes=True,
            disable_sliders=True,
            depth_test=False,
            position=(0.0, 0.0, HOVER_Z),
        )
        if on_gizmo is not None:
            self.gizmo.on_update(on_gizmo)

    def show_vehicle(self, name: str | None) -> None:
        """Show the vehicle `name`'s quad beside this one (both labelled), or hide it (None)."""
        if name is None:
            if self.vehicle is not None and self.vehicle.name is not None:
                self.vehicle.show(None)
                self.label.visible = False
            return
        if self.vehicle is None:
            self.vehicle = VehicleQuad(self._scene)
        if self.vehicle.name != name:
            self.vehicle.show(name)
            self.label.visible = True

    def set_reference(self, q_ref: np.ndarray, *, move_gizmo: bool = True) -> None:
        self.ghost.wxyz = np.asarray(q_ref, dtype=float)
        if move_gizmo:
            self.gizmo.wxyz = np.asarray(q_ref, dtype=float)


class VehicleQuad(_Quad):
    """The selected vehicle's quadcopter, posed from its telemetry, at VEHICLE_OFFSET beside the
    simulation's, with a label naming the vehicle."""

    def __init__(self, scene: viser.SceneApi) -> None:
        x, y = VEHICLE_OFFSET
        self.name: str | None = None
        self._build(scene, "/vehicle_quad", (x, y, HOVER_Z), axes_length=0.3, visible=False)
        self.label = scene.add_label(
            "/vehicle_label", "", position=(x, y, HOVER_Z + _LABEL_DZ), visible=False, anchor="bottom-center"
        )

    def show(self, name: str | None) -> None:
        self.name = name
        if name is not None:
            self.label.text = f"{name}: telemetry (Vehicle tab)"
        self.root.visible = name is not None
        self.label.visible = name is not None
