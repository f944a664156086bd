"""The Baxter model: where the URDF lives, what it says about the joints, and its MuJoCo build.

``models/baxter.urdf`` is the single source of truth. Pinocchio parses it directly; MuJoCo parses
the same file through :class:`mujoco.MjSpec`, after which we add what a URDF cannot express
(velocity servos, gravity compensation, sites, integrator). Editing the spec in memory keeps one
hand-edited file: the MJCF that ``baxter-ctc model export-mjcf`` writes is derived output only.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: The arm's joints in chain order; the thesis' theta_1 .. theta_7.
RIGHT_ARM_JOINTS: tuple[str, ...] = (
    "right_s0",
    "right_s1",
    "right_e0",
    "right_e1",
    "right_w0",
    "right_w1",
    "right_w2",
)

#: F_1 .. F_7: the frame of joint i is its child link.
RIGHT_ARM_LINKS: tuple[str, ...] = (
    "right_upper_shoulder",
    "right_lower_shoulder",
    "right_upper_elbow",
    "right_lower_elbow",
    "right_upper_forearm",
    "right_lower_forearm",
    "right_wrist",
)

#: Velocity-servo gains kv (N m s / rad) per joint. The shoulder and elbow carry the whole arm and
#: need several hundred to follow a 0.2 rad/s step within 20 ms; the light wrist needs far less.
DEFAULT_KV: tuple[float, ...] = (1000.0, 1000.0, 500.0, 500.0, 100.0, 100.0, 50.0)

#: Reflected rotor inertia of the gear trains (kg m^2), which the URDF cannot carry. Without it
#: the light wrist links are so small that a saturating servo rings from step to step.
DEFAULT_ARMATURE: tuple[float, ...] = (0.1, 0.1, 0.1, 0.1, 0.02, 0.02, 0.02)

_PACKAGE = "baxter_ctc"


def share_dir() -> Path:
    """Folder holding ``models/`` and ``config/``: the source tree, or ``share/baxter_ctc`` once installed."""
    env = os.environ.get("BAXTER_CTC_SHARE")
    candidates = [Path(env)] if env else []
    here = Path(__file__).resolve().parent
    candidates.append(here.parent)  # source checkout or editable install
    # colcon/pip install: <prefix>/lib/python3.X/site-packages/baxter_ctc -> <prefix>/share/baxter_ctc
    candidates.append(here.parents[3] / "share" / _PACKAGE if len(here.parents) > 3 else here)
    candidates.append(Path(sys.prefix) / "share" / _PACKAGE)
    for c in candidates:
        if (c / "models" / "baxter.urdf").is_file():
            return c
    raise FileNotFoundError(
        "baxter_ctc: cannot find models/baxter.urdf (looked in "
        + ", ".join(str(c) for c in candidates)
        + "); set BAXTER_CTC_SHARE"
    )


def default_urdf() -> Path:
    return share_dir() / "models" / "baxter.urdf"


@dataclass(frozen=True)
class JointLimits:
    """Per-joint limits of the arm, in chain order (rad, rad/s, N m)."""

    names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray
    damping: np.ndarray

    def margins(self, q: np.ndarray) -> np.ndarray:
        """Distance of each joint to its nearest angle limit; negative means past it."""
        q = np.asarray(q, dtype=float)
        return np.minimum(q - self.lower, self.upper - q)

    def within(self, q: np.ndarray, tol: float = 0.0) -> bool:
        return bool(np.all(self.margins(q) >= -tol))


def _file_key(path: Path) -> tuple[str, int, int]:
    """Which file, in which version: a memo keyed on it misses once the file is edited."""
    st = path.stat()
    return (str(path.resolve()), st.st_mtime_ns, st.st_size)


#: Memos of what the URDF gives, per file version and arguments. Why: a batch run builds a
#: controller and a sim, which read the limits three times and compile the model once; at the
#: thesis' T that set-up was 3 % of a 40 s KC run, and a sweep repeats it for every run.
_LIMITS: dict[tuple, JointLimits] = {}
_MODELS: dict[tuple, object] = {}
_MEMO_SIZE = 16


def _frozen(value: object) -> object:
    """An exact, hashable form of build arguments (arrays by their bytes, dicts by sorted items)."""
    if isinstance(value, dict):
        return tuple(sorted((k, _frozen(v)) for k, v in value.items()))
    if isinstance(value, np.ndarray):
        return (value.dtype.str, value.shape, value.tobytes())
    if isinstance(value, (list, tuple)):
        return tuple(_frozen(v) for v in value)
    return value


def _remember(memo: dict, key: tuple, value: object) -> None:
    if len(memo) >= _MEMO_SIZE:
        memo.pop(next(iter(memo)), None)  # the oldest: sweeps over gains make many keys
    memo[key] = value


def read_limits(
    urdf_path: str | os.PathLike | None = None, joints: Sequence[str] = RIGHT_ARM_JOINTS
) -> JointLimits:
    """Joint limits as the URDF states them (ranges, hardware speeds, peak torques, damping).

    Each call returns arrays of its own; the file is parsed once per version (:data:`_LIMITS`).
    """
    path = Path(urdf_path) if urdf_path else default_urdf()
    key = (_file_key(path), tuple(joints))
    known = _LIMITS.get(key)
    if known is None:
        known = _parse_limits(path, tuple(joints))
        _remember(_LIMITS, key, known)
    return JointLimits(
        known.names,
        *(a.copy() for a in (known.lower, known.upper, known.velocity, known.effort, known.damping)),
    )


def _parse_limits(path: Path, joints: tuple[str, ...]) -> JointLimits:
    import xml.etree.ElementTree as ET

    root = ET.parse(path).getroot()
    by_name = {j.get("name"): j for j in root.iter("joint")}
    rows = []
    for name in joints:
        j = by_name.get(name)
        if j is None or j.get("type") not in ("revolute", "continuous"):
            raise ValueError(f"{path}: no revolute joint named {name!r}")
        lim = j.find("limit")
        dyn = j.find("dynamics")
        rows.append(
            (
                float(lim.get("lower")),
                float(lim.get("upper")),
                float(lim.get("velocity")),
                float(lim.get("effort")),
                float(dyn.get("damping", 0.0)) if dyn is not None else 0.0,
            )
        )
    a = np.array(rows, dtype=float)
    return JointLimits(tuple(joints), a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4])


def build_mujoco_spec(
    urdf_path: str | os.PathLike | None = None,
    *,
    kv: float | Sequence[float] = DEFAULT_KV,
    armature: float | Sequence[float] = DEFAULT_ARMATURE,
    gravity_compensation: bool = True,
    timestep: float = 0.001,
    velocity_limits: Sequence[float] | None = None,
    sites: dict[str, tuple[str, Sequence[float]]] | None = None,
):
    """Load the URDF into an ``MjSpec`` and add Baxter's velocity servos.

    Each joint gets a velocity actuator with gain ``kv``, force limited to the joint's peak torque
    and control range limited to its speed limit. ``implicitfast`` integrates the servo damping
    implicitly, which keeps large gains on the light wrist stable at a 1 ms step. Collisions are
    off: the thesis' tasks involve no contact, and self-contacts between the approximate
    cylinders would only add spurious forces. ``sites`` maps a site name to (body, position), e.g.
    the constrained points of an experiment from ``build_task(cfg).constraints.sites(link_names)``.
    """
    import mujoco

    path = Path(urdf_path) if urdf_path else default_urdf()
    limits = read_limits(path)
    kvs = np.broadcast_to(np.asarray(kv, dtype=float), (len(limits.names),))
    if np.any(~np.isfinite(kvs)) or np.any(kvs <= 0):
        raise ValueError(f"sim.kv: expected positive gains, got {list(kvs)}")
    arm = np.broadcast_to(np.asarray(armature, dtype=float), (len(limits.names),))
    if np.any(~np.isfinite(arm)) or np.any(arm < 0):
        raise ValueError(f"sim.armature: expected non-negative values, got {list(arm)}")
    vel = limits.velocity if velocity_limits is None else np.asarray(velocity_limits, dtype=float)

    spec = mujoco.MjSpec.from_file(str(path))
    spec.option.timestep = float(timestep)
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    for geom in spec.geoms:
        geom.contype = 0
        geom.conaffinity = 0
    # With no geom able to collide the collision pipeline finds nothing, but it still ran every
    # step (broad phase over the body pairs: a sixth of a 1 ms step); off, the numbers are the same.
    spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    # The URDF's fixed links (base, torso, pedestal, head, arm mount, hand, gripper base, gripper)
    # are eight of its fifteen bodies; fused into the moving body they hang from, they leave
    # the same mass distribution and the kinematics pass half the bodies to walk. The sites
    # below keep the frames (MuJoCo moves them into the fused body, pose unchanged).
    spec.compiler.fusestatic = True
    for body in spec.bodies:
        if body.name != "world":
            body.gravcomp = 1.0 if gravity_compensation else 0.0
    if gravity_compensation:
        # Every body fully compensated on a fixed base: gravity's joint torques and the
        # compensating ones cancel, so with gravity off the arm moves the same (measured: the
        # same angles and servo torques over 4000 steps, velocities within 3e-18 rad/s), and
        # MuJoCo skips both the bias term's gravity and the per-body compensation: the step
        # takes 4.1 us instead of 5.1 (interleaved minima of 30 runs of 4000 steps).
        spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_GRAVITY)
    for i, name in enumerate(limits.names):
        spec.joint(name).armature = float(arm[i])
        act = spec.add_actuator(name=f"{name}_velocity", target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_velocity(kv=float(kvs[i]))
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-limits.effort[i], limits.effort[i]]
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = [-vel[i], vel[i]]
    # The robot's own frames; constrained points come from their constraints
    # (``ConstraintSet.sites``), since the model does not know the experiment.
    all_sites = {
        "right_gripper": ("right_gripper", (0.0, 0.0, 0.0)),
        "right_hand": ("right_hand", (0.0, 0.0, 0.0)),
    }
    all_sites.update(sites or {})
    for site_name, (body_name, pos) in all_sites.items():
        body = spec.body(body_name)
        if body is None:
            raise ValueError(f"site {site_name!r}: no body named {body_name!r}")
        body.add_site(
            name=site_name, pos=[float(x) for x in pos], size=[0.012, 0, 0], rgba=[0.1, 0.6, 1.0, 0.8]
        )
    return spec


def build_mujoco_model(urdf_path: str | os.PathLike | None = None, *, shapes: bool = True, **kwargs):
    """Compiled ``MjModel`` of :func:`build_mujoco_spec`: a copy of the one compiled for the same
    file version and arguments (:data:`_MODELS`), so each caller may change its own.

    ``shapes=False`` leaves out the geoms, when that leaves every body's mass and inertia as they
    were (a link without an <inertial> may owe them to its geoms). With collisions off only a
    viewer reads the geoms, and MuJoCo still places every one at every step: without them a step
    took 2.75 instead of 2.87 us, with the same states bit for bit (test_model).
    """
    import copy

    path = Path(urdf_path) if urdf_path else default_urdf()
    key = (_file_key(path), shapes, _frozen(kwargs))
    model = _MODELS.get(key)
    if model is None:
        spec = build_mujoco_spec(path, **kwargs)
        model = spec.compile()
        if not shapes:
            model = _without_shapes(spec, model)
        _remember(_MODELS, key, model)
    return copy.copy(model)


def _without_shapes(spec, full):
    """``full`` compiled again without its geoms; ``full`` itself when a body's mass or inertia
    would change (or vanish) without them."""
    for geom in list(spec.geoms):
        spec.delete(geom)
    try:
        bare = spec.compile()
    except ValueError:  # a moving body left without mass: MuJoCo refuses it
        return full
    fields = ("body_mass", "body_inertia", "body_ipos", "body_iquat")
    same = all(np.array_equal(getattr(bare, f), getattr(full, f)) for f in fields)
    return bare if same else full


def export_mjcf(out_path: str | os.PathLike, urdf_path: str | os.PathLike | None = None, **kwargs) -> Path:
    """Write the MuJoCo model derived from the URDF, for the viewer or other tools."""
    spec = build_mujoco_spec(urdf_path, **kwargs)
    spec.compile()
    out = Path(out_path)
    out.write_text(spec.to_xml())
    return out


def build_pinocchio_model(urdf_path: str | os.PathLike | None = None):
    import pinocchio as pin

    path = Path(urdf_path) if urdf_path else default_urdf()
    return pin.buildModelFromUrdf(str(path))
