#!/usr/bin/env python3
"""Writes the three real Ouster OS1-128 frames of ../shared/data/lidar-ouster as ROS 2 bags,
with a third-party writer (the `rosbags` package, pure Python, no ROS install), for the
tests of `storey replay --bag` (crates/storey/tests/cli_bag.rs).

    python3 scripts/ouster_bags.py DATA_DIR OUT_DIR

DATA_DIR is ../shared/data/lidar-ouster: the frames' PCDs (decoded by ouster-sdk from the
recording storey's pcap replay reads), frames.json (their timestamps) and the reference
poses (a KITTI pose per frame). OUT_DIR gets one bag directory per storage and layout:

* `mcap_ouster`, `sqlite3_ouster`: ouster-ros's point layout (x y z float32, intensity
  float32, `t` uint32 ns since the header stamp, reflectivity and ring uint16, range uint32,
  48-byte points), on `/ouster/points`;
* `mcap_float64`, `sqlite3_float64`: x y z float64, intensity float32, `timestamp` float64
  absolute seconds (Hesai's layout), ring uint16;
* `mcap_nox`: the float64 layout with its x field renamed, for the error test.

Each bag also has `/odom` (nav_msgs/Odometry, the reference poses, sensor frame = base) and
`/ouster/imu` (sensor_msgs/Imu: the angular velocity between consecutive reference poses).
The MCAP bags are written with zstd chunk compression, as `ros2 bag record` does.
"""

import json
import shutil
import math
import struct
import sys
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

TS = get_typestore(Stores.ROS2_HUMBLE)
T = TS.types
PC2, FIELD, IMU, ODOM = (
    "sensor_msgs/msg/PointCloud2",
    "sensor_msgs/msg/PointField",
    "sensor_msgs/msg/Imu",
    "nav_msgs/msg/Odometry",
)
INT32, UINT16, UINT32, FLOAT32, FLOAT64 = 5, 4, 6, 7, 8


def read_pcd(path):
    """x y z intensity t (float32) ring (uint16), binary, packed (see the data README)."""
    raw = path.read_bytes()
    end = raw.index(b"DATA binary\n") + len(b"DATA binary\n")
    header = raw[:end].decode()
    n = int(next(l for l in header.splitlines() if l.startswith("POINTS")).split()[1])
    dt = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("intensity", "<f4"), ("t", "<f4"), ("ring", "<u2")])
    return np.frombuffer(raw[end : end + n * dt.itemsize], dtype=dt)


def kitti(path):
    """One 3x4 row-major pose per line."""
    poses = []
    for line in path.read_text().split("\n"):
        if line.strip():
            m = np.array([float(v) for v in line.split()]).reshape(3, 4)
            poses.append(m)
    return poses


def quaternion(r):
    """(x, y, z, w) of a rotation matrix."""
    w = math.sqrt(max(0.0, 1.0 + r[0, 0] + r[1, 1] + r[2, 2])) / 2.0
    x = math.copysign(math.sqrt(max(0.0, 1.0 + r[0, 0] - r[1, 1] - r[2, 2])) / 2.0, r[2, 1] - r[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1.0 - r[0, 0] + r[1, 1] - r[2, 2])) / 2.0, r[0, 2] - r[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1.0 - r[0, 0] - r[1, 1] + r[2, 2])) / 2.0, r[1, 0] - r[0, 1])
    return x, y, z, w


def header(ns, frame):
    return T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000), frame_id=frame
    )


def cloud_ouster(p, stamp_ns):
    n = len(p)
    dt = np.dtype(
        {
            "names": ["x", "y", "z", "intensity", "t", "reflectivity", "ring", "range"],
            "formats": ["<f4", "<f4", "<f4", "<f4", "<u4", "<u2", "<u2", "<u4"],
            "offsets": [0, 4, 8, 16, 20, 24, 26, 32],
            "itemsize": 48,
        }
    )
    a = np.zeros(n, dtype=dt)
    for k in ("x", "y", "z", "intensity", "ring"):
        a[k] = p[k]
    a["t"] = np.round(p["t"].astype(np.float64) * 1e9).astype(np.uint32)
    a["reflectivity"] = p["intensity"].astype(np.uint16)
    a["range"] = np.round(np.sqrt(p["x"] ** 2 + p["y"] ** 2 + p["z"] ** 2) * 1000.0).astype(np.uint32)
    fields = [("x", 0, FLOAT32), ("y", 4, FLOAT32), ("z", 8, FLOAT32), ("intensity", 16, FLOAT32),
              ("t", 20, UINT32), ("reflectivity", 24, UINT16), ("ring", 26, UINT16), ("range", 32, UINT32)]
    return fields, 48, a.tobytes()


def cloud_float64(p, stamp_ns, x_name="x"):
    n = len(p)
    dt = np.dtype(
        {
            "names": ["x", "y", "z", "intensity", "timestamp", "ring"],
            "formats": ["<f8", "<f8", "<f8", "<f4", "<f8", "<u2"],
            "offsets": [0, 8, 16, 24, 32, 40],
            "itemsize": 48,
        }
    )
    a = np.zeros(n, dtype=dt)
    for k in ("x", "y", "z", "intensity", "ring"):
        a[k] = p[k]
    a["timestamp"] = stamp_ns * 1e-9 + p["t"].astype(np.float64)
    fields = [(x_name, 0, FLOAT64), ("y", 8, FLOAT64), ("z", 16, FLOAT64), ("intensity", 24, FLOAT32),
              ("timestamp", 32, FLOAT64), ("ring", 40, UINT16)]
    return fields, 48, a.tobytes()


def point_cloud2(fields, step, data, n, stamp_ns):
    return T[PC2](
        header=header(stamp_ns, "os_sensor"),
        height=1,
        width=n,
        fields=[T[FIELD](name=name, offset=off, datatype=dt, count=1) for name, off, dt in fields],
        is_bigendian=False,
        point_step=step,
        row_step=step * n,
        data=np.frombuffer(data, dtype=np.uint8),
        is_dense=True,
    )


def write_bag(out, storage, layout, frames, clouds, poses):
    path = out / f"{storage}_{layout}"
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    writer = Writer(path, version=8, storage_plugin=plugin)
    if storage == "mcap":
        from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    with writer:
        points = writer.add_connection("/ouster/points", PC2, typestore=TS)
        imu = writer.add_connection("/ouster/imu", IMU, typestore=TS)
        odom = writer.add_connection("/odom", ODOM, typestore=TS)
        for i, (f, p) in enumerate(zip(frames, clouds)):
            stamp = f["frame_timestamp_ns"]
            if layout == "ouster":
                fields, step, data = cloud_ouster(p, stamp)
            else:
                fields, step, data = cloud_float64(p, stamp, "x" if layout == "float64" else "x_renamed")
            msg = point_cloud2(fields, step, data, len(p), stamp)
            # Logged when the sweep is complete, as a driver publishes it.
            writer.write(points, stamp + 100_000_000, TS.serialize_cdr(msg, PC2))
            pose = poses[i]
            qx, qy, qz, qw = quaternion(pose[:, :3])
            Pose, Point, Quat = T["geometry_msgs/msg/Pose"], T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Quaternion"]
            Vec3 = T["geometry_msgs/msg/Vector3"]
            o = T[ODOM](
                header=header(stamp, "odom"),
                child_frame_id="os_sensor",
                pose=T["geometry_msgs/msg/PoseWithCovariance"](
                    pose=Pose(position=Point(x=pose[0, 3], y=pose[1, 3], z=pose[2, 3]), orientation=Quat(x=qx, y=qy, z=qz, w=qw)),
                    covariance=np.zeros(36),
                ),
                twist=T["geometry_msgs/msg/TwistWithCovariance"](
                    twist=T["geometry_msgs/msg/Twist"](linear=Vec3(x=0.0, y=0.0, z=0.0), angular=Vec3(x=0.0, y=0.0, z=0.0)),
                    covariance=np.zeros(36),
                ),
            )
            writer.write(odom, stamp, TS.serialize_cdr(o, ODOM))
            if i > 0:
                prev = poses[i - 1]
                d = prev[:, :3].T @ pose[:, :3]
                dt = (stamp - frames[i - 1]["frame_timestamp_ns"]) * 1e-9
                wz = math.atan2(d[1, 0], d[0, 0]) / dt
                m = T[IMU](
                    header=header(stamp, "os_imu"),
                    orientation=Quat(x=0.0, y=0.0, z=0.0, w=1.0),
                    orientation_covariance=np.zeros(9),
                    angular_velocity=Vec3(x=0.0, y=0.0, z=wz),
                    angular_velocity_covariance=np.zeros(9),
                    linear_acceleration=Vec3(x=0.0, y=0.0, z=9.81),
                    linear_acceleration_covariance=np.zeros(9),
                )
                writer.write(imu, stamp, TS.serialize_cdr(m, IMU))
    return path


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    data, out = Path(sys.argv[1]), Path(sys.argv[2])
    out.mkdir(parents=True, exist_ok=True)
    meta = json.loads((data / "frames.json").read_text())
    frames = meta["frames"]
    clouds = [read_pcd(data / f["file"]) for f in frames]
    poses = kitti(data / "OS-1-128_v2.3.0_1024x10_lb_n3_poses_kitti.txt")
    if len(poses) != len(frames):
        sys.exit(f"{len(poses)} reference poses for {len(frames)} frames")
    for storage, layout in [("mcap", "ouster"), ("sqlite3", "ouster"), ("mcap", "float64"), ("sqlite3", "float64"),
                            ("mcap", "nox")]:
        target = out / f"{storage}_{layout}"
        if target.exists():
            shutil.rmtree(target)
        print(write_bag(out, storage, layout, frames, clouds, poses))


if __name__ == "__main__":
    main()
