r"""An independent plant: the Falcon as a closed-chain MuJoCo multibody model.

The simulator of :mod:`falconlfd.sim` integrates the very model the controllers use
(paper eq. 4 with Table 1's structure). This plant shares none of that: it is a MuJoCo
model of the mechanism itself, so identification and control can be checked against a
plant whose structure the controller does not share. It implements
:class:`falconlfd.plant.Plant` (``--device mujoco``); MuJoCo is the optional extra
``mujoco`` (``pip install 'falconlfd[mujoco]'``).

Mechanism (per leg i, in the leg frame of FALCON.md section 2, axes U, V, W with U, V
rotated by the base angle :math:`\phi_i` about z):

* the **input link** (length ``a``) turns about the motor axis (parallel to V through
  ``(u, v, w) = (-c, -f, 0)``); the joint carries the **rotor inertia** reflected through
  the capstan (``armature``), **viscous damping** and **Coulomb friction** (MuJoCo's
  ``frictionloss``, a dry-friction constraint that sticks), and the motor;
* a **knee** link turns about a parallel axis at the elbow and carries the top bar of the
  **parallelogram**, offset ``d`` along the knee's direction;
* two **rods** of length ``b`` hinge on the top bar about the normal of the
  parallelogram's plane; the **bottom bar** hangs from the first rod, and the second
  rod's end is tied to the bottom bar by an equality constraint (``connect``): the loop
  of the parallelogram is closed by a constraint, not by the tree;
* the bottom bar reaches the effector at offset ``e`` through a hinge about V, and is
  welded to the **effector** (a free body): three such legs close the mechanism, and
  the effector translates.

Every link has a mass of its own (:class:`MujocoConfig`), none taken from Table 1: the
lumped parameters a least-squares fit finds on this plant (c_m, varphi, c_I, c_d, c_s, m)
come out near the paper's but not equal to them, and some of the dynamics (the rods'
and knees' inertia, the gravity of the distal links) has no counterpart in the model's
regressor at all.

Torques cross the protocol in model counts; the motor's gear is
:data:`falconlfd.units.NEWTON_METRES_PER_COUNT` (one count = 1e-4 N m). Commands are
rounded and clamped like the firmware's (``integer_torque``). Readings are encoder ticks
(FALCON.md section 5) with optional Gaussian noise before rounding.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .geometry import GEOMETRY, HOME
from .kinematics import _OFFSET_RAD, _RAD_PER_TICK, in_workspace, leg_angles
from .plant import PlantBase, PlantError, Reading, _new_reading
from .units import FIRMWARE_LIMIT, GRAMS_PER_MASS_UNIT, NEWTON_METRES_PER_COUNT

__all__ = ["MujocoConfig", "MujocoFalcon", "mujoco_available", "model_xml"]

#: kg per model mass unit (0.1 g).
_KG_PER_MASS_UNIT = GRAMS_PER_MASS_UNIT * 1e-3


def _finite3(a: np.ndarray) -> bool:
    """``np.all(np.isfinite(a))`` for a float array of shape (3,), on its three floats."""
    a0, a1, a2 = a.tolist()
    return math.isfinite(a0) and math.isfinite(a1) and math.isfinite(a2)


def mujoco_available() -> bool:
    """Whether the ``mujoco`` package (the optional extra) can be imported."""
    try:
        import mujoco  # noqa: F401
    except ImportError:
        return False
    return True


def _import_mujoco():
    try:
        import mujoco
    except ImportError:
        raise InputError("the MuJoCo plant needs the optional extra 'mujoco': "
                         "pip install 'falconlfd[mujoco]'") from None
    return mujoco


@dataclass(frozen=True)
class MujocoConfig:
    """Masses, drive and integration settings of the MuJoCo Falcon (SI units).

    The defaults are this model's own estimate of the mechanism (not Table 1): a light
    input link with a boss off its axis, aluminium-like rods, a grip of about 20 g, and a
    motor whose rotor inertia through the 7.7:1 capstan dominates the joint inertia.

    Attributes
    ----------
    dt : float
        Control period (s); the torque is held over it.
    substeps : int
        MuJoCo steps per control period.
    arm_mass, boss_mass : float
        Input link: a uniform rod along the link (kg) and a boss (kg) at ``boss_radius`` (m)
        and ``boss_angle`` (rad) off the link's axis in the leg plane.
    knee_mass, rod_mass, bar_mass : float
        Knee block at the elbow, each parallelogram rod, the bottom bar (kg).
    effector_mass : float
        The effector with its grip (kg).
    bar_half_width : float
        Half the width of the parallelogram (m), along the bars.
    armature : float
        Rotor inertia reflected to the joint (kg m^2).
    damping : float
        Viscous damping of the motor joint (N m s/rad).
    frictionloss : float
        Coulomb friction of the motor joint (N m).
    passive_damping : float
        Small damping of the passive joints (N m s/rad).
    integer_torque : bool
        Round commands to integer counts and clamp them at ``torque_limit``.
    torque_limit : float
        Firmware command limit (counts).
    noise_ticks : float
        Standard deviation of Gaussian encoder noise (ticks) added before rounding.
    constraint_timeconst : float
        Time constant (s) of the closure constraints (MuJoCo ``solref``).
    """

    dt: float = 0.001
    substeps: int = 4
    arm_mass: float = 0.015
    boss_mass: float = 0.030
    boss_radius: float = 0.030
    boss_angle: float = math.radians(40.0)
    knee_mass: float = 0.008
    rod_mass: float = 0.004
    bar_mass: float = 0.006
    effector_mass: float = 0.022
    bar_half_width: float = 0.0125
    armature: float = 4.2e-4
    damping: float = 3.0e-3
    frictionloss: float = 0.0100
    passive_damping: float = 1.0e-6
    integer_torque: bool = True
    torque_limit: float = float(FIRMWARE_LIMIT)
    noise_ticks: float = 0.0
    constraint_timeconst: float = 0.001

    def __post_init__(self) -> None:
        if not (0.0 < self.dt <= 0.01):
            raise InputError(f"mujoco dt must be in (0, 0.01] s, got {self.dt!r}")
        if int(self.substeps) != self.substeps or self.substeps < 1:
            raise InputError(f"mujoco substeps must be a positive whole number, got {self.substeps!r}")
        for name in ("arm_mass", "boss_mass", "knee_mass", "rod_mass", "bar_mass", "effector_mass",
                     "armature"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise InputError(f"mujoco {name} must be positive, got {v!r}")
        for name in ("damping", "frictionloss", "passive_damping", "noise_ticks"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise InputError(f"mujoco {name} must be non-negative, got {v!r}")
        if self.constraint_timeconst < 2 * self.dt / self.substeps:
            raise InputError("mujoco constraint_timeconst must be at least two physics steps, got "
                             f"{self.constraint_timeconst!r}")
        if self.torque_limit <= 0:
            raise InputError(f"mujoco torque_limit must be positive, got {self.torque_limit!r}")

    def scaled(self, factor: float) -> MujocoConfig:
        """Every mass, the rotor inertia, damping and friction times ``factor`` (a mismatch)."""
        from dataclasses import replace

        names = ("arm_mass", "boss_mass", "knee_mass", "rod_mass", "bar_mass", "effector_mass",
                 "armature", "damping", "frictionloss")
        return replace(self, **{n: getattr(self, n) * factor for n in names})


# --------------------------------------------------------------------------------------
# model construction
def _leg_frames(p: np.ndarray) -> list[dict[str, np.ndarray]]:
    """World points and directions of each leg's links with the effector at ``p``."""
    g = GEOMETRY
    th = leg_angles(p)
    legs = []
    for i, phi in enumerate(g.phi):
        U = np.array([math.cos(phi), math.sin(phi), 0.0])
        V = np.array([-math.sin(phi), math.cos(phi), 0.0])
        W = np.array([0.0, 0.0, 1.0])
        t1, t2, t3 = th[i]
        origin = g.r * U + g.s * V
        M = origin - g.c * U - g.f * V  # motor axis point
        D1 = math.cos(t1) * U + math.sin(t1) * W
        D2 = math.cos(t2) * U + math.sin(t2) * W
        E = M + g.a * D1
        T = E + g.d * D2
        R = math.cos(t3) * V + math.sin(t3) * D2
        N = np.cross(V, D2)
        B = T + g.b * R
        P = B + g.e * D2
        legs.append(dict(U=U, V=V, W=W, M=M, D1=D1, D2=D2, E=E, T=T, R=R, N=N, B=B, P=P,
                         theta=np.array([t1, t2, t3])))
    return legs


def _frame(x_axis: np.ndarray, y_axis: np.ndarray) -> np.ndarray:
    x = x_axis / np.linalg.norm(x_axis)
    y = y_axis - x * (x @ y_axis)
    y /= np.linalg.norm(y)
    return np.column_stack([x, y, np.cross(x, y)])


def _quat(R: np.ndarray) -> str:
    # rotation matrix to (w, x, y, z), Shepperd's method
    t = np.trace(R)
    if t > 0:
        w = math.sqrt(1.0 + t) / 2
        q = [w, (R[2, 1] - R[1, 2]) / (4 * w), (R[0, 2] - R[2, 0]) / (4 * w), (R[1, 0] - R[0, 1]) / (4 * w)]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        r = math.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = [0.0] * 4
        q[0] = (R[k, j] - R[j, k]) / (2 * r)
        q[1 + i] = r / 2
        q[1 + j] = (R[j, i] + R[i, j]) / (2 * r)
        q[1 + k] = (R[k, i] + R[i, k]) / (2 * r)
    return " ".join(f"{v:.15g}" for v in q)


def _v(x) -> str:
    return " ".join(f"{float(c):.15g}" for c in x)


def model_xml(config: MujocoConfig | None = None, *, home=HOME) -> str:
    """The MJCF text of the closed-chain Falcon, assembled at ``home`` (the reference pose).

    Every joint angle is zero at ``home``; the constraints are exactly satisfied there.
    """
    cfg = config or MujocoConfig()
    g = GEOMETRY
    p = np.asarray(home, dtype=float)
    h = cfg.bar_half_width
    h_phys = cfg.dt / cfg.substeps
    body = []
    eq = []
    act = []
    for i, L in enumerate(_leg_frames(p)):
        n = i + 1
        Rw_up = _frame(L["D1"], L["V"])
        Rw_knee = _frame(L["D2"], L["V"])
        Rw_rod = _frame(L["R"], np.cross(L["N"], L["R"]))
        # relative frames (child in parent)
        knee_pos = Rw_up.T @ (L["E"] - L["M"])
        knee_quat = Rw_up.T @ Rw_knee
        rodA_pos = Rw_knee.T @ (L["T"] + h * L["V"] - L["E"])
        rodB_pos = Rw_knee.T @ (L["T"] - h * L["V"] - L["E"])
        rod_quat = Rw_knee.T @ Rw_rod
        bot_pos = Rw_rod.T @ (g.b * L["R"])
        bot_quat = Rw_rod.T @ Rw_knee
        tip_pos = Rw_knee.T @ (L["P"] - (L["T"] + h * L["V"] + g.b * L["R"]))
        tip_quat = Rw_knee.T  # the tip is world-aligned, like the effector
        n_knee = Rw_knee.T @ L["N"]  # rod axis N in the knee and bottom frames
        bar_end = Rw_knee.T @ (-2 * h * L["V"])  # rod B's end in the bottom frame
        boss = (cfg.boss_radius * math.cos(cfg.boss_angle), 0.0, cfg.boss_radius * math.sin(cfg.boss_angle))
        v_tip = L["V"]  # tip hinge axis in world = tip frame
        body.append(f"""
    <body name="upper{n}" pos="{_v(L['M'])}" quat="{_quat(Rw_up)}">
      <joint name="motor{n}" type="hinge" axis="0 -1 0" armature="{cfg.armature:.9g}"
             damping="{cfg.damping:.9g}" frictionloss="{cfg.frictionloss:.9g}"/>
      <geom type="capsule" fromto="0 0 0 {g.a:.9g} 0 0" size="0.004" mass="{cfg.arm_mass:.9g}"/>
      <geom type="sphere" pos="{_v(boss)}" size="0.006" mass="{cfg.boss_mass:.9g}"/>
      <body name="knee{n}" pos="{_v(knee_pos)}" quat="{_quat(knee_quat)}">
        <joint name="knee{n}" type="hinge" axis="0 -1 0" damping="{cfg.passive_damping:.9g}"/>
        <geom type="box" pos="{g.d / 2:.9g} 0 0" size="{g.d / 2:.9g} {h:.9g} 0.003"
              mass="{cfg.knee_mass:.9g}"/>
        <body name="rodA{n}" pos="{_v(rodA_pos)}" quat="{_quat(rod_quat)}">
          <joint name="rodA{n}" type="hinge" axis="0 0 1" damping="{cfg.passive_damping:.9g}"/>
          <geom type="capsule" fromto="0 0 0 {g.b:.9g} 0 0" size="0.002" mass="{cfg.rod_mass:.9g}"/>
          <body name="bottom{n}" pos="{_v(bot_pos)}" quat="{_quat(bot_quat)}">
            <joint name="bottom{n}" type="hinge" axis="{_v(n_knee)}" damping="{cfg.passive_damping:.9g}"/>
            <geom type="capsule" fromto="0 0 0 {_v(bar_end)}" size="0.003" mass="{cfg.bar_mass:.9g}"/>
            <body name="tip{n}" pos="{_v(tip_pos)}" quat="{_quat(tip_quat)}">
              <joint name="tip{n}" type="hinge" axis="{_v(v_tip)}" damping="{cfg.passive_damping:.9g}"/>
              <geom type="sphere" size="0.002" mass="0.0005" contype="0" conaffinity="0"/>
            </body>
          </body>
        </body>
        <body name="rodB{n}" pos="{_v(rodB_pos)}" quat="{_quat(rod_quat)}">
          <joint name="rodB{n}" type="hinge" axis="0 0 1" damping="{cfg.passive_damping:.9g}"/>
          <geom type="capsule" fromto="0 0 0 {g.b:.9g} 0 0" size="0.002" mass="{cfg.rod_mass:.9g}"/>
        </body>
      </body>
    </body>""")
        eq.append(f'    <connect body1="rodB{n}" body2="bottom{n}" anchor="{g.b:.9g} 0 0"/>')
        eq.append(f'    <weld body1="tip{n}" body2="effector"/>')
        act.append(f'    <motor name="motor{n}" joint="motor{n}" gear="{NEWTON_METRES_PER_COUNT:.9g}"/>')
    tc = cfg.constraint_timeconst
    return f"""<mujoco model="novint_falcon_closed_chain">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{h_phys:.9g}" gravity="0 -9.81 0" integrator="implicitfast" solver="Newton"
          iterations="60" tolerance="1e-12" cone="pyramidal">
    <flag contact="disable"/>
  </option>
  <default>
    <geom contype="0" conaffinity="0" density="0"/>
    <equality solref="{tc:.9g} 1" solimp="0.99 0.999 0.0001"/>
  </default>
  <worldbody>
    <body name="effector" pos="{_v(p)}">
      <freejoint name="effector"/>
      <geom type="sphere" size="0.01" mass="{cfg.effector_mass:.9g}"/>
    </body>{''.join(body)}
  </worldbody>
  <equality>
{chr(10).join(eq)}
  </equality>
  <actuator>
{chr(10).join(act)}
  </actuator>
</mujoco>
"""


# --------------------------------------------------------------------------------------
class MujocoFalcon(PlantBase):
    """The closed-chain MuJoCo Falcon as a :class:`~falconlfd.plant.Plant` in virtual time.

    Parameters
    ----------
    config : MujocoConfig, optional
        Masses, drive and integration settings.
    payload : callable, optional
        Payload over time (model mass units, 0.1 g each), e.g. a
        :class:`~falconlfd.sim.PayloadSchedule`; it is added to the effector's mass.
    seed : int, optional
        Seed of the encoder noise.
    start : array-like, shape (3,), optional
        Where :meth:`reset` places the effector (default mid-workspace).
    f_ext : callable, optional
        External Cartesian load ``f_ext(t, x, v) -> (3,)`` in counts/m, as
        :class:`~falconlfd.sim.FalconSimulator`'s (an obstacle of :mod:`falconlfd.obstacles`):
        the effector is pushed by ``-f_ext`` (1e-4 N per count/m), evaluated at every
        physics step.
    """

    realtime = False
    name = "MuJoCo Falcon"

    def __init__(self, config: MujocoConfig | None = None, *, payload: Callable[[float], float] | None = None,
                 seed: int | None = None, start=None, f_ext: Callable | None = None) -> None:
        mujoco = _import_mujoco()
        self._f_ext = f_ext
        self._mj = mujoco
        self.config = config or MujocoConfig()
        self.dt = float(self.config.dt)
        self.start = np.array(HOME if start is None else start, dtype=float)
        self.payload = payload or (lambda t: 0.0)
        self._rng = np.random.default_rng(seed)
        self.model = mujoco.MjModel.from_xml_string(model_xml(self.config))
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._home_theta = np.array([L["theta"] for L in _leg_frames(np.asarray(HOME))])
        jid = lambda name: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)  # noqa: E731
        self._qadr = {name: int(m.jnt_qposadr[jid(name)]) for n in (1, 2, 3)
                      for name in (f"motor{n}", f"knee{n}", f"rodA{n}", f"bottom{n}", f"tip{n}", f"rodB{n}")}
        self._vadr = {name: int(m.jnt_dofadr[jid(name)]) for name in self._qadr}
        self._motor_q = np.array([self._qadr[f"motor{n}"] for n in (1, 2, 3)])
        self._motor_v = np.array([self._vadr[f"motor{n}"] for n in (1, 2, 3)])
        fj = jid("effector")
        self._free_q = int(m.jnt_qposadr[fj])
        self._free_v = int(m.jnt_dofadr[fj])
        self._eff = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "effector")
        self._eff_mass = float(m.body_mass[self._eff])
        self._tau = np.zeros(3)
        self._k = 0
        self._closed = False

    @property
    def t(self) -> float:
        """Simulated time (s)."""
        return self._k * self.dt

    @property
    def lumped_mass(self) -> float:
        """Total mass of the moving parts below the knees plus the effector (model mass units);
        a rough counterpart of Table 1's m, for reports."""
        m = self.model
        names = ["effector"] + [f"{b}{n}" for n in (1, 2, 3) for b in ("rodA", "rodB", "bottom", "tip")]
        kg = sum(float(m.body_mass[self._mj.mj_name2id(m, self._mj.mjtObj.mjOBJ_BODY, b)]) for b in names)
        return kg / _KG_PER_MASS_UNIT

    # ------------------------------------------------------------------ protocol
    def reset(self, p0=None, *, seed: int | None = None) -> Reading:
        """Place the effector at ``p0`` (default :attr:`start`) at rest and return a reading;
        ``seed`` reseeds the sensor noise (same seed, same run)."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        mj = self._mj
        p = np.array(self.start if p0 is None else p0, dtype=float)
        if p.shape != (3,) or not in_workspace(p, margin=0.0):
            raise InputError(f"MuJoCo Falcon start point {p} is not a reachable point of shape (3,)")
        mj.mj_resetData(self.model, self.data)
        self._set_pose(p)
        self._k = 0
        self._tau[:] = 0.0
        self.data.ctrl[:] = 0.0
        self.model.body_mass[self._eff] = self._eff_mass + float(self.payload(0.0)) * _KG_PER_MASS_UNIT
        mj.mj_forward(self.model, self.data)
        self._closed = False
        return self._reading()

    def step(self, tau, leds: int = 0) -> Reading:
        """Hold ``tau`` (3 counts) for one period and return the reading after it."""
        if self._closed:
            raise PlantError("MuJoCo Falcon is closed; call reset() first")
        tau = np.asarray(tau, dtype=float)
        if tau.shape != (3,) or not _finite3(tau):
            raise InputError(f"torque must be 3 finite counts, got {tau!r}")
        cfg = self.config
        if cfg.integer_torque:  # np.clip(np.rint(tau), -lim, lim), the clamp on the three floats
            tau = np.rint(tau)
            lim = cfg.torque_limit
            for i, ti in enumerate(tau.tolist()):
                if not -lim <= ti <= lim:
                    tau[i] = lim if ti > lim else -lim
        self._tau[:] = tau
        self.data.ctrl[:] = tau
        t_mid = self._k * self.dt + 0.5 * self.dt  # self.t + dt / 2
        self.model.body_mass[self._eff] = self._eff_mass + float(self.payload(t_mid)) * _KG_PER_MASS_UNIT
        mj = self._mj
        h_phys = self.dt / cfg.substeps
        for i in range(cfg.substeps):
            if self._f_ext is not None:  # an obstacle: the force on the effector, N
                d = self.data
                x = d.qpos[self._free_q:self._free_q + 3]
                v = d.qvel[self._free_v:self._free_v + 3]
                d.xfrc_applied[self._eff, :3] = -NEWTON_METRES_PER_COUNT * np.asarray(
                    self._f_ext(self.t + i * h_phys, x, v), dtype=float)
            mj.mj_step(self.model, self.data)
        self._k += 1
        if not np.isfinite(self.data.qpos).all():
            raise PlantError(f"MuJoCo Falcon diverged at t = {self.t:.3f} s")
        return self._reading()

    def write_zero(self, leds: int = 0) -> None:
        """Hold zero torque from now on (no time passes)."""
        self._tau[:] = 0.0
        self.data.ctrl[:] = 0.0

    def close(self) -> None:
        """Zero torque; idempotent."""
        self._tau[:] = 0.0
        self.data.ctrl[:] = 0.0
        self._closed = True

    # ------------------------------------------------------------------ internals
    def _set_pose(self, p: np.ndarray) -> None:
        qpos = self.data.qpos
        th = np.array([L["theta"] for L in _leg_frames(p)]) - self._home_theta
        for i, n in enumerate((1, 2, 3)):
            d1, d2, d3 = th[i]
            qpos[self._qadr[f"motor{n}"]] = d1
            qpos[self._qadr[f"knee{n}"]] = d2 - d1
            qpos[self._qadr[f"rodA{n}"]] = d3
            qpos[self._qadr[f"rodB{n}"]] = d3
            qpos[self._qadr[f"bottom{n}"]] = -d3
            qpos[self._qadr[f"tip{n}"]] = d2
        qpos[self._free_q:self._free_q + 3] = p
        qpos[self._free_q + 3:self._free_q + 7] = (1.0, 0.0, 0.0, 0.0)
        self.data.qvel[:] = 0.0

    def _reading(self) -> Reading:
        d = self.data
        q = self._home_theta[:, 0] + d.qpos[self._motor_q]
        qd = d.qvel[self._motor_v].copy()
        x = d.qpos[self._free_q:self._free_q + 3].copy()
        v = d.qvel[self._free_v:self._free_v + 3].copy()
        if not in_workspace(x, margin=0.0):
            raise PlantError(f"MuJoCo Falcon's effector left the reach at t = {self.t:.3f} s "
                             f"(x = {np.array2string(x, precision=4)} m)")
        raw = (q - _OFFSET_RAD) / _RAD_PER_TICK
        if self.config.noise_ticks > 0:
            raw = raw + self._rng.normal(scale=self.config.noise_ticks, size=3)
        r0, r1, r2 = raw.tolist()  # round() of a float is the int int(round(float(c))) gave
        t = self._k * self.dt  # self.t
        truth = {"x": x, "v": v, "q": q, "qd": qd, "payload": float(self.payload(t)),
                 "tau": self._tau.copy()}
        return _new_reading(t, (round(r0), round(r1), round(r2)), 0, True, None, None, truth)
