"""Smoke test of ``baxter-ctc bench``: structure and sanity of the figures, never speed targets."""

import json
import math

import pytest

from baxter_ctc import bench
from baxter_ctc.bench import BenchSettings, run_bench
from baxter_ctc.methods import registry

STAT_KEYS = {"median", "p99", "max", "mean", "count"}


def _positive_stats(st: dict) -> None:
    assert STAT_KEYS <= set(st)
    assert st["count"] > 0
    for k in ("median", "p99", "max", "mean"):
        assert math.isfinite(st[k]) and st[k] > 0, (k, st)
    assert st["median"] <= st["p99"] <= st["max"]


def _positive(x: float) -> None:
    assert x is not None and math.isfinite(x) and x > 0, x


@pytest.fixture(scope="module")
def result() -> dict:
    pytest.importorskip("pink")
    s = BenchSettings(
        quick=True,
        methods=("kc",),
        kinematics_samples=30,
        fast_duration=0.06,
        thesis_duration=0.2,
        batch_duration=0.2,
        batch_fast=False,
        batch_repeats=3,
        peer=True,
        peer_duration=0.06,
        peer_solvers=("daqp",),
        ros=False,
    )
    return run_bench(s)


def test_json_structure(result: dict) -> None:
    text = json.dumps(result, default=bench._json_default)
    back = json.loads(text)
    assert back["schema"] == bench.SCHEMA
    for key in ("settings", "machine", "kinematics", "methods", "batch", "peer", "ros", "targets", "elapsed"):
        assert key in back
    m = back["machine"]
    assert m["cpu_model"] and m["cores"] >= 1
    assert m["versions"]["numpy"] and "env" in m["blas"]


def test_kinematics_figures(result: dict) -> None:
    for name in ("fk", "fk_ee_jacobian", "w_b_w_r", "w_b_w_r_gradients"):
        st = result["kinematics"][name]
        _positive_stats(st)
        assert st["count"] == 30


def test_method_runs(result: dict) -> None:
    rows = result["methods"]
    assert [(r["method"], r["label"]) for r in rows] == [("kc", "500 Hz"), ("kc", "1 kHz"), ("kc", "thesis")]
    for r in rows:
        assert "error" not in r, r.get("error")
        _positive_stats(r["solve_time"])
        for k in ("rms_error", "max_error", "constraint_rms_velocity_error", "W_r", "real_time_factor"):
            _positive(r[k])
    assert rows[0]["T"] == bench.FAST_T and rows[1]["T"] == bench.KHZ_T
    assert rows[2]["T"] == registry()["kc"].thesis_T
    assert rows[0]["steps"] == 30 and rows[1]["steps"] == 60
    b = result["batch"][0]
    _positive(b["real_time_factor"])
    # the batch figure is the median of its runs, each kept
    assert b["repeats"] == 3 and len(b["real_time_factors"]) == 3
    assert b["real_time_factor"] == sorted(b["real_time_factors"])[1]
    assert b["steps"] == 4  # 0.2 s at the thesis' T = 50 ms
    # a 40 s batch is a target, named with its count of runs and judged on their median
    as_full = {
        "batch": [dict(b, duration=40.0, real_time_factors=[150.0, 210.0, 205.0], real_time_factor=205.0)]
    }
    (figure,) = [t for t in bench.check_targets(as_full) if t["figure"].startswith("batch KC")]
    assert figure["figure"] == "batch KC 40 s at T = 50 ms, median of 3 runs"
    assert figure["measured"] == 205.0 and figure["met"] is True


def test_peer_side_by_side(result: dict) -> None:
    peer = result["peer"]
    assert peer["available"], peer.get("reason")
    names = [r["name"] for r in peer["runs"]]
    assert names == ["pink-daqp", "mink-daqp", "kc", "kc*"]
    assert peer["tuned"] == {"kc": ["tuning.profile=rate"]}
    for r in peer["runs"]:
        assert "error" not in r, r.get("error")
        _positive_stats(r["step_time"])
        _positive_stats(r["solve_time"])
        for k in ("rms_error", "constraint_rms_velocity_error", "W_r"):
            _positive(r[k])
    assert peer["setup"]["p0_difference_m"] < 1e-9  # the peers' FK anchors the same trajectory
    # The side-by-side harness reproduces run_experiment: same samples, same accuracy figures (the
    # kc* row is the default at 2 ms, tuning auto = rate, as item 2 runs it).
    ours, ref = peer["runs"][3], result["methods"][0]
    assert ours["steps"] == ref["steps"]
    for k in ("rms_error", "max_error", "constraint_rms_velocity_error", "W_r"):
        assert ours[k] == pytest.approx(ref[k], rel=1e-9)
    for peer_name in ("pink-daqp", "mink-daqp"):
        ratios = peer["ratios_ours_over_peer"][peer_name]["kc"]
        for k in ("step_time_median", "solve_time_p99", "rms_error", "constraint_rms_velocity_error", "W_r"):
            _positive(ratios[k])
    # mink holds the elbow point through its equality rows as Pink does: D V_c T = v_d T
    mink_run = peer["runs"][1]
    assert mink_run["fallbacks"] == 0 and mink_run["constraint_rms_velocity_error"] < 1e-3
    assert "EqualityConstraintTask" in peer["setup"]["mink"]["doc"]
    # K_p T = 1/2 instead of the thesis' K_p T_0 = 0.125-0.19 per period (the unstarred row,
    # tuning.profile thesis), the manipulability term ramped in, the servos fed forward
    assert ours["rms_error"] < 0.8 * peer["runs"][2]["rms_error"]


def test_table(result: dict) -> None:
    table = bench.format_table(result)
    assert "kinematics primitives" in table and "pink-daqp" in table and "mink-daqp" in table
    assert "targets" in table
    md = bench.targets_markdown(result)
    assert md.count("\n| ") >= 5 and "FK median" in md and "| figure | target | measured | met |" in md


def test_cli_registered() -> None:
    from baxter_ctc.cli import build_parser

    args = build_parser().parse_args(["bench", "--quick", "--out", "x.json", "--methods", "kc,sqp"])
    assert args.func is bench.cmd_bench and args.quick and args.methods == "kc,sqp"


def test_ros_targets_read_the_500_hz_and_1_khz_rows_only() -> None:
    ros = {
        "available": True,
        "runs": [
            {"method": "sqp", "rate_hz": 500.0, "missed_share": 0.0015, "jitter_p99_ms": 0.7},
            {
                "method": "sqp",
                "rate_hz": 1000.0,
                "missed_share": 0.004,
                "jitter_p99_ms": 0.7,
                "recorder_receipt_ms": {"median": 0.4, "p99": 6.5, "max": 9.0, "n": 1000},
            },
            {"method": "sqp", "rate_hz": 100.0, "missed_share": 0.5, "jitter_p99_ms": 9.0},
            {"method": "kc", "rate_hz": 500.0, "error": "sim exited"},
        ],
    }
    rows = {
        t["figure"]: t
        for t in bench.check_targets({"methods": [], "ros": ros})
        if t["figure"].startswith("ROS")
    }
    # issue 12: <= 0.2 % missed at 500 Hz; <= 0.5 % missed, p99 jitter <= 0.3 ms and the
    # recorder's receipt p99 <= 5 ms at 1 kHz
    assert set(rows) == {
        "ROS sqp 500 Hz missed periods",
        "ROS sqp 1000 Hz missed periods",
        "ROS sqp 1000 Hz jitter p99",
        "ROS sqp 1000 Hz recorder receipt p99",
    }
    assert rows["ROS sqp 1000 Hz recorder receipt p99"]["met"] is False
    assert rows["ROS sqp 1000 Hz recorder receipt p99"]["measured"] == pytest.approx(6.5)
    assert rows["ROS sqp 500 Hz missed periods"]["met"] is True
    assert rows["ROS sqp 500 Hz missed periods"]["measured"] == pytest.approx(0.15)
    assert rows["ROS sqp 1000 Hz missed periods"]["met"] is True
    assert rows["ROS sqp 1000 Hz jitter p99"]["met"] is False


def test_the_machines_floor_is_printed_beside_the_targets_not_among_them() -> None:
    """ros.floor (launch.timer_floor) gets its own Markdown table and printed lines; it adds no target."""
    floor = [
        {
            "rate_hz": 1000.0,
            "priority": 50,
            "missed_share": 0.0061,
            "jitter_p99_ms": 0.71,
            "lateness_ms": {"median": 0.05, "p99": 0.64},
        }
    ]
    ros = {"available": True, "duration": 10.0, "runs": [], "floor": floor}
    result = {
        "machine": {"cpu_model": "test", "cores": 2},
        "settings": {"quick": True},
        "ros": ros,
        "targets": bench.check_targets({"methods": [], "ros": ros}),
    }
    assert not any("floor" in t["figure"] for t in result["targets"])
    md = bench.targets_markdown(result)
    assert "| 1000 Hz | 0.61 % | 0.71 ms | 0.64 ms |" in md
    assert "not a target" in md
    assert "floor" not in bench.targets_markdown({**result, "ros": {"runs": []}})
    from baxter_ctc.launch import format_realtime

    (line,) = [ln for ln in format_realtime(ros) if "floor" in ln]
    assert "SCHED_FIFO 50" in line and "missed 0.61%" in line and "jitter p99 0.710 ms" in line
