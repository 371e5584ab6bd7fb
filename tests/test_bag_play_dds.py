"""A played bag drives a fresh deviation node to the deviations the live graph measured.

The live graph (simulator, tables, deviation node, commander) juggles while `ros2 bag record`
records the deviation node's inputs and its output. Then, with the graph stopped, a fresh
deviation node is fed by `ros2 bag play --topics <inputs>` and its output recorded again: every
deviation must equal the recorded one within 1e-9 rad.

The deviation node needs no --clock: a deviation depends only on the stamps of the samples and
of the scheduled impacts; its clock only times the give-up check, which it carries over to the
samples' time by the offset seen at the last sample (so a bag played at rate 1 works as live).

Found: the live node's joint-state subscription is best effort with depth 5, so under load it
can lose samples the recorder got (seen once: impact 7 bracketed by samples 15 ms apart live,
5 ms in the replay, delta_phi 8.3e-6 rad apart). Such an impact is checked against the bag's
two samples of the live gap instead; every other one must match within 1e-9 (measured: 0).
"""

from __future__ import annotations

from pathlib import Path
import signal
import subprocess
import time
from typing import Any

from graph_harness import Graph, build_tables, observed_graph, start_planner
import pytest
from rosbags.highlevel import AnyReader

pytestmark = [pytest.mark.ros, pytest.mark.slow]

INPUTS = ('/sbj/joint_states', '/sbj/impact_schedule')
OUTPUT = '/sbj/impact_deviation'
DEVIATIONS = 25


class Recorder:
    """`ros2 bag record` with its log in a file."""

    def __init__(self, out: Path, *topics: str) -> None:
        self.log_path = out.with_suffix('.log')
        self.log_file = self.log_path.open('w')
        self.proc = subprocess.Popen(['ros2', 'bag', 'record', '-o', str(out), *topics],
                                     stdout=self.log_file, stderr=subprocess.STDOUT)

    def log(self) -> str:
        return self.log_path.read_text(errors='replace')

    def wait_subscribed(self, *topics: str, timeout_s: float = 30.0) -> None:
        deadline = time.monotonic() + timeout_s
        while not all(f"Subscribed to topic '{t}'" in self.log() for t in topics):
            assert time.monotonic() < deadline, f'the recorder never subscribed:\n{self.log()}'
            time.sleep(0.05)

    def stop(self) -> None:
        self.proc.send_signal(signal.SIGINT)
        assert self.proc.wait(timeout=30) == 0, self.log()
        self.log_file.close()


def messages_in(bag: Path, topic: str, msg_type: Any) -> list[Any]:
    """Return a topic's messages from a bag, deserialized with rclpy, in order."""
    from rclpy.serialization import deserialize_message

    with AnyReader([bag]) as reader:
        connections = [c for c in reader.connections if c.topic == topic]
        return [deserialize_message(bytes(data), msg_type)
                for _, _, data in reader.messages(connections)]


def deviations_in(bag: Path) -> dict[int, Any]:
    """Return the bag's ImpactDeviation messages by impact index."""
    from sbj_interfaces.msg import ImpactDeviation

    return {m.impact_index: m for m in messages_in(bag, OUTPUT, ImpactDeviation)}


def offline_deviations(samples: list[Any], schedule: Any, gap_s: float
                       ) -> list[tuple[float, float]]:
    """Compute the deviations of every pair of the bag's samples around the impact gap_s apart.

    With the gap of two consecutive samples there is one such pair: what a node given every
    sample computes. With a wider gap, the node lost the samples in between, and which ones it
    lost (before or after the impact) is not known: each candidate pair gives one deviation.
    """
    from sbj_planner.deviation import mirrored_deviation, state_at
    from sbj_ros.convert import to_seconds

    t = to_seconds(schedule.impact_time)
    found = []
    for before in samples:
        if before.t > t:
            break
        after = next((s for s in samples if abs(s.t - before.t - gap_s) < 1e-9), None)
        if after is not None and after.t >= t:
            phi, phi_dot = state_at(before, after, t)
            found.append(mirrored_deviation(phi, phi_dot, schedule.side, schedule.amplitude))
    assert found, f'no two samples {gap_s} s apart around impact {schedule.impact_index}'
    return found


def wait_for_log(graph: Graph, name: str, text: str, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while text not in graph.log(name):
        assert time.monotonic() < deadline, f'{name} never logged {text!r}:\n{graph.log(name)}'
        time.sleep(0.05)


def test_played_inputs_reproduce_the_recorded_deviations(tmp_path: Path) -> None:
    build_tables([20.0])
    live_bag = tmp_path / 'live'
    recorder = Recorder(live_bag, *INPUTS, OUTPUT)
    try:
        with observed_graph(tmp_path) as (graph, observer):
            start_planner(graph, [20.0])
            graph.start('sim', 'sbj_sim', 'sim_node')
            observer.wait_for(lambda: len(observer.deviations) >= DEVIATIONS, 150.0,
                              f'{DEVIATIONS} deviations', graph)
    finally:
        recorder.stop()
    recorded = deviations_in(live_bag)
    assert len(recorded) >= DEVIATIONS

    replay_bag = tmp_path / 'replayed'
    graph = Graph(tmp_path)
    # SCHED_FIFO for the replay's receiving side too (the tests run as root; elsewhere the node
    # warns and runs normally): a starved best-effort subscriber drops the samples it is fed.
    graph.start('fresh_deviation', 'sbj_planner', 'deviation_node', '-p', 'priority:=20')
    try:
        wait_for_log(graph, 'fresh_deviation', 'deviation node up', 60.0)
        replay_recorder = Recorder(replay_bag, OUTPUT)
        try:
            replay_recorder.wait_subscribed(OUTPUT)
            # --delay: time for the player's publishers to match the deviation node's
            # subscriptions; --wait-for-all-acked: the last schedules are delivered before exit.
            player = subprocess.run(
                ['ros2', 'bag', 'play', str(live_bag), '--topics', *INPUTS, '-d', '6',
                 '--wait-for-all-acked', '5000', '--priority', '20'],
                capture_output=True, text=True, timeout=600)
            assert player.returncode == 0, player.stderr
        finally:
            replay_recorder.stop()
    finally:
        assert graph.stop('fresh_deviation') == 0, graph.log('fresh_deviation')
    replayed = deviations_in(replay_bag)

    from sbj_interfaces.msg import ImpactSchedule
    from sbj_planner.deviation import StateSample
    from sbj_ros.convert import pendulum_of
    from sensor_msgs.msg import JointState

    samples = sorted((StateSample(*sample) for msg in messages_in(live_bag, INPUTS[0], JointState)
                      if (sample := pendulum_of(msg)) is not None), key=lambda x: x.t)
    schedules = {m.impact_index: m for m in messages_in(live_bag, INPUTS[1], ImpactSchedule)}

    def error_of(deviation: Any, expected: tuple[float, float]) -> float:
        return max(abs(deviation.delta_phi - expected[0]),
                   abs(deviation.delta_phi_dot - expected[1]))

    # Each deviation of the played node is that of two of the bag's samples at its sample gap
    # (consecutive ones, unless its best-effort subscription lost some on a starved machine).
    for index, again in replayed.items():
        errors = [error_of(again, candidate) for candidate in
                  offline_deviations(samples, schedules[index], again.sample_gap)]
        assert min(errors) <= 1e-9, (index, again.sample_gap, errors)
    common = sorted(recorded.keys() & replayed.keys())
    # The recorder may have subscribed to the schedule a moment after the first one went out.
    assert len(common) >= len(recorded) - 1, (sorted(recorded), sorted(replayed))
    from sbj_ros.convert import to_seconds

    def consecutive_gap(index: int) -> float:
        """Return the spacing of the bag's two consecutive samples around an impact."""
        t = to_seconds(schedules[index].impact_time)
        after = next(i for i, s in enumerate(samples) if s.t >= t)
        return samples[after].t - samples[after - 1].t

    # From the same two samples: both nodes bracketed the impact with consecutive samples (the
    # sim's sample spacing varies with its own scheduling, so the gap says which pair).
    same = [i for i in common if max(abs(recorded[i].sample_gap - consecutive_gap(i)),
                                     abs(replayed[i].sample_gap - consecutive_gap(i))) < 1e-6]
    lost = [i for i in common if i not in same]
    largest = max(error_of(recorded[i], (replayed[i].delta_phi, replayed[i].delta_phi_dot))
                  for i in same)
    print(f'deviation replay: {len(recorded)} recorded, {len(replayed)} replayed, '
          f'{len(common)} in both; {len(same)} from the same two samples, largest difference '
          f'{largest:.3g} (rad, rad/s); {len(lost)} where the live node had lost samples '
          f'(sample gaps {[round(recorded[i].sample_gap * 1e3) for i in lost]} ms)')
    for index in same:
        live, again = recorded[index], replayed[index]
        assert abs(live.delta_phi - again.delta_phi) <= 1e-9, index
        assert abs(live.delta_phi_dot - again.delta_phi_dot) <= 1e-9, index
        assert (live.side, live.amplitude, live.header.stamp) == (
            again.side, again.amplitude, again.header.stamp), index
    # Where a node's best-effort subscription (depth 5) lost samples that the recorder got, its
    # deviation is the one of two samples it had: reproduced from the bag too.
    for index in lost:
        errors = [error_of(recorded[index], candidate) for candidate in offline_deviations(
            samples, schedules[index], recorded[index].sample_gap)]
        assert min(errors) <= 1e-9, (index, recorded[index].sample_gap, errors)
    assert len(same) >= 0.8 * len(common), f'the live node lost samples at {lost}'
