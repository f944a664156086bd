"""The supervisor: one run through the node processes, stopped in order, and the ``launch`` command."""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..config import ConfigError, load_experiment
from .bag_metrics import metrics_from_bag, report_bag, summary_line
from .gate import RosGraph, wait_until_wired
from .plan import LaunchPlan, plan_run, write_run_files
from .processes import MODES, LaunchError, NodeProcess, ros_environment, start_node


# == the run =====================================================================================
class Terminated(Exception):
    """SIGTERM or SIGHUP reached the supervisor: the nodes are stopped as for Ctrl-C."""


#: the signals that end a run the way Ctrl-C does (Python's default for these ends the process at
#: once, without the stop sequence: the four nodes went on running, the controller commanding)
TERMINATING = (signal.SIGTERM, signal.SIGHUP)


@contextmanager
def _signals(handler: Any, signals: Sequence[signal.Signals]) -> Iterator[None]:
    """``handler`` for ``signals`` while the block runs (main thread only, where Python delivers them)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.signal(s, handler) for s in signals}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def _raise_terminated(signum: int, _frame: Any) -> None:
    raise Terminated(signal.Signals(signum).name)


@dataclass
class LaunchResult:
    plan: LaunchPlan
    returncodes: dict[str, int | None]
    failures: list[str]
    wall_time: float  # from the start call to the controller's exit
    domain_id: str

    @property
    def ok(self) -> bool:
        return not self.failures


def run_launch(
    plan: LaunchPlan, *, env: Mapping[str, str] | None = None, timeout: float | None = None, log: Any = None
) -> LaunchResult:
    """Start the nodes, run the trajectory, stop them in order; never leaves a process behind."""
    say = log or (lambda msg: print(f"launch: {msg}", file=sys.stderr, flush=True))
    env = ros_environment(env)
    files = write_run_files(plan)
    ns = plan.namespace
    ns_args = ["-r", f"__ns:={ns}"] if ns else []
    if timeout is None:
        timeout = plan.duration + 60.0 if plan.mode == "realtime" else max(120.0, 20.0 * plan.duration)
    procs: dict[str, NodeProcess] = {}
    failures: list[str] = []
    graph: RosGraph | None = None
    wall = 0.0

    with _signals(_raise_terminated, TERMINATING):
        try:
            for n in plan.nodes:
                procs[n] = start_node(n, files[n], env, plan.launch_dir, ns_args)
            (plan.launch_dir / "commands.txt").write_text(
                "".join(f"{n}: {' '.join(procs[n].command)}\n" for n in plan.nodes)
            )
            say(
                f"{plan.cfg.experiment.name}/{plan.method}, {plan.duration:g} s, {plan.mode}: started "
                f"{', '.join(plan.nodes)} (ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}; logs and params in {plan.launch_dir})"
            )
            graph = RosGraph(env, ns)
            wait_until_wired(graph, lambda: _first_dead(procs, plan.nodes), plan.robot_model, plan.profile)
            ok, message = graph.call_start()
            if not ok:
                raise LaunchError(f"controller did not start: {message}")
            wall = _wait_for_controller(procs, plan.nodes, timeout)
            rc = procs["controller"].returncode
            if rc != 0:
                failures.append(
                    f"controller failed (exit code {rc}): {procs['controller'].last_stderr_line()}"
                )
        except LaunchError as exc:
            failures.append(str(exc))
        except KeyboardInterrupt:
            failures.append("interrupted")
        except Terminated as exc:
            failures.append(f"terminated ({exc})")
        finally:
            # a second Ctrl-C or kill must not cut the stop short (each node gets SIGINT, SIGTERM, SIGKILL)
            with _signals(signal.SIG_IGN, (signal.SIGINT, *TERMINATING)):
                if graph is not None:
                    graph.close()
                codes = _stop_in_order(procs, failures)
    return LaunchResult(plan, codes, failures, wall, env["ROS_DOMAIN_ID"])


def _first_dead(procs: Mapping[str, NodeProcess], names: Sequence[str]) -> str | None:
    """Why the first of ``names`` that has exited is a failure, or None while all run."""
    for n in names:
        rc = procs[n].returncode
        if rc is not None:
            return f"{n} exited early (exit code {rc}): {procs[n].last_stderr_line() or 'no output'}"
    return None


def _wait_for_controller(procs: Mapping[str, NodeProcess], nodes: Sequence[str], timeout: float) -> float:
    """Until the controller exits (end of the trajectory); the wall time it took. A LaunchError
    when another node dies first or the timeout passes."""
    t0 = time.monotonic()
    while procs["controller"].returncode is None:
        problem = _first_dead(procs, tuple(n for n in nodes if n != "controller"))
        if problem:
            raise LaunchError(problem)
        if time.monotonic() - t0 > timeout:
            raise LaunchError(f"controller did not finish within {timeout:g} s")
        time.sleep(0.05)
    return time.monotonic() - t0


def _stop_in_order(procs: Mapping[str, NodeProcess], failures: list[str]) -> dict[str, int | None]:
    """Stop every node, the bag closed before the sim goes; a node's failing exit is added to
    ``failures`` unless one names it already."""
    codes: dict[str, int | None] = {}
    for n in ("controller", "recorder", "robot_state", "sim"):
        if n in procs:
            codes[n] = procs[n].stop()
    for n in ("recorder", "sim", "robot_state"):
        if n in codes and codes[n] != 0 and not any(f.startswith(n) for f in failures):
            failures.append(f"{n} failed (exit code {codes[n]}): {procs[n].last_stderr_line()}")
    return codes


# == CLI =========================================================================================
def cmd_launch(args: argparse.Namespace) -> int:
    cfg = load_experiment(args.experiment, args.set or [])
    plan = plan_run(
        cfg,
        args.method,
        args.bag,
        mode=args.mode,
        duration=args.duration,
        rate=args.rate,
        viewer=args.viewer,
        namespace=args.namespace or "",
    )
    plan.robot_model = not args.no_robot_model
    result = run_launch(plan, timeout=args.timeout)
    for failure in result.failures:
        print(f"baxter-ctc launch: {failure}", file=sys.stderr)
    if not result.ok:
        if result.failures == ["interrupted"]:
            return 130
        return 143 if len(result.failures) == 1 and result.failures[0].startswith("terminated") else 1
    print(f"bag {plan.bag_dir} ({result.wall_time:.1f} s wall)")
    try:
        if args.report:
            out = report_bag(plan.bag_dir, args.report, plots=not args.no_plots)
            metrics = json.loads((Path(out) / "metrics.json").read_text())
            print(f"{summary_line(metrics)} -> {out}")
        else:
            print(summary_line(metrics_from_bag(plan.bag_dir)))
    except ConfigError as exc:
        print(f"baxter-ctc launch: report: {exc}", file=sys.stderr)
        return 1
    return 0


def add_cli(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("launch", help="run an experiment through the sim, controller and recorder nodes")
    p.add_argument(
        "experiment", help="experiment YAML, or a packaged name (preliminary, scleronomic, rheonomic)"
    )
    from ..cli import add_method_option

    add_method_option(p, "default: the file's `method`")
    p.add_argument("--duration", type=float, help="seconds of trajectory (default: the experiment's)")
    p.add_argument(
        "--mode",
        choices=MODES,
        default="lockstep",
        help="lockstep: deterministic, on sim time (default); realtime: wall clock",
    )
    p.add_argument("--rate", type=float, help="control rate in Hz (default: 1/T of the method)")
    p.add_argument("--bag", required=True, help="bag directory to create (must not exist, or be empty)")
    p.add_argument("--report", metavar="DIR", help="then write metrics.json, timeseries.csv (and plots) here")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a setting (repeatable)")
    p.add_argument("--timeout", type=float, help="give up after this many seconds of run (wall)")
    p.add_argument("--viewer", action="store_true", help="open the MuJoCo viewer (needs a display)")
    p.add_argument("--namespace", help="run the three nodes under this ROS namespace (e.g. /robot1)")
    p.add_argument("--no-plots", action="store_true")
    p.add_argument(
        "--no-robot-model",
        action="store_true",
        help="no robot_state_node (robot_description, /tf, desired path) and none in the bag",
    )
    p.set_defaults(func=cmd_launch)
