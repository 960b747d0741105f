"""The wire format: explicit arrays and images, clear errors, no pickling."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest

from decovln.serve import protocol
from decovln.serve.protocol import ProtocolError


def test_arrays_and_images_round_trip():
    depth = np.random.default_rng(0).random((4, 5, 1), dtype=np.float32)
    message = protocol.unpack(protocol.pack({"type": "frame", "depth": protocol.encode_array(depth)}), 1 << 20)
    assert np.array_equal(protocol.decode_array(message["depth"], "depth"), depth)
    rgb = np.random.default_rng(1).integers(0, 256, (24, 32, 3), dtype=np.uint8)
    assert np.array_equal(protocol.decode_image(protocol.encode_image(rgb, "raw")), rgb)
    lossy = protocol.decode_image(protocol.encode_image(rgb, "jpeg", quality=95))
    assert lossy.shape == rgb.shape and lossy.dtype == np.uint8
    with pytest.raises(ValueError, match="dtype object"):
        protocol.encode_array(np.array([None]))


@pytest.mark.parametrize(("data", "code", "names"), [
    ("text", "malformed", "text websocket"),
    (b"\x93\x01\x02\x03", "malformed", "'type'"),
    (msgpack.packb({1: "x"}), "malformed", "msgpack"),
    (b"x" * 101, "too_large", "max_message_bytes=100"),
])
def test_bad_messages_are_named(data, code, names):
    with pytest.raises(ProtocolError, match=names) as error:
        protocol.unpack(data, 100)
    assert error.value.code == code and error.value.reply()["type"] == "error"


def test_fields_are_checked_by_type_and_shape():
    with pytest.raises(ProtocolError, match="field 'seq' must be int"):
        protocol.field({"type": "frame", "seq": True}, "seq", int)
    with pytest.raises(ProtocolError, match="'frame' message needs field 'seq'"):
        protocol.field({"type": "frame"}, "seq", int)
    with pytest.raises(ProtocolError, match="dtype"):
        protocol.decode_array({"dtype": "object", "shape": [1], "data": b"x"}, "image")
    with pytest.raises(ProtocolError, match="not a JPEG"):
        protocol.decode_image({"format": "jpeg", "data": b"nope"})
    with pytest.raises(ProtocolError, match="odometry"):
        protocol.parse_odometry({"odometry": [1.0, "y", 0.0]})
    with pytest.raises(ProtocolError, match="camera"):
        protocol.Camera.parse({"width": 0, "height": 10, "hfov": 90})
