#!/usr/bin/env python3
"""Writes the mono8 frames of a capture's image topic to standard output as raw grey video.

    python mcap_frames.py CAPTURE.mcap [TOPIC] | ffmpeg -f rawvideo -pix_fmt gray -s WxH ...

Frames in log-time order, each `width * height` bytes (row padding dropped), back to back:
what `ffmpeg -f rawvideo -pix_fmt gray` reads and `irbeacon decode -` reads. It uses the
`mcap` and `mcap-ros2-support` packages of tests/writers/requirements.txt. The measurement
of which video codecs keep the beacons (docs/results.md) starts here.
"""

import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def main():
    path = sys.argv[1]
    topic = sys.argv[2] if len(sys.argv) > 2 else "/camera/image_raw"
    out = sys.stdout.buffer
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, _, _, img in reader.iter_decoded_messages(topics=[topic], log_time_order=True):
            if img.encoding not in ("mono8", "8UC1"):
                sys.exit(f"{path}: frame encoding {img.encoding}, not mono8")
            data = bytes(img.data)
            for y in range(img.height):
                out.write(data[y * img.step : y * img.step + img.width])


if __name__ == "__main__":
    main()
