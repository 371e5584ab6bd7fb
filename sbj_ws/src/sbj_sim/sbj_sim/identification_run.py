"""Identification runs on the simulated robot: free swings with the paddle held, as bags.

Section II.B identifies the model from swings recorded with a non-moving paddle at several
positions. The plant swings freely from a release angle with the paddle held still (no
trajectory: the limiter holds it), its encoders sample the swing as a driver would, and the
samples go into one MCAP bag per paddle position as /sbj/joint_states, which
`ros2 run sbj_analysis identify` reads.
"""

from __future__ import annotations

from collections.abc import Sequence
import math
from pathlib import Path

import numpy as np
from sbj_model import ModelParams

from sbj_sim.plant import Plant, PlantConfig, SensorConfig

JOINT_STATE = 'sensor_msgs/msg/JointState'


def record_identification_runs(true_params: ModelParams, out: Path, *,
                               paddle_positions: Sequence[float] = (0.02, 0.09, 0.16),
                               release_deg: float = 25.0, duration_s: float = 20.0,
                               rate_hz: float = 200.0, encoder_noise_deg: float = 0.0,
                               seed: int = 0) -> list[Path]:
    """Record one bag per paddle position under out/; return the bag folders."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    if out.exists() and any(out.iterdir()):
        raise FileExistsError(f'{out} exists and is not empty; choose another folder')
    store = get_typestore(Stores.ROS2_JAZZY)
    JointState = store.types[JOINT_STATE]  # noqa: N806 (a message class)
    Header = store.types['std_msgs/msg/Header']  # noqa: N806
    Time = store.types['builtin_interfaces/msg/Time']  # noqa: N806
    bags = []
    for k, z_p in enumerate(paddle_positions):
        config = PlantConfig(seed=seed + k, sensors=SensorConfig(
            rate_hz=1000.0, angle_noise_deg=encoder_noise_deg))
        plant = Plant(true_params, config,
                      initial_state=[math.radians(release_deg), 0.0, float(z_p), 0.0])
        m = plant.advance(duration_s).measurements
        every = max(1, round(1000.0 / rate_hz))
        path = out / f'identification_z{1000 * z_p:03.0f}mm'
        with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
            connection = writer.add_connection('/sbj/joint_states', JOINT_STATE,
                                               typestore=store)
            for i in range(0, len(m), every):
                t = 100.0 + float(m.t[i])
                ns = round(t * 1e9)
                msg = JointState(
                    header=Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9),
                                  frame_id=''),
                    name=['pendulum_joint', 'paddle_joint'],
                    position=np.array([m.phi[i], m.z_p[i]]),
                    velocity=np.array([m.phi_dot[i], m.z_p_dot[i]]), effort=np.array([]))
                writer.write(connection, ns, store.serialize_cdr(msg, JOINT_STATE))
        bags.append(path)
    return bags
