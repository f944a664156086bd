"""The bench's targets and its printed table (and the README's Markdown targets)."""

from __future__ import annotations

from typing import Any

from .settings import FAST_T
from .side_by_side import RATIO_KEYS

KINEMATICS_LABELS = {
    "fk": "FK (Kinematics.state)",
    "fk_ee_jacobian": "FK + end-effector Jacobian",
    "w_b_w_r": "w_b + w_r (evaluate, no gradients)",
    "w_b_w_r_gradients": "w_b + w_r + gradients (evaluate)",
    "pinocchio_joint_jacobians": "Pinocchio computeJointJacobians + frames (Pink's update)",
}

#: the recorder's receipt latency target at 1 kHz (issue 12), ms
RECEIPT_P99_MS = 5.0

# --------------------------------------------------------------------------------------------
# targets, table, CLI


def _find(rows: list[dict], method: str, label: str) -> dict | None:
    return next((r for r in rows if r["method"] == method and r["label"] == label and "error" not in r), None)


class _Targets(list):
    """The rows of :func:`check_targets`, one ``add`` per target."""

    def add(
        self,
        figure: str,
        target: str,
        measured: float | None,
        limit: float,
        scale: float = 1e3,
        unit: str = "ms",
        higher: bool = False,
    ) -> None:
        met = None if measured is None else (measured >= limit if higher else measured <= limit)
        self.append(
            {
                "figure": figure,
                "target": target,
                "measured": None if measured is None else measured * scale,
                "unit": unit,
                "met": met,
            }
        )


def check_targets(result: dict[str, Any]) -> list[dict[str, Any]]:
    """The performance targets against the measured figures (None: not measured in this run)."""
    out = _Targets()
    _core_targets(out, result)
    _batch_targets(out, result.get("batch", []))
    _ros_targets(out, (result.get("ros") or {}).get("runs") or [])
    _peer_targets(out, (result.get("peer") or {}).get("ratios_ours_over_peer") or {})
    return list(out)


def _core_targets(out: _Targets, result: dict[str, Any]) -> None:
    """Kinematics, the solves at T = 1 ms and the whole batch step."""
    rows = result.get("methods", [])
    kin = result.get("kinematics") or {}
    for key, label, lim in (
        ("fk", "FK median", 2e-6),
        ("w_b_w_r_gradients", "task evaluation with both gradients median", 30e-6),
    ):
        out.add(label, f"<= {lim * 1e6:g} us", kin[key]["median"] if key in kin else None, lim, 1e6, "us")
    sqp = _find(rows, "sqp", "1 kHz")
    for stat, lim in (("median", 0.1e-3), ("p99", 0.3e-3)):
        measured = sqp["solve_time"][stat] if sqp else None
        out.add(f"SQP solve {stat} at T = 1 ms", f"<= {lim * 1e3:g} ms", measured, lim)
    for method, lim in (("qp", 0.15e-3), ("kc", 0.05e-3)):
        r = _find(rows, method, "1 kHz")
        measured = r["solve_time"]["p99"] if r else None
        out.add(f"{method.upper()} solve p99 at T = 1 ms", f"<= {lim * 1e3:g} ms", measured, lim)
    # the whole batch step: run_experiment's wall time (sim, controller, metrics, set-up) per step
    step = sqp["wall_time"] / max(1, sqp["steps"]) if sqp else None
    out.add("SQP batch step incl. sim at T = 1 ms", "<= 0.3 ms", step, 0.3e-3)


def _batch_targets(out: _Targets, batch: list[dict[str, Any]]) -> None:
    # the target is the thesis' experiment (KC at its T); the 2 ms batch row is for information
    for b in batch:
        if "error" not in b and b["duration"] >= 40.0 - 1e-9 and b["T"] > FAST_T:
            label = f"batch KC 40 s at T = {b['T'] * 1e3:g} ms, median of {b.get('repeats', 1)} runs"
            out.add(label, ">= 200x real time", b["real_time_factor"], 200.0, 1.0, "x", higher=True)


def _ros_targets(out: _Targets, runs: list[dict[str, Any]]) -> None:
    """Missed periods at 500 Hz and 1 kHz; jitter and the recorder's receipt at 1 kHz."""
    ros_targets = {500.0: (0.002, None), 1000.0: (0.005, 0.3)}
    for r in runs:
        rate = min(ros_targets, key=lambda f: abs(f - r.get("rate_hz", 0.0)))
        if abs(r.get("rate_hz", 0.0) - rate) > 1e-9 or r.get("error"):
            continue
        missed, jitter = ros_targets[rate]
        name = f"ROS {r['method']} {rate:g} Hz"
        out.add(f"{name} missed periods", f"<= {missed * 100:g} %", r.get("missed_share"), missed, 100.0, "%")
        if jitter is not None:
            out.add(f"{name} jitter p99", f"<= {jitter:g} ms", r.get("jitter_p99_ms"), jitter, 1.0)
            receipt = (r.get("recorder_receipt_ms") or {}).get("p99")
            out.add(f"{name} recorder receipt p99", f"<= {RECEIPT_P99_MS:g} ms", receipt, RECEIPT_P99_MS, 1.0)


def _peer_targets(out: _Targets, ratios: dict[str, dict[str, dict[str, float]]]) -> None:
    for peer_name, by_method in ratios.items():
        for name, r in by_method.items():
            if not name.endswith("*"):  # the ratios are for the shipped gains at this T: the
                continue  # * rows (tuning auto = rate); unstarred rows keep the thesis' rule
            keys = (("step_time_median", "step time median"), ("rms_error", "RMS tracking error"))
            if not name.startswith("kc"):
                keys += (("constraint_rms_velocity_error", "RMS constraint velocity error"),)
            for key, label in keys:
                out.add(f"{name} / {peer_name} {label}", "<= 1", r.get(key), 1.0, 1.0, "ratio")


def _ms(st: dict | None) -> str:
    if not st:
        return "-"
    return f"{st['median'] * 1e3:7.3f} {st['p99'] * 1e3:7.3f} {st['max'] * 1e3:7.3f}"


def _us(st: dict) -> str:
    return f"{st['median'] * 1e6:8.1f} {st['p99'] * 1e6:8.1f} {st['max'] * 1e6:8.1f}"


def _num(x: float | None, scale: float = 1.0, fmt: str = "{:.4g}") -> str:
    return "-" if x is None else fmt.format(x * scale)


def _peer_lines(peer: dict | None) -> list[str]:
    """Section 3 of the table: the peers' and our runs side by side, and the ratios."""
    if not peer:
        return []
    if not peer.get("available"):
        return ["", f"3. peers: {peer.get('reason')}"]
    setup = peer["setup"]
    names = ", ".join(
        f"{k} {setup[k].get('version')} ({', '.join(setup[k]['solvers'])})" for k in peer["peers"]
    )
    lines = [
        "",
        f"3. peers: {names} vs ours, T = {peer['T'] * 1e3:g} ms, {peer['duration']:g} s each, "
        "interleaved step by step",
        "   run         steps  step med    p99     max [ms]  solve med    p99     max [ms]  "
        "RMS e[mm]  RMS A.qd[mm/s]    W_r  fallbacks",
    ]
    for k, why in (peer.get("unavailable") or {}).items():
        lines.append(f"   {k}: {why}")
    for r in peer["runs"]:
        if "error" in r:
            lines.append(f"   {r['name']:10s} FAILED: {r['error']}")
            continue
        lines.append(
            f"   {r['name']:10s} {r['steps']:6d}  {_ms(r['step_time'])}      {_ms(r['solve_time'])}      "
            f"{_num(r['rms_error'], 1e3, '{:9.5f}')}  "
            f"{_num(r['constraint_rms_velocity_error'], 1e3, '{:14.5f}')}  "
            f"{r['W_r']:6.4f}  {r['fallbacks']}"
        )
    if peer.get("tuned"):
        lines.append(
            "   *: the default at T = {:g} ms ({}; tuning auto); unstarred: tuning.profile=thesis".format(
                peer["T"] * 1e3, "; ".join(sorted({", ".join(v) for v in peer["tuned"].values()}))
            )
        )
    lines.append(
        "   ours/peer             step med   p99   max | solve med   p99   max | RMS e  max e  RMS A.qd    W_r"
    )
    for peer_name, by_method in peer["ratios_ours_over_peer"].items():
        for name, r in by_method.items():
            vals = [r.get(k if sub is None else f"{k}_{sub}") for k, sub in RATIO_KEYS]
            c = ["-" if v is None else f"{v:.3g}" for v in vals]
            lines.append(
                f"   {name + '/' + peer_name:21s} {c[0]:>6s} {c[1]:>5s} {c[2]:>5s} | "
                f"{c[3]:>6s} {c[4]:>5s} {c[5]:>5s} | {c[6]:>5s} {c[7]:>5s} "
                f"{c[8]:>8s} {c[9]:>6s}"
            )
    return lines


def targets_markdown(result: dict[str, Any]) -> str:
    """The issue's targets and the measured figures as the README's Markdown table."""
    m = result["machine"]
    rows = [
        f"Measured {'quick' if result['settings']['quick'] else 'full'} bench on {m['cpu_model']}, "
        f"{m['cores']} cores, load {m.get('load_average_start')} -> {m.get('load_average_end')}.",
        "",
        "| figure | target | measured | met |",
        "|---|---|---|---|",
    ]
    for t in result.get("targets") or []:
        meas = "-" if t["measured"] is None else f"{t['measured']:.4g} {t['unit']}"
        rows.append(
            f"| {t['figure']} | {t['target']} | {meas} | "
            f"{ {True: 'yes', False: '**no**', None: 'n/a'}[t['met']] } |"
        )
    rows += _floor_markdown(((result.get("ros") or {}).get("floor")) or [])
    return "\n".join(rows) + "\n"


def _floor_markdown(floor: list[dict[str, Any]]) -> list[str]:
    """The machine's own floor for the realtime rows (launch.timer_floor): for scale, not a target."""
    if not floor:
        return []
    rows = [
        "",
        "The machine's floor for the realtime rows, in the same run: an empty loop at the "
        "controller's SCHED_FIFO priority that sleeps to each tick (not a target).",
        "",
        "| rate | missed periods | jitter p99 | lateness p99 |",
        "|---|---|---|---|",
    ]
    for fl in floor:
        missed = "-" if fl["missed_share"] is None else f"{fl['missed_share'] * 100:.3g} %"
        jitter = "-" if fl["jitter_p99_ms"] is None else f"{fl['jitter_p99_ms']:.3g} ms"
        late = fl["lateness_ms"]["p99"]
        rows.append(
            f"| {fl['rate_hz']:g} Hz | {missed} | {jitter} | {'-' if late is None else f'{late:.3g} ms'} |"
        )
    return rows


def format_table(result: dict[str, Any]) -> str:
    """The human-readable summary of a bench result."""
    m = result["machine"]
    lines = [
        f"baxter-ctc bench ({'quick' if result['settings']['quick'] else 'full'}) on {m['cpu_model']}, "
        f"{m['cores']} cores, load {m.get('load_average_start')} -> {m.get('load_average_end')}",
        "timings: median p99 max over the stated sample count; other processes share this machine",
    ]
    kin = result.get("kinematics")
    if kin:
        lines += ["", "1. kinematics primitives per call [us]      median      p99      max   samples"]
        for k, st in kin.items():
            lines.append(f"   {KINEMATICS_LABELS.get(k, k):40s} {_us(st)} {st['count']:8d}")
    lines += _method_lines(result.get("methods"), result.get("batch", []))
    lines += _peer_lines(result.get("peer"))
    lines += _ros_lines(result.get("ros"))
    targets = result.get("targets")
    if targets:
        lines += ["", "targets"]
        for t in targets:
            meas = "-" if t["measured"] is None else f"{t['measured']:.4g} {t['unit']}"
            flag = {True: "met", False: "MISSED", None: "n/a"}[t["met"]]
            lines.append(f"   {t['figure']:44s} {t['target']:18s} {meas:>14s}  {flag}")
    lines.append(f"\nbench took {result['elapsed']:.1f} s")
    return "\n".join(lines)


def _method_lines(rows: list[dict[str, Any]] | None, batch: list[dict[str, Any]]) -> list[str]:
    lines: list[str] = []
    if rows:
        lines += [
            "",
            "2. scleronomic experiment, solve time per step [ms] and accuracy",
            "   method T[ms]  steps   median     p99     max   RMS e[mm]  max e[mm]  "
            "RMS A.qd[mm/s]  drift[mm]    W_r     RTF",
            "   (solve: around the method's solve(); RTF: run_experiment's, sim + controller + metrics)",
        ]
        for r in rows:
            if "error" in r:
                lines.append(f"   {r['method']:6s} {r['T'] * 1e3:5g}  FAILED: {r['error']}")
                continue
            lines.append(
                f"   {r['method']:6s} {r['T'] * 1e3:5g} {r['steps']:6d}  {_ms(r['solve_time'])}  "
                f"{_num(r['rms_error'], 1e3, '{:9.5f}')}  {_num(r['max_error'], 1e3, '{:9.5f}')}  "
                f"{_num(r['constraint_rms_velocity_error'], 1e3, '{:14.5f}')}  "
                f"{_num(r['constraint_max_drift'], 1e3, '{:9.5f}')}  {r['W_r']:6.4f}  "
                f"{r['real_time_factor']:6.1f}x"
            )
    for b in batch:
        if "error" in b:
            lines.append(f"   batch kc T = {b['T'] * 1e3:g} ms FAILED: {b['error']}")
            continue
        runs = b.get("real_time_factors") or [b["real_time_factor"]]
        lines.append(
            f"   batch kc T = {b['T'] * 1e3:g} ms over {b['duration']:g} s ({b['steps']} steps): "
            f"{b['real_time_factor']:.1f}x real time, median of {len(runs)} runs "
            f"({min(runs):.1f}-{max(runs):.1f}x; wall {b['wall_time']:.2f} s each, incl. metrics)"
        )
    return lines


def _ros_lines(ros: dict[str, Any] | None) -> list[str]:
    if ros is None:
        return []
    if not ros.get("available"):
        return ["", f"4. ROS controller rates: {ros.get('reason')}"]
    from ..launch import format_realtime

    title = "4. ROS controller in realtime through the three nodes (see the JSON for definitions)"
    return ["", title, *format_realtime(ros)]
