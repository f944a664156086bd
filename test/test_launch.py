"""`baxter-ctc launch`: three node processes over real DDS, a bag read back, metrics vs the batch.

Acceptance runs: 10 s of the scleronomic experiment in lockstep per method (bag
counts within 2 % of rate x duration, metrics within 10 % of the batch run), realtime KC at
100 Hz, a failing node named by the launcher, and the colcon-installed executables.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from clirun import run_cli

from baxter_ctc.bag import read_bag
from baxter_ctc.config import load_experiment
from baxter_ctc.experiment import run_experiment
from baxter_ctc.launch import is_bag_dir, metrics_from_bag
from baxter_ctc.methods import registry
from baxter_ctc.nodes.diagnostics import status_values

REPO_ROOT = Path(__file__).resolve().parents[1]
DURATION = 10.0
COMPARED = ("rms_error", "max_error", "W_b", "W_r")


def _launch(args: list[str], env: dict[str, str], timeout: float = 300.0) -> subprocess.CompletedProcess:
    return run_cli(["launch", *args], env, timeout)


def _close(a: float, b: float, rel: float = 0.10) -> bool:
    return abs(a - b) <= rel * abs(b) + 1e-12


@pytest.mark.timeout(300)
@pytest.mark.parametrize("method", list(registry()))
def test_lockstep_run_matches_the_batch(method: str, ros_env: dict[str, str], tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    report = tmp_path / "report"
    res = _launch(
        [
            "scleronomic",
            "--method",
            method,
            "--duration",
            str(DURATION),
            "--bag",
            str(bag),
            "--report",
            str(report),
            "--no-plots",
        ],
        ros_env,
    )
    assert res.returncode == 0, f"{res.stdout}\n{res.stderr}"
    assert is_bag_dir(bag)
    cfg = load_experiment("scleronomic")
    T = cfg.method_params(method).T
    expected = DURATION / T

    contents = read_bag(bag)  # mcap + mcap_ros2, metadata.yaml cross-checked
    counts = contents.message_counts()
    assert contents.metadata_counts() == counts
    states = contents.messages["/joint_states"]
    unique = {(m.header.stamp.sec, m.header.stamp.nanosec) for _, m in states}
    # The lockstep sim re-sends the state it waits on until the run starts (same stamp): a
    # state is one stamp.
    assert abs(len(unique) - expected) <= 0.02 * expected, (len(unique), expected)
    assert len(states) - len(unique) <= 5, "more repeated waiting states than discovery explains"
    assert abs(counts["/velocity_controller/commands"] - expected) <= 0.02 * expected, counts
    assert counts["/controller/command"] == counts["/velocity_controller/commands"]

    m = json.loads((report / "metrics.json").read_text())
    assert m["source"] == "bag" and m["method"] == method
    batch = run_experiment(cfg, method, duration=DURATION).metrics
    assert m["samples"] == batch["samples"] and m["duration"] == pytest.approx(batch["duration"])
    for key in COMPARED:
        assert _close(m[key], batch[key]), (key, m[key], batch[key])
    for axis in "xyz":
        assert _close(m[axis]["rms"], batch[axis]["rms"]), (axis, m[axis], batch[axis])
    for key in ("rms_velocity_error", "max_drift"):
        assert _close(m["constraint"][key], batch["constraint"][key]), key
    assert m["fallbacks"] == batch["fallbacks"] and m["nan_free"]
    assert m["joint_limit_violations"] == 0
    print(
        f"\n{method}: lockstep wall {m['bag'].get('wall_time', float('nan')):.2f} s for "
        f"{DURATION:g} s, response median "
        f"{m['bag']['state_publish_to_command_publish_ms']['median']:.2f} ms; batch "
        f"{batch['wall_time']:.2f} s"
    )


@pytest.mark.timeout(180)
@pytest.mark.parametrize("compensation", ["off", "auto"])
def test_realtime_kc_at_100_hz(ros_env: dict[str, str], tmp_path: Path, compensation: str) -> None:
    """Realtime KC at 100 Hz, with and without prediction of the state's age. With it the first
    step plans for its own time, so the trajectory's t = 0 is then, not at the older state's stamp:
    the first reference is the arm's own p(0) within 5 um (the trajectory starts at 17 mm/s; from
    the stamp it was 17-190 um ahead for a state 1-11 ms old, and SQP at 500 Hz spent its first
    68 steps rate-limited catching up)."""
    bag = tmp_path / "bag"
    res = _launch(
        [
            "scleronomic",
            "--method",
            "kc",
            "--mode",
            "realtime",
            "--rate",
            "100",
            "--duration",
            str(DURATION),
            "--set",
            f"delay_compensation={compensation}",
            "--bag",
            str(bag),
        ],
        ros_env,
    )
    assert res.returncode == 0, f"{res.stdout}\n{res.stderr}"
    first = read_bag(bag).messages["/controller/tracking_error"][0][1].vector
    first_error = float(np.linalg.norm([first.x, first.y, first.z]))
    print(f"\nfirst step's tracking error {first_error * 1e6:.2f} um")
    assert first_error < 5e-6
    m = metrics_from_bag(bag)
    b = m["bag"]
    assert b["log_time_clock"] == "system_time" and b["trigger"] == "timer"
    assert 95.0 <= b["command_rate_hz"] <= 105.0, b
    assert abs(b["commands"] - 100 * DURATION) <= 0.05 * 100 * DURATION, b
    assert m["rms_error"] <= 1e-3, m["rms_error"]
    for axis in "xyz":
        assert m[axis]["rms"] <= 1e-3
    assert m["joint_limit_violations"] == 0 and m["nan_free"]
    # realtime runs ask for SCHED_FIFO: controller over sim over recorder (or say why not)
    for node, priority in (("controller", 50), ("sim", 40), ("recorder", 30)):
        log = (tmp_path / "bag.launch" / f"{node}.stderr.log").read_text()
        assert (
            f"SCHED_FIFO at priority {priority}" in log
            or f"realtime_priority {priority}: not permitted" in log
        ), (node, log[-2000:])
    lat = b["state_publish_to_command_receipt_ms"]
    print(
        f"\nrealtime KC 100 Hz: commands {b['command_rate_hz']:.2f} Hz, period p99 "
        f"{b['command_period_ms']['p99']:.2f} ms; latency median {lat['median']:.2f} ms, "
        f"p99 {lat['p99']:.2f} ms; RMS {m['rms_error'] * 1e3:.4f} mm"
    )


@pytest.mark.timeout(120)
def test_launch_names_the_node_that_failed(ros_env: dict[str, str], tmp_path: Path) -> None:
    """right_e1 = -1 rad is outside its range: the sim refuses it, the launch says so and fails."""
    res = _launch(
        [
            "scleronomic",
            "--method",
            "kc",
            "--duration",
            "1",
            "--bag",
            str(tmp_path / "bag"),
            "--set",
            "initial_joint_angles=[0.52, -0.52, 1.05, -1.0, -1.05, 0.79, 0.0]",
        ],
        ros_env,
    )
    assert res.returncode == 1, f"{res.stdout}\n{res.stderr}"
    line = [ln for ln in res.stderr.splitlines() if ln.startswith("baxter-ctc launch:")]
    assert line and "sim" in line[0] and "initial_joint_angles" in line[0], res.stderr
    # ...and nothing is left running: the recorder closed its bag
    assert (tmp_path / "bag" / "metadata.yaml").is_file()


def _processes_mentioning(text: str) -> list[int]:
    """PIDs whose command line contains ``text`` (the nodes carry their params file's path)."""
    pids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if text.encode() in (d / "cmdline").read_bytes():
                    pids.append(int(d.name))
            except OSError:
                pass
    return pids


@pytest.mark.timeout(180)
def test_sigterm_stops_every_node_and_closes_the_bag(ros_env: dict[str, str], tmp_path: Path) -> None:
    """``kill`` (SIGTERM) of a running launch, twice: the supervisor stops the nodes in order as for
    Ctrl-C and exits 143. Before, Python's default SIGTERM ended it at once and all four nodes went
    on running, the controller still commanding the arm."""
    import signal
    import time

    bag = tmp_path / "bag"
    args = ["launch", "scleronomic", "--method", "kc", "--mode", "realtime", "--duration", "60"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "baxter_ctc.cli", *args, "--bag", str(bag)],
        env=ros_env,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 90.0
        while not list(bag.glob("*.mcap")):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the bag never appeared"
            time.sleep(0.2)
        time.sleep(3.0)  # the trajectory under way
        assert len(_processes_mentioning(f"{bag}.launch/")) == 4
        proc.send_signal(signal.SIGTERM)
        time.sleep(0.5)
        proc.send_signal(signal.SIGTERM)  # during the stop sequence: ignored, not a cut-short stop
        out, err = proc.communicate(timeout=120)
        left = _processes_mentioning(f"{bag}.launch/")
    finally:
        if proc.poll() is None:
            proc.kill()
        for pid in _processes_mentioning(f"{bag}.launch/"):  # no orphan outlives a failed test
            os.kill(pid, signal.SIGKILL)
    assert proc.returncode == 143, f"{out}\n{err}"
    assert "terminated (SIGTERM)" in err
    assert left == []
    contents = read_bag(bag)  # closed: footer and metadata written, every message counted
    assert contents.complete
    assert contents.metadata_counts() == contents.message_counts()
    assert contents.message_counts()["/joint_states"] > 100


@pytest.fixture(scope="module")
def colcon_install(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """baxter_ctc built and installed by colcon, the way a ROS workspace would."""
    ws = tmp_path_factory.mktemp("colcon_ws")
    colcon = Path(sys.executable).parent / "colcon"
    env = dict(os.environ, COLCON_HOME=str(ws / "colcon_home"))
    res = subprocess.run(
        [
            str(colcon if colcon.exists() else "colcon"),
            "--log-base",
            str(ws / "log"),
            "build",
            "--base-paths",
            str(REPO_ROOT),
            "--build-base",
            str(ws / "build"),
            "--install-base",
            str(ws / "install"),
            "--event-handlers",
            "desktop_notification-",
        ],
        cwd=ws,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
        stdin=subprocess.DEVNULL,
    )
    assert res.returncode == 0, res.stdout + res.stderr
    return ws / "install" / "baxter_ctc"


@pytest.mark.timeout(300)
def test_installed_executables_run_a_launch(
    colcon_install: Path, ros_env: dict[str, str], tmp_path: Path
) -> None:
    """lib/baxter_ctc/baxter-ctc launches lib/baxter_ctc/{sim,controller,recorder}_node with
    --ros-args --params-file, importing the installed package, not the source tree."""
    lib = colcon_install / "lib" / "baxter_ctc"
    site = (
        colcon_install / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}" / "site-packages"
    )
    env = dict(ros_env)
    env["PYTHONPATH"] = str(site)  # the source tree is not on the path
    env["AMENT_PREFIX_PATH"] = os.pathsep.join([str(colcon_install), sys.prefix])
    env.pop("BAXTER_CTC_SHARE", None)
    bag = tmp_path / "bag"
    res = subprocess.run(
        [
            str(lib / "baxter-ctc"),
            "launch",
            "scleronomic",
            "--method",
            "kc",
            "--duration",
            "2",
            "--bag",
            str(bag),
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=240,
        cwd=tmp_path,
        stdin=subprocess.DEVNULL,
    )
    assert res.returncode == 0, f"{res.stdout}\n{res.stderr}"
    commands = (tmp_path / "bag.launch" / "commands.txt").read_text()
    for node in ("sim_node", "controller_node", "recorder_node"):
        assert f"{lib / node} --ros-args --params-file" in commands, commands
    m = metrics_from_bag(bag)
    assert m["samples"] == 41 and m["rms_error"] < 1e-3
    # The shipped real-robot params file, from the install tree: it parses and names what it lacks.
    res = subprocess.run(
        [
            str(lib / "controller_node"),
            "--ros-args",
            "--params-file",
            str(colcon_install / "share" / "baxter_ctc" / "config" / "real_baxter.yaml"),
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
        stdin=subprocess.DEVNULL,
    )
    assert res.returncode == 2
    assert "command_format baxter needs baxter_core_msgs (not installed)" in res.stderr, res.stderr


@pytest.mark.timeout(120)
def test_failed_solves_use_the_fallback_and_are_counted(ros_env: dict[str, str], tmp_path: Path) -> None:
    """A target 2 m away in 0.5 s is beyond the arm: those periods use the fallback, the
    controller counts and reports them, and the bag agrees with the batch."""
    overrides = ["trajectory={type: line, displacement: [2.0, 0.0, 0.0], duration: 0.5}"]
    bag = tmp_path / "bag"
    res = _launch(
        [
            "scleronomic",
            "--method",
            "sqp",
            "--duration",
            "1",
            "--bag",
            str(bag),
            *sum((["--set", o] for o in overrides), []),
        ],
        ros_env,
    )
    assert res.returncode == 0, f"{res.stdout}\n{res.stderr}"
    m = metrics_from_bag(bag)
    batch = run_experiment(load_experiment("scleronomic", overrides), "sqp", duration=1.0).metrics
    # Since issue 8 an out-of-reach period is an elastic step marked degraded (constraints kept,
    # tracking least squares), not a fallback; the two paths must still agree on the count.
    assert batch["fallbacks"] + batch["degraded_steps"] >= 5
    assert m["fallbacks"] == batch["fallbacks"] and m["nan_free"]
    assert m["degraded_steps"] == batch["degraded_steps"] and m["degraded_time"] == pytest.approx(
        batch["degraded_time"]
    )
    log = (tmp_path / "bag.launch" / "controller.stderr.log").read_text()
    assert f"{batch['fallbacks']} fallbacks" in log, log
    assert "tracking degraded" in log or "used the fallback" in log, log
    status = read_bag(bag).messages["/controller/status"][-1][1].status[0]
    values = status_values(status)
    assert values["fallbacks"] == str(batch["fallbacks"])
    assert values["degraded_steps"] == str(batch["degraded_steps"])


@pytest.mark.timeout(60)
def test_bench_realtime_reports_finite_figures(ros_env: dict[str, str], capfd: pytest.CaptureFixture) -> None:
    """One short realtime run through the bench hook: every figure is there and finite (no speed
    thresholds: this machine may be shared), and the hook prints nothing itself."""
    import math

    from baxter_ctc.launch import bench_realtime, format_realtime

    out = bench_realtime(True, methods=("kc",), rates=(100.0,), duration=1.0, env=ros_env)
    (run,) = out["runs"]
    assert "error" not in run, run["error"]
    assert run["method"] == "kc" and run["rate_hz"] == 100.0 and out["duration"] == 1.0
    for key in (
        "achieved_hz",
        "jitter_p99_ms",
        "missed_share",
        "latency_median_ms",
        "latency_p99_ms",
        "rms_error_mm",
    ):
        assert isinstance(run[key], float) and math.isfinite(run[key]), (key, run[key])
        assert key in out["definitions"]
    assert run["achieved_hz"] > 0 and 0.0 <= run["missed_share"] <= 1.0
    assert run["latency_median_ms"] <= run["latency_p99_ms"]
    assert run["log_time_clock"] == "system_time" and run["trigger"] == "timer"
    assert len(run["load_average"]) == 3
    assert capfd.readouterr().out == ""
    assert any(line.lstrip().startswith("kc") for line in format_realtime(out))
    assert out["floor"] == [] and "floor" in out["definitions"]  # only rates with targets get one
    # a run that cannot be made is a row with its error, not an exception
    (bad,) = bench_realtime(True, methods=("kc",), rates=(0.5,), env=ros_env)["runs"]
    assert "outside [0.0001, 1] s" in bad["error"], bad


def test_the_nodes_get_the_shipped_dds_discovery_profile_unless_one_is_set() -> None:
    """config/fastdds.xml (participant announcements every 0.25 s; see the file for why) reaches
    the launcher's nodes and `ros2 launch`'s, and a user's own profile wins."""
    import xml.etree.ElementTree as ET

    from baxter_ctc.launch import ros_environment
    from baxter_ctc.launch.processes import DDS_PROFILE

    env = ros_environment({"PATH": "/usr/bin"})
    assert env["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(DDS_PROFILE)
    assert (
        ros_environment({"FASTRTPS_DEFAULT_PROFILES_FILE": "/mine.xml"})["FASTRTPS_DEFAULT_PROFILES_FILE"]
        == "/mine.xml"
    )
    ns = {"f": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    part = ET.parse(DDS_PROFILE).getroot().find("f:profiles/f:participant", ns)
    assert part is not None and part.get("is_default_profile") == "true"
    lease = part.find("f:rtps/f:builtin/f:discovery_config/f:leaseAnnouncement", ns)
    assert (
        lease is not None
        and float(lease.find("f:sec", ns).text) + 1e-9 * float(lease.find("f:nanosec", ns).text) == 0.25
    )
