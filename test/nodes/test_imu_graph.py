"""Any 6-axis IMU through launch/imu.launch.py: a generic sensor_msgs/Imu publisher (not the
emulator) -> imu_recorder -> noise_analysis with axes all, each in its own process."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import yaml
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "test"))
from launch_scene import Scene  # noqa: E402

#: white noise density per axis: gyro rad/s/sqrt(Hz), accel m/s^2/sqrt(Hz) (the truth)
DENSITY = {"gyro_x": 1.0e-3, "gyro_y": 2.0e-3, "gyro_z": 3.0e-3, "accel_x": 2.0e-3, "accel_y": 4.0e-3,
           "accel_z": 6.0e-3}
N_FAST = 30_000      # 300 s at 100 Hz, published fast with synthetic stamps, then real time

PUBLISHER = r"""
import sys, time
import numpy as np
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu
density = [float(x) for x in sys.argv[1].split(",")]
n_fast = int(sys.argv[2])
rclpy.init()
node = Node("my_imu_driver")
pub = node.create_publisher(Imu, "/my_imu/data", QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE))
while pub.get_subscription_count() < 1:       # the recorder
    rclpy.spin_once(node, timeout_sec=0.1)
time.sleep(1.0)
rng = np.random.default_rng(11)
sd = np.array(density) * np.sqrt(100.0)       # per-sample sd at 100 Hz
m = Imu()
m.header.frame_id = "my_imu"
t0 = 1_700_000_000_000_000_000
k = 0
while rclpy.ok():
    y = rng.standard_normal(6) * sd
    t = t0 + k * 10_000_000
    m.header.stamp.sec, m.header.stamp.nanosec = t // 10**9, t % 10**9
    m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z = y[:3]
    m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z = y[3] , y[4], 9.80665 + y[5]
    pub.publish(m)
    k += 1
    if k % 500 == 0:
        print(f"published {k}", flush=True)
    time.sleep(0.0004 if k < n_fast else 0.01)
"""


def test_a_generic_six_axis_imu_gets_kalibr_yaml_parameters_covariances_and_simulation_on_every_axis(
        spawn, listener, ros_env, tmp_path):
    from diagnostic_msgs.msg import DiagnosticStatus
    from sensor_msgs.msg import Imu

    from gyro_allan.core.allan import allan_deviation
    from gyro_allan.core.fit import closed_loop_fraction
    from gyro_allan.report import load_model_json

    scene = Scene(REPO / "launch" / "imu.launch.py",
                  {"imu_topic": "/my_imu/data", "target_duration_s": "280", "output_dir": str(tmp_path / "o")},
                  tmp_path)
    assert scene.node("imu_recorder").params["target_duration_s"] == 280   # an integer: the node accepts it
    got: dict = {"params": None, "sim": [], "data": []}
    latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL, reliability=ReliabilityPolicy.RELIABLE)
    listener.create_subscription(DiagnosticStatus, "noise/parameters",
                                 lambda m: got.__setitem__("params", {kv.key: kv.value for kv in m.values}), latched)
    listener.create_subscription(Imu, "imu/simulated", got["sim"].append, 1000)
    listener.create_subscription(Imu, "imu/data", got["data"].append, 100)
    pub = spawn("my_imu", "-c", PUBLISHER, ",".join(str(DENSITY[k]) for k in DENSITY), str(N_FAST))
    scene.start(ros_env)
    try:
        listener.spin_for(150.0, until=lambda: got["params"] is not None)
        logs = "\n".join(f"--- {p.name}\n{p.text()[-2000:]}" for p in scene.processes) + pub.text()[-500:]
        assert got["params"] is not None, logs
        p = got["params"]
        keys = list(DENSITY)
        assert p["axes"] == ",".join(keys)
        for key in keys:
            unit = "rad_per_s_per_sqrtHz" if key.startswith("gyro") else "m_per_s2_per_sqrtHz"
            name = "angle_random_walk" if key.startswith("gyro") else "velocity_random_walk"
            assert abs(float(p[f"{key}.{name}_{unit}"]) / DENSITY[key] - 1) < 0.05, (key, p)
        kalibr = yaml.safe_load((tmp_path / "o" / "analysis" / "imu.yaml").read_text())
        assert kalibr["rostopic"] == "/my_imu/data"
        assert abs(kalibr["gyroscope_noise_density"] / DENSITY["gyro_z"] - 1) < 0.05
        assert abs(kalibr["accelerometer_noise_density"] / DENSITY["accel_z"] - 1) < 0.05
        assert kalibr["gyroscope_random_walk"] > 0 and kalibr["accelerometer_random_walk"] > 0

        got["sim"].clear()
        got["data"].clear()
        listener.spin_for(20.0)
        # imu/data: the input with the six fitted per-sample variances on the diagonals
        assert got["data"], "nothing on imu/data"
        d = got["data"][-1]
        for k, key in enumerate(keys):
            field = d.angular_velocity_covariance if k < 3 else d.linear_acceleration_covariance
            var_key = ("imu_angular_velocity_variance_rad2_s2" if k < 3 else "imu_linear_acceleration_variance_m2_s4")
            assert abs(field[4 * (k % 3)] / float(p[f"{key}.{var_key}"]) - 1) < 1e-6, key
        # imu/simulated: six axes whose Allan curves lie in each axis' fitted band
        sim = got["sim"]
        assert len(sim) > 1500, len(sim)
        series = {"gyro_x": [m.angular_velocity.x for m in sim], "gyro_y": [m.angular_velocity.y for m in sim],
                  "gyro_z": [m.angular_velocity.z for m in sim], "accel_x": [m.linear_acceleration.x for m in sim],
                  "accel_y": [m.linear_acceleration.y for m in sim], "accel_z": [m.linear_acceleration.z for m in sim]}
        for key, y in series.items():
            model = load_model_json(p[f"{key}.model_json"])
            frac = closed_loop_fraction(model, allan_deviation(np.array(y), 100.0, "octave"))
            assert frac >= 0.95, (key, frac)
        for proc in scene.processes:
            assert "Traceback" not in proc.text(), proc.text()
    finally:
        scene.stop()
    for proc in scene.processes:
        assert proc.proc.returncode == 0, (proc.name, proc.text()[-2000:])

