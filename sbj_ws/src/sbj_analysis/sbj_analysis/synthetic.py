"""Synthetic bags with known contents, for the tests and benchmarks of this package.

`write_juggling_bag` writes every topic of the graph (joint states of a known swing with known
deviations injected at known nominal impacts, the schedule, the deviation node's output, the
commander status, the ball, the paddle trajectories) with our sbj_interfaces types registered
from their .msg files, so the bag carries their definitions like a real recording.
`write_identification_bag` integrates a "true" robot with the paddle held and writes encoder-
quantised joint states. Both write real rosbag2 MCAP bags with rosbags' Writer; no ROS needed.
"""

from __future__ import annotations

from collections.abc import Collection, Sequence
import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np

from sbj_analysis.bagio import interface_msg_dir
from sbj_analysis.topics import (
    BALL_CONTACT,
    BALL_DROPPED,
    BALL_FLIGHT,
    BALL_STATE,
    COMMANDER_STATUS,
    IMPACT_DEVIATION,
    IMPACT_SCHEDULE,
    JOINT_STATES,
    PADDLE_JOINT,
    PADDLE_TRAJECTORY,
    PENDULUM_JOINT,
    TRACE,
)

ENCODER_COUNTS = 2**16

_TYPES = {
    JOINT_STATES: 'sensor_msgs/msg/JointState',
    IMPACT_SCHEDULE: 'sbj_interfaces/msg/ImpactSchedule',
    IMPACT_DEVIATION: 'sbj_interfaces/msg/ImpactDeviation',
    COMMANDER_STATUS: 'sbj_interfaces/msg/CommanderStatus',
    BALL_STATE: 'sbj_interfaces/msg/BallState',
    PADDLE_TRAJECTORY: 'trajectory_msgs/msg/JointTrajectory',
    TRACE: 'sbj_interfaces/msg/PathTrace',
}


def typestore_with_interfaces(msg_dir: Path | None = None) -> Any:
    """Return the ROS 2 Jazzy typestore with the sbj_interfaces messages registered."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    folder = msg_dir or interface_msg_dir()
    if folder is None:
        raise FileNotFoundError('the sbj_interfaces .msg files were found neither in the source '
                                'tree nor in the install space')
    store = get_typestore(Stores.ROS2_JAZZY)
    types: dict[str, Any] = {}
    for file in sorted(Path(folder).glob('*.msg')):
        types.update(get_types_from_msg(file.read_text(encoding='utf-8'),
                                        f'sbj_interfaces/msg/{file.stem}'))
    store.register(types)
    return store


class _Messages:
    """Message factories of one typestore."""

    def __init__(self, store: Any) -> None:
        self.store = store
        self.t = store.types

    def time(self, seconds: float) -> Any:
        total = round(seconds * 1e9)
        return self.t['builtin_interfaces/msg/Time'](sec=total // 1_000_000_000,
                                                     nanosec=total % 1_000_000_000)

    def duration(self, seconds: float) -> Any:
        total = round(seconds * 1e9)
        return self.t['builtin_interfaces/msg/Duration'](sec=total // 1_000_000_000,
                                                         nanosec=total % 1_000_000_000)

    def header(self, seconds: float) -> Any:
        return self.t['std_msgs/msg/Header'](stamp=self.time(seconds), frame_id='')

    def joint_state(self, t: float, phi: float, phi_dot: float, z_p: float, z_p_dot: float
                    ) -> Any:
        return self.t['sensor_msgs/msg/JointState'](
            header=self.header(t), name=[PENDULUM_JOINT, PADDLE_JOINT],
            position=np.array([phi, z_p]), velocity=np.array([phi_dot, z_p_dot]),
            effort=np.array([], dtype=float))


def _write(path: Path, store: Any, records: list[tuple[float, str, Any]]) -> Path:
    from rosbags.rosbag2 import StoragePlugin, Writer

    records.sort(key=lambda r: r[0])
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connections = {}
        for _, topic, _ in records:
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, _TYPES[topic], typestore=store)
        for t, topic, msg in records:
            writer.write(connections[topic], round(t * 1e9),
                         store.serialize_cdr(msg, _TYPES[topic]))
    return path


# --- a juggling run ---------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class SyntheticImpact:
    """An injected nominal impact: index, time [s], side, amplitude [rad], deviation."""

    index: int
    time: float
    side: int
    amplitude: float
    delta_phi: float
    delta_phi_dot: float


@dataclasses.dataclass(frozen=True)
class JugglingTruth:
    """What `write_juggling_bag` injected."""

    path: Path
    impacts: list[SyntheticImpact]
    push_index: int | None
    push_half_swings: int | None
    latencies: list[float]
    drop_time: float | None
    drop_impacts: int | None
    fallback_reasons: list[str]
    active_step_time: float | None
    node_errors: dict[int, tuple[float, float]]
    start: float
    end: float
    #: impacts with /sbj/trace records (0 unless written with trace=True)
    traced: int = 0


def _smoothstep(s: np.ndarray) -> np.ndarray:
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s**2)


def _smoothstep_rate(s: np.ndarray) -> np.ndarray:
    inside = (s > 0.0) & (s < 1.0)
    return np.where(inside, 30.0 * s**2 * (1.0 - s) ** 2, 0.0)


def swing(t: np.ndarray, impacts: Sequence[SyntheticImpact], flight_time: float,
          width: float = 0.25) -> tuple[np.ndarray, np.ndarray]:
    """Return phi, phi' of the synthetic swing with the deviations added as smooth bumps.

    A bump of width 0.25 s keeps phi''' small (like the physical swing), so the deviation
    interpolated from 200 Hz samples is within 0.02 deg/s of the analytic one.
    """
    times = np.array([i.time for i in impacts])
    amplitudes = np.array([i.amplitude for i in impacts])
    k = np.clip(np.searchsorted(times, t, side='right') - 1, 0, len(impacts) - 2)
    s = (t - times[k]) / flight_time
    a = amplitudes[k] + (amplitudes[k + 1] - amplitudes[k]) * _smoothstep(s)
    a_dot = (amplitudes[k + 1] - amplitudes[k]) * _smoothstep_rate(s) / flight_time
    omega = math.pi / flight_time
    phase = omega * (t - times[0])
    phi = a * np.cos(phase)
    phi_dot = a_dot * np.cos(phase) - a * omega * np.sin(phase)
    for impact in impacts:
        tau = t - impact.time
        near = np.abs(tau) < 5.0 * width
        g = np.exp(-(tau[near] / width) ** 2)
        g_dot = -2.0 * tau[near] / width**2 * g
        h = tau[near] * g
        h_dot = g + tau[near] * g_dot
        phi[near] += impact.side * (impact.delta_phi * g + impact.delta_phi_dot * h)
        phi_dot[near] += impact.side * (impact.delta_phi * g_dot + impact.delta_phi_dot * h_dot)
    return phi, phi_dot


def write_juggling_bag(path: str | Path, *, n_impacts: int = 48, rate_hz: float = 200.0,
                       flight_time: float = 0.9375, start: float = 1000.0,
                       amplitude_deg: float = 20.0, step_to_deg: float | None = 21.0,
                       step_at: int = 24, push_at: int | None = 30, drop_at: int | None = 40,
                       fallbacks_at: Sequence[int] = (10, 35),
                       node_errors: dict[int, tuple[float, float]] | None = None,
                       topics: Collection[str] | None = None, trace: bool = False,
                       seed: int = 7) -> JugglingTruth:
    """Write a juggling bag with every topic of the graph; return what was injected.

    The deviations are drawn like the paper's V.A (mean +0.05 deg, std 0.18 deg; -0.36 deg/s,
    1.01 deg/s) and kept inside (23); at `push_at` a push of (3.9 deg, -53.5 deg/s) decays
    back inside (23) in three half-swings. node_errors adds (rad, rad/s) to the deviation
    node's published value at those impacts; `topics` restricts what is written. With
    `trace`, every impact also gets the /sbj/trace records of the deviation node, the
    commander, the table server (not at a fallback) and the simulator, their hops between the
    impact and the trajectory's arrival (see `_trace_records`).
    """
    rng = np.random.default_rng(seed)
    store = typestore_with_interfaces()
    m = _Messages(store)
    tau = 0.05
    first = start + 0.5013
    dphi = np.clip(rng.normal(math.radians(0.05), math.radians(0.18), n_impacts),
                   -math.radians(0.45), math.radians(0.45))
    dphid = np.clip(rng.normal(math.radians(-0.36), math.radians(1.01), n_impacts),
                    -math.radians(2.8), math.radians(2.8))
    push_half_swings = None
    if push_at is not None:
        recovery = [(3.9, -53.5), (1.3, -14.0), (0.35, -4.2)]
        for k, (a, b) in enumerate(recovery):
            dphi[push_at + k] = math.radians(a)
            dphid[push_at + k] = math.radians(b)
        push_half_swings = len(recovery)
    amplitudes = [math.radians(step_to_deg if step_to_deg is not None and i >= step_at
                               else amplitude_deg) for i in range(n_impacts)]
    planned = [SyntheticImpact(i, first + i * flight_time, 1 if i % 2 == 0 else -1,
                               amplitudes[i], float(dphi[i]), float(dphid[i]))
               for i in range(n_impacts)]
    # The deviations as the analytic swing has them at the impact times (the wide bumps of the
    # neighbours leak in below 1e-6 rad): the truth the analysis must find.
    times = np.array([i.time for i in planned])
    phi_i, phi_dot_i = swing(times, planned, flight_time)
    impacts = [dataclasses.replace(i, delta_phi=float(i.side * phi_i[n] - i.amplitude),
                                   delta_phi_dot=float(i.side * phi_dot_i[n]))
               for n, i in enumerate(planned)]
    end = impacts[-1].time + 0.6
    records: list[tuple[float, str, Any]] = []

    t = np.arange(start, end, 1.0 / rate_hz)
    phi, phi_dot = swing(t, planned, flight_time)
    z_p = 0.10 + 0.04 * np.sin(math.pi * (t - first) / flight_time)
    z_p_dot = 0.04 * math.pi / flight_time * np.cos(math.pi * (t - first) / flight_time)
    for k in range(t.size):
        records.append((float(t[k]) + 0.0004, JOINT_STATES,
                        m.joint_state(float(t[k]), float(phi[k]), float(phi_dot[k]),
                                      float(z_p[k]), float(z_p_dot[k]))))

    errors = dict(node_errors or {})
    latencies: list[float] = []
    fallbacks = 0
    reasons: list[str] = []
    active_step_time = None
    for i, impact in enumerate(impacts):
        published = impacts[i - 1].time + 0.004 if i else start + 0.2
        records.append((published, IMPACT_SCHEDULE, store.types[_TYPES[IMPACT_SCHEDULE]](
            header=m.header(published), impact_time=m.time(impact.time), side=impact.side,
            amplitude=impact.amplitude, impact_index=impact.index)))
        error = errors.get(i, (0.0, 0.0))
        records.append((impact.time + 0.006, IMPACT_DEVIATION,
                        store.types[_TYPES[IMPACT_DEVIATION]](
                            header=m.header(impact.time), side=impact.side,
                            amplitude=impact.amplitude,
                            delta_phi=impact.delta_phi + error[0],
                            delta_phi_dot=impact.delta_phi_dot + error[1],
                            impact_index=impact.index, sample_gap=1.0 / rate_hz)))
        latency = 0.008 + 0.004 * float(rng.random())
        latencies.append(latency)
        arrival = impact.time + latency
        knots = np.linspace(0.0, flight_time - 2 * tau, 6)
        points = [store.types['trajectory_msgs/msg/JointTrajectoryPoint'](
            positions=np.array([0.10 + 0.03 * math.sin(math.pi * x / flight_time)]),
            velocities=np.array([0.0]), accelerations=np.array([0.0]), effort=np.array([]),
            time_from_start=m.duration(float(x))) for x in knots]
        records.append((arrival, PADDLE_TRAJECTORY, store.types[_TYPES[PADDLE_TRAJECTORY]](
            header=m.header(impact.time + tau), joint_names=[PADDLE_JOINT], points=points)))
        if i in fallbacks_at:
            fallbacks += 1
            reasons.append(f'table answer late: {2.0 + i / 10:.1f} ms late')
        target = amplitudes[-1] if step_to_deg is not None and i >= step_at - 4 else amplitudes[0]
        if active_step_time is None and i + 1 < n_impacts and amplitudes[i + 1] != amplitudes[0]:
            active_step_time = arrival
        next_amplitude = amplitudes[min(i + 1, n_impacts - 1)]
        records.append((arrival + 0.0005, COMMANDER_STATUS, store.types[_TYPES[COMMANDER_STATUS]](
            header=m.header(arrival + 0.0005), mode='juggling', feedback='nearest',
            active_amplitude_deg=math.degrees(next_amplitude),
            target_amplitude_deg=math.degrees(target), impact_count=i + 1,
            fallbacks=fallbacks, last_fallback_reason=reasons[-1] if reasons else '',
            table_answers=i + 1 - fallbacks, online_answers=0, online_misses=0)))
        if trace:
            sample = start + math.ceil((impact.time - start) * rate_hz) / rate_hz
            records += _trace_records(m, impact.time, sample, arrival, impact.time + tau,
                                      fell_back=i in fallbacks_at)

    drop_time = drop_impacts = None
    ball_t = np.arange(start, end, 0.02)
    launched_at = 0
    phase_at = np.full(ball_t.size, BALL_FLIGHT)
    count_at = np.zeros(ball_t.size, dtype=int)
    for n, tb in enumerate(ball_t):
        done = sum(1 for i in impacts if i.time <= tb)
        if drop_at is not None and tb >= impacts[drop_at].time + 0.3:
            if tb < impacts[min(drop_at + 4, n_impacts - 1)].time:
                phase_at[n] = BALL_DROPPED
                count_at[n] = drop_at + 1
                if drop_time is None:
                    drop_time, drop_impacts = float(tb), drop_at + 1
                continue
            launched_at = drop_at + 4
        count_at[n] = max(0, done - launched_at)
        if any(abs(tb - i.time) < 0.011 for i in impacts):
            phase_at[n] = BALL_CONTACT
    for n, tb in enumerate(ball_t):
        records.append((float(tb) + 0.0003, BALL_STATE, store.types[_TYPES[BALL_STATE]](
            header=m.header(float(tb)),
            position=store.types['geometry_msgs/msg/Point'](
                x=0.3 * math.cos(math.pi * (tb - first) / flight_time), y=0.5, z=0.0),
            velocity=store.types['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0),
            phase=int(phase_at[n]), impacts=int(count_at[n]))))
    if topics is not None:
        records = [r for r in records if r[1] in topics]
    _write(Path(path), store, records)
    return JugglingTruth(Path(path), impacts, push_at, push_half_swings, latencies, drop_time,
                         drop_impacts, reasons, active_step_time, errors, start, end,
                         traced=n_impacts if trace else 0)


def _trace_records(m: _Messages, impact: float, sample: float, arrival: float,
                   plan_start: float, *, fell_back: bool) -> list[tuple[float, str, Any]]:
    """Return the /sbj/trace records of one impact, as the graph's nodes write them.

    `sample` is the first joint state after the impact, `arrival` the trajectory's receive
    time in the bag; the hops between follow in path order, fixed fractions of a millisecond
    apart (the plan is published at least 0.2 ms after the answer, received at `arrival`).
    """
    ms = 1e-3
    received = sample + 0.4 * ms
    published = received + 0.3 * ms
    at_commander = published + 0.5 * ms
    request = at_commander + 0.2 * ms
    commander: list[tuple[str, float]] = [('deviation_received', at_commander),
                                          ('request_sent', request)]
    tables: list[tuple[str, float]] = []
    if fell_back:
        decided = request + 2.0 * ms
        commander.append(('fallback', decided))
    else:
        tables = [('request_received', request + 0.4 * ms), ('answer_ready', request + 1.4 * ms)]
        decided = request + 1.8 * ms
        commander.append(('answer_received', decided))
    plan = max(decided + 0.2 * ms, arrival - 0.3 * ms)
    commander.append(('plan_published', plan))
    plant = [('plan_received', max(arrival, plan + 0.1 * ms))]
    plant.append(('plan_queued', plant[0][1] + 0.2 * ms))
    record_type = m.t[_TYPES[TRACE]]

    def record(node: str, stamp: float, start: float, hops: list[tuple[str, float]]
               ) -> tuple[float, str, Any]:
        return (hops[-1][1] + 0.1 * ms, TRACE, record_type(
            header=m.header(stamp), plan_start=m.time(start), node=node,
            hops=[h for h, _ in hops], times=[m.time(t) for _, t in hops]))

    records = [record('deviation', impact, 0.0, [('sample_measured', sample),
                                                 ('sample_received', received),
                                                 ('deviation_published', published)]),
               record('commander', impact, plan_start, commander),
               record('sim', 0.0, plan_start, plant)]
    if tables:
        records.append(record('tables', impact, 0.0, tables))
    return records


# --- identification runs ----------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class IdentificationRun:
    """One held-paddle swing: paddle position [m], release angle [rad], length [s]."""

    z_p: float
    phi0: float
    duration: float


def quantise(values: np.ndarray, quantum: float) -> np.ndarray:
    """Return values rounded to whole counts of `quantum`."""
    return np.round(values / quantum) * quantum


def write_identification_bag(path: str | Path, true_params: Any, run: IdentificationRun, *,
                             rate_hz: float = 200.0, start: float = 100.0,
                             noise_counts: float = 0.3, seed: int = 0) -> Path:
    """Integrate the true robot with the paddle held and write its quantised joint states.

    The pendulum encoder has ENCODER_COUNTS counts per revolution (Gaussian noise of
    noise_counts counts before rounding); the paddle position is rounded to 1 um.
    """
    import sbj_model

    rng = np.random.default_rng(seed)
    store = typestore_with_interfaces()
    m = _Messages(store)
    n = round(run.duration * rate_hz) + 1
    trajectory = sbj_model.integrate_constant_control(
        true_params, [run.phi0, 0.0, run.z_p, 0.0], 0.0, (n - 1) / rate_hz, n_samples=n,
        rtol=1e-11, atol=1e-12)
    quantum = 2.0 * math.pi / ENCODER_COUNTS
    states = trajectory.states
    phi = quantise(states[:, 0] + rng.normal(0.0, noise_counts * quantum, n), quantum)
    phi_dot = states[:, 1] + rng.normal(0.0, 2e-3, n)
    z_p = quantise(states[:, 2] + rng.normal(0.0, 1e-6, n), 1e-6)
    records: list[tuple[float, str, Any]] = []
    for k in range(n):
        t = start + float(trajectory.t[k])
        records.append((t + 0.0003, JOINT_STATES,
                        m.joint_state(t, float(phi[k]), float(phi_dot[k]), float(z_p[k]), 0.0)))
    return _write(Path(path), store, records)
