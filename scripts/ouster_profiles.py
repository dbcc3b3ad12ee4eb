#!/usr/bin/env python3
"""Vendor-made packets of the other Ouster lidar profiles, for storey-drivers' oracle test.

The shared recording (data/lidar-ouster) is RNG15_RFL8_NIR8 only. This script reads it with
the vendor's ouster-sdk, copies each frame's range and reflectivity into a LidarScan of
another profile (LEGACY, RNG19_RFL8_SIG16_NIR16, RNG19_RFL8_SIG16_NIR16_DUAL), fills the
fields storey does not use (signal, near-IR, the second return) with values that would show
if a decoder read the wrong bytes, and has ouster-sdk's own `scan_to_packets` encode the
packets. Each profile becomes OUT/<profile>.pcap (Ethernet/IPv4/UDP to port 7502) and
OUT/<profile>.json (the metadata with that profile). storey decoding them must give exactly
the clouds it decodes from the original recording.

    python3 scripts/ouster_profiles.py DATA/lidar-ouster OUT     # needs ouster-sdk (PyPI)
"""
import os
import struct
import sys
import warnings

import numpy as np
from ouster.sdk import core, pcap

PROFILES = ["LEGACY", "RNG19_RFL8_SIG16_NIR16", "RNG19_RFL8_SIG16_NIR16_DUAL"]


def write_pcap(path, payloads):
    with open(path, "wb") as f:
        f.write(struct.pack("<IHHiIII", 0xA1B2C3D4, 2, 4, 0, 0, 65535, 1))
        for k, p in enumerate(payloads):
            udp = struct.pack("!HHHH", 7502, 7502, len(p) + 8, 0) + p
            ip = struct.pack("!BBHHHBBH4s4s", 0x45, 0, len(udp) + 20, k & 0xFFFF, 0, 64, 17, 0,
                             bytes([192, 168, 1, 10]), bytes([192, 168, 1, 1])) + udp
            eth = b"\x00" * 12 + b"\x08\x00" + ip
            f.write(struct.pack("<IIII", 1000 + k // 1000, (k % 1000) * 1000, len(eth), len(eth)))
            f.write(eth)


def main():
    warnings.simplefilter("ignore", FutureWarning)
    data, out = sys.argv[1], sys.argv[2]
    os.makedirs(out, exist_ok=True)
    meta = os.path.join(data, "OS-1-128_v2.3.0_1024x10.json")
    info = core.SensorInfo(open(meta).read())
    src = pcap.PcapFrameSetSource(os.path.join(data, "OS-1-128_v2.3.0_1024x10_lb_n3.pcap"), sensor_info=[info])
    scans = [fs[0] for fs in src]
    C = core.ChanField
    for name in PROFILES:
        other = core.SensorInfo(open(meta).read())
        other.format.udp_profile_lidar = getattr(core.UDPProfileLidar, name)
        packets = []
        for ls in scans:
            ls2 = core.LidarScan(other)
            ls2.frame_id = ls.frame_id
            ls2.timestamp[:] = ls.timestamp
            ls2.measurement_id[:] = ls.measurement_id
            ls2.status[:] = ls.status
            ls2.packet_timestamp[:] = ls.packet_timestamp
            rng = ls.field(C.RANGE)
            fields = set(ls2.fields)
            ls2.field(C.RANGE)[:] = rng
            ls2.field(C.REFLECTIVITY)[:] = ls.field(C.REFLECTIVITY)
            noise = (np.arange(rng.size, dtype=np.uint64).reshape(rng.shape) * 2654435761) % 65521
            for f in (C.SIGNAL, C.NEAR_IR, C.SIGNAL2):
                if f in fields:
                    ls2.field(f)[:] = noise.astype(ls2.field(f).dtype)
            if C.RANGE2 in fields:
                ls2.field(C.RANGE2)[:] = np.where(rng > 0, rng + 1234, 0)
                ls2.field(C.REFLECTIVITY2)[:] = 255 - ls.field(C.REFLECTIVITY)
            fmt = core.PacketFormat(other)
            made = core.frame_to_packets(ls2, fmt, other.init_id, other.sn)
            packets += [bytes(p.buf) for p in made if isinstance(p, core.LidarPacket)]
        write_pcap(os.path.join(out, name + ".pcap"), packets)
        open(os.path.join(out, name + ".json"), "w").write(other.to_json_string())
        print(f"{name}: {len(packets)} packets of {len(packets[0])} bytes")


if __name__ == "__main__":
    main()
