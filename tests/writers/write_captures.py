#!/usr/bin/env python3
"""Writes captures with other MCAP writers than irbeacon's, and what reading them must give.

    python write_captures.py OUTDIR

Writers: the Python `mcap` library (with a CDR encoder written here), `mcap-ros2-support`'s
ROS 2 writer, and `rosbags`' rosbag2 writer. OUTDIR gets one capture per case (a file or a
rosbag2 folder), `expect.json` (per case: the topic and every frame's time, log time and
size) and per case a `<case>.gray` file: the expected 8-bit frames, packed row after row,
frame after frame. 16-bit frames are scaled by the reader's stated rule (a per-capture shift
that follows the running maximum), JPEG frames are decoded with Pillow (other JPEG decoders
may differ by a count or two (Pillow and the image crate: by 1 here), so `tolerance` says how much).

The cases cover what the reader must handle in real files: schemas only inside chunks and no
Statistics record, messages outside chunks, padded rows, unusual topics and frame ids (a very
long one, non-ASCII), header stamps that differ from log times (and a zero stamp), mono16 in
both byte orders, PNG and JPEG CompressedImage, rosbags' bag folder, and a bag split into two
files.
"""

import io
import json
import struct
import sys
from pathlib import Path

import numpy as np
from PIL import Image

from mcap.writer import CompressionType, Writer as McapWriter
from mcap_ros2.writer import Writer as Ros2Writer

T0 = 1_700_000_000_000_000_000

IMAGE_DEPS = """================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""
IMAGE_MSGDEF = """std_msgs/Header header
uint32 height
uint32 width
string encoding
uint8 is_bigendian
uint32 step
uint8[] data
""" + IMAGE_DEPS
COMPRESSED_MSGDEF = """std_msgs/Header header
string format
uint8[] data
""" + IMAGE_DEPS


def pattern(k, width, height, maxval):
    """A frame whose every pixel depends on frame, row and column, with a bright spot."""
    y, x = np.mgrid[0:height, 0:width]
    v = (x * 7 + y * 13 + k * 31) % 200 + 20
    v = v * maxval // 255
    v[height // 2, (k * 3) % width] = maxval
    return v.astype(np.uint16 if maxval > 255 else np.uint8)


class Cdr:
    """A little-endian XCDR1 encoder (alignment relative to the byte after the header)."""

    def __init__(self):
        self.b = bytearray(b"\x00\x01\x00\x00")

    def align(self, n):
        while (len(self.b) - 4) % n:
            self.b.append(0)

    def u32(self, v):
        self.align(4)
        self.b += struct.pack("<I", v)

    def i32(self, v):
        self.align(4)
        self.b += struct.pack("<i", v)

    def u8(self, v):
        self.b.append(v)

    def string(self, s):
        raw = s.encode()
        self.u32(len(raw) + 1)
        self.b += raw + b"\x00"

    def seq(self, data):
        self.u32(len(data))
        self.b += data


def cdr_image(stamp, frame_id, height, width, encoding, bigendian, step, data):
    c = Cdr()
    c.i32(stamp // 1_000_000_000)
    c.u32(stamp % 1_000_000_000)
    c.string(frame_id)
    c.u32(height)
    c.u32(width)
    c.string(encoding)
    c.u8(bigendian)
    c.u32(step)
    c.seq(data)
    return bytes(c.b)


def padded(rows_bytes, step):
    """Rows (bytes each) padded with 0xEE to `step` bytes."""
    return b"".join(r + b"\xee" * (step - len(r)) for r in rows_bytes)


def raw_bytes(px, bigendian):
    """Rows of a uint8/uint16 array as bytes, 16-bit in the given byte order."""
    if px.dtype == np.uint8:
        return [row.tobytes() for row in px]
    dt = ">u2" if bigendian else "<u2"
    return [row.astype(dt).tobytes() for row in px]


class Shift:
    """The reader's 16-bit rule: shift by the running maximum's bits beyond 8."""

    def __init__(self):
        self.shift = 0

    def __call__(self, px):
        need = max(0, int(px.max()).bit_length() - 8)
        self.shift = max(self.shift, need)
        return (px >> self.shift).astype(np.uint8)


class Case:
    def __init__(self, out, name, topic, tolerance=0):
        self.out, self.name, self.topic, self.tolerance = out, name, topic, tolerance
        self.frames = []
        self.gray = bytearray()

    def expect(self, t_ns, log_time_ns, px8):
        h, w = px8.shape
        self.frames.append(
            {"t_ns": t_ns, "log_time_ns": log_time_ns, "width": w, "height": h}
        )
        self.gray += px8.tobytes()

    def finish(self, path, expect):
        (self.out / f"{self.name}.gray").write_bytes(bytes(self.gray))
        expect[self.name] = {
            "path": path,
            "topic": self.topic,
            "tolerance": self.tolerance,
            "frames": self.frames,
        }


def times(k):
    """(stamp, log_time): 10 ms apart, received 2.5 ms later with some jitter."""
    stamp = T0 + k * 10_000_000
    return stamp, stamp + 2_500_000 + (k * 37_000) % 500_000


def py_mcap_schemas_in_chunks(out, expect):
    """mcap writer, repeat_schemas=False, no Statistics, zstd, small chunks, padded rows."""
    case = Case(out, "py-schemas-in-chunks", "/camera/image_raw")
    path = out / "py-schemas-in-chunks.mcap"
    with open(path, "wb") as f:
        w = McapWriter(
            f,
            chunk_size=6000,
            compression=CompressionType.ZSTD,
            repeat_schemas=False,
            use_statistics=False,
        )
        w.start(profile="ros2", library="write_captures.py")
        sid = w.register_schema("sensor_msgs/msg/Image", "ros2msg", IMAGE_MSGDEF.encode())
        other = w.register_channel("/diagnostics_json", "json", 0)
        cid = w.register_channel("/camera/image_raw", "cdr", sid)
        width, height, step = 61, 48, 64
        for k in range(12):
            stamp, log_t = times(k)
            px = pattern(k, width, height, 255)
            data = padded(raw_bytes(px, 0), step)
            msg = cdr_image(stamp, "camera_optical_frame", height, width, "mono8", 0, step, data)
            w.add_message(cid, log_time=log_t, data=msg, publish_time=log_t, sequence=k)
            w.add_message(other, log_time=log_t, data=b'{"ok": true}', publish_time=log_t)
            case.expect(stamp, log_t, px)
        w.finish()
    case.finish(path.name, expect)


def py_mcap_unchunked_odd_topic(out, expect):
    """mcap writer without chunks (messages at top level), written out of log-time order, an
    unusual topic, a 5000-character non-ASCII frame id, 8UC1, and one frame stamped 0 (its
    time is then the log time)."""
    topic = "/vehicle/front_ir_2/image_rect"
    case = Case(out, "py-unchunked", topic)
    path = out / "py-unchunked.mcap"
    frame_id = "ir_kamera_\u00fc" * 500
    rows = []
    with open(path, "wb") as f:
        w = McapWriter(f, use_chunking=False, compression=CompressionType.NONE)
        w.start(profile="ros2", library="write_captures.py")
        sid = w.register_schema("sensor_msgs/msg/Image", "ros2msg", IMAGE_MSGDEF.encode())
        cid = w.register_channel(topic, "cdr", sid)
        width, height = 40, 30
        order = [0, 2, 1, 3, 5, 4, 6, 7]
        for k in order:
            stamp, log_t = times(k)
            if k == 3:
                stamp = 0
            px = pattern(k, width, height, 255)
            msg = cdr_image(stamp, frame_id, height, width, "8UC1", 0, width, px.tobytes())
            w.add_message(cid, log_time=log_t, data=msg, publish_time=log_t, sequence=k)
            rows.append((log_t, stamp or log_t, px))
        w.finish()
    for log_t, t, px in sorted(rows, key=lambda r: r[0]):
        case.expect(t, log_t, px)
    case.finish(path.name, expect)


def ros2_image(stamp, frame_id, px, encoding, bigendian, step):
    data = padded(raw_bytes(px, bigendian), step)
    return {
        "header": {
            "stamp": {"sec": stamp // 1_000_000_000, "nanosec": stamp % 1_000_000_000},
            "frame_id": frame_id,
        },
        "height": px.shape[0],
        "width": px.shape[1],
        "encoding": encoding,
        "is_bigendian": bigendian,
        "step": step,
        "data": data,
    }


def ros2_mono16(out, expect, name, encoding, bigendian, maxvals, pad, compression):
    """mcap-ros2-support writer, 16-bit frames whose maxima change over the capture."""
    case = Case(out, name, "/camera/image_raw")
    path = out / f"{name}.mcap"
    shift = Shift()
    with open(path, "wb") as f:
        w = Ros2Writer(f, chunk_size=20_000, compression=compression)
        schema = w.register_msgdef("sensor_msgs/msg/Image", IMAGE_MSGDEF)
        width, height = 48, 32
        for k, maxval in enumerate(maxvals):
            stamp, log_t = times(k)
            px = pattern(k, width, height, maxval).astype(np.uint16)
            msg = ros2_image(stamp, "ir", px, encoding, bigendian, 2 * width + pad)
            w.write_message("/camera/image_raw", schema, msg, log_time=log_t, publish_time=log_t)
            case.expect(stamp, log_t, shift(px))
        w.finish()
    case.finish(path.name, expect)


def ros2_compressed(out, expect, name, fmt_name, encode, tolerance, decode):
    """mcap-ros2-support writer, CompressedImage."""
    topic = "/camera/image_raw/compressed"
    case = Case(out, name, topic, tolerance)
    path = out / f"{name}.mcap"
    with open(path, "wb") as f:
        w = Ros2Writer(f, chunk_size=50_000, compression=CompressionType.LZ4)
        schema = w.register_msgdef("sensor_msgs/msg/CompressedImage", COMPRESSED_MSGDEF)
        width, height = 64, 40
        for k in range(8):
            stamp, log_t = times(k)
            px = pattern(k, width, height, 255)
            data = encode(px)
            msg = {
                "header": {
                    "stamp": {"sec": stamp // 1_000_000_000, "nanosec": stamp % 1_000_000_000},
                    "frame_id": "ir",
                },
                "format": fmt_name,
                "data": data,
            }
            w.write_message(topic, schema, msg, log_time=log_t, publish_time=log_t)
            case.expect(stamp, log_t, decode(data))
        w.finish()
    case.finish(path.name, expect)


def pil_encode(fmt, **kw):
    def enc(px):
        b = io.BytesIO()
        Image.fromarray(px, mode="L").save(b, format=fmt, **kw)
        return b.getvalue()

    return enc


def pil_decode(data):
    return np.asarray(Image.open(io.BytesIO(data)).convert("L"), dtype=np.uint8)


def rosbags_bag(out, expect):
    """rosbags' rosbag2 writer (mcap storage): schemas in the chunk and the summary, no CRCs."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    Image_ = ts.types["sensor_msgs/msg/Image"]
    Header = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    case = Case(out, "rosbags-bag", "/camera/image_raw")
    bag = out / "rosbags-bag"
    width, height, step = 50, 20, 52
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection("/camera/image_raw", Image_.__msgtype__, typestore=ts)
        for k in range(10):
            stamp, log_t = times(k)
            px = pattern(k, width, height, 255)
            msg = Image_(
                header=Header(
                    stamp=Time(sec=stamp // 1_000_000_000, nanosec=stamp % 1_000_000_000),
                    frame_id="cam",
                ),
                height=height,
                width=width,
                encoding="mono8",
                is_bigendian=0,
                step=step,
                data=np.frombuffer(padded(raw_bytes(px, 0), step), dtype=np.uint8),
            )
            w.write(conn, log_t, ts.serialize_cdr(msg, Image_.__msgtype__))
            case.expect(stamp, log_t, px)
    case.finish(bag.name, expect)


def split_bag(out, expect):
    """A bag split into two files as `ros2 bag record --max-bag-duration` leaves it."""
    name = "split-bag"
    bag = out / name
    bag.mkdir()
    case = Case(out, name, "/camera/image_raw")
    width, height = 32, 24
    files = []
    k = 0
    for part in range(2):
        fname = f"{name}_{part}.mcap"
        files.append((fname, k))
        with open(bag / fname, "wb") as f:
            w = Ros2Writer(f, chunk_size=3000, compression=CompressionType.ZSTD)
            schema = w.register_msgdef("sensor_msgs/msg/Image", IMAGE_MSGDEF)
            for _ in range(6):
                stamp, log_t = times(k)
                px = pattern(k, width, height, 255)
                msg = ros2_image(stamp, "cam", px, "mono8", 0, width)
                w.write_message(
                    "/camera/image_raw", schema, msg, log_time=log_t, publish_time=log_t
                )
                case.expect(stamp, log_t, px)
                k += 1
            w.finish()
    listing = "".join(f"    - {f}\n" for f, _ in files)
    entries = "".join(
        f"    - path: {f}\n      starting_time:\n        nanoseconds_since_epoch: "
        f"{times(k0)[1]}\n      duration:\n        nanoseconds: 50000000\n"
        f"      message_count: 6\n"
        for f, k0 in files
    )
    (bag / "metadata.yaml").write_text(
        "rosbag2_bagfile_information:\n"
        "  version: 5\n"
        "  storage_identifier: mcap\n"
        "  duration:\n    nanoseconds: 110000000\n"
        f"  starting_time:\n    nanoseconds_since_epoch: {times(0)[1]}\n"
        "  message_count: 12\n"
        "  topics_with_message_count:\n"
        "    - topic_metadata:\n"
        "        name: /camera/image_raw\n"
        "        type: sensor_msgs/msg/Image\n"
        "        serialization_format: cdr\n"
        "        offered_qos_profiles: \"\"\n"
        "      message_count: 12\n"
        "  compression_format: \"\"\n"
        "  compression_mode: \"\"\n"
        f"  relative_file_paths:\n{listing}"
        f"  files:\n{entries}"
    )
    case.finish(name, expect)


def main():
    out = Path(sys.argv[1])
    out.mkdir(parents=True, exist_ok=True)
    expect = {}
    py_mcap_schemas_in_chunks(out, expect)
    py_mcap_unchunked_odd_topic(out, expect)
    # 12-bit frames (little endian), then one 10-bit-only frame: the shift stays at 4.
    ros2_mono16(out, expect, "ros2-mono16-le", "mono16", 0,
                [1023, 4095, 4095, 600, 2000, 4095], 0, CompressionType.ZSTD)
    # Big endian 16UC1 with padded rows, 10 bit.
    ros2_mono16(out, expect, "ros2-16uc1-be", "16UC1", 1,
                [200, 1023, 700, 1023], 6, CompressionType.NONE)
    ros2_compressed(out, expect, "ros2-png", "png", pil_encode("PNG"), 0, pil_decode)
    ros2_compressed(out, expect, "ros2-jpeg", "mono8; jpeg compressed mono8",
                    pil_encode("JPEG", quality=92), 2, pil_decode)
    rosbags_bag(out, expect)
    split_bag(out, expect)
    (out / "expect.json").write_text(json.dumps(expect, indent=1))


if __name__ == "__main__":
    main()
