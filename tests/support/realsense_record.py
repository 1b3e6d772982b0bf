"""Writes depth frames into a librealsense recording (.db3) through librealsense's own
software device and recorder, as a D455 recording would be written.

    realsense_record.py SPEC.json OUT.db3

SPEC: {"width", "height", "fx", "fy", "ppx", "ppy", "depth_units", "fps",
       "stream": "depth" | "infrared", "frames": [raw little-endian frame files]}
A depth frame is width*height uint16 (Z16); an infrared one width*height uint8 (Y8), for a
recording that holds no depth stream.
"""
import ctypes
import json
import os
import sys
import time

import libusb_package

# The wheel's librealsense needs libusb-1.0.so.0, which libusb-package ships.
ctypes.CDLL(os.path.join(os.path.dirname(libusb_package.__file__), "libusb-1.0.so"),
            mode=ctypes.RTLD_GLOBAL)
import pyrealsense2 as rs  # noqa: E402


def main(spec_path, out):
    with open(spec_path) as f:
        spec = json.load(f)
    w, h = spec["width"], spec["height"]
    depth = spec.get("stream", "depth") == "depth"
    dev = rs.software_device()
    sensor = dev.add_sensor("Stereo Module")
    k = rs.intrinsics()
    k.width, k.height = w, h
    k.fx, k.fy, k.ppx, k.ppy = spec["fx"], spec["fy"], spec["ppx"], spec["ppy"]
    k.model = rs.distortion.brown_conrady  # a D455's depth stream: Brown-Conrady, all zero
    k.coeffs = [0.0] * 5
    vs = rs.video_stream()
    vs.type = rs.stream.depth if depth else rs.stream.infrared
    vs.index, vs.uid = (0, 0) if depth else (1, 1)
    vs.width, vs.height, vs.fps = w, h, spec["fps"]
    vs.bpp = 2 if depth else 1
    vs.fmt = rs.format.z16 if depth else rs.format.y8
    vs.intrinsics = k
    profile = sensor.add_video_stream(vs)
    if depth:
        sensor.add_read_only_option(rs.option.depth_units, spec["depth_units"])
    recorder = rs.recorder(out, dev)
    rec_sensor = recorder.query_sensors()[0]
    rec_sensor.open(profile)
    rec_sensor.start(lambda frame: None)
    base = os.path.dirname(spec_path)
    for i, name in enumerate(spec["frames"]):
        with open(os.path.join(base, name), "rb") as f:
            pixels = bytearray(f.read())
        assert len(pixels) == w * h * vs.bpp, f"{name}: {len(pixels)} bytes"
        frame = rs.software_video_frame()
        frame.pixels = pixels
        frame.bpp = vs.bpp
        frame.stride = w * vs.bpp
        frame.timestamp = i * 1000.0 / spec["fps"]
        frame.domain = rs.timestamp_domain.hardware_clock
        frame.frame_number = i + 1
        frame.profile = profile.as_video_stream_profile()
        if depth:
            frame.depth_units = spec["depth_units"]
        sensor.on_video_frame(frame)
        # The recorder stamps a frame when it arrives: paced at the stream's rate, the
        # recording plays back in real time as a camera's would.
        time.sleep(1.0 / spec["fps"])
    rec_sensor.stop()
    rec_sensor.close()
    del rec_sensor, recorder


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
