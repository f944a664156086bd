"""The baxter-ctc command line: inspect and run, through the real entry point."""

import json
from pathlib import Path

import pytest
from clirun import run_cli

REPO = Path(__file__).resolve().parents[1]


def _cli(*args, check=True):
    p = run_cli(args, cwd=REPO)
    if check:
        assert p.returncode == 0, p.stderr
    return p


def test_inspect_json_reports_the_thesis_end_effector_position():
    p = _cli("inspect", "--q", "0.5236,-0.5236,1.0472,0.7854,-1.0472,0.7854,0", "--json")
    out = json.loads(p.stdout)
    ee = out["end_effector_position"]
    for got, want in zip(ee, (1.0704, -0.1066, 0.3299)):
        assert abs(got - want) <= 0.5e-3
    assert len(out["constraint_point_positions"]) == 1
    assert 1.0e-4 < out["w_b"] < 1.7e-4 and 0.09 < out["w_r"] < 0.16
    assert len(out["joint_limit_margins"]) == 7 and out["within_limits"]


def test_inspect_text_and_config(tmp_path):
    p = _cli("inspect", str(REPO / "config/experiments/rheonomic.yaml"))
    assert "w_b" in p.stdout and "constraint point elbow_point" in p.stdout
    bad = _cli("inspect", "--q", "1,2,3", check=False)
    assert bad.returncode == 2 and "--q" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1


def test_inspect_q_takes_a_leading_negative_angle():
    q = [-0.5, -0.5236, 1.0472, 0.7854, -1.0472, 0.7854, 0.0]
    text = ",".join(map(str, q))
    for args in (("--q", text), (f"--q={text}",)):
        out = json.loads(_cli("inspect", *args, "--json").stdout)
        assert out["q"] == q


@pytest.mark.parametrize(
    "text, message",
    [
        ("0.5,,-0.5,0,0,0,0", "--q: field 2 of 7 is empty"),
        ("0.5,0,0,0,0,0,", "--q: field 7 of 7 is empty"),
        ("0.5,0,x,0,0,0,0", "--q: field 3 of 7 ('x') is not a number"),
        ("0.5,0,0,0,inf,0,0", "--q: field 5 of 7 is 'inf'"),
        ("-0.5,0,0,0,0,0", "expected 7 comma-separated angles in rad, got 6 field(s)"),
    ],
)
def test_inspect_q_names_the_bad_field(text, message):
    p = _cli("inspect", "--q", text, check=False)
    assert p.returncode == 2 and message in p.stderr, p.stderr
    assert len(p.stderr.strip().splitlines()) == 1


def test_inspect_flags_a_configuration_past_its_limits():
    p = _cli("inspect", "--q", "0,0,0,-0.5,0,0,0", "--json", check=False)
    assert p.returncode == 3 and json.loads(p.stdout)["within_limits"] is False


def test_run_writes_metrics_and_timeseries(tmp_path):
    out = tmp_path / "run"
    _cli(
        "run",
        "scleronomic",
        "--method",
        "kc",
        "--duration",
        "2",
        "--out",
        str(out),
        "--no-plots",
        "--set",
        "methods.kc.k_b=500",
    )
    m = json.loads((out / "metrics.json").read_text())
    for key in (
        "experiment",
        "method",
        "T",
        "duration",
        "p0",
        "x",
        "y",
        "z",
        "rms_error",
        "max_error",
        "W_b",
        "W_r",
        "constraint",
        "solve_time",
        "fallbacks",
        "joint_limit_violations",
    ):
        assert key in m
    for key in ("ise", "iae", "itae", "itse", "l2"):
        assert m["x"][key] >= 0
    assert set(m["constraint"]) >= {"rms_velocity_error", "max_velocity_error", "max_drift"}
    assert set(m["solve_time"]) >= {"median", "p99", "max"}
    assert m["method"] == "kc" and m["T"] == 0.05 and m["duration"] == pytest.approx(2.0)
    header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert header[:2] == ["t", "q_1"] and "vc_0" in header and "drift_0" in header
    assert "k_b: 500" in (out / "config.yaml").read_text()


@pytest.mark.parametrize(
    "override, message",
    [
        (
            "robot.end_effector=right_hand_typo",
            "robot.end_effector: no link named 'right_hand_typo' in the URDF",
        ),
        ("robot.urdf=/no/such/baxter.urdf", "robot.urdf: no such file: /no/such/baxter.urdf"),
    ],
)
def test_run_rejects_a_robot_setting_the_urdf_cannot_meet(tmp_path, override, message):
    """The schema cannot know the URDF's links: building the arm names the setting, in one line."""
    p = _cli("run", "scleronomic", "--out", str(tmp_path / "x"), "--set", override, check=False)
    assert p.returncode == 2
    assert p.stderr.strip().splitlines() == [f"baxter-ctc run: {message}"]
    assert not (tmp_path / "x").exists()


def test_run_rejects_a_bad_override_in_one_line(tmp_path):
    p = _cli("run", "scleronomic", "--out", str(tmp_path / "x"), "--set", "methods.sqp.alpha=2", check=False)
    assert p.returncode == 2
    assert "methods.sqp.alpha" in p.stderr and len(p.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x").exists()
