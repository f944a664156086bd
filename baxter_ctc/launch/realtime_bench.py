"""The realtime bench (``baxter-ctc bench``'s realtime rows): realtime runs through the nodes,
per method and rate, and their figures read back from the bags."""

from __future__ import annotations

import os
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..config import load_experiment
from .bag_metrics import bag_run
from .plan import plan_run, realtime_methods
from .processes import STATUS_TOPIC
from .supervisor import run_launch

REALTIME_EXPERIMENT = "scleronomic"


#: 1 kHz is Baxter's own joint-controller rate (issue 12's realtime targets are at 500 Hz and 1 kHz)
REALTIME_RATES_HZ = (100.0, 500.0, 1000.0)
REALTIME_DURATION_S = {True: 3.0, False: 10.0}  # quick, full
#: the rates whose realtime rows have targets get the machine's floor (an empty timer loop)
FLOOR_MIN_RATE_HZ = 500.0
REALTIME_DEFINITIONS = {
    "achieved_hz": "commands per second on the controller's command topic: (n - 1) / (last - first) "
    "of the recorder's receipt (log) times, wall clock (bag_run's command_rate_hz); "
    "n includes stale zeros and the 3 zero commands held after the trajectory",
    "jitter_p99_ms": "p99 over consecutive commands of |period - T|, periods from the command "
    "messages' publish times (DDS source timestamp, the controller's wall clock)",
    "period_ms": "median, p99 and max of those publish-time periods",
    "missed_share": "(lost timer periods + stale zero commands) / timer periods; timer periods = "
    "round((last - first command publish time) / T) + 1, lost = timer periods - "
    "commands (an rcl timer skips the ticks it is late for; one command per callback), "
    "exact to +-1 period; stale: the controller's own count (its last ~/status)",
    "latency_median_ms": "median over control steps of (publish time of the step's command echo "
    "/controller/command, sent right after the command - publish time of the "
    "joint state it used), matched by stamp (bag_run state_publish_to_command_"
    "publish_ms): state age at the timer tick + solve + publish; a state used by "
    "two steps counts once, the first step (it waited for the start call) not",
    "latency_p99_ms": "p99 of the same",
    "rms_error_mm": "sqrt(mean |p_d - p_e|^2) over the control instants k T, from the bag "
    "(bag_run's metrics rms_error, the batch runner's metric)",
    "late_periods": "publish-time periods longer than 1.5 T",
    "steps, stale, fallbacks": "the controller's own counters (its last ~/status)",
    "load_average": "os.getloadavg() (1, 5, 15 min) just before the run",
    "recorder_receipt_ms": "median, p99, max over every message in the bag of (the recorder's "
    "receipt (log) time - its publish time), both wall clock; the log time is DDS's reception "
    "time since 2026-12-24 (before: when the executor took the message)",
    "recorder_lost, recorder_dropped": "messages the recorder never received (DDS's message-lost "
    "event) or dropped from its full queue, all topics (metadata.yaml custom_data)",
    "floor": "per rate with targets, an empty loop in the bench's process (launch.timer_floor): one "
    "thread at the controller's SCHED_FIFO priority sleeps to each tick and does nothing, skipping "
    "the ticks it wakes too late for as an rcl timer does; missed_share and jitter_p99_ms as above "
    "from its wake-up times, lateness_ms past each deadline. Run before the nodes, same duration",
}


def _publish_times(mcap_path: Path, topic: str) -> np.ndarray:
    """Sorted publish times (ns; the DDS source timestamps the recorder stored) of one topic."""
    from mcap.reader import make_reader

    with open(mcap_path, "rb") as fh:
        reader = make_reader(fh)
        times = [m.publish_time for _s, _c, m in reader.iter_messages(topics=[topic])]
    return np.sort(np.asarray(times, dtype=np.int64))


def recorder_receipt_ms(mcap_path: Path) -> dict[str, float] | None:
    """Median, p99 and max over every recorded message of (log time - publish time), ms: how
    long each took to reach the recorder (a realtime bag, whose log times are the system clock;
    None without messages)."""
    from mcap.reader import make_reader

    with open(mcap_path, "rb") as fh:
        d = [m.log_time - m.publish_time for _s, _c, m in make_reader(fh).iter_messages()]
    if not d:
        return None
    ms = np.asarray(d, dtype=np.int64) * 1e-6
    return {
        "median": float(np.median(ms)),
        "p99": float(np.percentile(ms, 99)),
        "max": float(ms.max()),
        "n": len(d),
    }


def _controller_status(mcap_path: Path) -> dict[str, str]:
    """The key/values of the controller's last ``~/status`` in a bag (empty if none)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from ..nodes.diagnostics import status_values

    last: dict[str, str] = {}
    with open(mcap_path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for *_rest, decoded in reader.iter_decoded_messages(topics=[STATUS_TOPIC], log_time_order=True):
            for st in decoded.status:
                if st.name.startswith("baxter_ctc") and st.name.endswith("controller: tracking"):
                    last = status_values(st)
    return last


def period_figures(publish_ns: np.ndarray, T: float, stale: int = 0) -> dict[str, Any]:
    """Jitter and missed periods of a fixed-rate publisher from its publish times (ns)."""
    t = np.sort(np.asarray(publish_ns, dtype=np.int64))
    if t.size < 2:
        return {
            "periods": None,
            "missed_periods": None,
            "missed_share": None,
            "jitter_p99_ms": None,
            "period_ms": None,
        }
    dt = np.diff(t) * 1e-9
    dev = np.abs(dt - T)
    # An rcl timer skips the ticks it is late for and each callback publishes one command, so
    # the periods from the first command to the last, less the commands, were lost. Exact up to
    # one period: the first and last commands' delays after their ticks are not known.
    periods = int(round((t[-1] - t[0]) * 1e-9 / T)) + 1
    missed = min(periods, max(0, periods - int(t.size)) + int(stale))
    return {
        "periods": periods,
        "missed_periods": missed,
        "missed_share": missed / periods,
        "jitter_p99_ms": float(np.percentile(dev, 99) * 1e3),
        "jitter_max_ms": float(dev.max() * 1e3),
        "period_ms": {
            "median": float(np.median(dt) * 1e3),
            "p99": float(np.percentile(dt, 99) * 1e3),
            "max": float(dt.max() * 1e3),
        },
        "late_periods": int(np.count_nonzero(dt > 1.5 * T)),
    }


def realtime_figures(bag_dir: str | Path, T: float) -> dict[str, Any]:
    """The realtime bench's figures of one realtime run's bag (see REALTIME_DEFINITIONS)."""
    from ..bag import bag_mcap_paths

    m = bag_run(bag_dir).metrics
    b = m["bag"]
    mcap_path = bag_mcap_paths(bag_dir)[0]
    status = _controller_status(mcap_path)
    stale = int(status.get("stale", 0) or 0)
    pub = _publish_times(mcap_path, b["command_topic"])
    per = period_figures(pub, T, stale)
    lat = b.get("state_publish_to_command_publish_ms") or {}
    receipt = b.get("state_publish_to_command_receipt_ms") or {}
    solve = m.get("solve_time") or {}
    counts = _recorder_counts(bag_dir)

    def ms(x: Any) -> float | None:
        return None if x is None else float(x) * 1e3

    return {
        "achieved_hz": b.get("command_rate_hz"),
        "jitter_p99_ms": per["jitter_p99_ms"],
        "missed_share": per["missed_share"],
        "latency_median_ms": lat.get("median"),
        "latency_p99_ms": lat.get("p99"),
        "rms_error_mm": ms(m.get("rms_error")),
        "commands": b.get("commands"),
        "steps": _int_or(status.get("steps"), b.get("steps")),
        "stale": stale,
        "periods": per["periods"],
        "missed_periods": per["missed_periods"],
        "late_periods": per.get("late_periods"),
        "jitter_max_ms": per.get("jitter_max_ms"),
        "period_ms": per["period_ms"],
        "receipt_period_ms": b.get("command_period_ms"),
        "latency_max_ms": lat.get("max"),
        "latency_samples": lat.get("n"),
        "latency_to_receipt_median_ms": receipt.get("median"),
        "latency_to_receipt_p99_ms": receipt.get("p99"),
        "recorder_receipt_ms": (
            recorder_receipt_ms(mcap_path) if b.get("log_time_clock") == "system_time" else None
        ),
        "solve_median_ms": ms(solve.get("median")),
        "solve_p99_ms": ms(solve.get("p99")),
        "max_error_mm": ms(m.get("max_error")),
        "fallbacks": _int_or(status.get("fallbacks"), None),
        "log_time_clock": b.get("log_time_clock"),
        "trigger": b.get("trigger"),
        "recorder_lost": counts["lost"],
        "recorder_dropped": counts["dropped"],
    }


def _recorder_counts(bag_dir: str | Path) -> dict[str, int | None]:
    """Messages the recorder lost in DDS and dropped from its queue: metadata.yaml's custom_data
    ``baxter_ctc.recorder.<lost|dropped>`` (topic=count,...), 0 when none, None without metadata."""
    from ..bag import read_metadata

    try:
        info = read_metadata(bag_dir)
    except (OSError, ValueError):
        info = None
    if info is None:
        return {"lost": None, "dropped": None}
    custom = info.get("custom_data") or {}

    def total(key: str) -> int:
        text = custom.get(f"baxter_ctc.recorder.{key}") or ""
        return sum(int(item.rpartition("=")[2]) for item in text.split(",") if item)

    return {"lost": total("lost"), "dropped": total("dropped")}


def _int_or(text: str | None, default: Any) -> Any:
    try:
        return int(text) if text is not None else default
    except ValueError:
        return default


def _loadavg() -> list[float] | None:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


def bench_realtime(
    quick: bool,
    *,
    methods: Sequence[str] | None = None,
    rates: Sequence[float] = REALTIME_RATES_HZ,
    duration: float | None = None,
    env: Mapping[str, str] | None = None,
    keep_dir: str | Path | None = None,
) -> dict[str, Any]:
    """Realtime runs of the scleronomic experiment through the three nodes, per method and rate.

    Each run is ``plan_run(..., mode='realtime', rate=R)`` + ``run_launch`` into a temporary bag
    (kept under ``keep_dir`` if given), read back by :func:`realtime_figures`. A failed run is a
    row with ``error``; prints nothing. Duration: 3 s per run quick, 10 s full.
    """
    import contextlib
    import tempfile

    D = float(duration if duration is not None else REALTIME_DURATION_S[bool(quick)])
    methods = realtime_methods() if methods is None else methods
    cfg = load_experiment(REALTIME_EXPERIMENT)
    out: dict[str, Any] = {
        "experiment": REALTIME_EXPERIMENT,
        "mode": "realtime",
        "duration": D,
        "methods": list(methods),
        "rates_hz": [float(r) for r in rates],
        "definitions": dict(REALTIME_DEFINITIONS),
        "load_average_start": _loadavg(),
    }
    runs: list[dict[str, Any]] = []
    t_start = time.perf_counter()
    where = (
        contextlib.nullcontext(str(Path(keep_dir).expanduser().resolve()))
        if keep_dir is not None
        else tempfile.TemporaryDirectory(prefix="baxter_ctc_rt_")
    )
    from .timer_floor import timer_floor

    # the machine's own ceiling for these rows, in the same minutes (see timer_floor)
    out["floor"] = [timer_floor(float(r), D) for r in rates if float(r) >= FLOOR_MIN_RATE_HZ]
    with where as tmp:
        Path(tmp).mkdir(parents=True, exist_ok=True)
        for method in methods:
            for rate in rates:
                runs.append(_realtime_row(cfg, method, float(rate), D, Path(tmp), env))
    out["runs"] = runs
    out["load_average_end"] = _loadavg()
    out["elapsed"] = time.perf_counter() - t_start
    return out


def _realtime_row(
    cfg: Any, method: str, rate: float, duration: float, tmp: Path, env: Mapping[str, str] | None
) -> dict[str, Any]:
    """One realtime run and its figures; a failure is the row's ``error``, never an exception."""
    row: dict[str, Any] = {
        "method": method,
        "rate_hz": rate,
        "T": 1.0 / rate,
        "label": f"{rate:g} Hz",
        "load_average": _loadavg(),
    }
    try:
        plan = plan_run(
            cfg, method, tmp / f"{method}_{rate:g}hz", mode="realtime", duration=duration, rate=rate
        )
        res = run_launch(plan, env=env, timeout=duration + 30.0, log=lambda _msg: None)
        row["wall_time"] = res.wall_time
        row["domain_id"] = res.domain_id
        if res.failures == ["interrupted"]:
            raise KeyboardInterrupt
        if not res.ok:
            row["error"] = "; ".join(res.failures)
        else:
            row.update(realtime_figures(plan.bag_dir, plan.T))
    except KeyboardInterrupt:
        raise
    except Exception as exc:  # noqa: BLE001 - one failed run must not lose the others
        row["error"] = f"{type(exc).__name__}: {exc}"
    return row


def format_realtime(out: Mapping[str, Any]) -> list[str]:
    """Table lines of a :func:`bench_realtime` result (for the bench's printout)."""

    def f(x: Any, fmt: str) -> str:
        return "-" if x is None else fmt.format(x)

    lines = [
        f"   {out.get('experiment')}, realtime, {out.get('duration'):g} s per run; load "
        f"{out.get('load_average_start')} -> {out.get('load_average_end')}",
        "   method  rate  achieved[Hz]  jitter p99[ms]  missed  latency med  p99[ms]  RMS e[mm]  load1"
        "  recorder receipt p99[ms]",
    ]
    for r in out.get("runs", []):
        head = f"   {r['method']:6s} {r['rate_hz']:5g}"
        if "error" in r:
            lines.append(f"{head}  FAILED: {r['error']}")
            continue
        load = (r.get("load_average") or [None])[0]
        lines.append(
            f"{head}  {f(r['achieved_hz'], '{:12.2f}')}  {f(r['jitter_p99_ms'], '{:14.3f}')}  "
            f"{f(r['missed_share'], '{:6.2%}')}  {f(r['latency_median_ms'], '{:11.3f}')}  "
            f"{f(r['latency_p99_ms'], '{:7.3f}')}  {f(r['rms_error_mm'], '{:9.4f}')}  "
            f"{f(load, '{:5.2f}')}  {f((r.get('recorder_receipt_ms') or {}).get('p99'), '{:24.3f}')}"
        )
    for fl in out.get("floor") or []:
        lines.append(
            f"   floor  {fl['rate_hz']:5g}  (an empty SCHED_FIFO {fl['priority']} timer loop)  jitter p99 "
            f"{f(fl['jitter_p99_ms'], '{:.3f}')} ms, missed {f(fl['missed_share'], '{:.2%}')}, late p99 "
            f"{f(fl['lateness_ms']['p99'], '{:.3f}')} ms"
        )
    return lines
