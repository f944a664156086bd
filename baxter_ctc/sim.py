"""MuJoCo Baxter with velocity-servoed joints: the plant that both the batch runner and sim_node step.

The real Baxter takes joint velocity commands, holds when commands stop, and compensates gravity
in firmware. This sim reproduces those traits: each joint is a velocity servo (force-limited to
its peak torque), commands are clamped to the speed limits, and a guard scales any command that
would carry a joint into its angle limit, so no command, however bad, drives a joint past it.
A stop from speed (hold, a zero command) is ramped so that no joint is pushed past its speed
limit by the others' braking either.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields

import numba
import numpy as np

from .kernels import IN1, IN2, OUT1
from .model import DEFAULT_ARMATURE, DEFAULT_KV, RIGHT_ARM_JOINTS, build_mujoco_model, read_limits
from .schema import setting

#: The guard stops each joint this far inside its angle limit (rad): the servo's response and the
#: other joints' reactions carry it up to ~0.25 mrad further (measured, test_sim), so the true
#: limit is never passed. The methods plan 5 mrad inside (robot.joint_limit_margin).
GUARD_MARGIN = 5e-4

#: A servo whose speed step would overshoot its speed limit at peak torque gets a reference this
#: fraction of the torque limit away from its speed: unclamped, MuJoCo damps it implicitly.
UNCLAMPED_TORQUE = 0.95

#: A command change that would keep some servo at its peak torque, made while some joint runs
#: faster than RAMP_SPEED of its limit, is ramped (see BaxterSim._ramp), all joints together, at
#: the rate whose torques take RAMP_TORQUE of each joint's peak: the rest is left for the servos'
#: tracking. 0.9 stops the arm from full speed in 0.23 s; 1.0 measured no worse.
RAMP_TORQUE = 0.9
#: Stopping all joints at once from full speed pushed the shoulder 0.35-0.45 of its limit past its
#: speed; from a quarter of full speed (a quarter of the momentum) that is ~0.1, far inside it.
RAMP_SPEED = 0.25


@numba.njit(cache=True, nogil=True)
def _overshoot_bound(u_j: float, qd_j: float, overshoot: np.ndarray, j: int, step: float) -> bool:
    """Joint j's term of :meth:`BaxterSim._eased`'s cheap bound, its operations in their order."""
    kv, effort, inv_armature, vmax = overshoot[0, j], overshoot[1, j], overshoot[2, j], overshoot[3, j]
    gain = step * effort * inv_armature
    return abs(kv * (u_j - qd_j)) > effort and (
        abs(qd_j) + gain > vmax or gain > abs(u_j - qd_j) + effort / kv
    )


@numba.njit(
    numba.types.boolean(IN1, IN1, IN1, IN1, IN2, IN2, numba.types.float64, numba.types.float64, OUT1),
    cache=True,
    nogil=True,
)
def _guard_into(u, q, qd, m_diag, guard, overshoot, tau, step, out) -> bool:
    """:meth:`BaxterSim.guarded` before easing, compiled (one signature, loaded at import): the
    plain-float operations of the array form in its order, so the same bits. True when some
    servo at peak torque might pass its speed limit or its reference within ``step`` s, the
    cheap bound of :meth:`BaxterSim._eased` (M >= diag(armature), so (M^-1)_jj <= 1 / armature_j).
    ``guard``: rows half effort, upper and lower bound, speed limit; ``overshoot``: rows kv,
    effort, 1 / armature, speed limit. Why: it runs every physics step, and in Python floats
    it took more than half of a step's 13 us."""
    may_overshoot = False
    for j in range(u.shape[0]):
        m = m_diag[j]
        a = guard[0, j] / (m if m > 1e-9 else 1e-9)  # a quarter of 2 a_max d
        # past a limit (d < 0) the first term wins: back in at |d| / tau
        d_hi, d_lo = guard[1, j] - q[j], q[j] - guard[2, j]
        lo_a, lo_b = d_lo / tau, math.sqrt(a * abs(d_lo))
        hi_a, hi_b = d_hi / tau, math.sqrt(a * abs(d_hi))
        low = -(lo_a if lo_a < lo_b else lo_b)
        high = hi_a if hi_a < hi_b else hi_b
        v = u[j] if u[j] > low else low
        v = v if v < high else high
        s = qd[j]
        if abs(s) > guard[3, j]:  # mirror the reference about the speed limit: the servo brakes
            mirrored = 2.0 * (1.0 if s > 0 else -1.0) * guard[3, j] - s
            if s > 0:
                v = v if v < mirrored else mirrored
            else:
                v = v if v > mirrored else mirrored
        out[j] = v
        may_overshoot = may_overshoot or _overshoot_bound(v, s, overshoot, j, step)
    return may_overshoot


@numba.njit(numba.types.boolean(IN1, IN1, IN2, numba.types.float64), cache=True, nogil=True)
def _may_overshoot(u, qd, overshoot, step) -> bool:
    """:func:`_guard_into`'s bound for a reference of its own."""
    for j in range(u.shape[0]):
        if _overshoot_bound(u[j], qd[j], overshoot, j, step):
            return True
    return False


@numba.njit(
    numba.types.boolean(
        IN1, IN1, IN1, IN1, IN2, numba.types.float64, numba.types.float64, numba.types.float64
    ),
    cache=True,
    nogil=True,
)
def _far_from_limits(u, q, qd, m_diag, idle, n_steps, dt, tau) -> bool:
    """:meth:`BaxterSim._guard_idle` before its easing test, compiled: every joint stays out of the
    guard's reach for ``n_steps`` at its speed limit and ``u`` is below the guard's admissible
    speed there. ``idle``: rows upper and lower limit, speed limit, effort. The Python floats'
    operations in their order (the same decisions); it ran on each period of a batch run."""
    for j in range(u.shape[0]):
        vmax = idle[2, j]
        reach = vmax * n_steps * dt
        d_hi = idle[0, j] - GUARD_MARGIN - q[j] - reach
        d_lo = q[j] - idle[1, j] - GUARD_MARGIN - reach
        if d_hi <= 0.0 or d_lo <= 0.0 or abs(qd[j]) > 0.9 * vmax:
            return False
        # the inertia may grow a little along the way: take half the deceleration
        m = m_diag[j]
        a = 0.25 * idle[3, j] / (m if m > 1e-9 else 1e-9)
        hi_a, hi_b = d_hi / tau, math.sqrt(a * d_hi)
        lo_a, lo_b = d_lo / tau, math.sqrt(a * d_lo)
        if not (u[j] <= (hi_a if hi_a < hi_b else hi_b) and -u[j] <= (lo_a if lo_a < lo_b else lo_b)):
            return False
    return True


class CommandError(ValueError):
    """A velocity command that is not safe to apply (NaN, inf, wrong length, unknown joint)."""


@dataclass
class SimPhysics:
    """The sim's own settings, with their schema (default, unit, range, meaning).

    The experiment's ``sim:`` section (:class:`baxter_ctc.config.SimSection`) and sim_node's
    parameters inherit these fields, so a new sim setting is declared here once and reaches the
    YAML, the ROS parameters and :class:`BaxterSim` through :meth:`SimSettings.of`.
    """

    timestep: float = setting(0.001, doc="physics step", unit="s", lo=1e-5, hi=0.01)
    kv: list[float] = setting(
        list(DEFAULT_KV),
        doc="velocity-servo gains per joint",
        unit="N m s/rad",
        lo=0.0,
        lo_open=True,
        length=7,
    )
    armature: list[float] = setting(
        list(DEFAULT_ARMATURE), doc="reflected rotor inertia per joint", unit="kg m^2", lo=0.0, length=7
    )
    gravity_compensation: bool = setting(True, doc="compensate gravity as Baxter's firmware does")
    #: Near a limit the admissible speed toward it is (distance to limit) / limit_guard_time,
    #: which the servo can always obey.
    limit_guard_time: float = setting(
        0.02, doc="time constant of the approach to an angle limit", unit="s", lo=0.001, hi=1.0
    )
    servo_lag: float = setting(
        0.0,
        doc="time constant of a first-order lag of each servo's speed tracking (0: none)",
        unit="s",
        lo=0.0,
        hi=1.0,
    )
    #: Solvers land a hair outside their bounds: up to the tolerance a command is clamped.
    velocity_tolerance: float = setting(
        0.01,
        doc="commands faster than (1 + this) x the speed limit are "
        "refused like a NaN; slower ones are clamped to the limit",
        lo=0.0,
        hi=1.0,
    )


@dataclass
class SimSettings(SimPhysics):
    """What :class:`BaxterSim` is built from: the physics, and the robot's model and speed limits."""

    urdf: str | None = None  # None: the packaged models/baxter.urdf
    velocity_limits: Sequence[float] | None = None  # None: the URDF's

    @classmethod
    def of(
        cls, physics: SimPhysics, urdf: str | None = None, velocity_limits: Sequence[float] | None = None
    ) -> SimSettings:
        """The settings of a validated ``sim:`` section (or sim_node's parameters), field by field."""
        values = {f.name: getattr(physics, f.name) for f in fields(SimPhysics)}
        return cls(**values, urdf=urdf, velocity_limits=velocity_limits)


def _index(adr: np.ndarray) -> slice | np.ndarray:
    """A run of consecutive addresses as a slice (a view, no gather), else the addresses."""
    if adr.size and np.array_equal(adr, np.arange(adr[0], adr[0] + adr.size)):
        return slice(int(adr[0]), int(adr[0]) + adr.size)
    return adr


class _GuardFloats:
    """The guard's per-joint constants, fixed at construction: arrays for its compiled parts
    (:func:`_guard_into`, :func:`_may_overshoot`, :func:`_far_from_limits`), plain floats for the
    part in Python (:meth:`BaxterSim._eased`), and the state's addresses as slices.

    Why: the guard runs every physics step; on 7 joints one compiled call (or, for the easing,
    plain floats) is several times cheaper than a dozen small numpy calls, and computes the same
    IEEE operations.
    """

    def __init__(self, sim: BaxterSim) -> None:
        self.qadr = _index(sim._qadr)
        self.dadr = _index(sim._dadr)
        self.act = _index(sim._act)
        lim = sim.limits
        rows = np.array([sim._half_effort, sim._upper_in, sim._lower_in, sim.velocity_limits], dtype=float)
        over = np.array([sim._kv, lim.effort, sim._inv_armature, sim.velocity_limits], dtype=float)
        self.guard = rows  # _guard_into's
        self.overshoot = over  # _guard_into's and _may_overshoot's
        self.overshoot_floats = tuple(over.tolist())
        self.idle = np.array([lim.upper, lim.lower, sim.velocity_limits, lim.effort], dtype=float)
        self.diag = np.arange(sim.n) * sim.model.nv + sim._dadr  # (M^-1)_jj in the raveled (n, nv)


class BaxterSim:
    """Steps the MuJoCo model; commands are joint velocities in chain order (rad/s).

    ``shapes=True`` keeps the links' geoms, which only a viewer shows (see build_mujoco_model).
    """

    def __init__(
        self, settings: SimSettings | None = None, q0: Sequence[float] | None = None, *, shapes: bool = False
    ):
        import mujoco

        self._mj = mujoco
        self.settings = settings or SimSettings()
        s = self.settings
        self.limits = read_limits(s.urdf)
        self.model = build_mujoco_model(
            s.urdf,
            kv=s.kv,
            armature=s.armature,
            gravity_compensation=s.gravity_compensation,
            timestep=s.timestep,
            velocity_limits=s.velocity_limits,
            shapes=shapes,  # the geoms, for a viewer; the physics never reads them
        )
        self.data = mujoco.MjData(self.model)
        self.joint_names: tuple[str, ...] = RIGHT_ARM_JOINTS
        self.n = len(self.joint_names)
        self._qadr = np.array([self.model.jnt_qposadr[self.model.joint(j).id] for j in self.joint_names])
        self._dadr = np.array([self.model.jnt_dofadr[self.model.joint(j).id] for j in self.joint_names])
        # Diagonal of the CSR mass matrix d.M: the last entry of each (lower-triangle) row.
        self._madr = np.array([self.model.M_rowadr[i] + self.model.M_rownnz[i] - 1 for i in self._dadr])
        self._act = np.array([self.model.actuator(f"{j}_velocity").id for j in self.joint_names])
        self.velocity_limits = (
            self.limits.velocity if s.velocity_limits is None else np.asarray(s.velocity_limits, dtype=float)
        )
        self._half_effort = 0.5 * self.limits.effort
        self._kv = np.asarray(s.kv, dtype=float)
        arm = np.asarray(s.armature, dtype=float)
        self._inv_armature = np.divide(1.0, arm, out=np.full(self.n, np.inf), where=arm > 0)
        self._unit = np.zeros((self.n, self.model.nv))  # rows of the identity at the arm's dofs
        self._unit[np.arange(self.n), self._dadr] = 1.0
        self._upper_in = self.limits.upper - GUARD_MARGIN
        self._lower_in = self.limits.lower + GUARD_MARGIN
        self._command = np.zeros(self.n)
        self._ramped = np.zeros(self.n)  # the command on its way to the servos (see _ramp)
        self._ramp_done = True
        self._ramp_torque = RAMP_TORQUE * self.limits.effort
        self._ramp_speed = RAMP_SPEED * self.velocity_limits
        self._ramp_gate = 2.0 * self.limits.effort  # see _ramp
        self._full = np.zeros(self.model.nv)
        self._m_delta = np.zeros(self.model.nv)
        self._reference = np.zeros(self.n)  # the lagged speed reference (servo_lag > 0)
        self._lag = 1.0 - np.exp(-s.timestep / s.servo_lag) if s.servo_lag > 0 else 1.0
        self._floats = _GuardFloats(self)
        self._guard_time = float(s.limit_guard_time)
        self._refuse_above = self.velocity_limits * (1.0 + s.velocity_tolerance)
        self._clamp = (-self.velocity_limits, self.velocity_limits)
        self.reset(q0 if q0 is not None else np.zeros(self.n))

    # -- state --------------------------------------------------------------------------------
    def reset(self, q0: Sequence[float]) -> None:
        q0 = np.asarray(q0, dtype=float)
        if q0.shape != (self.n,) or not np.all(np.isfinite(q0)):
            raise ValueError(f"initial joint angles: expected {self.n} finite values, got {q0.tolist()}")
        if not self.limits.within(q0):
            bad = [self.joint_names[i] for i in np.flatnonzero(self.limits.margins(q0) < 0)]
            raise ValueError(f"initial joint angles: outside the limits of {', '.join(bad)}")
        self._mj.mj_resetData(self.model, self.data)
        self.data.qpos[self._qadr] = q0
        self._command[:] = 0.0
        self._ramped[:] = 0.0
        self._ramp_done = True
        self._reference[:] = 0.0
        self._mj.mj_forward(self.model, self.data)

    @property
    def time(self) -> float:
        return float(self.data.time)

    # (through the addresses as slices where they run on, as they do here: one copy, no gather)
    @property
    def q(self) -> np.ndarray:
        return self.data.qpos[self._floats.qadr].copy()

    @property
    def qd(self) -> np.ndarray:
        return self.data.qvel[self._floats.dadr].copy()

    @property
    def effort(self) -> np.ndarray:
        """Servo torques (N m)."""
        return self.data.actuator_force[self._floats.act].copy()

    @property
    def command(self) -> np.ndarray:
        return self._command.copy()

    def measurement(self) -> np.ndarray:
        """[theta, theta_dot, effort] in one (3 n,) array: what a joint state carries, in one copy."""
        d, f = self.data, self._floats
        return np.concatenate([d.qpos[f.qadr], d.qvel[f.dadr], d.actuator_force[f.act]])

    # -- commands -----------------------------------------------------------------------------
    def validate_command(self, u: Sequence[float]) -> np.ndarray:
        """Raise :class:`CommandError` for commands that must never reach the servos."""
        arr = np.asarray(u, dtype=float)
        if arr.shape != (self.n,):
            raise CommandError(f"velocity command has {arr.size} values, expected {self.n}")
        if (np.abs(arr) <= self._refuse_above).all():  # one check: finite and not too fast
            return arr
        if not np.all(np.isfinite(arr)):
            bad = [self.joint_names[i] for i in np.flatnonzero(~np.isfinite(arr))]
            raise CommandError(f"velocity command is not finite for {', '.join(bad)}")
        over = np.abs(arr) > self._refuse_above
        if np.any(over):
            i = int(np.flatnonzero(over)[0])
            raise CommandError(
                f"velocity command {arr[i]:.6g} rad/s for {self.joint_names[i]} is above its "
                f"speed limit {self.velocity_limits[i]:g} rad/s"
            )
        return arr

    def set_command(self, u: Sequence[float]) -> np.ndarray:
        """Validate, clamp to the speed limits and hold ``u`` until the next command."""
        arr = self.validate_command(u)
        self._command = arr.clip(*self._clamp)
        self._start_ramp()
        return self._command.copy()

    def hold(self) -> None:
        """Zero velocity: what the real arm does when commands time out (ramped, see _ramp)."""
        self._command[:] = 0.0
        self._start_ramp()

    def _at_once(self, delta: np.ndarray) -> bool:
        """True when a command change of ``delta`` needs no ramp (see :meth:`_ramp`)."""
        slow = (np.abs(self.data.qvel[self._dadr]) <= self._ramp_speed).all()
        return bool(slow or (np.abs(self._kv * delta) <= self._ramp_gate).all())

    def _start_ramp(self) -> None:
        """A new command: in force at once (the fast paths stay open), or ramped by :meth:`step`."""
        self._ramp_done = self._at_once(self._command - self._ramped)
        if self._ramp_done:
            self._ramped = self._command.copy()

    def _ramp(self) -> np.ndarray:
        """The command for this physics step: the held one, or a step of the ramp toward it.

        Why: stopping every joint at once from full speed (hold, or a zero command) saturates all
        the servos, and the other joints' braking torques react on the heavy, torque-limited
        shoulder, which ran up to 35 % past its speed limit however hard its own servo braked.
        A change made while the arm is slow, or one that asks no servo for more than twice its
        peak torque (kv |u - r| <= 2 effort: it saturates for less than one servo time constant,
        M_jj / kv_j, as the first steps of SQP do), is applied at once, as before. A larger
        one moves all joints along the straight line to the new command at the rate a whose
        torques M a plus the present velocity-product ones stay within RAMP_TORQUE of every
        joint's peak: the arm stops as one body, as fast as its weakest joint allows.
        """
        u, r = self._command, self._ramped
        delta = u - r
        if self._at_once(delta):
            self._ramped = u.copy()
            self._ramp_done = True
            return u
        d, dadr = self.data, self._dadr
        self._full[dadr] = delta
        self._mj.mj_mulM(self.model, d, self._m_delta, self._full)
        m = self._m_delta[dadr]
        load = d.qfrc_bias[dadr] - d.qfrc_passive[dadr]  # velocity products (and any gravity left)
        # a = k delta: the largest k with |k m_j + load_j| <= budget_j on every joint, but never
        # below a tenth of the peak (a load that takes the whole budget must not stall the stop)
        room = np.maximum(self._ramp_torque - np.sign(m) * load, 0.1 * self.limits.effort)
        with np.errstate(divide="ignore"):
            k = float(np.min(room / np.abs(m)))
        self._ramped = r + min(1.0, k * self.model.opt.timestep) * delta
        return self._ramped

    def guarded(self, u: np.ndarray) -> np.ndarray:
        """Limit the speed toward each angle limit so that the servo can always stop in time.

        Toward a limit at distance d the admissible speed is min(d / limit_guard_time,
        sqrt(a d)), with a a quarter of the deceleration the peak torque gives the joint's current
        inertia (diagonal of the mass matrix): the heavy shoulder needs ~0.1 rad to stop from
        2 rad/s, far more than the exponential approach alone would leave it, and a gentle stop
        spares the other joints its reaction. A joint found past
        a limit (the other joints' inertia can push it there) is driven back at d / limit_guard_time,
        and a joint faster than its speed limit gets the reference mirrored about the limit, so
        its servo brakes with up to twice the overshoot instead of holding on.
        """
        f = self._floats
        d = self.data
        qd = d.qvel[f.dadr]
        out = np.empty(self.n)
        # in plain floats (_guard_into), each expression the array form's, operation for operation,
        # with numpy's rule on ties (+0 vs -0): minimum and maximum, and the clip as maximum then
        # minimum, keep the second
        dt = self.model.opt.timestep
        if not _guard_into(
            u, d.qpos[f.qadr], qd, d.M[self._madr], f.guard, f.overshoot, self._guard_time, dt, out
        ):
            return out
        eased = self._eased(out, qd, 1)
        return out if eased is None else np.array(eased)

    def _no_speed_overshoot(self, u: np.ndarray, qd: np.ndarray, n_steps: int) -> np.ndarray:
        """The reference, eased where the servo at peak torque would pass its speed limit or the
        reference itself.

        A clamped actuator force gets no implicit damping, so the servo gains effort x (M^-1)_jj x dt
        of speed per step and the step that reaches the speed limit overshoots it (6 % on the elbow,
        from rest to full speed). On a light wrist joint that step (0.5 rad/s) is more than twice
        effort / kv, so the step that reaches the reference can land more than effort / kv past it,
        clamped the other way in the next: a stop then chattered at +-0.26 rad/s for good (a landing
        within effort / kv is damped, as before). Below the torque limit
        the implicit damping makes the servo approach its reference without overshoot; the
        reference is set just below it.
        """
        eased = self._eased(u, qd, n_steps)
        return u if eased is None else np.array(eased)

    def _eased(self, u: np.ndarray, qd: np.ndarray, n_steps: int) -> list[float] | None:
        """:meth:`_no_speed_overshoot` in plain floats, the array form's operations in its order
        (see :meth:`guarded`); None when no joint needs easing."""
        step = n_steps * self.model.opt.timestep
        if not _may_overshoot(u, qd, self._floats.overshoot, step):  # a cheap bound first
            return None
        joints = list(zip(u.tolist(), qd.tolist(), *self._floats.overshoot_floats))
        # the joint's acceleration per unit torque, the others' torques held: diagonal of M^-1
        m_inv = np.empty_like(self._unit)
        self._mj.mj_solveM(self.model, self.data, m_inv, self._unit)
        out, eased = [], False
        for (u_j, qd_j, kv, eff, _, vmax), m in zip(joints, m_inv.ravel()[self._floats.diag].tolist()):
            force = kv * (u_j - qd_j)
            sign = 1.0 if force > 0 else -1.0  # force != 0 where it matters (|force| > effort)
            gain = step * eff * m  # the speed the peak torque adds this step
            if abs(force) > eff and (abs(qd_j + sign * gain) > vmax or gain > abs(u_j - qd_j) + eff / kv):
                out.append(qd_j + sign * UNCLAMPED_TORQUE * eff / kv)
                eased = True
            else:
                out.append(u_j)
        return out if eased else None

    # -- stepping -----------------------------------------------------------------------------
    def _guard_idle(self, n_steps: int) -> bool:
        """True when no joint can come near enough to a limit within ``n_steps`` for the guard
        to change the command: then MuJoCo may take all the steps in one C call."""
        f = self._floats
        d = self.data
        qd = d.qvel[f.dadr]
        if not _far_from_limits(
            self._command,
            d.qpos[f.qadr],
            qd,
            d.M[self._madr],
            f.idle,
            float(n_steps),
            self.model.opt.timestep,
            self._guard_time,
        ):
            return False
        eased = self._eased(self._command, qd, n_steps)
        return eased is None or eased == self._command.tolist()

    def step(self, n_steps: int = 1) -> None:
        """Advance ``n_steps`` physics steps under the held command."""
        mj, m, d = self._mj, self.model, self.data
        if self._lag < 1.0:
            for _ in range(n_steps):
                target = self._command if self._ramp_done else self._ramp()
                self._reference += self._lag * (target - self._reference)
                d.ctrl[self._act] = self.guarded(self._reference)
                mj.mj_step(m, d)
            return
        if n_steps > 1 and self._ramp_done and self._guard_idle(n_steps):
            d.ctrl[self._act] = self._command
            mj.mj_step(m, d, n_steps)
            return
        for _ in range(n_steps):
            target = self._command if self._ramp_done else self._ramp()
            d.ctrl[self._act] = self.guarded(target)
            mj.mj_step(m, d)

    def advance(self, duration: float) -> None:
        """Advance by ``duration`` seconds (rounded to whole physics steps)."""
        self.step(max(1, int(round(duration / self.model.opt.timestep))))
