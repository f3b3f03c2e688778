"""The MuJoCo plant: platform, cables (spatial tendons), pulleys, drums and their drives; no rewards.

The drives take set-points streamed by a controller (feedforward tension, cable length and its
rate) and close a PD loop on what they measure at the control rate (500 Hz by default, as on
the paper's prototype); `step(command)` drives them with a plain command instead. On the
ideal plant the drive output is the cable tension itself (a cable cannot push: a command
below zero gives zero tension and counts as slack); on the realistic plant it commands the
drum motor, torque = drum_radius x command, limited to torque_limit when spools are on.
Every force on the platform comes from the tendons, computed by MuJoCo at every substep;
the loop between substeps is compiled (cspr_gym/plant/drive_loop.py).
"""

from __future__ import annotations

import math
import pathlib
from dataclasses import dataclass, fields

import mujoco
import numpy as np

from cspr_gym.core.errors import check_range
from cspr_gym.core.orientation import quaternion_to_matrix
from cspr_gym.core.robot import Robot
from cspr_gym.plant import drive_loop
from cspr_gym.plant.config import PlantConfig
from cspr_gym.plant.mjcf import DRUM_RAIL, FREE_LENGTH_OFFSET, pulley_local, robot_xml, scene_xml


@dataclass(frozen=True)
class ServoResult:
    """Per control step of a servo call: tensions, slack, drum saturation."""
    tension: np.ndarray  # (n, 6) actual tensions after each control step [N]
    slack: np.ndarray  # (n,) any cable slack
    cable_slack: np.ndarray  # (n, 6) each cable slack
    saturated: np.ndarray  # (n,) any drum torque-limited
    command: np.ndarray  # (n, 6) drive outputs u [N]
    pose: np.ndarray  # (n, 7) platform position and quaternion [w, x, y, z] after each step
    offset_limited: np.ndarray  # (n,) any drive's set-point offset cut by the command floor

    def copy(self) -> ServoResult:
        """A copy with arrays of its own."""
        return ServoResult(*(getattr(self, f.name).copy() for f in fields(self)))


def command_floor(name: str, value) -> float:
    """A drive-command floor [N] as the drive loop takes it: None is -inf (no floor)."""
    if value is None:
        return -math.inf
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
        raise ValueError(f"{name} must be a finite number of newtons >= 0 or None; got {value!r}")
    return float(value)


MIN_PHYSICS_DT = 1e-5  # s: MuJoCo's timestep floor (the model's is 5e-4), so a step always ends
MAX_SUBSTEPS = 1000  # physics steps per drive step


class CablePlant:
    """MuJoCo model of the CSPR at one fidelity, stepped at the control rate."""

    def __init__(self, robot: Robot | None = None, config: PlantConfig | None = None,
                 control_dt: float = 0.002, model_path: str | None = None, physics_dt: float | None = None):
        self.robot = robot or Robot.prototype()
        self.config = config or PlantConfig()
        if not (isinstance(control_dt, (int, float)) and math.isfinite(control_dt) and control_dt > 0):
            raise ValueError(f"control_dt must be a positive number of seconds; got {control_dt!r}")
        self.ideal = self.config.fidelity == "ideal"
        self.model = self._load(model_path)
        if physics_dt is not None:  # MuJoCo's timestep in place of the model's (models/cspr/README.md's study)
            self.model.opt.timestep = check_range("physics_dt", physics_dt, low=MIN_PHYSICS_DT, high=0.01)
        self.data = mujoco.MjData(self.model)
        n_sub = control_dt / self.model.opt.timestep
        if abs(n_sub - round(n_sub)) > 1e-6 or round(n_sub) < 1:
            raise ValueError(f"control_dt must be a whole multiple of the physics timestep "
                             f"{self.model.opt.timestep:g} s (physics_dt); got {control_dt:g} s")
        if round(n_sub) > MAX_SUBSTEPS:
            raise ValueError(f"control_dt {control_dt:g} s is {round(n_sub):,} physics steps of "
                             f"{self.model.opt.timestep:g} s; at most {MAX_SUBSTEPS:,} per drive step are allowed")
        self.n_substeps = int(round(n_sub))
        self.control_dt = float(control_dt)
        m = self.model
        idx = np.zeros(drive_loop.N_IDX, dtype=np.int64)
        idx[drive_loop.I_QP] = m.jnt_qposadr[m.joint("platform").id]
        idx[drive_loop.I_QV] = m.jnt_dofadr[m.joint("platform").id]
        idx[drive_loop.I_NSUB] = self.n_substeps
        idx[drive_loop.I_IDEAL] = int(self.ideal)
        kind = "tension" if self.ideal else "cable"
        idx[drive_loop.I_CABLE_ACT:drive_loop.I_CABLE_ACT + 6] = [m.actuator(f"{kind}{j}").id for j in range(1, 7)]
        if not self.ideal:
            idx[drive_loop.I_PULLEYS] = int(self.config.pulleys)
            idx[drive_loop.I_DRUM_ACT:drive_loop.I_DRUM_ACT + 6] = [m.actuator(f"drum{j}").id for j in range(1, 7)]
            joints = [m.joint(f"drum{j}").id for j in range(1, 7)]
            idx[drive_loop.I_DRUM_QP:drive_loop.I_DRUM_QP + 6] = m.jnt_qposadr[joints]
            idx[drive_loop.I_DRUM_QV:drive_loop.I_DRUM_QV + 6] = m.jnt_dofadr[joints]
            self._drum_body = np.array([m.body(f"drum{j}").id for j in range(1, 7)])
            if self.config.pulleys:
                idx[drive_loop.I_MOCAP:drive_loop.I_MOCAP + 6] = [m.body_mocapid[m.body(f"pulley{j}").id]
                                                        for j in range(1, 7)]
        self._idx = idx
        self._qp, self._qv = int(idx[drive_loop.I_QP]), int(idx[drive_loop.I_QV])
        self._cable_act = idx[drive_loop.I_CABLE_ACT:drive_loop.I_CABLE_ACT + 6].copy()
        self._tendon = np.array([m.tendon(f"cable{j}").id for j in range(1, 7)])
        self._par = np.zeros((drive_loop.N_PAR, 6))
        self._scal = np.array([self.config.drum_radius, DRUM_RAIL + FREE_LENGTH_OFFSET, FREE_LENGTH_OFFSET])
        self._b = np.ascontiguousarray(self.robot.b)
        self._a = np.ascontiguousarray(self.robot.a)
        self._q_state = np.zeros(6)
        self._q_scratch = np.zeros(6)
        self._swivel = np.zeros(12)
        self._length = np.zeros(6)
        self._rate = np.zeros(6)
        self._r_eff = np.zeros(6)
        self._buffers = {}
        self._zeros = np.zeros((1, 6))
        self._const_data = None  # set_config's scratch for mj_setConst
        self.set_config(self.config)

    # ------------------------------------------------------------------ model

    def _load(self, model_path):
        if model_path is not None:
            path = pathlib.Path(model_path)
            if not path.is_file():
                raise FileNotFoundError(f"model_path {str(path)!r} does not exist or is not a file")
            model = mujoco.MjModel.from_xml_path(str(path))
        else:
            r_p = self.config.pulley_radius[0] if (self.config.pulleys and not self.ideal) else 0.0
            text = robot_xml(self.robot, "ideal" if self.ideal else "realistic", pulley_radius=r_p)
            model = mujoco.MjModel.from_xml_string(scene_xml("cspr.xml"), assets={"cspr.xml": text.encode()})
        need = [("tendon", f"cable{j}") for j in range(1, 7)] + [("body", "platform"), ("joint", "platform")]
        if self.ideal:
            need += [("actuator", f"tension{j}") for j in range(1, 7)]
        else:
            need += [("actuator", f"cable{j}") for j in range(1, 7)] + [("actuator", f"drum{j}") for j in range(1, 7)]
            need += [("joint", f"drum{j}") for j in range(1, 7)]
            if self.config.pulleys:
                need += [("body", f"pulley{j}") for j in range(1, 7)] + [("geom", f"pulley{j}") for j in range(1, 7)]
        for kind, name in need:
            if mujoco.mj_name2id(model, getattr(mujoco.mjtObj, f"mjOBJ_{kind.upper()}"), name) < 0:
                raise ValueError(f"model {model_path or '(generated)'} lacks {kind} {name!r} needed by fidelity "
                                 f"{self.config.fidelity!r} (pulleys={self.config.pulleys})")
        return model

    def set_config(self, config: PlantConfig) -> None:
        """Apply a (randomised) configuration of the same fidelity and pulley switch."""
        if config.fidelity != self.config.fidelity or (not self.ideal and config.pulleys != self.config.pulleys):
            raise ValueError("set_config needs the same fidelity and pulley switch as the plant was built with; "
                             f"built {self.config.fidelity}/pulleys={self.config.pulleys}, "
                             f"got {config.fidelity}/pulleys={config.pulleys}")
        self.config = config
        if self.ideal:
            return
        m, c = self.model, config
        r = c.drum_radius
        if c.spools:
            m.body_mass[self._drum_body] = np.asarray(c.drum_inertia) / r**2
            m.dof_damping[self._idx[drive_loop.I_DRUM_QV:drive_loop.I_DRUM_QV + 6]] = np.asarray(c.drum_friction) / r**2
        else:
            m.body_mass[self._drum_body] = c.nominal_drum_mass
            m.dof_damping[self._idx[drive_loop.I_DRUM_QV:drive_loop.I_DRUM_QV + 6]] = 0.0
        if c.pulleys:
            for j in range(6):
                g = pulley_local(c.pulley_radius[j])
                m.geom_size[m.geom(f"pulley{j + 1}").id, 0] = c.pulley_radius[j]
                m.geom_pos[m.geom(f"pulley{j + 1}").id] = g["center"]
                m.site_pos[m.site(f"pulley{j + 1}_side").id] = g["side"]
        p = self._par
        p[drive_loop.P_EA] = c.EA if c.elasticity else c.EA_rigid
        p[drive_loop.P_DAMP] = c.EA_damping if c.elasticity else c.EA_rigid_damping
        p[drive_loop.P_WSCALE] = c.winding_scale if c.spools else 0.0
        p[drive_loop.P_WAMP] = c.winding_amplitude if c.spools else 0.0
        p[drive_loop.P_WPHASE] = c.winding_phase
        p[drive_loop.P_TLIM] = c.torque_limit
        self._idx[drive_loop.I_SPOOLS] = int(c.spools)
        self._idx[drive_loop.I_ELASTIC] = int(c.elasticity)
        self._scal[0] = c.drum_radius
        # MuJoCo 4 uses body masses and positions through constants that only mj_setConst refreshes;
        # on a scratch MjData of this plant's own (making one takes about 0.8 ms:
        # benchmarks/profile_batch.py; tests/test_plant.py checks the constants are
        # a fresh MjData's)
        if self._const_data is None:
            self._const_data = mujoco.MjData(m)
        mujoco.mj_setConst(m, self._const_data)

    # ------------------------------------------------------------------ state

    @property
    def position(self) -> np.ndarray:
        """Platform position [m]."""
        return self.data.qpos[self._qp:self._qp + 3]

    @property
    def quaternion(self) -> np.ndarray:
        """Platform orientation quaternion (w, x, y, z)."""
        return self.data.qpos[self._qp + 3:self._qp + 7]

    @property
    def velocity(self) -> np.ndarray:
        """Linear velocity of the centre of mass, fixed frame."""
        return self.data.qvel[self._qv:self._qv + 3]

    @property
    def angular_velocity(self) -> np.ndarray:
        """Angular velocity, platform frame (MuJoCo's free-joint convention, as omega in eq. 3)."""
        return self.data.qvel[self._qv + 3:self._qv + 6]

    @property
    def rotation(self) -> np.ndarray:
        """Platform-to-fixed rotation from the current quaternion (xmat lags one substep after mj_step)."""
        return quaternion_to_matrix(self.data.qpos[self._qp + 3:self._qp + 7])

    @property
    def cable_tension(self) -> np.ndarray:
        """Actual tension of each cable [N], from the MuJoCo actuator forces."""
        f = self.data.actuator_force[self._cable_act]
        return f.copy() if self.ideal else 0.0 - f

    @property
    def tendon_length(self) -> np.ndarray:
        """MuJoCo's tendon lengths as of the last forward pass."""
        return self.data.ten_length[self._tendon].copy()

    def free_length(self) -> np.ndarray:
        """Unstretched cable paid out below B_j [m] (realistic plant)."""
        return FREE_LENGTH_OFFSET + self.data.qpos[self._idx[drive_loop.I_DRUM_QP:drive_loop.I_DRUM_QP + 6]]

    def measured_cable_length(self) -> tuple[np.ndarray, np.ndarray]:
        """What the drives measure, and its rate: the cable length itself on the ideal plant; on
        the realistic one the encoder's paid-out length (zeroed at reset to the nominal model's
        unstretched length, encoder angle x nominal drum radius), blind to the winding error."""
        self._q_scratch[:] = self._q_state  # reading the encoders must not change the drives' state
        drive_loop.measure(self._idx, self._par, self._scal, self.data.qpos, self.data.qvel, self._b, self._a,
                      self._q_scratch, self._length, self._rate, self._r_eff)
        return self._length.copy(), self._rate.copy()

    # ------------------------------------------------------------------ stepping

    def reset(self, p, quat, v=(0, 0, 0), omega=(0, 0, 0), tension=None, nominal_EA: float | None = None):
        """Put the platform at pose (p, quat [w,x,y,z]) with velocity v (fixed frame) and angular
        velocity omega (platform frame). On the realistic plant each cable is paid out so that it
        carries `tension` [N] (the cables' true EA) with zero stretch rate, and the encoder is
        zeroed to the nominal model's unstretched length l EA_nom / (EA_nom + tension)."""
        for name, val, n in (("p", p, 3), ("quat", quat, 4), ("v", v, 3), ("omega", omega, 3)):
            arr = np.asarray(val, float)
            if arr.shape != (n,) or not np.all(np.isfinite(arr)):
                raise ValueError(f"reset {name} must be {n} finite numbers; got {val!r}")
        d, m = self.data, self.model
        mujoco.mj_resetData(m, d)
        d.qpos[self._qp:self._qp + 3] = p
        d.qpos[self._qp + 3:self._qp + 7] = np.asarray(quat, float) / np.linalg.norm(quat)
        d.qvel[self._qv:self._qv + 3] = v
        d.qvel[self._qv + 3:self._qv + 6] = omega
        self._q_state[:] = 0.0
        if not self.ideal:
            T = np.zeros(6) if tension is None else np.asarray(tension, float)
            if T.shape != (6,) or not np.all(np.isfinite(T)) or np.any(T < 0):
                raise ValueError(f"reset tension must be 6 finite numbers >= 0; got {tension!r}")
            if self.config.pulleys:
                self._swivel[0::2], self._swivel[1::2] = 1.0, 0.0
                drive_loop.swivel_pulleys(self._idx, d.qpos, self._b, self._a, self._swivel, d.mocap_quat)
            mujoco.mj_forward(m, d)
            dqp = self._idx[drive_loop.I_DRUM_QP:drive_loop.I_DRUM_QP + 6]
            L_path = d.ten_length[self._tendon] - DRUM_RAIL  # drum joints at zero
            EA = self._par[drive_loop.P_EA]
            d.qpos[dqp] = L_path * EA / (EA + T) - FREE_LENGTH_OFFSET
            d.qvel[self._idx[drive_loop.I_DRUM_QV:drive_loop.I_DRUM_QV + 6]] = d.ten_velocity[self._tendon]
            self._par[drive_loop.P_SIGMA_HOME] = d.qpos[dqp]
            l_point = self.robot.cable_lengths(np.asarray(p, float), quaternion_to_matrix(np.asarray(quat, float)))
            ea = self.config.nominal_EA if nominal_EA is None else nominal_EA
            self._par[drive_loop.P_ENC_HOME] = l_point * ea / (ea + T)
            drive_loop.set_elastics(self._idx, self._par, self._scal, d.qpos, m.actuator_biasprm)
        mujoco.mj_forward(m, d)

    def servo(self, ff, length_ref, rate_ref, kp: float, kd: float, length_offset=None, rate_offset=None,
              command_floor_N: float | None = None) -> ServoResult:
        """Run len(ff) control steps: the drives track the set-points (n, 6) with PD gains kp
        [N/m] and kd [N s/m] on their measurements, adding the feedforward ff [N].

        length_offset, rate_offset (n, 6): an offset added to the length and rate set-points
        (whoever computes it); command_floor_N: the offset may not lower a drive command below
        min(command_floor_N, the command without it) (None: no floor). Where it would, it is cut
        there, and `offset_limited` says at which steps."""
        ff = np.ascontiguousarray(ff, dtype=float)
        n = ff.shape[0]
        offsets = [(name, arr) for name, arr in (("length_offset", length_offset),
                                                   ("rate_offset", rate_offset)) if arr is not None]
        for name, arr in [("ff", ff), ("length_ref", length_ref), ("rate_ref", rate_ref)] + offsets:
            if np.shape(arr) != (n, 6):
                raise ValueError(f"{name} must have shape ({n}, 6); got {np.shape(arr)}")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{name} must be finite")
        floor = command_floor("command_floor_N", command_floor_N)
        res = self.servo_unchecked(ff, np.ascontiguousarray(length_ref, dtype=float),
                                   np.ascontiguousarray(rate_ref, dtype=float), float(kp), float(kd),
                                   *(None if r is None else np.ascontiguousarray(r, dtype=float)
                                     for r in (length_offset, rate_offset)), floor)
        return res.copy()

    def servo_unchecked(self, ff, length_ref, rate_ref, kp: float, kd: float, length_offset=None,
                        rate_offset=None, command_floor_N: float = -math.inf) -> ServoResult:
        """servo() for callers that pass C-contiguous float64 (n, 6) arrays they have checked
        (None offsets: zero) and a float floor (-inf: none); the result's arrays are buffers
        reused by the next call of the same length."""
        out_t, out_f, out_u, out_p = self.drive(ff, length_ref, rate_ref, kp, kd, length_offset, rate_offset,
                                                command_floor_N)
        return ServoResult(tension=out_t, slack=out_f[:, 0] > 0, cable_slack=out_f[:, 3:] > 0,
                           saturated=out_f[:, 1] > 0, command=out_u,
                           pose=out_p, offset_limited=out_f[:, 2] > 0)

    def drive_arguments(self, n: int) -> tuple:
        """drive()'s arguments of the drive loop but the set-points, offsets, floor and gains, for
        a compiled caller that runs it itself (the env's one-call step): mj_step's address, the
        model's and data's pointers and arrays, the plant's state, then the measurement's scratch
        (q_scratch, length, rate, r_eff) and drive()'s buffers for n drive steps
        (drive_buffers)."""
        m, d = self.model, self.data
        return (drive_loop.MJ_STEP, m._address, d._address, self._idx, self._par, self._scal, d.qpos, d.qvel,
                d.ctrl, d.mocap_quat, m.actuator_biasprm, d.actuator_force, self._b, self._a, self._q_state,
                self._swivel, self._q_scratch, self._length, self._rate, self._r_eff, *self.drive_buffers(n))

    def drive_buffers(self, n: int) -> tuple:
        """The buffers the drive loop fills over n drive steps (drive()'s result): tension (n, 6),
        flags (n, 9), command (n, 6), pose (n, 7)."""
        return self._buffer(n)[:4]

    def _buffer(self, n: int) -> tuple:
        buf = self._buffers.get(n)
        if buf is None:
            buf = self._buffers[n] = (np.empty((n, 6)), np.empty((n, 9)), np.empty((n, 6)), np.empty((n, 7)),
                                      np.zeros((n, 6)))
        return buf

    def drive(self, ff, length_ref, rate_ref, kp: float, kd: float, length_offset=None, rate_offset=None,
              command_floor_N: float = -math.inf) -> tuple:
        """servo_unchecked's drive loop alone: its buffers (tension (n, 6), flags (n, 9): any
        cable slack, any drum torque-limited, any offset limited, each cable slack; command
        (n, 6); pose (n, 7)), reused by the next call of the same length."""
        out_t, out_f, out_u, out_p, zeros = self._buffer(ff.shape[0])
        dl = zeros if length_offset is None else length_offset
        dr = zeros if rate_offset is None else rate_offset
        m, d = self.model, self.data
        drive_loop.run_servo(drive_loop.MJ_STEP, m._address, d._address, self._idx, self._par, self._scal, d.qpos,
                             d.qvel, d.ctrl, d.mocap_quat, m.actuator_biasprm, d.actuator_force, self._b, self._a,
                             self._q_state, self._swivel, ff, length_ref, rate_ref, dl, dr, float(command_floor_N),
                             kp, kd, out_t, out_f, out_u, out_p)
        return out_t, out_f, out_u, out_p

    def step(self, command) -> ServoResult:
        """Hold six drive commands [N] for one control period, with no feedback."""
        u = np.asarray(command, dtype=float)
        if u.shape != (6,):
            raise ValueError(f"command must have shape (6,); got {u.shape}")
        if not np.all(np.isfinite(u)):
            raise ValueError(f"command must be finite; got {u.tolist()}")
        res = self.servo_unchecked(np.ascontiguousarray(u[None], dtype=float), self._zeros, self._zeros, 0.0, 0.0)
        return res.copy()
