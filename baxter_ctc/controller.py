"""The controller core: trajectory, constraints and one method, stepped at a fixed period T.

The batch runner and ``controller_node`` both drive this class, so a run in the batch and a run
over ROS compute the same commands from the same joint angles. It owns what is shared by the
methods: the reference at t and t + T, the constraint's v_d(t) with optional position feedback,
and the drift estimate that feedback needs.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, replace

import numpy as np

from .config import ConfigError, ExperimentConfig
from .constraints import build_constraints, drift_increment
from .kernels import warm_task
from .kinematics import Kinematics, RobotModelError
from .methods import Reference, StepInfo, TrackingMethod, make_method
from .predictor import StatePredictor
from .servo_feedforward import ServoFeedforward
from .task import TaskState, TrackingTask
from .trajectories import Trajectory, make_trajectory
from .tuning import tuned, tuned_params


@dataclass
class ControlOutput:
    """One control period: the command and what the controller saw."""

    t: float
    u: np.ndarray
    info: StepInfo
    p_d: np.ndarray
    p_e: np.ndarray
    error: np.ndarray
    v_d: np.ndarray  # desired constraint velocity (thesis v_d(t), before feedback)
    v_c: np.ndarray  # A(theta) u: constraint velocity the command asks for
    drift: np.ndarray  # integral of (A theta_dot - v_d) dt, estimated from measured theta
    w_b: float
    w_r: float
    finished: bool = False
    extra: dict = field(default_factory=dict)
    state: TaskState | None = None  # the task at the angles planned from (the batch's metrics reuse it)
    #: How far past the state's own time the step planned (s): the state's age plus d_c under
    #: delay compensation, 0 without it. The trajectory time at the state's stamp is t - ahead.
    ahead: float = 0.0


class CommandRateLimiter:
    """Caps the change of the joint-velocity command per period at a_max T (per joint).

    Why: a velocity step is an infinite acceleration; on the arm it is a jolt that the servo turns
    into a torque spike. The limiter sits after the method, so the batch and the node send the
    same limited commands. It applies to the method's commands (start-up, resume, always);
    a stop (zero velocity on a fault, a hold, the end) bypasses it and re-seeds it at zero, so a
    stop is immediate and the next start ramps up again. ``a_max`` None switches it off.
    """

    def __init__(self, a_max: np.ndarray | float | None, T: float, n: int) -> None:
        self.n = n
        self.step_max = (
            None if a_max is None else np.broadcast_to(np.asarray(a_max, dtype=float) * T, (n,)).copy()
        )
        self.u_prev = np.zeros(n)
        self.sent = np.zeros(n)  # what the servos last got (the plan plus any feed-forward)
        self.limited = 0  # periods in which the cap bound (a count for diagnostics)

    def reset(self, u: np.ndarray | None = None) -> None:
        """The command now in force (zero after a stop; the arm is taken to be at rest)."""
        self.u_prev = np.zeros(self.n) if u is None else np.asarray(u, dtype=float).copy()
        self.sent = self.u_prev.copy()

    def window(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """[lo, hi] narrowed to one allowed step from the last command sent, never beyond lo, hi:
        the feed-forward's servo command keeps the rate limit too, not only the plan."""
        if self.step_max is None:
            return lo, hi
        return np.clip(self.sent - self.step_max, lo, hi), np.clip(self.sent + self.step_max, lo, hi)

    def __call__(self, u: np.ndarray) -> np.ndarray:
        if self.step_max is None:
            self.u_prev = np.asarray(u, dtype=float).copy()
            return u
        du = u - self.u_prev
        over = np.abs(du) > self.step_max
        if not np.any(over):  # the usual case: u exactly as the method gave it
            self.u_prev = np.asarray(u, dtype=float).copy()
            return u
        self.limited += 1
        out = np.where(over, self.u_prev + np.clip(du, -self.step_max, self.step_max), u)
        self.u_prev = out
        return out


#: Resume: the earliest candidate whose reference is this close to the nearest one wins (m).
RESUME_TOLERANCE = 1e-3
RESUME_SAMPLES = 2000  # at most this many candidate times between the pause and now
#: Start anchor: rest readings farther than this from the start reading (any joint) were taken
#: while the arm still moved, and are left out of the mean (rad; 10x the preset's noise).
REST_TOLERANCE = 1e-3
#: A planned-for time this close below 0 counts as the trajectory's start (s; lead_time).
LEAD_SNAP = 1e-9


class TrajectoryClock:
    """Trajectory time tau from the measurement time t (s since start), paused by holds.

    Why: after a dropout or a hold the reference must not jump ahead of the arm (it would lurch
    to catch up). While held, tau stands still. The resume re-anchors tau to the arm
    (:meth:`Controller._trajectory_time`): the earliest time between the pause and now whose
    reference is as near the measured end effector as any (within ``RESUME_TOLERANCE``). If the
    arm stood still (a stalled sim, ~/hold) that is the pause point, so the trajectory waits; if
    it went on under its last command (a controller starved of states) it is about now.
    Without holds tau = t, so the batch is unchanged.
    """

    def __init__(self, T: float) -> None:
        self.T = T
        self.reset()

    def reset(self) -> None:
        self.offset = 0.0  # total time spent paused (t - tau)
        self.paused = False
        self.tau_last: float | None = None

    def pause(self) -> None:
        self.paused = True

    def resume_at(self, t: float, tau: float) -> float:
        """End the pause with trajectory time ``tau`` at measurement time ``t``."""
        self.offset, self.paused, self.tau_last = t - tau, False, tau
        return tau

    def tau(self, t: float) -> float:
        if self.paused:  # resume one period after the last step (at 0 if held from the start)
            self.offset = t - (self.T + (-self.T if self.tau_last is None else self.tau_last))
        self.paused = False
        tau = t - self.offset
        self.tau_last = tau
        return tau


def build_task(cfg: ExperimentConfig, kinematics: Kinematics | None = None) -> TrackingTask:
    """The task of ``cfg``: its arm (or ``kinematics``), constraints and manipulability link. A robot
    setting the URDF cannot meet is a ConfigError naming it (robot.urdf, .joint_names, .end_effector)."""
    try:
        kin = kinematics or Kinematics(
            cfg.robot.urdf, joints=cfg.robot.joint_names, end_effector=cfg.robot.end_effector
        )
    except RobotModelError as exc:
        raise ConfigError(f"robot.{exc.setting}: {exc}") from None
    return TrackingTask(
        kin,
        build_constraints(cfg.constraints),
        selection=cfg.manipulability.selection,
        manipulability_link=cfg.manipulability.link,
    )


class Controller:
    """Trajectory tracking under holonomic constraints with one of the registered methods."""

    def __init__(
        self, cfg: ExperimentConfig, method: str | None = None, kinematics: Kinematics | None = None
    ):
        self.method_name = method or cfg.method
        self.stated_cfg = cfg  # as given; self.cfg is it with the tuning profile applied
        cfg = self.cfg = tuned(cfg, self.method_name)
        self.task = build_task(cfg, kinematics)
        kin = self.task.kinematics
        vmax = (
            np.asarray(cfg.robot.velocity_limits)
            if cfg.robot.velocity_limits is not None
            else kin.limits.velocity
        )
        self.velocity_limits = vmax
        margin = cfg.robot.joint_limit_margin
        planning_limits = replace(
            kin.limits, lower=kin.limits.lower + margin, upper=kin.limits.upper - margin
        )
        self.method: TrackingMethod = make_method(
            self.method_name, self.task, cfg.method_params(self.method_name), planning_limits, vmax
        )
        self.T = self.method.T
        self.duration = cfg.experiment.duration
        self.trajectory: Trajectory | None = None
        self.p0: np.ndarray | None = None
        self._rest: deque[tuple[float, np.ndarray]] = deque()  # (stamp, angles) read at rest
        self.rest_readings = 0  # how many the last start averaged
        self._drift_origin: np.ndarray | None = None  # the rest mean, where the drift counts from
        self._q_last: np.ndarray | None = None
        self._A_last: np.ndarray | None = None
        self._t_last = 0.0
        self.drift = np.zeros(self.task.m)
        self.predictor = self._make_predictor()
        self.clock = TrajectoryClock(self.T)
        self.limiter = CommandRateLimiter(cfg.robot.max_acceleration, self.T, self.task.n)
        self.caught_up = 0  # periods whose feedback error was capped (:meth:`_catch_up`)
        self.method.set_rate_limit(cfg.robot.max_acceleration)  # it plans within the limiter
        self.feedforward = ServoFeedforward(
            kin.model, cfg.sim.kv, cfg.sim.armature, self.T, cfg.servo_feedforward
        )
        # numba loads (or compiles) baxter_ctc.kernels now, not in the first control period
        warm_task(self.task, np.asarray(cfg.initial_joint_angles, dtype=float))

    # -- life cycle ---------------------------------------------------------------------------
    def observe_at_rest(self, q: np.ndarray, stamp: float) -> None:
        """A joint state read while the arm stands still before :meth:`start` (stamp in s).

        Why: one noisy reading shifts the whole trajectory by FK(reading) - FK(pose); the
        mean of the last ``anchor_rest_time`` of readings shrinks that by sqrt(their number).
        A repeated stamp (a lockstep sim re-sending its state) counts once.
        """
        window = float(self.cfg.anchor_rest_time)
        rest, stamp = self._rest, float(stamp)
        if window <= 0.0 or (rest and stamp == rest[-1][0]):
            return
        if rest and stamp < rest[-1][0]:  # time went back (a restarted sim): start afresh
            rest.clear()
        rest.append((stamp, np.array(q, dtype=float)))
        while rest[0][0] < stamp - window - 1e-9:
            rest.popleft()

    def anchor_angles(self, q0: np.ndarray) -> np.ndarray:
        """The mean of the rest readings near q0, or q0 when there are none.

        Computed as q_1 + mean(q_i - q_1): exactly q_1 when all readings are equal (an ideal
        plant), so noise-free runs stay bit for bit what they were without the rest.
        """
        near = [q for _, q in self._rest if np.max(np.abs(q - q0)) <= REST_TOLERANCE]
        self.rest_readings = len(near)
        if not near:
            return q0
        first = near[0]
        return first + np.mean(np.asarray(near) - first, axis=0)

    def start(self, q0: np.ndarray) -> None:
        """Anchor the trajectory at p(0) = FK(theta(0)), theta(0) the mean of the readings at rest
        (:meth:`observe_at_rest`; q0 itself without them); time runs from here."""
        q0 = np.asarray(q0, dtype=float)
        q_anchor = self.anchor_angles(q0)
        self.p0 = self.task.kinematics.end_effector_position(q_anchor)
        self._rest.clear()
        # the constraint drift counts from the same mean (not from the first noisy reading)
        self._drift_origin = None if q_anchor.tobytes() == q0.tobytes() else q_anchor
        self.trajectory = make_trajectory(self.cfg.trajectory, self.p0)
        self.method.reset(q0)
        self._q_last = q0.copy()
        self._A_last: np.ndarray | None = None
        self._t_last = 0.0
        self.drift = np.zeros(self.task.m)
        if self.predictor is not None:
            self.predictor.reset()
        self.clock.reset()
        self.limiter.reset()

    @property
    def started(self) -> bool:
        return self.trajectory is not None

    def finished(self, t: float) -> bool:
        return t >= self.duration - 1e-9

    def update_method_params(self, params) -> None:
        """Live settings (the node's ``ros2 param set``), under the run's tuning profile."""
        self.method.update_params(tuned_params(self.stated_cfg, self.method_name, params))

    # -- constraint bookkeeping ---------------------------------------------------------------
    def v_d(self, t: float) -> np.ndarray:
        return self.task.constraints.v_d(t)

    def _integrate_drift(self, q: np.ndarray, A: np.ndarray, t: float) -> None:
        """drift += trapezoid estimate of the integral of (A theta_dot - v_d) since the last step."""
        if self.task.m and self._A_last is None and self._drift_origin is not None:
            self.drift = A @ (q - self._drift_origin)  # the first state's offset from the rest mean
        elif self.task.m and self._q_last is not None and self._A_last is not None and t > self._t_last:
            self.drift = self.drift + drift_increment(
                self._A_last, A, q - self._q_last, self.v_d(self._t_last), self.v_d(t), t - self._t_last
            )
        self._q_last, self._A_last, self._t_last = q.copy(), A, t

    def reference(self, t: float, vd_correction: np.ndarray) -> Reference:
        assert self.trajectory is not None
        T = self.T
        traj = self.trajectory
        # The command holds for the whole period, so the constraint asks for v_d's mean over it
        # (Simpson's rule); the thesis samples v_d(t), which lags a rheonomic v_d by T/2.
        t = float(t)  # a float takes the trajectories' one-time path (no array handling)
        v_mean, v_next = self.task.constraints.v_d_mean_and_end(t, T)
        return Reference(
            t=t,
            T=T,
            p_d=traj.position(t),
            p_d_dot=traj.velocity(t),
            p_d_next=traj.position(t + T),
            v_d=v_mean + vd_correction,
            v_d_next=v_next + vd_correction,
        )

    # -- the control period -------------------------------------------------------------------
    def step(self, q: np.ndarray, t: float, now: float | None = None) -> ControlOutput:
        """Command for [t, t + T) from the measured angles at t (seconds since start).

        ``now``: the controller's clock when the state measured at t is used (None: t itself).
        With delay compensation the command is planned for when it will act (:meth:`_compensate`).
        """
        if not self.started:
            self.start(q)
        t_state = t
        q, t, now = self._compensate(np.asarray(q, dtype=float), t, now)
        ahead = t - t_state
        if t < -LEAD_SNAP and self.lead_time():  # it acts before the trajectory starts: wait
            return self._lead_in_output(q, t, now, ahead)
        ts = self.task.evaluate(q, gradients=self._needs_gradients())
        t = self._trajectory_time(t, ts.p_e)  # t less the time spent held
        self._integrate_drift(q, ts.A, t)
        if ts.grad_w_b is None:
            ts.grad_w_b = np.zeros(self.task.n)
            ts.grad_w_r = np.zeros(self.task.n)
        correction = -self.task.constraints.gains * self.drift
        tt = min(t, self.duration)
        ref = self.reference(tt, correction)
        finished = self.finished(t)
        if finished:
            u, info = np.zeros(self.task.n), StepInfo(status="finished")
        else:
            self.method.u_prev = self.limiter.u_prev.copy()  # the command in force (zero after a hold)
            self.method.secondary_weight = soft_start_weight(t, self.T, self.cfg.manipulability.ramp_time)
            u, info = self.method.step(q, ts, self._catch_up(ref, ts.p_e))
        v_prev = self.limiter.u_prev  # the plan in force; the limiter rebinds it, never writes into it
        u = self._limit_rate(u, finished)
        self._record(now, u)  # the predictor's model: the arm follows the plan
        return ControlOutput(
            t=t,
            u=self._servo_command(q, u, v_prev, finished),
            info=info,
            p_d=ref.p_d,
            p_e=ts.p_e,
            error=ref.p_d - ts.p_e,
            v_d=self.v_d(tt),
            v_c=ts.A @ u,
            drift=self.drift.copy(),
            w_b=ts.w_b,
            w_r=ts.w_r,
            finished=finished,
            state=ts,
            ahead=ahead,
        )

    # -- delay compensation -------------------------------------------------------------------
    def lead_time(self) -> float:
        """How long before the trajectory's t = 0 the first command must be issued (s).

        Why: with a command delay d_c nothing sent at t = 0 moves the arm before d_c, while a
        trajectory that starts at speed is already d_c v ahead; the Smith predictor only plans
        from then on. Knowing d_c, the controller starts stepping ceil(d_c / T) periods early,
        so the first command that is not a hold acts at t = 0 (d_c a multiple of T) or within a
        period of it. 0 without compensation (nothing is known of the delay) or with d_c = 0, so
        the ideal plant's runs are unchanged.
        """
        delay = self.command_delay()
        if not delay:
            return 0.0
        return math.ceil(delay / self.T - 1e-9) * self.T

    def _lead_in_output(self, q: np.ndarray, horizon: float, now: float, ahead: float) -> ControlOutput:
        """Zero command for a period that ends before the trajectory starts (see lead_time)."""
        u = np.zeros(self.task.n)
        self.limiter.reset()
        self._record(now, u)
        ts = self.task.evaluate(q, gradients=False)
        assert self.p0 is not None
        zero = np.zeros(self.task.m)
        return ControlOutput(
            t=horizon,
            u=u,
            info=StepInfo(status="lead-in"),
            p_d=self.p0.copy(),
            p_e=ts.p_e,
            error=self.p0 - ts.p_e,
            v_d=zero,
            v_c=zero.copy(),
            drift=self.drift.copy(),
            w_b=ts.w_b,
            w_r=ts.w_r,
            state=ts,
            ahead=ahead,
        )

    def command_delay(self) -> float | None:
        """The command transport delay to compensate (s), or None when compensation is off."""
        setting = self.cfg.delay_compensation
        if setting == "off":
            return None
        if setting == "auto":  # what the experiment's plant declares (0 for the ideal sim)
            return float(self.cfg.sim.command_delay or 0.0)
        return float(setting)

    def declared_state_age(self) -> float:
        """A state's age where no clock measures it (lockstep): the experiment plant's state delay
        under ``auto``, else 0 (s)."""
        return float(self.cfg.sim.state_delay or 0.0) if self.cfg.delay_compensation == "auto" else 0.0

    def _make_predictor(self) -> StatePredictor | None:
        delay = self.command_delay()
        filter_time = float(self.cfg.state_filter_time)
        if delay is None and filter_time <= 0.0:
            return None
        lag = float(self.cfg.sim.servo_lag or 0.0) if self.cfg.delay_compensation == "auto" else 0.0
        return StatePredictor(self.task.n, delay or 0.0, servo_lag=lag, filter_time=filter_time)

    def _compensate(self, q: np.ndarray, t: float, now: float | None) -> tuple[np.ndarray, float, float]:
        """(angles, time) to plan from, and the issue time: theta_hat(now + d_c) at now + d_c.

        The state's age (now - t) comes from its stamp; d_c from the setting. Off: as measured.
        """
        if now is None:  # no clock to measure the age with: the age the plant declares
            now = t + self.declared_state_age()
        now = max(float(now), t)
        if self.predictor is None:
            return q, t, now
        delay = self.command_delay()
        horizon = t if delay is None else now + delay
        q_hat = self.predictor.predict(q, t, horizon, self.T)
        return q_hat, horizon, now

    def _record(self, now: float, u: np.ndarray) -> None:
        if self.predictor is not None:
            self.predictor.record(now, u)

    def _needs_gradients(self) -> bool:
        return self.method.needs_gradients()

    def _trajectory_time(self, t: float, p_e: np.ndarray) -> float:
        """tau for this step; on a resume re-anchored to the arm (see TrajectoryClock)."""
        clock = self.clock
        if not (clock.paused and clock.tau_last is not None and self.trajectory is not None):
            return clock.tau(t)
        lo = clock.tau_last + self.T
        hi = max(lo, t - clock.offset)  # where tau would be had it run on
        n = int(min(RESUME_SAMPLES, max(1, round((hi - lo) / self.T))))
        cand = np.linspace(lo, hi, n + 1)
        d = np.linalg.norm(self.trajectory.position(cand) - p_e, axis=1)
        return clock.resume_at(t, float(cand[int(np.argmax(d <= d.min() + RESUME_TOLERANCE))]))

    def _catch_up(self, ref: Reference, p_e: np.ndarray) -> Reference:
        """The reference the method tracks: the error e_p = p_d - p_e capped at r (direction kept).

        Why: a stall or a hold leaves the arm behind by far more than a period's worth, and a
        feedback that closes c of it each period asks for c e_p / T, a speed step the rate limiter
        spreads over many periods; with a period or two of state delay on top, that saturated loop
        swings at the rate limit instead of settling (KC at 1 kHz, states two periods old, a 57 ms
        stall: 10-13 mm). The cap keeps the demand reachable, by the method's kind:

        * a closed form (KC, DLS) clips an unreachable command and still heads for the target, so
          it may ask for the braking speed sqrt(2 a_c |e_p|), from which a_c stops the arm within
          the error: r = T sqrt(2 a_c |e_p|);
        * an optimiser (QP, SQP) meets an unreachable demand with the elastic step, which recovers
          slowly, so it is asked for no more than a_c gives in one period: r = a_c T^2.

        p_d and p_d(t + T) move together, so the SQP's target keeps its feed-forward.
        """
        a_c = self.cfg.catch_up_acceleration
        if a_c <= 0.0:
            return ref
        e = ref.p_d - p_e
        norm = math.sqrt(float(e @ e))
        r = self.T * math.sqrt(2.0 * a_c * norm) if self.method.closed_form else a_c * self.T * self.T
        if norm <= r:
            return ref
        self.caught_up += 1
        shift = e * (1.0 - r / norm)  # the part of the error left out of this period's feedback
        return replace(ref, p_d=ref.p_d - shift, p_d_next=ref.p_d_next - shift)

    def _limit_rate(self, u: np.ndarray, finished: bool) -> np.ndarray:
        """The method's command through the rate limiter; the final zero is a stop (not limited)."""
        if finished:
            self.limiter.reset()
            return u
        return self.limiter(np.asarray(u, dtype=float))

    def _servo_command(self, q: np.ndarray, u: np.ndarray, v_prev: np.ndarray, finished: bool) -> np.ndarray:
        """What the servos get for the plan u: with ``servo_feedforward`` the plan's change of speed
        is fed forward (:class:`~baxter_ctc.servo_feedforward.ServoFeedforward`); a stop is sent as is."""
        if finished or not self.feedforward.gain:
            return u
        bounds = self.limiter.window(*self.method.limit_bounds(q))
        self.limiter.sent = self.feedforward.command(q, u, v_prev, bounds)
        return self.limiter.sent

    def fault_command(self) -> np.ndarray:
        """Zero velocity: what the controller sends when it cannot trust its inputs."""
        return np.zeros(self.task.n)

    def hold(self) -> np.ndarray:
        """Zero velocity now, the trajectory clock paused and the limiter re-seeded at zero.

        Called for every period the node does not step the method (stale or jumping input, a
        second publisher, ~/hold), so the resume neither chases the lost time nor steps the
        command from zero to full speed.
        """
        self.clock.pause()
        self.limiter.reset()
        return self.fault_command()


def periods(duration: float, T: float) -> int:
    return int(math.floor(duration / T + 1e-9))


def soft_start_weight(t: float, T: float, ramp_time: float) -> float:
    """s(t) = min(1, (t + T) / tau_r), the secondary objective's weight for the period [t, t + T).

    Started at full weight from rest, the null-space motion is a velocity step that the servos'
    lag turns into tip and constraint error; ramped in, it is a bounded acceleration. Its value
    at the period's end means the first command already moves a little (s = T / tau_r), and any
    tau_r <= T is no ramp at all, so the thesis' runs are unchanged by a ramp shorter than their T.
    """
    if ramp_time <= 0.0:
        return 1.0
    return min(1.0, max(0.0, (t + T) / ramp_time))
