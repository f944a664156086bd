"""TrackingTask.evaluate: the one compiled call (kernels.task_into) against the numpy path it
replaces, bit for bit, for every gradient mode and the constraint layouts it takes."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from baxter_ctc.config import load_experiment
from baxter_ctc.constraint_types.joint_linear import JointLinearConstraint
from baxter_ctc.constraints import ConstraintSet, HolonomicConstraint
from baxter_ctc.kinematics import Kinematics
from baxter_ctc.task import TrackingTask

FIELDS = (
    "p_e",
    "R_e",
    "J_e",
    "A",
    "w_b",
    "w_r",
    "grad_w_b",
    "grad_w_r",
    "dJ_e",
    "dA",
    "points_J",
    "points_H",
)
MODES = (True, "w_b", False)


@pytest.fixture(scope="module")
def kin() -> Kinematics:
    return Kinematics()


def _numpy_twin(task: TrackingTask) -> TrackingTask:
    twin = copy.copy(task)
    twin._compiled = None  # the numpy path, which the compiled call must reproduce
    return twin


def _differences(task: TrackingTask, configs: list[np.ndarray], ref: TrackingTask | None = None) -> dict:
    """(mode, field) -> number of configurations where ``task`` and the numpy path of ``ref``
    (default: of ``task`` itself) differ in any bit or in shape (None must match None)."""
    twin, bad = _numpy_twin(ref or task), {}
    for q in configs:
        for mode in MODES:
            a, b = task.evaluate(q, mode), twin.evaluate(q, mode)
            for f in FIELDS:
                x, y = getattr(a, f), getattr(b, f)
                same = (x is None) == (y is None) and (
                    x is None or (np.shape(x) == np.shape(y) and np.array_equal(x, y))
                )
                if not same:
                    bad[(mode, f)] = bad.get((mode, f), 0) + 1
    return bad


def _configs(kin: Kinematics, count: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    lo, hi = kin.limits.lower, kin.limits.upper
    # the rheonomic run's start (Table 4.9), where w_b is singular (theta_3 = pi/2), and random ones
    start = load_experiment("rheonomic").initial_joint_angles
    return [np.asarray(start, dtype=float)] + [rng.uniform(lo, hi) for _ in range(count)]


LAYOUTS = {
    "thesis": lambda: [HolonomicConstraint(4, [0.05, 0, 0], [[1, 0, 0, 0, 0, 0]])],
    "none": lambda: [],
    "two rows with rotation, body": lambda: [
        HolonomicConstraint(4, [0.05, 0.01, -0.02], [[1, 0, 0, 0, 0, 0], [0, 0, 0, 0, 1, 0]])
    ],
    "world frame with rotation": lambda: [
        HolonomicConstraint(5, [0.0, 0.03, 0.1], [[0, 0.6, 0, 0, 0.8, 0]], frame="world")
    ],
    "two constraints": lambda: [
        HolonomicConstraint(4, [0.05, 0, 0], [[1, 0, 0, 0, 0, 0]], name="a"),
        HolonomicConstraint(6, [0, 0, 0.1], [[0, 0, 0, 1, 0, 0]], frame="world", name="b"),
    ],
}


@pytest.mark.parametrize("layout", list(LAYOUTS))
def test_the_compiled_evaluation_gives_the_numpy_paths_bits(kin: Kinematics, layout: str) -> None:
    """Every field of every gradient mode equal to the last bit, including w_r's pseudo-inverse
    path (more than one constraint row) and the task without constraints."""
    task = TrackingTask(kin, ConstraintSet(LAYOUTS[layout]()))
    assert task._compiled is not None
    assert _differences(task, _configs(kin, 300, seed=len(layout))) == {}


def test_the_bit_comparison_catches_a_layout_with_the_wrong_w_b_link(kin: Kinematics) -> None:
    """The comparison above can fail: a task whose compiled layout names another link for w_b
    gives other numbers than its numpy twin."""
    task = TrackingTask(kin, ConstraintSet(LAYOUTS["thesis"]()))
    wrong = copy.copy(task)
    ke, te, Re, b, *rest = task._compiled
    wrong._compiled = (ke, te, Re, b + 1, *rest)
    bad = {f for (_, f) in _differences(wrong, _configs(kin, 5, seed=3), ref=task)}
    assert {"w_b", "grad_w_b"} <= bad


@pytest.mark.parametrize(
    "build",
    [
        lambda kin: TrackingTask(kin, ConstraintSet([JointLinearConstraint([[0, 0, 0, 0, 1, 0, -1]])])),
        lambda kin: TrackingTask(kin, ConstraintSet(LAYOUTS["thesis"]()), selection="pose"),
    ],
    ids=["joint_linear constraint", "pose selection"],
)
def test_other_constraint_types_and_the_pose_selection_keep_the_numpy_path(kin: Kinematics, build) -> None:
    task = build(kin)
    assert task._compiled is None
    ts = task.evaluate(_configs(kin, 1, seed=0)[1])
    assert np.isfinite(ts.w_r) and ts.dA is not None


@pytest.mark.parametrize("compiled", [True, False])
def test_a_misspelt_gradient_mode_is_refused_on_either_path(kin: Kinematics, compiled: bool) -> None:
    task = TrackingTask(kin, ConstraintSet(LAYOUTS["thesis"]()))
    task = task if compiled else _numpy_twin(task)
    with pytest.raises(ValueError, match="gradients: expected True, False or 'w_b', got 'wb'"):
        task.evaluate(np.zeros(7), gradients="wb")


def test_a_read_only_angle_array_needs_no_other_compiled_form(kin: Kinematics) -> None:
    """A node's angles are read-only np.frombuffer views of its messages: the evaluation must not
    make numba compile task_into again for them (16 s, once, in a node's first control period)."""
    from baxter_ctc.kernels import task_into

    task = TrackingTask(kin, ConstraintSet(LAYOUTS["thesis"]()))
    q = np.linspace(-0.5, 0.5, 7)
    ref = task.evaluate(q, True)
    frozen = np.frombuffer(q.tobytes(), dtype="<f8")
    assert not frozen.flags.writeable
    for mode in MODES:
        ts = task.evaluate(frozen, mode)
        np.testing.assert_array_equal(ts.p_e, ref.p_e)
    assert len(task_into.signatures) == 1, task_into.signatures
