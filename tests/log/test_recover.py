"""Recovering trial logs cut short: a real simulated trial's log cut at many offsets (its
records rewritten with uncompressed chunks, and as the trial wrote it, zstd), an image-free zstd
log cut inside a chunk, a zero-filled tail, a complete log, and bad inputs.

What recovery must keep is computed independently of it: the complete file's messages whose
records end before the cut, found by walking the complete file's chunks from its chunk indexes
(uncompressed), or the messages of the chunks before the cut and a prefix of the cut one's (zstd).
"""

from __future__ import annotations

import io
import json
import struct
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Chunk, DataEnd, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

from nao_lab.cli import main
from nao_lab.log import schemas
from nao_lab.log.reader import is_truncated, read_log
from nao_lab.log.recorder import Recorder
from nao_lab.log.recover import RECOVER_METADATA_NAME, recover_log

MESSAGE_OPCODE = 0x05


def _uncompressed_copy(source: Path, destination: Path) -> Path:
    """``source``'s records in their order and chunks, with mcap's own reader and writer, the
    chunks uncompressed: where each message ends in the file is then known."""
    with open(source, "rb") as stream, open(destination, "wb") as output:
        writer = Writer(output, chunk_size=1 << 30, compression=CompressionType.NONE)
        writer.start(profile="", library="nao_lab")
        schemas_, channels = {}, {}

        def add(record) -> None:
            if isinstance(record, Schema):
                schemas_[record.id] = writer.register_schema(record.name, record.encoding, record.data)
            elif isinstance(record, Channel):
                channels[record.id] = writer.register_channel(record.topic, record.message_encoding, schemas_[record.schema_id], record.metadata)
            elif isinstance(record, Message):
                writer.add_message(channels[record.channel_id], record.log_time, record.data, record.publish_time, record.sequence)

        for record in StreamReader(stream, emit_chunks=True).records:
            if isinstance(record, DataEnd):
                break  # the summary the writer writes again
            if isinstance(record, Chunk):
                for inner in breakup_chunk(record, validate_crc=True):
                    add(inner)
                writer.flush()  # the chunk ends where the trial's did
            elif isinstance(record, Metadata):
                writer.add_metadata(record.name, record.metadata)
            elif isinstance(record, Attachment):
                writer.add_attachment(record.create_time, record.log_time, record.name, record.media_type, record.data)
            else:
                add(record)
        writer.finish()
    return destination


@pytest.fixture(scope="module")
def trial_log(trial_log_path: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The shared 2 s trial's log with its chunks uncompressed (read only: the tests cut and
    damage copies of it)."""
    with open(trial_log_path, "rb") as stream:
        assert {index.compression for index in make_reader(stream).get_summary().chunk_indexes} == {"zstd"}  # as a trial writes it
    return _uncompressed_copy(trial_log_path, tmp_path_factory.mktemp("uncompressed") / "trial.mcap")


def _messages_with_end_offsets(path: Path) -> list[tuple[int, str, int, int, int, bytes]]:
    """(end offset in the file, topic, log time, publish time, sequence, data) of every message,
    in file order, from the complete file's chunk indexes (its chunks must be uncompressed)."""
    data = path.read_bytes()
    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
    topics = {channel.id: channel.topic for channel in summary.channels.values()}
    rows = []
    for index in sorted(summary.chunk_indexes, key=lambda index: index.chunk_start_offset):
        assert index.compression == ""
        (name_length,) = struct.unpack_from("<I", data, index.chunk_start_offset + 9 + 28)
        start = index.chunk_start_offset + 9 + 28 + 4 + name_length + 8
        position, end = start, start + index.uncompressed_size
        while position < end:
            opcode = data[position]
            (length,) = struct.unpack_from("<Q", data, position + 1)
            record_end = position + 9 + length
            if opcode == MESSAGE_OPCODE:
                channel_id, sequence, log_time, publish_time = struct.unpack_from("<HIQQ", data, position + 9)
                rows.append((record_end, topics[channel_id], log_time, publish_time, sequence, data[position + 31 : record_end]))
            position = record_end
    return rows


def _recovered(path: Path) -> list[tuple[str, int, int, int, bytes]]:
    """(topic, log time, publish time, sequence, data) of every message, in file order, read by
    mcap's seeking reader (which needs the summary and indexes)."""
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        return [
            (channel.topic, message.log_time, message.publish_time, message.sequence, bytes(message.data))
            for _, channel, message in reader.iter_messages(log_time_order=False)
        ]


def _cut_offsets(path: Path) -> dict[str, int]:
    """Where to cut the log: by its layout, which varies from run to run (chunks close on time)."""
    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
    chunks = sorted(summary.chunk_indexes, key=lambda index: index.chunk_start_offset)
    first, largest = chunks[0], max(chunks, key=lambda index: index.chunk_length)
    ends = [row[0] for row in _messages_with_end_offsets(path)]
    in_largest = [end for end in ends if largest.chunk_start_offset < end <= largest.chunk_start_offset + largest.chunk_length]
    size = path.stat().st_size
    return {
        "in the metadata records": summary.metadata_indexes[2].offset + 10,
        "in an attachment": summary.attachment_indexes[0].offset + 40,
        "in the first chunk's header": first.chunk_start_offset + 20,
        "in the first chunk's schemas": first.chunk_start_offset + 2_000,
        "just after the third message": ends[2] + 5,
        "in the middle of the largest chunk": in_largest[len(in_largest) // 2] + 7,
        "just before the first chunk's end": first.chunk_start_offset + first.chunk_length - 1,
        "on a record boundary": chunks[1].chunk_start_offset,
        "in a record's 9-byte header": chunks[1].chunk_start_offset + 4,
        "in the middle of the file": size // 2,
        "in the last chunk": chunks[-1].chunk_start_offset + chunks[-1].chunk_length * 3 // 4,
        "just before the data end": chunks[-1].chunk_start_offset + chunks[-1].chunk_length + 10,
        "in the summary": size - 500,
        "one byte short": size - 1,
    }


def test_every_complete_message_of_a_cut_log_is_recovered(trial_log: Path, tmp_path: Path) -> None:
    data = trial_log.read_bytes()
    every = _messages_with_end_offsets(trial_log)
    complete = read_log(trial_log)
    with open(trial_log, "rb") as stream:
        summary = make_reader(stream).get_summary()
    counts = {}
    for where, offset in _cut_offsets(trial_log).items():
        cut = tmp_path / f"cut_{offset}.mcap"
        cut.write_bytes(data[:offset])
        fixed = tmp_path / f"fixed_{offset}.mcap"
        report = recover_log(cut, fixed)
        expected = [row[1:] for row in every if row[0] <= offset]
        recovered = _recovered(fixed)
        assert recovered == expected, f"cut {where} (byte {offset})"
        assert report.truncated and is_truncated(cut), where
        assert report.message_count == len(expected)
        assert report.kept_bytes + report.dropped_bytes == offset
        # the reader of a cut log reads what recovery keeps, the cut chunk's messages too
        assert [(m.topic, m.stamp_ns) for m in read_log(cut).messages] == [row[:2] for row in expected], where
        with open(fixed, "rb") as stream:
            fixed_summary = make_reader(stream).get_summary()
        assert fixed_summary.statistics.message_count == len(expected)
        if expected:  # schemas and channels travel with the first chunk
            assert fixed_summary.schemas == summary.schemas
            assert fixed_summary.channels == summary.channels
        log = read_log(fixed)
        assert not log.truncated
        kept_metadata = [name for name in complete.metadata if name in log.metadata]
        assert all(log.metadata[name] == complete.metadata[name] for name in kept_metadata)
        assert RECOVER_METADATA_NAME in log.metadata
        assert [(a.name, a.data) for a in log.attachments] == [(a.name, a.data) for a in complete.attachments[: len(log.attachments)]]
        counts[where] = (len(expected), len(log.metadata) - 1, len(log.attachments))
        if where == "in the middle of the largest chunk":
            assert report.cut.kind == "chunk" and report.cut.messages_salvaged > 0
    assert counts["in the metadata records"] == (0, 2, 0)
    assert counts["in an attachment"] == (0, len(complete.metadata) - 1, 0)  # all but the stats at the end
    assert counts["in the first chunk's header"][0] == counts["in the first chunk's schemas"][0] == 0
    assert counts["just after the third message"][0] == 3
    assert counts["just before the data end"][0] == counts["in the summary"][0] == len(complete.messages)
    assert counts["in the summary"][1:] == (len(complete.metadata), len(complete.attachments))


def test_the_report_says_where_the_cut_was(trial_log: Path, tmp_path: Path) -> None:
    offsets = _cut_offsets(trial_log)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(trial_log.read_bytes()[: offsets["in the middle of the largest chunk"]])
    report = recover_log(cut, tmp_path / "fixed.mcap")
    assert report.cut is not None and report.cut.kind == "chunk" and report.cut.compression == ""
    assert 0 < report.cut.messages_salvaged <= report.message_count
    assert not report.data_section_complete and report.problems == []
    assert sum(report.messages_per_topic.values()) == report.message_count
    assert report.attachments == ["config.yaml", "gait.yaml", "calibration.yaml", "feet.yaml", "layout.yaml"]
    assert "inside the chunk record" in report.describe_input()
    assert json.loads(json.dumps(report.as_dict()))["message_count"] == report.message_count


def test_a_complete_log_is_rewritten_with_the_same_messages(trial_log: Path, tmp_path: Path) -> None:
    fixed = tmp_path / "fixed.mcap"
    report = recover_log(trial_log, fixed)
    assert not report.truncated and report.data_section_complete and report.dropped_bytes == 0
    assert report.cut is None and not report.ids_renumbered
    original, rewritten = read_log(trial_log), read_log(fixed)
    assert rewritten.messages == original.messages
    assert _recovered(fixed) == _recovered(trial_log)
    assert rewritten.channels == original.channels
    assert rewritten.attachments == original.attachments
    assert {name: rewritten.metadata[name] for name in original.metadata} == original.metadata
    assert rewritten.statistics.message_count == original.statistics.message_count
    assert rewritten.statistics.messages_per_topic == original.statistics.messages_per_topic
    assert report.messages_per_topic == original.statistics.messages_per_topic
    assert json.loads(rewritten.metadata[RECOVER_METADATA_NAME]["truncated"]) is False


def test_a_zero_filled_tail_ends_the_walk_like_a_cut(trial_log: Path, tmp_path: Path) -> None:
    """A power loss can leave the file's last blocks as zeros: the records before them count."""
    offset = _cut_offsets(trial_log)["in the middle of the largest chunk"]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(trial_log.read_bytes()[:offset])
    zeros = tmp_path / "zeros.mcap"
    zeros.write_bytes(trial_log.read_bytes()[:offset] + bytes(65_536))
    assert _recovered(recover_log(zeros, tmp_path / "a.mcap").destination) == _recovered(recover_log(cut, tmp_path / "b.mcap").destination)


def test_a_chunk_failing_its_crc_is_kept_and_reported(trial_log: Path, tmp_path: Path) -> None:
    """Damage is not a cut: the chunk's records are kept, and the report says they may be corrupt."""
    every = _messages_with_end_offsets(trial_log)
    data = bytearray(trial_log.read_bytes())
    data[every[10][0] - 3] ^= 0x01  # inside the data of the first chunk's 11th message
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    report = recover_log(damaged, tmp_path / "fixed.mcap")
    assert report.message_count == len(every)
    assert len(report.problems) == 1 and "CRC" in report.problems[0]


def test_a_cut_zstd_chunk_keeps_its_decodable_blocks(tmp_path: Path) -> None:
    """An image-free log with zstd chunks: the complete 128 KiB blocks of the cut chunk decode."""
    path = tmp_path / "zstd.mcap"
    start_ns = time.time_ns()
    with Recorder(path, compression="zstd", flush_message_count=1_000, flush_interval_s=60.0) as recorder:
        for tick in range(1_000):
            stamp_ns = start_ns + tick * 20_000_000
            examples = schemas.example_messages(stamp_ns)
            for topic in ("/control/phase", "/control/error", "/robot/joint_states"):
                recorder.record(topic, stamp_ns, examples[topic])
    complete = _recovered(path)
    with open(path, "rb") as stream:
        first = min(make_reader(stream).get_summary().chunk_indexes, key=lambda index: index.chunk_start_offset)
    assert first.compression == "zstd" and first.uncompressed_size > 3 * 128 * 1024
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: first.chunk_start_offset + first.chunk_length * 3 // 4])
    fixed = tmp_path / "fixed.mcap"
    report = recover_log(cut, fixed)
    recovered = _recovered(fixed)
    assert report.cut.compression == "zstd" and report.cut.messages_salvaged == len(recovered) > 0
    assert [(m.topic, m.stamp_ns) for m in read_log(cut).messages] == [row[:2] for row in recovered]  # the reader's too
    assert recovered == complete[: len(recovered)]
    with open(fixed, "rb") as stream:
        assert {index.compression for index in make_reader(stream).get_summary().chunk_indexes} == {"zstd"}


def _chunk_messages(path: Path) -> list[tuple[int, int, list[tuple[str, int, int, int, bytes]]]]:
    """(start, end offset, messages) of each chunk of ``path``, in file order, by mcap's reader."""
    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
        topics = {channel.id: channel.topic for channel in summary.channels.values()}
        rows = []
        for index in sorted(summary.chunk_indexes, key=lambda index: index.chunk_start_offset):
            stream.seek(index.chunk_start_offset)
            chunk = next(record for record in StreamReader(stream, skip_magic=True, emit_chunks=True).records if isinstance(record, Chunk))
            messages = [(topics[m.channel_id], m.log_time, m.publish_time, m.sequence, bytes(m.data)) for m in breakup_chunk(chunk) if isinstance(m, Message)]
            rows.append((index.chunk_start_offset, index.chunk_start_offset + index.chunk_length, messages))
            stream.seek(0)
    return rows


#: A zstd block holds at most 128 KiB: a cut this far into a chunk (its header aside) leaves at
#: least one whole block.
ZSTD_BLOCKS_BYTES = 2 * 128 * 1024 + 1024


def test_a_trial_log_as_written_zstd_keeps_its_whole_chunks_and_a_prefix_of_the_cut_one(trial_log_path: Path, tmp_path: Path) -> None:
    chunks = _chunk_messages(trial_log_path)
    assert len(chunks) >= 3
    largest = max(chunks, key=lambda chunk: chunk[1] - chunk[0])
    assert largest[1] - largest[0] > ZSTD_BLOCKS_BYTES
    data = trial_log_path.read_bytes()
    for where, offset in {
        "in the middle of the largest chunk": (largest[0] + largest[1]) // 2,
        "past two zstd blocks of the largest chunk": largest[0] + ZSTD_BLOCKS_BYTES,
        "in the first chunk": (chunks[0][0] + chunks[0][1]) // 2,
        "in the last chunk": chunks[-1][0] + (chunks[-1][1] - chunks[-1][0]) * 3 // 4,
        "between chunks": chunks[1][0],
    }.items():
        cut = tmp_path / f"cut_{offset}.mcap"
        cut.write_bytes(data[:offset])
        report = recover_log(cut, tmp_path / f"fixed_{offset}.mcap")
        whole = [message for start, end, messages in chunks if end <= offset for message in messages]
        recovered = _recovered(report.destination)
        assert recovered[: len(whole)] == whole, where
        cut_chunk = next((messages for start, end, messages in chunks if start < offset < end), [])
        salvaged = recovered[len(whole) :]
        assert salvaged == cut_chunk[: len(salvaged)], where  # what the cut chunk gives is its beginning
        assert report.message_count == len(recovered) and report.truncated
        if where == "past two zstd blocks of the largest chunk":
            assert report.cut.compression == "zstd" and report.cut.messages_salvaged == len(salvaged) > 0, where


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(argv)
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    return code, captured.out, captured.err


def test_the_command_prints_counts_and_json(trial_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(trial_log.read_bytes()[: trial_log.stat().st_size // 2])
    code, out, _ = _run(["recover", str(cut), "--output", str(tmp_path / "fixed.mcap"), "--json"], capsys)
    counts = json.loads(out)
    assert code == 0 and counts["truncated"] and counts["message_count"] == sum(counts["messages_per_topic"].values()) > 0
    assert counts["attachments"] == ["config.yaml", "gait.yaml", "calibration.yaml", "feet.yaml", "layout.yaml"]
    code, out, _ = _run(["recover", str(trial_log), "--output", str(tmp_path / "again.mcap")], capsys)
    assert code == 0 and "complete (it had its summary)" in out and "/camera/image" in out
    code, _, _ = _run(["recover", str(cut), "--output", str(tmp_path / "fixed.mcap"), "--force"], capsys)
    assert code == 0


def _header_then_no_header(path: Path) -> None:
    """An MCAP magic followed by a metadata record instead of a header."""
    stream = io.BytesIO()
    writer = Writer(stream)
    writer.start()
    writer.add_metadata("x", {"a": "b"})
    writer.finish()
    data = stream.getvalue()
    header_end = 8 + 9 + struct.unpack_from("<Q", data, 9)[0]
    path.write_bytes(data[:8] + data[header_end : header_end + 9 + struct.unpack_from("<Q", data, header_end + 1)[0]])


@pytest.mark.parametrize(
    "case, expected",
    [
        ("not mcap", "not an MCAP file"),
        ("empty", "not an MCAP file"),
        ("missing", "cannot open the log"),
        ("directory", "cannot open the log"),
        ("no header", "its first record is not a header"),
        ("output is input", "the output is the input"),
        ("output exists", "exists; pass --force"),
        ("output is a directory", "is a directory; name a file"),
    ],
)
def test_bad_inputs_exit_2_with_one_line(trial_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str, expected: str) -> None:
    source, output = tmp_path / "in.mcap", tmp_path / "out.mcap"
    source.write_bytes(trial_log.read_bytes()[:50_000])
    if case == "not mcap":
        source.write_text('{"this is": "json"}')
    elif case == "empty":
        source.write_bytes(b"")
    elif case == "missing":
        source.unlink()
    elif case == "directory":
        source.unlink()
        source.mkdir()
    elif case == "no header":
        _header_then_no_header(source)
    elif case == "output is input":
        output = tmp_path / "." / "in.mcap"
    elif case == "output exists":
        output.write_bytes(b"keep me")
    elif case == "output is a directory":
        output = tmp_path
    before = source.read_bytes() if source.is_file() else None
    code, out, err = _run(["recover", str(source), "--output", str(output)], capsys)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("nao-lab recover: error:") and expected in err, err
    if before is not None:
        assert source.read_bytes() == before
    if case == "output exists":
        assert output.read_bytes() == b"keep me"
    assert not list(tmp_path.glob(".*recovering*"))


def _in_place_case(trial_log: Path, directory: Path) -> tuple[Path, list]:
    """A copy of the trial log cut in the middle of its largest chunk, in ``directory``, and
    what recovering it must keep."""
    offset = _cut_offsets(trial_log)["in the middle of the largest chunk"]
    cut = directory / "trial.mcap"
    cut.write_bytes(trial_log.read_bytes()[:offset])
    expected = [row[1:] for row in _messages_with_end_offsets(trial_log) if row[0] <= offset]
    return cut, expected


def test_a_cut_log_is_recovered_in_place_with_every_complete_message(trial_log: Path, tmp_path: Path) -> None:
    from nao_lab.log.recover import recover_in_place

    cut, expected = _in_place_case(trial_log, tmp_path)
    report = recover_in_place(cut)
    assert report.destination == cut and not is_truncated(cut)
    assert _recovered(cut) == expected
    assert sorted(p.name for p in tmp_path.iterdir()) == ["trial.mcap"]  # no temporary left beside it


def test_a_log_on_a_full_disk_is_recovered_in_place_in_memory(trial_log: Path, tmp_path: Path) -> None:
    import subprocess

    from nao_lab.log.recover import recover_in_place

    disk = tmp_path / "disk"
    disk.mkdir()
    size_mib = trial_log.stat().st_size // (1024 * 1024) + 2
    if subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_mib}m", "tmpfs", str(disk)], capture_output=True).returncode != 0:
        pytest.skip("cannot mount a tmpfs here (not root)")
    try:
        cut, expected = _in_place_case(trial_log, disk)
        # the disk is full: no room for a second copy. Unbuffered: a buffered file would keep the
        # bytes the full disk refused and raise ENOSPC again when it closes (as it did once, when
        # the free space was not a multiple of the writes)
        with open(disk / "filler", "wb", buffering=0) as filler:
            try:
                while filler.write(b"\0" * 65536):
                    pass
            except OSError:
                pass
        report = recover_in_place(cut)
        assert not is_truncated(cut) and _recovered(cut) == expected and report.message_count == len(expected)
    finally:
        subprocess.run(["umount", "-l", str(disk)], capture_output=True)
