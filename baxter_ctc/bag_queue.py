"""A bag written off the receiving thread: bounded queue, counted drops, a clean stop on a full disk.

The recorder's executor thread must only stamp a message and hand it on: writing, chunking and
flushing in that thread delayed receipt by up to 79 ms (p99, at 500 Hz). :class:`QueuedBagWriter`
owns a :class:`~baxter_ctc.bag.BagWriter` and one writer thread; every call on the BagWriter
(topics, messages, flushes, close) runs there, in the order it was queued, so the BagWriter needs
no lock. The queue holds at most ``capacity`` messages: beyond that a message is dropped and
counted per topic (``dropped``), never lost silently; topic registrations are never dropped.

A full disk (ENOSPC, EDQUOT) stops the writing, not the process: the writer thread gives back
the space it reserved at the start, cuts the MCAP file after its last complete record and writes
metadata.yaml for exactly what the file holds (:func:`~baxter_ctc.bag.reindex_bag`). The owner
reads ``failure`` and reports it in one line; :func:`~baxter_ctc.bag.recover_bag` with
``out_dir`` on another disk then makes a finished copy.

No ROS import here.
"""

from __future__ import annotations

import errno
import os
import queue
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from . import bag

DEFAULT_CAPACITY = 50_000  # messages; about 8 s of the 1 kHz run's six topics
#: Kept free on the bag's disk from the start, for metadata.yaml after a disk-full stop
#: (a few kB per topic; the file holds its own copy of the QoS profiles).
RESERVE_BYTES = 256 * 1024
RESERVE_FILE = ".baxter_ctc_reserve"
DISK_FULL_ERRNOS = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)
_STOP = object()


@dataclass
class WriteFailure:
    """Why the writer thread stopped early, and what the bag holds."""

    path: Path
    bytes_written: int
    messages_kept: int
    error: str
    disk_full: bool
    metadata_written: bool

    def one_line(self) -> str:
        what = "disk full" if self.disk_full else "write failed"
        meta = "metadata.yaml written for it" if self.metadata_written else "metadata.yaml NOT written"
        return (
            f"{what} writing {self.path}: {self.bytes_written} bytes written "
            f"({self.messages_kept} complete messages, {meta}); {self.error}; "
            f"recover a finished copy elsewhere with "
            f"baxter_ctc.bag.recover_bag({str(self.path.parent)!r}, out_dir=...)"
        )


def _reserve(bag_dir: Path, size: int) -> Path | None:
    path = bag_dir / RESERVE_FILE
    try:
        with open(path, "wb") as stream:
            stream.write(b"\0" * size)
            stream.flush()
            os.fsync(stream.fileno())
    except OSError:
        try:
            path.unlink()
        except OSError:
            pass
        return None
    return path


class QueuedBagWriter:
    """:class:`~baxter_ctc.bag.BagWriter` behind a bounded queue and a writer thread.

    ``add_topic`` and ``write`` return at once (producer side: one thread, the executor's);
    ``close`` waits until everything queued is written. Counters are written by one thread each,
    so reading them from the other is safe.
    """

    def __init__(
        self,
        writer: bag.BagWriter,
        capacity: int = DEFAULT_CAPACITY,
        reserve_bytes: int = RESERVE_BYTES,
        start: bool = True,
    ) -> None:
        if capacity < 1:
            raise ValueError(f"queue capacity must be >= 1, got {capacity}")
        self.writer = writer
        self.capacity = int(capacity)
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._queued = 0  # producer only
        self._written = 0  # writer thread only
        self.dropped: dict[str, int] = {}
        #: messages the middleware reports it never delivered, per topic (note_lost)
        self.lost: dict[str, int] = {}
        self.failure: WriteFailure | None = None
        self._reserve = _reserve(writer.path, reserve_bytes) if reserve_bytes > 0 else None
        self.metadata: dict[str, Any] | None = None
        self._thread = threading.Thread(target=self._run, name="bag_writer", daemon=True)
        if start:
            self._thread.start()

    def start(self) -> None:
        """Start the writer thread (for a queue made with ``start=False``)."""
        self._thread.start()

    # -- producer side ------------------------------------------------------------------------
    def add_topic(
        self, topic: str, type_name: str, profiles: Sequence[Mapping[str, Any]], type_hash: str
    ) -> None:
        """Queue a topic; the definition is looked up here, so a missing one raises here."""
        definition = bag.message_definition(type_name)
        self._queue.put(("topic", topic, type_name, list(profiles), type_hash, definition))

    def write(self, topic: str, data: bytes, log_time: int, publish_time: int, sequence: int) -> bool:
        """Queue one message; False (and counted in ``dropped``) when the queue is full or failed."""
        if self.failure is not None or self._queued - self._written >= self.capacity:
            self.dropped[topic] = self.dropped.get(topic, 0) + 1
            return False
        self._queued += 1
        self._queue.put((topic, data, log_time, publish_time, sequence))
        return True

    @property
    def pending(self) -> int:
        return self._queued - self._written

    @property
    def dropped_total(self) -> int:
        return sum(self.dropped.values())

    def note_lost(self, topic: str, count: int) -> None:
        """Count ``count`` messages of ``topic`` that never reached the recorder: DDS gave up on
        them (a reader that fell further behind than its publisher's history). They are not in
        the bag, so the bag says how many (``baxter_ctc.recorder.lost``)."""
        if count > 0:
            self.lost[topic] = self.lost.get(topic, 0) + int(count)

    @property
    def lost_total(self) -> int:
        return sum(self.lost.values())

    # -- writer thread ------------------------------------------------------------------------
    def _run(self) -> None:
        w = self.writer
        timeout = max(0.01, w._flush_interval_s / 2)
        while True:
            try:
                item = self._queue.get(timeout=timeout)
            except queue.Empty:
                item = None
            if item is _STOP:
                return
            if self.failure is not None:
                if item is not None and item[0] != "topic":
                    self._written += 1
                continue
            try:
                if item is None:
                    w.flush_if_due()
                elif item[0] == "topic":
                    _, topic, type_name, profiles, type_hash, definition = item
                    w.add_topic(topic, type_name, profiles, type_hash=type_hash, definition=definition)
                else:
                    self._written += 1
                    w.write(*item)
            except OSError as exc:
                self._fail(exc)

    def _fail(self, exc: OSError) -> None:
        """Stop writing; free the reserve; cut the file to whole records; metadata.yaml for them."""
        w = self.writer
        w._closed = True
        try:
            w._stream.close()  # its flush fails again, but the file is closed and the rest dropped
        except OSError:
            pass
        self._release_reserve()
        kept, size, wrote_metadata = 0, 0, False
        try:
            scan_counts = bag.count_messages(w.mcap_path)
            kept = sum(scan_counts.values())
            size = bag.truncate_to_complete_records(w.mcap_path)
            w.custom_data["baxter_ctc.recorder.stopped"] = f"{type(exc).__name__}: {exc.strerror or exc}"
            self.metadata = bag.reindex_bag(w.path, custom_data=w.custom_data)
            wrote_metadata = True
        except (OSError, ValueError) as second:
            exc = second if not isinstance(second, OSError) else exc
        self.failure = WriteFailure(
            w.mcap_path,
            size,
            kept,
            exc.strerror or str(exc),
            getattr(exc, "errno", None) in DISK_FULL_ERRNOS,
            wrote_metadata,
        )

    def _release_reserve(self) -> None:
        if self._reserve is not None:
            try:
                self._reserve.unlink()
            except OSError:
                pass
            self._reserve = None

    # -- finishing ----------------------------------------------------------------------------
    def close(self) -> dict[str, Any]:
        """Write what is queued, then finish the bag (or keep the disk-full metadata)."""
        if not self._thread.is_alive() and self._thread.ident is None:
            self._thread.start()  # never started: still write what was queued
        if self._thread.is_alive():
            self._queue.put(_STOP)
            self._thread.join()
        self._release_reserve()
        if self.failure is not None:
            assert self.metadata is not None or not self.failure.metadata_written
            return self.metadata or {}
        for key, counts in (("dropped", self.dropped), ("lost", self.lost)):
            if counts:
                self.writer.custom_data[f"baxter_ctc.recorder.{key}"] = ",".join(
                    f"{t}={n}" for t, n in sorted(counts.items())
                )
        try:
            self.metadata = self.writer.close()
        except OSError as exc:
            self._fail(exc)
            return self.metadata or {}
        return self.metadata
