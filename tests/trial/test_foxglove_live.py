"""The trial live in Foxglove (`run-trial --foxglove`): the log's channels, its messages, a client's view."""

from __future__ import annotations

import asyncio
import base64
import json
import re
import struct
import subprocess
import sys

import pytest

from nao_lab.cli import main
from nao_lab.errors import ConfigError
from nao_lab.log import foxglove_protobuf, schemas
from nao_lab.log.reader import decode_image
from nao_lab.trial.foxglove_live import FOXGLOVE_INSTALL_HINT, FOXGLOVE_SUBPROTOCOL, FoxgloveLive, check_foxglove_host

pytest.importorskip("foxglove", reason="foxglove-sdk is in the test extra: pip install -e '.[test]'")
websockets_client = pytest.importorskip("websockets.asyncio.client")

#: foxglove.websocket.v1's binary opcode of a message on a subscription.
MESSAGE_DATA_OPCODE = 0x01
WANTED = (schemas.IMAGE_TOPIC, schemas.TF_TOPIC, "/control/status")


async def _watch_live_trial(output_dir) -> tuple[list[dict], dict[str, list[tuple[int, dict]]], int]:
    """Run a short trial with --foxglove 0 and watch it as a client does: (the advertised
    channels, the messages received on WANTED by topic as (log time, message), exit code)."""
    process = await asyncio.create_subprocess_exec(
        sys.executable,
        "-m",
        "nao_lab.cli",
        "run-trial",
        "--fast",
        "--duration",
        "2",
        "--foxglove",
        "0",
        "--no-dashboard",
        "--output",
        str(output_dir),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    url = None
    while url is None:
        line = (await asyncio.wait_for(process.stderr.readline(), 60)).decode()
        assert line, "run-trial ended without serving Foxglove"
        found = re.search(r"Foxglove live on (ws://\S+)", line)
        url = found.group(1) if found else None
    received: dict[str, list[tuple[int, dict]]] = {topic: [] for topic in WANTED}
    async with websockets_client.connect(url, subprotocols=[FOXGLOVE_SUBPROTOCOL], compression=None, max_size=None) as socket:
        assert json.loads(await socket.recv())["op"] == "serverInfo"
        advertise = json.loads(await socket.recv())
        assert advertise["op"] == "advertise"
        by_topic = {channel["topic"]: channel for channel in advertise["channels"]}
        subscriptions = {index: topic for index, topic in enumerate(WANTED)}
        await socket.send(
            json.dumps({"op": "subscribe", "subscriptions": [{"id": index, "channelId": by_topic[topic]["id"]} for index, topic in subscriptions.items()]})
        )
        # the server closes the connection when the trial ends
        async for frame in socket:
            if isinstance(frame, bytes) and frame[0] == MESSAGE_DATA_OPCODE:
                subscription, log_time_ns = struct.unpack_from("<IQ", frame, 1)
                topic = subscriptions[subscription]
                received[topic].append((log_time_ns, _decode(topic, frame[13:])))
    code = await asyncio.wait_for(process.wait(), 60)
    await process.stderr.read()
    return advertise["channels"], received, code


def _decode(topic: str, data: bytes) -> dict:
    """A message as a client decodes it from its channel's encoding."""
    spec = schemas.TOPICS[topic]
    return foxglove_protobuf.decode(spec.schema_name, data) if spec.is_protobuf else json.loads(data)


def test_a_client_sees_the_trial_live_on_the_logs_channels(tmp_path):
    from jsonschema import Draft202012Validator

    channels, received, code = asyncio.run(_watch_live_trial(tmp_path))
    assert code == 0
    # the same channels as the log: names, encodings and schemas (Foxglove's types as protobuf,
    # whose schema the protocol sends base64-encoded; nao-lab's own as JSON Schemas)
    assert {channel["topic"] for channel in channels} == set(schemas.TOPICS)
    for channel in channels:
        spec = schemas.TOPICS[channel["topic"]]
        assert (channel["encoding"], channel["schemaEncoding"], channel["schemaName"]) == (spec.message_encoding, spec.schema_encoding, spec.schema_name)
        schema = base64.b64decode(channel["schema"]) if spec.is_protobuf else channel["schema"].encode()
        assert schema == spec.schema_data
    assert schemas.TOPICS[schemas.IMAGE_TOPIC].is_protobuf and schemas.TOPICS[schemas.TF_TOPIC].is_protobuf
    for topic in schemas.IMAGE_TOPIC, schemas.TF_TOPIC:
        assert received[topic], f"no message on {topic}"
        for log_time_ns, message in received[topic]:
            stamped = message if topic == schemas.IMAGE_TOPIC else message["transforms"][0]
            assert schemas.stamp_ns_from_timestamp(stamped["timestamp"]) == log_time_ns  # stamped as the log stamps it
    # nao-lab's own messages: JSON, valid under the channel's schema
    status = schemas.TOPICS["/control/status"]
    assert received["/control/status"] and not status.is_protobuf
    validator = Draft202012Validator(schemas.schema_dict(status.schema_name))
    assert all(not list(validator.iter_errors(message)) for _, message in received["/control/status"])
    # the camera's JPEG as its own bytes, not base64 text
    image = received[schemas.IMAGE_TOPIC][0][1]
    assert isinstance(image["data"], bytes) and decode_image(image)[:2] == b"\xff\xd8" and image["format"] == "jpeg"
    transforms = received[schemas.TF_TOPIC][0][1]["transforms"]
    assert {(t["parent_frame_id"], t["child_frame_id"]) for t in transforms} >= {("world", "torso")}


def test_without_the_sdk_run_trial_exits_2_with_the_install_command(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "foxglove", None)  # import foxglove raises ImportError
    code = main(["run-trial", "--fast", "--duration", "1", "--foxglove", "--no-dashboard", "--output", str(tmp_path)])
    assert code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "foxglove-sdk" in lines[0] and FOXGLOVE_INSTALL_HINT in lines[0], lines
    assert not list(tmp_path.iterdir()), "nothing started"


@pytest.mark.parametrize("host", ["0.0.0.0", "192.168.1.20", "lab-laptop.local", "::"])
def test_a_host_other_machines_reach_is_refused(host):
    with pytest.raises(ConfigError, match="loopback only.*ssh"):
        check_foxglove_host(host)
    with pytest.raises(ConfigError):
        FoxgloveLive(port=0, host=host)


def test_a_held_up_sender_drops_the_oldest_and_counts_them():
    live = FoxgloveLive(port=0, max_pending=3, max_pending_images=1, period_s=60.0)  # the sender waits until close
    try:
        for k in range(5):
            live.record(schemas.EVENTS_TOPIC, 10**18 + k, {"k": k})
        live.record_image_jpeg(10**18, b"\xff\xd8a")
        live.record_image_jpeg(10**18, b"\xff\xd8b")
        assert live.dropped == 3
        assert [message["k"] for _, _, message in live._pending] == [2, 3, 4]  # the newest stay
    finally:
        live.close()
    assert live.sent == 0  # no client subscribed: nothing serialised
