"""Reads MCAP files with rosbags' AnyReader and with mcap-ros2-support, printing JSON.

Usage: rosbags_read.py FILE...  ->  {"FILE": {"profile": ..., "topics": {TOPIC: {"type": ...,
"rosbags": [msg, ...], "mcap_ros2": [msg, ...]}}}} where each msg is the decoded message as
plain JSON (uint8 arrays longer than 64 as {"len", "sum"}, NaN as "NaN"). A file AnyReader
cannot open gives {"error": "..."}.
"""
import json
import math
import sys
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader


def plain(v):
    # rosbags' dataclasses also list `__msgtype__` and the constants (upper case) as fields.
    if isinstance(v, (bytes, bytearray)) or (isinstance(v, np.ndarray) and v.dtype == np.uint8):
        b = bytes(v)
        return {"len": len(b), "sum": sum(b)} if len(b) > 64 else list(b)
    if isinstance(v, np.ndarray):
        return [plain(x) for x in v.tolist()]
    if isinstance(v, (list, tuple)):
        return [plain(x) for x in v]
    if isinstance(v, float):
        return "NaN" if math.isnan(v) else v
    if isinstance(v, (np.floating,)):
        return plain(float(v))
    if isinstance(v, (np.integer,)):
        return int(v)
    if hasattr(v, "__dataclass_fields__"):
        return {k: plain(getattr(v, k)) for k in v.__dataclass_fields__ if not k.startswith("__") and not k.isupper()}
    if hasattr(v, "__slots__"):
        return {k: plain(getattr(v, k)) for k in v.__slots__}
    return v


def read(path):
    out = {"topics": {}}
    with open(path, "rb") as f:
        r = make_reader(f)
        out["profile"] = r.get_header().profile
    try:
        with AnyReader([Path(path)]) as reader:
            for conn, _t, raw in reader.messages():
                t = out["topics"].setdefault(conn.topic, {"type": conn.msgtype, "rosbags": []})
                t["rosbags"].append(plain(reader.deserialize(raw, conn.msgtype)))
    except Exception as e:  # noqa: BLE001 - report any failure to open as data
        return {"error": f"{type(e).__name__}: {e}"}
    with open(path, "rb") as f:
        r = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, _m, msg in r.iter_decoded_messages():
            t = out["topics"].setdefault(channel.topic, {"type": schema.name, "rosbags": []})
            t.setdefault("mcap_ros2", []).append(plain(msg))
    return out


print(json.dumps({p: read(p) for p in sys.argv[1:]}))
