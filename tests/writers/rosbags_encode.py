"""Serialises sensor messages with rosbags (its own ROS 2 type definitions, not ours) and
prints {"TYPE": {"le": HEX, "be": HEX}} for tests/integration/writers.rs to decode."""
import json

import numpy as np
from rosbags.typesys import Stores, get_typestore

ts = get_typestore(Stores.ROS2_HUMBLE)
T = ts.types
Time = T["builtin_interfaces/msg/Time"]
Header = T["std_msgs/msg/Header"]
V3 = T["geometry_msgs/msg/Vector3"]
Pt = T["geometry_msgs/msg/Point"]
Q = T["geometry_msgs/msg/Quaternion"]


def hdr(sec, nsec, frame):
    return Header(stamp=Time(sec=sec, nanosec=nsec), frame_id=frame)


cov36 = np.arange(36, dtype=np.float64) * 0.25
msgs = {
    "nav_msgs/msg/Odometry": T["nav_msgs/msg/Odometry"](
        header=hdr(1700000000, 10000000, "odom"),
        child_frame_id="base_link",
        pose=T["geometry_msgs/msg/PoseWithCovariance"](
            pose=T["geometry_msgs/msg/Pose"](
                position=Pt(x=12.5, y=-3.25, z=0.125), orientation=Q(x=0.0, y=0.0, z=0.6, w=0.8)
            ),
            covariance=cov36,
        ),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T["geometry_msgs/msg/Twist"](
                linear=V3(x=8.0, y=0.1, z=0.0), angular=V3(x=0.0, y=0.0, z=0.02)
            ),
            covariance=cov36 * 2,
        ),
    ),
    "sensor_msgs/msg/Imu": T["sensor_msgs/msg/Imu"](
        header=hdr(42, 5, "imu_link"),
        orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0),
        orientation_covariance=np.array([-1.0] + [0.0] * 8),
        angular_velocity=V3(x=0.001, y=-0.002, z=0.05),
        angular_velocity_covariance=np.full(9, 0.01),
        linear_acceleration=V3(x=0.3, y=0.0, z=9.81),
        linear_acceleration_covariance=np.full(9, 0.1),
    ),
    "sensor_msgs/msg/NavSatFix": T["sensor_msgs/msg/NavSatFix"](
        header=hdr(5, 0, "gps"),
        status=T["sensor_msgs/msg/NavSatStatus"](status=2, service=9),
        latitude=50.7753,
        longitude=6.0839,
        altitude=201.5,
        position_covariance=np.array([0.04, 0, 0, 0, 0.04, 0, 0, 0, 0.25]),
        position_covariance_type=2,
    ),
    "sensor_msgs/msg/CameraInfo": T["sensor_msgs/msg/CameraInfo"](
        header=hdr(1, 0, "camera"),
        height=1200,
        width=1600,
        distortion_model="plumb_bob",
        d=np.array([-0.1, 0.01, 0.0, 0.0, 0.0]),
        k=np.array([2000.0, 0, 800, 0, 2000, 600, 0, 0, 1]),
        r=np.array([1.0, 0, 0, 0, 1, 0, 0, 0, 1]),
        p=np.array([2000.0, 0, 800, 0, 0, 2000, 600, 0, 0, 0, 1, 0]),
        binning_x=1,
        binning_y=2,
        roi=T["sensor_msgs/msg/RegionOfInterest"](
            x_offset=4, y_offset=8, height=100, width=200, do_rectify=True
        ),
    ),
}
print(json.dumps({
    k: {
        "le": bytes(ts.serialize_cdr(m, k)).hex(),
        "be": bytes(ts.serialize_cdr(m, k, little_endian=False)).hex(),
    }
    for k, m in msgs.items()
}))
