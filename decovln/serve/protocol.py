"""The robot ↔ policy-server wire protocol: msgpack maps over binary websocket messages.

Every message is a map with a ``type``. Arrays travel explicitly as ``{"dtype", "shape", "data"}``
(raw bytes of a whitelisted dtype) and images as ``{"format": "jpeg", "data"}`` or
``{"format": "raw", "dtype": "uint8", "shape": [H, W, 3], "data"}``; nothing is ever pickled and
msgpack extension types are refused.

robot → server: ``hello`` (protocol version ``v``, ``instruction``, ``camera`` {width, height,
hfov}, optional ``token``, ``episode`` (a VLN-CE dict, for reference policies that need the scene),
``resume`` (a session id)); ``frame`` (``seq``, ``t`` seconds, ``image``, optional ``odometry``
[x, y, heading] and ``collided``); ``act`` (``req``); ``reset`` (a new ``instruction`` /
``episode``); ``bye``.

server → robot: ``welcome`` (``session``, ``resumed`` and the server's metadata); ``chunk`` (``req``,
``actions``, ``names``, ``pose`` [dx, dy, dθ], ``frame_seq`` — the newest frame the decision saw —,
``timings``, frame counters); ``reset_ok``; ``bye_ok``; ``error`` (``code``, ``message``, and the
``req`` / ``seq`` it answers; ``fatal``: the server closes the connection after it; ``retry_after_s``:
present when the refusal is temporary).
"""

from __future__ import annotations

import io
import logging
import math
from dataclasses import dataclass
from typing import Any

import msgpack
import numpy as np

PROTOCOL_VERSION = 1
ROBOT_TYPES = ("hello", "frame", "act", "reset", "bye")
ARRAY_DTYPES = ("uint8", "int16", "int32", "int64", "float32", "float64")
IMAGE_FORMATS = ("jpeg", "raw")
MAX_IMAGE_SIDE = 4096
TRANSPORT_LOG = logging.getLogger("decovln.serve.transport")  # websockets' per-connection chatter: warnings only
TRANSPORT_LOG.setLevel(logging.WARNING)


class ProtocolError(ValueError):
    """A message the server (or client) refuses; ``code`` is machine-readable, the message names the
    field and what would be valid. ``fatal``: the connection is closed after the error reply.
    ``retry_after_s``: the refusal is temporary, and trying again after about that long may succeed."""

    def __init__(self, code: str, message: str, fatal: bool = False, ref: dict[str, Any] | None = None,
                 retry_after_s: float | None = None) -> None:
        super().__init__(message)
        self.code, self.fatal, self.ref, self.retry_after_s = code, fatal, dict(ref or {}), retry_after_s

    def reply(self) -> dict[str, Any]:
        reply = {"type": "error", "code": self.code, "message": str(self), "fatal": self.fatal, **self.ref}
        if self.retry_after_s is not None:
            reply["retry_after_s"] = float(self.retry_after_s)
        return reply


# --------------------------------------------------------------------------- arrays and images
def encode_array(array: np.ndarray) -> dict[str, Any]:
    array = np.ascontiguousarray(array)
    if array.dtype.name not in ARRAY_DTYPES:
        raise ValueError(f"array dtype {array.dtype} cannot be sent; valid: {', '.join(ARRAY_DTYPES)}")
    return {"dtype": array.dtype.name, "shape": list(array.shape), "data": array.tobytes()}


def decode_array(node: Any, field: str) -> np.ndarray:
    if not isinstance(node, dict) or not {"dtype", "shape", "data"} <= set(node):
        raise ProtocolError("malformed", f"field '{field}' must be a map with dtype, shape and data")
    dtype, shape, data = node["dtype"], node["shape"], node["data"]
    if dtype not in ARRAY_DTYPES:
        raise ProtocolError("malformed", f"field '{field}.dtype'={dtype!r}; valid: {', '.join(ARRAY_DTYPES)}")
    if not isinstance(shape, list) or not all(isinstance(n, int) and n >= 0 for n in shape) or len(shape) > 4:
        raise ProtocolError("malformed", f"field '{field}.shape' must be a list of at most 4 sizes >= 0, got {shape!r}")
    if not isinstance(data, bytes):
        raise ProtocolError("malformed", f"field '{field}.data' must be binary")
    expected = int(np.prod(shape, dtype=np.int64)) * np.dtype(dtype).itemsize
    if len(data) != expected:
        raise ProtocolError("malformed", f"field '{field}.data' has {len(data)} bytes; dtype {dtype} and shape "
                                         f"{shape} need {expected}")
    return np.frombuffer(data, dtype=dtype).reshape(shape)


def encode_image(rgb: np.ndarray, image_format: str = "jpeg", quality: int = 90) -> dict[str, Any]:
    """uint8 ``[H, W, 3]`` as JPEG (``quality`` 1..95) or raw bytes."""
    if image_format == "raw":
        return {"format": "raw", **encode_array(np.asarray(rgb, dtype=np.uint8))}
    if image_format != "jpeg":
        raise ValueError(f"image format {image_format!r}; valid: {', '.join(IMAGE_FORMATS)}")
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(np.asarray(rgb, dtype=np.uint8)).save(buffer, format="JPEG", quality=int(quality))
    return {"format": "jpeg", "data": buffer.getvalue()}


def fit_size(width: int, height: int, max_pixels: int) -> tuple[int, int]:
    """``(width, height)`` when it has at most ``max_pixels`` pixels, else the largest size of (nearly)
    the same aspect ratio that has: the size the server stores a camera's frames at."""
    if width * height <= max_pixels:
        return width, height
    scale = math.sqrt(max_pixels / (width * height))
    w, h = max(1, int(width * scale)), max(1, int(height * scale))
    while w * h > max_pixels:
        w, h = (w - 1, h) if w >= h else (w, h - 1)
    return w, h


def decode_image(node: Any, field: str = "image", size: tuple[int, int] | None = None,
                 fit: tuple[int, int] | None = None) -> np.ndarray:
    """uint8 ``[H, W, 3]`` from an image node; anything else is a ``malformed`` error naming the field.

    ``size``: the ``(width, height)`` the image must have (``bad_frame`` otherwise, checked on the JPEG
    header before anything is decoded); ``fit``: the ``(width, height)`` to return it at, downscaled
    (a JPEG is decoded at 1/2, 1/4 or 1/8 scale where that still covers ``fit``, so decoding never
    holds much more than the fitted frame)."""
    from PIL import Image, UnidentifiedImageError

    if not isinstance(node, dict) or node.get("format") not in IMAGE_FORMATS:
        raise ProtocolError("malformed", f"field '{field}.format' must be one of {', '.join(IMAGE_FORMATS)}")
    if node["format"] == "raw":
        rgb = decode_array(node, field)
        _check_rgb(rgb, field)
        _check_size((rgb.shape[1], rgb.shape[0]), size, field)
        if fit is not None and fit != (rgb.shape[1], rgb.shape[0]):
            rgb = np.asarray(Image.fromarray(rgb).resize(fit, Image.Resampling.BILINEAR))
        return rgb
    if not isinstance(node.get("data"), bytes):
        raise ProtocolError("malformed", f"field '{field}.data' must be binary JPEG")
    try:
        with Image.open(io.BytesIO(node["data"])) as image:
            if image.format != "JPEG":
                raise ProtocolError("malformed", f"field '{field}.data' is a {image.format} image; format 'jpeg' "
                                                 "needs a JPEG file (or send format 'raw')")
            if max(image.size) > MAX_IMAGE_SIDE:
                raise ProtocolError("bad_frame", f"field '{field}': {image.size} exceeds {MAX_IMAGE_SIDE} px")
            _check_size(image.size, size, field)
            if fit is not None and fit != image.size:
                image.draft("RGB", fit)
            decoded = image if image.mode == "RGB" else image.convert("RGB")
            if fit is not None and decoded.size != fit:
                decoded = decoded.resize(fit, Image.Resampling.BILINEAR)
            rgb = np.asarray(decoded)
    except Image.DecompressionBombError as exc:
        raise ProtocolError("bad_frame", f"field '{field}': {exc}") from None
    except (UnidentifiedImageError, OSError) as exc:
        raise ProtocolError("malformed", f"field '{field}.data' is not a JPEG image ({exc})") from None
    _check_rgb(rgb, field)
    return rgb


def _check_rgb(rgb: np.ndarray, field: str) -> None:
    if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ProtocolError("bad_frame", f"field '{field}' must be uint8 [H, W, 3], got {rgb.dtype} {list(rgb.shape)}")


def _check_size(actual: tuple[int, int], size: tuple[int, int] | None, field: str) -> None:
    if size is not None and tuple(actual) != tuple(size):
        raise ProtocolError("bad_frame", f"field '{field}' is {actual[0]}x{actual[1]} px, the hello declared "
                                         f"camera {size[0]}x{size[1]}")


# --------------------------------------------------------------------------- messages
def pack(message: dict[str, Any]) -> bytes:
    return msgpack.packb(message, use_bin_type=True)


def unpack(data: bytes | str, max_bytes: int) -> dict[str, Any]:
    """One message; raises ``ProtocolError`` (``too_large`` / ``malformed``) naming what is wrong."""
    if isinstance(data, str):
        raise ProtocolError("malformed", "messages must be binary msgpack, got a text websocket message")
    if len(data) > max_bytes:
        raise ProtocolError("too_large", f"message of {len(data)} bytes exceeds serve.max_message_bytes={max_bytes}")
    try:
        message = msgpack.unpackb(data, raw=False, strict_map_key=True, max_ext_len=0)
    except Exception as exc:  # msgpack raises several unrelated types on bad input
        raise ProtocolError("malformed", f"not a msgpack message ({type(exc).__name__}: {exc})") from None
    if not isinstance(message, dict) or not isinstance(message.get("type"), str):
        raise ProtocolError("malformed", "a message must be a msgpack map with a string field 'type'")
    return message


def field(message: dict[str, Any], name: str, kind: type | tuple[type, ...], required: bool = True,
          default: Any = None) -> Any:
    """``message[name]`` checked against ``kind`` (bool is not an int here)."""
    if name not in message or message[name] is None:
        if required:
            raise ProtocolError("malformed", f"'{message.get('type')}' message needs field '{name}'")
        return default
    value = message[name]
    kinds = kind if isinstance(kind, tuple) else (kind,)
    if isinstance(value, bool) and bool not in kinds:
        raise ProtocolError("malformed", f"field '{name}' must be {'/'.join(k.__name__ for k in kinds)}, got bool")
    if not isinstance(value, kinds):
        raise ProtocolError("malformed", f"field '{name}' must be {'/'.join(k.__name__ for k in kinds)}, "
                                         f"got {type(value).__name__}")
    return value


@dataclass(frozen=True)
class Camera:
    width: int
    height: int
    hfov: float

    @classmethod
    def parse(cls, node: Any) -> "Camera":
        if not isinstance(node, dict):
            raise ProtocolError("malformed", "field 'camera' must be a map with width, height and hfov")
        width, height = field(node, "width", int), field(node, "height", int)
        hfov = float(field(node, "hfov", (int, float)))
        if not (0 < width <= MAX_IMAGE_SIDE and 0 < height <= MAX_IMAGE_SIDE and 0 < hfov < 180):
            raise ProtocolError("malformed", f"field 'camera': {width}x{height} px, hfov {hfov}: sides must be in "
                                             f"1..{MAX_IMAGE_SIDE} and hfov in (0, 180) degrees")
        return cls(width, height, hfov)


def hello(instruction: str, camera: Camera, token: str | None = None, episode: dict[str, Any] | None = None,
          resume: str | None = None) -> dict[str, Any]:
    return {"type": "hello", "v": PROTOCOL_VERSION, "instruction": instruction,
            "camera": {"width": camera.width, "height": camera.height, "hfov": camera.hfov},
            "token": token, "episode": episode, "resume": resume}


def frame(seq: int, t: float, image: dict[str, Any], odometry: tuple[float, float, float] | None = None,
          collided: bool = False) -> dict[str, Any]:
    return {"type": "frame", "seq": int(seq), "t": float(t), "image": image,
            "odometry": None if odometry is None else [float(v) for v in odometry], "collided": bool(collided)}


def parse_odometry(message: dict[str, Any]) -> tuple[float, float, float] | None:
    odometry = field(message, "odometry", list, required=False)
    if odometry is None:
        return None
    if len(odometry) != 3 or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in odometry):
        raise ProtocolError("malformed", f"field 'odometry' must be [x, y, heading] numbers, got {odometry!r}")
    if not all(math.isfinite(v) for v in odometry):
        raise ProtocolError("malformed", f"field 'odometry' must be finite [x, y, heading] (metres, radians), "
                                         f"got {odometry!r}")
    return float(odometry[0]), float(odometry[1]), float(odometry[2])


def finite_number(message: dict[str, Any], name: str) -> float:
    """``message[name]``, a number that must be finite (NaN and infinities are refused by name)."""
    value = float(field(message, name, (int, float)))
    if not math.isfinite(value):
        raise ProtocolError("malformed", f"field '{name}' must be a finite number, got {value!r}")
    return value
