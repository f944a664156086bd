"""The queued bag writer: order and counts kept, drops counted, a full disk handled.

Real files throughout; the full disk is a real tmpfs mount (skipped, with the reason, where this
process may not mount one).
"""

from __future__ import annotations

import contextlib
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from baxter_ctc import bag
from baxter_ctc.bag_queue import RESERVE_FILE, QueuedBagWriter

TYPE = "std_msgs/msg/String"


def _cdr_string(text: str) -> bytes:
    """CDR (little endian) of std_msgs/String: header, uint32 length with the NUL, bytes."""
    raw = text.encode() + b"\0"
    return b"\x00\x01\x00\x00" + len(raw).to_bytes(4, "little") + raw


@contextlib.contextmanager
def small_filesystem(where: Path, size_kib: int) -> Iterator[Path]:
    where.mkdir(parents=True, exist_ok=True)
    result = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size_kib}k", "tmpfs", str(where)],
        capture_output=True,
        text=True,
        stdin=subprocess.DEVNULL,
    )
    if result.returncode != 0:
        pytest.skip(
            f"cannot mount a {size_kib} KiB tmpfs here (needs CAP_SYS_ADMIN): "
            f"{(result.stderr or result.stdout).strip()}"
        )
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], capture_output=True, stdin=subprocess.DEVNULL)


def test_queue_keeps_order_and_counts(tmp_path: Path) -> None:
    writer = bag.BagWriter(tmp_path / "b")
    q = QueuedBagWriter(writer)
    q.add_topic("/a", TYPE, [], "")
    q.add_topic("/b", TYPE, [], "")
    for i in range(3000):
        assert q.write("/a" if i % 3 else "/b", _cdr_string(f"m{i}"), 1000 + i, 1000 + i, i)
    metadata = q.close()
    contents = bag.read_bag(tmp_path / "b")
    assert q.dropped == {}
    assert contents.message_counts() == {"/a": 2000, "/b": 1000}
    assert contents.metadata_counts() == {"/a": 2000, "/b": 1000}
    assert metadata["message_count"] == 3000
    a = [m.data for _t, m in contents.messages["/a"]]
    assert a == [f"m{i}" for i in range(3000) if i % 3]
    assert not (tmp_path / "b" / RESERVE_FILE).exists()


def test_a_full_queue_drops_and_counts_them(tmp_path: Path) -> None:
    writer = bag.BagWriter(tmp_path / "b")
    q = QueuedBagWriter(writer, capacity=5, start=False)  # the writer thread is not running yet
    q.add_topic("/a", TYPE, [], "")
    accepted = [q.write("/a", _cdr_string(str(i)), 10 + i, 10 + i, i) for i in range(12)]
    assert accepted == [True] * 5 + [False] * 7
    assert q.dropped == {"/a": 7} and q.dropped_total == 7
    metadata = q.close()
    assert bag.count_messages(writer.mcap_path) == {"/a": 5}
    assert metadata["custom_data"]["baxter_ctc.recorder.dropped"] == "/a=7"


def test_messages_lost_before_the_recorder_are_counted_per_topic(tmp_path: Path) -> None:
    writer = bag.BagWriter(tmp_path / "b")
    q = QueuedBagWriter(writer, capacity=100)
    q.add_topic("/a", TYPE, [], "")
    q.write("/a", _cdr_string("x"), 10, 10, 0)
    for topic, count in (("/b", 3), ("/a", 2), ("/b", 0), ("/a", 5)):
        q.note_lost(topic, count)
    assert q.lost == {"/a": 7, "/b": 3} and q.lost_total == 10
    metadata = q.close()
    assert metadata["custom_data"]["baxter_ctc.recorder.lost"] == "/a=7,/b=3"
    assert "baxter_ctc.recorder.dropped" not in metadata["custom_data"]
    assert bag.read_bag(tmp_path / "b").metadata["custom_data"]["baxter_ctc.recorder.lost"] == "/a=7,/b=3"


def test_disk_full_keeps_whole_records_and_writes_metadata(tmp_path: Path) -> None:
    with small_filesystem(tmp_path / "small", 768) as disk:
        writer = bag.BagWriter(disk / "b", flush_interval_s=0.01)
        q = QueuedBagWriter(writer)
        q.add_topic("/big", TYPE, [], "")
        payload = "x" * 4000
        i = 0
        while q.failure is None and i < 100_000:
            q.write("/big", _cdr_string(f"{i}:{payload}"), 1000 + i, 1000 + i, i)
            i += 1
            while q.pending > 50 and q.failure is None:
                time.sleep(0.001)  # let the writer catch up: no drops in this test
        metadata = q.close()
        failure = q.failure
        assert failure is not None, "the disk never filled up"
        assert failure.disk_full and failure.metadata_written
        line = failure.one_line()
        assert "\n" not in line and str(writer.mcap_path) in line
        assert f"{failure.bytes_written} bytes written" in line
        assert writer.mcap_path.stat().st_size == failure.bytes_written
        in_file = bag.count_messages(writer.mcap_path)
        assert in_file["/big"] == failure.messages_kept > 0
        on_disk = bag.read_metadata(disk / "b")
        assert on_disk is not None and on_disk == metadata
        assert {
            t["topic_metadata"]["name"]: t["message_count"] for t in on_disk["topics_with_message_count"]
        } == in_file
        assert not (disk / "b" / RESERVE_FILE).exists()
        # repair on another disk: a finished bag with the same messages
        recovered = bag.recover_bag(disk / "b", out_dir=tmp_path / "recovered")
        contents = bag.read_bag(tmp_path / "recovered")
        assert contents.complete and contents.message_counts() == in_file
        assert recovered["message_count"] == in_file["/big"]
        assert [m.data.split(":")[0] for _t, m in contents.messages["/big"]] == [
            str(k) for k in range(in_file["/big"])
        ]


def test_recover_into_refuses_a_non_empty_or_same_directory(tmp_path: Path) -> None:
    with bag.BagWriter(tmp_path / "b") as writer:
        writer.add_topic("/a", TYPE)
        writer.write("/a", _cdr_string("x"), 1)
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "f").write_text("x")
    with pytest.raises(FileExistsError, match="not empty"):
        bag.recover_bag(tmp_path / "b", out_dir=tmp_path / "full")
    with pytest.raises(FileExistsError):
        bag.recover_bag(tmp_path / "b", out_dir=tmp_path / "b")
