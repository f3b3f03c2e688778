"""Offscreen rendering of a plant, with the reference path drawn into the scene."""

from __future__ import annotations

import mujoco
import numpy as np


class PlantRenderer:
    """mujoco.Renderer around a plant's model; draws the reference path as a polyline."""

    def __init__(self, model: mujoco.MjModel, width: int = 640, height: int = 480, max_geom: int = 4000):
        self.renderer = mujoco.Renderer(model, height=height, width=width, max_geom=max_geom)
        self.path: np.ndarray | None = None

    def set_path(self, points: np.ndarray, max_points: int = 400) -> None:
        """The reference path to draw, thinned to at most max_points points."""
        pts = np.asarray(points, float)
        step = max(1, len(pts) // max_points)
        self.path = pts[::step]

    def render(self, data: mujoco.MjData, camera: str | int = "oblique", tension: np.ndarray | None = None,
               tension_max_N: float = 1.5) -> np.ndarray:
        """An RGB frame; with `tension` (6,), each cable coloured by it: grey when slack (<= 0),
        then blue (low) to red (tension_max_N and above), drawn 4 mm thick."""
        r = self.renderer
        if tension is not None:
            m = r.model
            for j, t in enumerate(np.asarray(tension, float)):
                tid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TENDON, f"cable{j + 1}")
                u = min(max(t / tension_max_N, 0.0), 1.0)
                m.tendon_rgba[tid] = (0.6, 0.6, 0.6, 1.0) if t <= 0 else (u, 0.2, 1.0 - u, 1.0)
                m.tendon_width[tid] = max(m.tendon_width[tid], 0.004)  # visual only: thick enough to see
        r.update_scene(data, camera=camera)
        if self.path is not None and len(self.path) > 1:
            scn = r.scene
            for a, b in zip(self.path[:-1], self.path[1:]):
                if scn.ngeom >= scn.maxgeom:
                    break
                g = scn.geoms[scn.ngeom]
                mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_LINE, np.zeros(3), np.zeros(3), np.zeros(9),
                                    np.array([0.2, 0.9, 0.3, 0.8], dtype=np.float32))
                mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_LINE, 2.0, a, b)
                scn.ngeom += 1
        return r.render()

    def close(self) -> None:
        """Free the renderer's GL context."""
        self.renderer.close()


def save_png(path: str, image: np.ndarray) -> None:
    """An RGB image as PNG, atomically."""
    import io

    from matplotlib.image import imsave

    from cspr_gym.core.atomic import atomic_write

    buf = io.BytesIO()
    imsave(buf, image, format="png")
    atomic_write(path, lambda f: f.write(buf.getvalue()), binary=True)


def render_model_picture(path: str, width: int = 960, height: int = 720) -> None:
    """The realistic plant on the extended combined trajectory, 1.2 m out and tilted by 45 deg."""
    from cspr_gym.core.feedforward import inverse_dynamics
    from cspr_gym.core.trajectories import Combined
    from cspr_gym.plant.config import PlantConfig
    from cspr_gym.plant.plant import CablePlant

    traj = Combined()
    plant = CablePlant(config=PlantConfig())
    s = traj.sample(np.linspace(0, traj.period, 361))
    i = 40
    plant.reset(s.p[i], s.quat[i], tension=inverse_dynamics(traj.robot, s).tension[i])
    ref = plant.model.body_mocapid[plant.model.body("reference").id]
    plant.data.mocap_pos[ref] = s.p[i]
    plant.data.mocap_quat[ref] = s.quat[i]
    mujoco.mj_kinematics(plant.model, plant.data)
    rend = PlantRenderer(plant.model, width, height)
    rend.set_path(s.p)
    save_png(path, rend.render(plant.data, camera="oblique"))
    rend.close()


if __name__ == "__main__":
    import sys

    render_model_picture(sys.argv[1] if len(sys.argv) > 1 else "models/cspr/cspr.png")
