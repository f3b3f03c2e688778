"""MJCF of the CSPR, generated from the analytic core's robot data (one source of truth).

Two variants:

- ``ideal``: the paper's assumptions. Each cable is a spatial tendon from a point eyelet at B_j
  to A_j with a motor on the tendon: an ideal tension source on a massless, inextensible cable.
- ``realistic``: each cable is a spatial tendon from a site on its drum slider, straight down
  the vertical axis through B_j, then either through a point eyelet at B_j or around a swivel
  pulley of radius r_p (``pulleys=True``), to A_j. The pulley is a sphere on a mocap body that
  swivels about the vertical axis through B_j to face the cable (set by the plant every control
  step); the cable meets it at B_j and wraps its far side, so the wrap never changes side. The
  drum slider's joint coordinate is the paid-out length, so the tendon's rest length is a
  constant: the elastic cable is a pull-only Kelvin-Voigt element on the stretch (an
  affine-bias actuator on the tendon with forcerange [-F, 0]) whose damping acts on the
  stretch rate, never on reeling. A motor on each drum joint winds the cable.

`models/cspr/` holds the default files written by `write_model_files`; tests/test_plant.py
proves them equal to this generator.
"""

from __future__ import annotations

import math
import pathlib

import numpy as np

from cspr_gym.core.robot import Robot

DRUM_RAIL = 1.5  # m: vertical run from the drum slider (at zero paid-out offset) down to B_j
FREE_LENGTH_OFFSET = 1.8  # m: free cable length below B_j when the drum joint is at zero
TIMESTEP = 0.0005  # s
CABLE_RGBA = "0.85 0.25 0.1 1"


def _fmt(v) -> str:
    return " ".join(f"{x:.10g}" for x in np.atleast_1d(v))


def pulley_local(r_p: float) -> dict:
    """Pulley centre and side site in the swivel frame (origin B_j, x towards the cable's
    horizontal direction, z up): the sphere touches the vertical axis at B_j."""
    return {"center": np.array([r_p, 0.0, 0.0]),
            "side": np.array([r_p, 0.0, 0.0]) + 1.5 * r_p * np.array([-1.0, 0.0, -1.0]) / math.sqrt(2)}


def _platform_body(robot: Robot, z0: float) -> list[str]:
    Ixx, Iyy, Izz = robot.inertia
    r = robot.r if math.isfinite(robot.r) else float(np.linalg.norm(robot.a_prime[0]))
    lines = [
        f'    <body name="platform" pos="0 0 {z0:.10g}">',
        '      <freejoint name="platform"/>',
        f'      <inertial pos="0 0 0" mass="{robot.mass:.10g}" diaginertia="{Ixx:.10g} {Iyy:.10g} {Izz:.10g}"/>',
        f'      <geom name="platform_plate" type="cylinder" size="{r:.10g} 0.004" pos="0 0 {robot.d:.10g}" '
        'rgba="0.3 0.45 0.7 1" mass="0"/>',
        '      <geom name="platform_cm" type="sphere" size="0.012" rgba="0.9 0.8 0.2 1" mass="0"/>',
    ]
    for j in range(6):
        lines.append(f'      <site name="A{j + 1}" pos="{_fmt(robot.a[j])}" size="0.006" rgba="0.1 0.1 0.1 1"/>')
    lines.append("    </body>")
    return lines


def robot_xml(robot: Robot, variant: str = "realistic", pulley_radius: float = 0.015,
              drum_mass: float = 0.044, z0: float = -1.5) -> str:
    """The robot MJCF. variant: "ideal" or "realistic"; pulley_radius 0 means point eyelets."""
    if variant not in ("ideal", "realistic"):
        raise ValueError(f"variant must be 'ideal' or 'realistic'; got {variant!r}")
    if not (math.isfinite(pulley_radius) and pulley_radius >= 0):
        raise ValueError(f"pulley_radius must be >= 0 m; got {pulley_radius!r}")
    ideal = variant == "ideal"
    out = [f'<mujoco model="cspr_{variant}">',
           '  <compiler angle="radian" autolimits="true"/>',
           f'  <option timestep="{TIMESTEP}" integrator="implicitfast" gravity="0 0 {-robot.g:.10g}">',
           '    <flag contact="disable"/>',
           "  </option>",
           '  <visual><global offwidth="1280" offheight="960"/></visual>',
           "  <default>",
           f'    <tendon width="0.005" rgba="{CABLE_RGBA}"/>',
           '    <geom contype="0" conaffinity="0"/>',
           "  </default>",
           "  <worldbody>",
           f'    <geom name="frame" type="cylinder" size="{np.linalg.norm(robot.b[0, :2]) + 0.05:.10g} 0.005" '
           'pos="0 0 0.06" rgba="0.5 0.5 0.5 0.25"/>']
    for j in range(6):
        n = j + 1
        out.append(f'    <site name="B{n}" pos="{_fmt(robot.b[j])}" size="0.008" rgba="0.1 0.1 0.1 1"/>')
        if ideal:
            continue
        if pulley_radius > 0:
            g = pulley_local(pulley_radius)
            out.append(f'    <body name="pulley{n}" mocap="true" pos="{_fmt(robot.b[j])}">')
            out.append(f'      <geom name="pulley{n}" type="sphere" size="{pulley_radius:.10g}" '
                       f'pos="{_fmt(g["center"])}" rgba="0.6 0.6 0.65 1"/>')
            out.append(f'      <site name="pulley{n}_side" pos="{_fmt(g["side"])}" size="0.002" rgba="0 0 0 0"/>')
            out.append("    </body>")
        # gravcomp: the slider stands for a rotating drum, whose weight does not pull cable
        out.append(f'    <body name="drum{n}" pos="{_fmt(robot.b[j] + [0, 0, DRUM_RAIL])}" gravcomp="1">')
        out.append(f'      <joint name="drum{n}" type="slide" axis="0 0 -1" '
                   f'range="{0.2 - FREE_LENGTH_OFFSET:.10g} {DRUM_RAIL - 0.05:.10g}"/>')
        out.append(f'      <inertial pos="0 0 0" mass="{drum_mass:.10g}" diaginertia="1e-6 1e-6 1e-6"/>')
        out.append(f'      <geom name="drum{n}" type="box" size="0.02 0.02 0.02" rgba="0.25 0.25 0.3 1" mass="0"/>')
        out.append(f'      <site name="drum{n}" size="0.003"/>')
        out.append("    </body>")
    out += _platform_body(robot, z0)
    out.append("  </worldbody>")
    out.append("  <tendon>")
    for j in range(6):
        n = j + 1
        out.append(f'    <spatial name="cable{n}">')
        if ideal:
            out.append(f'      <site site="B{n}"/>')
        else:
            out.append(f'      <site site="drum{n}"/>')
            if pulley_radius > 0:
                out.append(f'      <geom geom="pulley{n}" sidesite="pulley{n}_side"/>')
            else:
                out.append(f'      <site site="B{n}"/>')
        out.append(f'      <site site="A{n}"/>')
        out.append("    </spatial>")
    out.append("  </tendon>")
    out.append("  <actuator>")
    for j in range(6):
        n = j + 1
        if ideal:
            # gear -1: ctrl = tension >= 0 pulls A_j towards B_j
            out.append(f'    <motor name="tension{n}" tendon="cable{n}" gear="-1"/>')
        else:
            # bias parameters (stiffness, rest length, damping) are set by the plant per episode
            out.append(f'    <general name="cable{n}" tendon="cable{n}" gaintype="fixed" gainprm="0" '
                       'biastype="affine" biasprm="0 0 0" forcerange="-1000 0"/>')
    if not ideal:
        for j in range(6):
            n = j + 1
            # gear -1: a positive drum force winds cable in (against the paid-out coordinate)
            out.append(f'    <motor name="drum{n}" joint="drum{n}" gear="-1"/>')
    out.append("  </actuator>")
    out.append("</mujoco>")
    return "\n".join(out) + "\n"


def scene_xml(robot_file: str) -> str:
    """Floor, light, cameras and the reference marker around an included robot file."""
    return f"""<mujoco model="cspr scene">
  <include file="{robot_file}"/>
  <statistic center="0 0 -1.2" extent="2.6"/>
  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.35 0.35 0.35" specular="0 0 0"/>
    <rgba haze="0.15 0.25 0.35 1"/>
    <global azimuth="120" elevation="-20"/>
  </visual>
  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.3 0.5 0.7" rgb2="0 0 0" width="512" height="3072"/>
    <texture type="2d" name="groundplane" builtin="checker" mark="edge" rgb1="0.2 0.3 0.4"
      rgb2="0.1 0.2 0.3" markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="groundplane" texture="groundplane" texuniform="true" texrepeat="5 5" reflectance="0.2"/>
  </asset>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" size="0 0 0.05" pos="0 0 -3" type="plane" material="groundplane"/>
    <camera name="front" pos="0 -4.8 -0.6" xyaxes="1.0000 -0.0000 0.0000 0.0000 0.1036 0.9946"/>
    <camera name="oblique" pos="2.6 -3.4 0.2" xyaxes="0.7944 0.6075 -0.0000 -0.1765 0.2309 0.9568"/>
    <camera name="top" pos="0 0 4.0" xyaxes="1 0 0 0 1 0"/>
    <body name="reference" mocap="true" pos="0 0 -1.5">
      <geom name="reference" type="cylinder" size="0.1 0.004" pos="0 0 0" rgba="0.2 0.9 0.3 0.35"/>
    </body>
  </worldbody>
</mujoco>
"""


MODEL_FILES = {"cspr.xml": "realistic", "cspr_ideal.xml": "ideal"}
SCENE_FILES = {"scene.xml": "cspr.xml", "scene_ideal.xml": "cspr_ideal.xml"}


def default_model_texts(robot: Robot | None = None) -> dict[str, str]:
    """The MJCF texts of every model variant and scene, by file name."""
    robot = robot or Robot.prototype()
    texts = {name: robot_xml(robot, variant) for name, variant in MODEL_FILES.items()}
    texts.update({name: scene_xml(inc) for name, inc in SCENE_FILES.items()})
    return texts


def write_model_files(folder: str | pathlib.Path) -> list[pathlib.Path]:
    """Write the MJCF files into a folder (atomically); return their paths."""
    from cspr_gym.core.atomic import atomic_write

    folder = pathlib.Path(folder)
    written = []
    for name, text in default_model_texts().items():
        atomic_write(str(folder / name), lambda f, t=text: f.write(t))
        written.append(folder / name)
    return written


if __name__ == "__main__":
    import sys

    for p in write_model_files(sys.argv[1] if len(sys.argv) > 1 else "models/cspr"):
        print(p)
