"""The driver core against the emulator on a virtual bus: no ROS graph."""

from __future__ import annotations

import itertools
import math
import time
from typing import Any

import pytest
from sbj_driver.cia402 import MODE_CSP, DriveState
from sbj_driver.config import EncoderSource
from sbj_driver.controller import DriverState
from sbj_driver.emulator import FaultKind
from sbj_driver.errors import BringUpError
from sbj_model.trajectory import PaddleTrajectory


@pytest.mark.parametrize('source', [EncoderSource.CANOPEN_ENCODER, EncoderSource.DRIVE_AUX])
def test_bring_up_reaches_operation_enabled_in_csp(rig_factory: Any,
                                                   source: EncoderSource) -> None:
    rig = rig_factory(encoder_source=source, angle_rad=-0.3, encoder_zero_offset_counts=100)
    started = time.monotonic()
    rig.controller.bring_up()
    assert time.monotonic() - started < 0.5
    drive = rig.emulator.drive
    assert rig.controller.state is DriverState.ENABLED
    assert rig.controller.drive_state is DriveState.OPERATION_ENABLED
    assert drive.state is DriveState.OPERATION_ENABLED and drive.mode == MODE_CSP
    # The mapping the driver configured by SDO, as the emulated drive holds it.
    tpdo, rpdo = drive.node.tpdo[1], drive.node.rpdo[1]
    assert [v.index for v in tpdo.map] == [0x6041, 0x6064] and tpdo.trans_type == 1
    assert [v.index for v in rpdo.map] == [0x6040, 0x607A] and rpdo.trans_type == 1
    aux = drive.node.tpdo[2]
    assert aux.enabled is (source is EncoderSource.DRIVE_AUX)
    assert drive.node.sdo[0x607D][2].raw == 180_000  # the stroke as software limits
    assert drive.node.sdo[0x60C2][1].raw == 1 and drive.node.sdo[0x60C2][2].raw == -3
    rig.wait(lambda: rig.controller.measurement is not None, 1.0, 'a measurement')
    measured = rig.controller.measurement
    resolution = 2 * math.pi / rig.config.encoder_counts_per_rev
    assert measured.phi == pytest.approx(-0.3, abs=resolution)  # negative: the reading wrapped
    assert measured.z_p == pytest.approx(0.10, abs=1e-6)
    assert not [e for e in rig.events if e[0] == 'error']


def test_tracking_stays_within_the_following_error(rig: Any, cosine: Any) -> None:
    start = time.time() + 0.03
    trajectory = cosine(start, 0.6)
    assert rig.controller.accept_trajectory(trajectory) is None
    rig.wait(lambda: time.time() > trajectory.end_time_s + 0.05, 2.0, 'the trajectory to end')
    records = rig.records_between(start + 0.02, trajectory.end_time_s)
    assert len(records) > 400
    errors = [abs(r.z - trajectory.sample(r.t).position) for r in records]
    window_m = rig.emulator.drive.node.sdo[0x6065].raw / rig.config.paddle_counts_per_meter
    assert max(errors) < window_m
    # Peak speed 0.28 m/s: the lag of 0.5 ms leaves about 0.15 mm; a SYNC late by several
    # periods on a loaded machine holds the demand meanwhile, hence only the median here.
    assert sorted(errors)[len(errors) // 2] < 2e-4
    assert rig.emulator.drive.error_code == 0
    assert rig.controller.state is DriverState.ENABLED
    stats = rig.controller.limiter_stats  # 'stale' counts the hold after the end
    counters = rig.controller.counters()
    # The limiter never clamps while the cycle keeps time. After skipped SYNCs the drive has
    # bridged them at its last velocity (controller._bridge; held, past the bridging) while the
    # trajectory curved on: the limiter rejoins it from that bridged state within a_max and
    # v_max, and those cycles count as clamps. (Fresh clones on a 2-core machine showed 1 and
    # 2 acceleration clamps after 16 and 7 bridged skips, none beyond the bridging: the rule
    # that allowed clamps only past the bridging was wrong, not the controller.) A clamp
    # without any skipped SYNC fails, with the counters.
    if counters['skipped_syncs'] == 0:
        assert stats['position'] == stats['velocity'] == stats['acceleration'] == 0, (
            f'{stats} {counters}')
    # The measurements follow too (stamped with the SYNC time).
    late = [s for s in rig.samples if start + 0.05 < s.stamp_s < trajectory.end_time_s]
    assert late and max(abs(s.z_p - trajectory.sample(s.stamp_s).position) for s in late) \
        < window_m


def test_a_malicious_trajectory_never_produces_an_out_of_limit_target(rig: Any) -> None:
    limits = rig.config.limits
    now = time.time()
    nasty = PaddleTrajectory.from_points(now + 0.01, [0.0, 0.02, 0.04, 0.3],
                                         [0.5, -0.2, 1e6, 0.05], [50.0, -1e3, 0.0, 40.0])
    assert rig.controller.accept_trajectory(nasty) is None
    # A jump every 20 ms between the stroke's ends at 10 m/s, each replacing the last.
    for k in range(15):
        t0 = time.time() + 0.02
        z = limits.z_max + 0.1 if k % 2 else limits.z_min - 0.1
        jump = PaddleTrajectory.from_points(t0, [0.0, 0.05], [z, -z], [10.0, -10.0])
        assert rig.controller.accept_trajectory(jump) is None
        time.sleep(0.02)
    with pytest.raises(ValueError, match='not finite'):
        PaddleTrajectory.from_points(now, [0.0, 1.0], [0.1, math.nan], [0.0, 0.0])
    assert 'stale trajectory refused' in rig.controller.accept_trajectory(
        PaddleTrajectory.from_points(now - 1.0, [0.0, 0.5], [0.1, 0.1], [0.0, 0.0]))
    time.sleep(0.1)
    cpm = rig.config.paddle_counts_per_meter
    period = rig.config.period_s
    records = [r for r in rig.records_between(now, time.time())
               if r.state == DriveState.OPERATION_ENABLED.value]
    assert len(records) > 300
    targets = [r.target_counts for r in records]
    assert min(targets) >= round(limits.z_min * cpm) and max(targets) <= round(limits.z_max * cpm)
    # Consecutive SYNCs one period apart (a SYNC skipped on a loaded machine spans two).
    periods = [max(1, round((b.t - a.t) / period)) for a, b in itertools.pairwise(records)]
    steps = [b - a for a, b in itertools.pairwise(targets)]
    for n, step in zip(periods, steps, strict=True):
        assert abs(step) <= limits.v_max * n * period * cpm + 1
    for (n1, s1), (n2, s2) in itertools.pairwise(zip(periods, steps, strict=True)):
        if n1 == n2 == 1:
            assert abs(s2 - s1) <= limits.a_max * period**2 * cpm + 2  # 2: the rounding
    stats = rig.controller.limiter_stats
    assert stats['position'] > 0 and stats['acceleration'] > 0
    assert rig.emulator.drive.error_code == 0  # the drive never saw a following error


def test_watchdog_stops_the_axis_within_20_ms_after_the_trajectory_ends(rig: Any) -> None:
    start = time.time() + 0.03
    # From rest to 0.2 m/s, then on at 0.2 m/s until the last point, which expires moving.
    ramp = PaddleTrajectory.from_points(start, [0.0, 0.05, 0.15], [0.10, 0.105, 0.125],
                                        [0.0, 0.2, 0.2])
    assert rig.controller.accept_trajectory(ramp) is None
    end = ramp.end_time_s
    rig.wait(lambda: time.time() > end + 0.1, 2.0, 'the end of the ramp')
    before = rig.records_between(end - 0.01, end - 0.003)
    assert before and min(r.v for r in before) > 0.15  # it was moving when the points ran out
    after = rig.records_between(end + 0.020, end + 0.1)
    assert len(after) > 50
    assert max(abs(r.v) for r in after) < 1e-9
    assert max(r.z for r in after) - min(r.z for r in after) < 1e-9
    assert len({r.target_counts for r in after}) == 1
    counters = rig.controller.counters()
    assert counters['trajectory_expirations'] == 1 and counters['no_trajectory_cycles'] > 50
    assert rig.controller.state is DriverState.ENABLED  # a gap is braking, not a fault


_FAULTS = {
    FaultKind.OVER_CURRENT: ('left OPERATION ENABLED', 0x2310, False),
    FaultKind.FOLLOWING_ERROR: ('left OPERATION ENABLED', 0x8611, False),
    FaultKind.LOST_SYNC: ('drive node 1 silent', 0x8700, True),
    FaultKind.DRIVE_SILENT: ('drive node 1 silent', 0, True),
    FaultKind.ENCODER_SILENT: ('encoder node 2 silent', 0, True),
}


@pytest.mark.parametrize('kind', list(_FAULTS))
def test_an_injected_fault_refuses_commands_until_reset_fault(rig_factory: Any, cosine: Any,
                                                              kind: FaultKind) -> None:
    rig = rig_factory(watchdog_silent_cycles=10)
    rig.controller.bring_up()
    reason, code, lasting = _FAULTS[kind]
    trajectory = cosine(time.time() + 0.02, 1.0, depth=0.04, frequency_hz=2.0)
    assert rig.controller.accept_trajectory(trajectory) is None
    time.sleep(0.1)
    rig.emulator.inject(kind)
    rig.wait(lambda: rig.controller.state is DriverState.FAULT, 1.0, 'the fault')
    assert reason in rig.controller.fault_reason
    assert any(level == 'error' and 'FAULT' in text for level, text in rig.events)
    refusal = rig.controller.accept_trajectory(cosine(time.time() + 0.01, 0.5))
    assert refusal is not None and 'FAULT' in refusal and 'reset_fault' in refusal
    # The axis stops (the drive's fault reaction or the quick stop) and stays stopped.
    rig.wait(lambda: rig.emulator.axis.v == 0.0, 1.0, 'the axis to stop')
    z_stopped = rig.emulator.axis.z
    time.sleep(0.05)
    assert rig.emulator.axis.z == z_stopped and rig.emulator.axis.v == 0.0
    if lasting:
        ok, message = rig.controller.reset_fault()
        assert not ok and 'still silent' in message
        rig.emulator.clear(kind)
        rig.wait(lambda: rig.controller.counters()['missing_drive'] == 0
                 and rig.controller.counters()['missing_angle'] == 0, 1.0, 'the TPDOs')
    if code:
        rig.wait(lambda: rig.emulator.drive.error_code == code, 1.0, f'error 0x{code:04X}')
    ok, message = rig.controller.reset_fault()
    assert ok, message
    assert rig.controller.state is DriverState.ENABLED
    assert rig.emulator.drive.state is DriveState.OPERATION_ENABLED
    assert rig.emulator.drive.error_code == 0
    follow = cosine(time.time() + 0.02, 0.2, z0=rig.controller.measurement.z_p)
    assert rig.controller.accept_trajectory(follow) is None
    rig.wait(lambda: time.time() > follow.end_time_s, 1.0, 'motion after the reset')
    assert rig.controller.state is DriverState.ENABLED, rig.controller.fault_reason


def test_stop_brakes_the_axis_to_rest_and_disables_the_drive(rig: Any) -> None:
    start = time.time() + 0.02
    ramp = PaddleTrajectory.from_points(start, [0.0, 0.1, 1.0], [0.05, 0.065, 0.17],
                                        [0.0, 0.3, 0.0])
    rig.controller.reset_fault()  # not in fault: a refusal, and nothing changes
    assert rig.controller.accept_trajectory(ramp) is None
    rig.wait(lambda: time.time() > start + 0.15, 1.0, 'motion')
    report = rig.controller.stop()
    assert report.at_rest, report
    assert report.speed_at_request_mps > 0.2
    assert report.braking_s < 0.1
    assert report.drive_state == DriveState.READY_TO_SWITCH_ON.value
    assert rig.emulator.drive.state is DriveState.READY_TO_SWITCH_ON
    assert rig.emulator.axis.v == 0.0
    assert report.position_m == pytest.approx(rig.emulator.axis.z, abs=2e-6)
    assert rig.controller.accept_trajectory(ramp) is not None


def test_reset_fault_outside_fault_is_refused(rig: Any) -> None:
    ok, message = rig.controller.reset_fault()
    assert not ok and 'not in fault' in message


def test_a_drive_in_fault_at_start_up_leaves_the_driver_in_fault(rig_factory: Any) -> None:
    rig = rig_factory()
    rig.emulator.inject(FaultKind.OVER_CURRENT)
    rig.controller.bring_up()
    assert rig.controller.state is DriverState.FAULT
    assert 'at start-up' in rig.controller.fault_reason
    assert '0x2310' in rig.controller.fault_reason
    ok, message = rig.controller.reset_fault()
    assert ok, message
    assert rig.emulator.drive.state is DriveState.OPERATION_ENABLED


def test_bring_up_names_the_missing_node(rig_factory: Any) -> None:
    from sbj_driver.config import DriverConfig

    rig = rig_factory(drive_node_id=5, bringup_timeout_s=0.1,
                      emulator_overrides={'driver_config': DriverConfig()})
    with pytest.raises(BringUpError, match=r'drive node 5 sent no boot-up.*drive_node_id'):
        rig.controller.bring_up()


def test_a_paddle_outside_the_stroke_is_not_enabled(rig_factory: Any) -> None:
    # The drive reports 0.19 m: the zero offset is wrong by 9 cm.
    from sbj_driver.config import DriverConfig

    rig = rig_factory(paddle_zero_offset_counts=-90_000,
                      emulator_overrides={'driver_config': DriverConfig()})
    with pytest.raises(BringUpError, match='outside the stroke'):
        rig.controller.bring_up()
    assert rig.controller.state is DriverState.FAULT


def test_a_late_trajectory_is_obeyed_from_now_on(rig: Any) -> None:
    late = PaddleTrajectory.from_points(time.time() - 0.05, [0.0, 0.3, 0.6], [0.10, 0.12, 0.12],
                                        [0.0, 0.0, 0.0])
    assert rig.controller.accept_trajectory(late) is None
    assert rig.controller.counters()['late_trajectories'] == 1
    rig.wait(lambda: time.time() > late.end_time_s + 0.02, 2.0, 'the end of the trajectory')
    assert rig.emulator.axis.z == pytest.approx(0.12, abs=2e-6)


@pytest.mark.parametrize(('stall_s', 'rejoin_s'), [
    (0.004, 0.15),  # twice 4 ms at 0.85 m/s: bridged
    # Twice 8 ms: each within the drive's bridging, together beyond it (the drive holds); at
    # 0.85 m/s the limiter then chases a trajectory using 16 of its 20 m/s^2 for a while.
    (0.008, None),
])
def test_a_stall_while_sending_the_rpdo_sends_a_target_for_the_late_sync(
        rig: Any, cosine: Any, stall_s: float, rejoin_s: float | None) -> None:
    depth, frequency_hz = 0.045, 3.0
    # The RPDO goes out, then the cycle stops (twice in a row: the target prepared anew
    # stalls as well). The SYNC must not carry a target for a period gone by, and the second
    # preparation must bridge from what the drive last latched, not from the first one.
    start = time.time() + 0.03
    trajectory = cosine(start, 0.6, depth=depth, frequency_hz=frequency_hz)
    controller = rig.controller
    before_sync = controller.before_sync
    stalls: list[float] = []

    def stalling() -> None:
        before_sync()
        if len(stalls) < 2 and time.time() > start + 0.25 / frequency_hz:
            stalls.append(time.time())
            time.sleep(stall_s)

    controller.before_sync = stalling  # type: ignore[method-assign]
    assert controller.accept_trajectory(trajectory) is None
    rig.wait(lambda: time.time() > trajectory.end_time_s + 0.05, 2.0, 'the trajectory to end')
    assert len(stalls) == 2
    assert controller.counters()['skipped_syncs'] >= round(1.6 * stall_s / rig.config.period_s)
    records = rig.records_between(start, trajectory.end_time_s)
    paddle_of = rig.emulator.drive.units.paddle_of
    steps = [abs(paddle_of(r.target_counts) - r.demand_m) for r in records]
    assert max(steps) <= rig.config.limits.v_max * rig.config.period_s + 2e-6
    assert rig.emulator.drive.error_code == 0
    assert controller.state is DriverState.ENABLED, controller.fault_reason
    if rejoin_s is not None:
        late = [r for r in records if r.t > stalls[-1] + rejoin_s]
        assert late
        # Tracking as before the stall: at 0.85 m/s the servo lag alone is about 0.5 mm.
        assert max(abs(r.z - trajectory.sample(r.t).position) for r in late) < 2e-3


@pytest.mark.parametrize(('stall_s', 'depth', 'frequency_hz'), [
    (0.005, 0.045, 3.0),  # bridged at 0.85 m/s
    (0.025, 0.03, 1.5),  # beyond the bridging: the drive holds, at 0.28 m/s
])
def test_a_stalled_cycle_resumes_from_the_demand_the_drive_bridged(
        rig: Any, cosine: Any, stall_s: float, depth: float, frequency_hz: float) -> None:
    # The cycle thread stops for stall_s once, near the trajectory's peak speed. The drive
    # bridges the missing targets (10 periods at its last velocity, then it holds); the
    # targets after the stall must go on from that demand, not from where the trajectory went
    # meanwhile, which makes the drive jump by the stall's motion in one period (and at speed
    # trip its following error window).
    start = time.time() + 0.03
    trajectory = cosine(start, 0.6, depth=depth, frequency_hz=frequency_hz)
    controller = rig.controller
    after_sync = controller.after_sync
    stalled: list[float] = []

    def stalling(stamp_s: float, reference_s: float, dt_s: float) -> None:
        after_sync(stamp_s, reference_s, dt_s)
        if not stalled and stamp_s > start + 0.25 / frequency_hz:
            stalled.append(stamp_s)
            time.sleep(stall_s)

    controller.after_sync = stalling  # type: ignore[method-assign]
    assert controller.accept_trajectory(trajectory) is None
    rig.wait(lambda: time.time() > trajectory.end_time_s + 0.05, 2.0, 'the trajectory to end')
    counters = controller.counters()
    assert counters['skipped_syncs'] >= round(0.8 * stall_s / rig.config.period_s)
    assert counters['stalls_beyond_bridging'] >= (1 if stall_s > 0.015 else 0)
    records = rig.records_between(start, trajectory.end_time_s)
    paddle_of = rig.emulator.drive.units.paddle_of
    steps = [abs(paddle_of(r.target_counts) - r.demand_m) for r in records]
    # Every interpolation period within v_max (the limiter's position rounding aside).
    assert max(steps) <= rig.config.limits.v_max * rig.config.period_s + 2e-6
    assert rig.emulator.drive.error_code == 0
    assert controller.state is DriverState.ENABLED, controller.fault_reason
    # The trajectory is rejoined within the limits: on it again 0.15 s after the stall.
    late = [r for r in records if r.t > stalled[0] + 0.15]
    assert late
    # Tracking as before the stall: at 0.85 m/s the servo lag alone is about 0.5 mm.
    assert max(abs(r.z - trajectory.sample(r.t).position) for r in late) < 2e-3


def test_the_first_sample_after_a_nominal_impact_goes_out_at_once(rig: Any) -> None:
    # 1 kHz cycle, samples every 5th: an impact between two of them gets its own sample.
    rig.controller.set_publish_rate(200.0)
    deadline = time.monotonic() + 5.0
    while len(rig.samples) < 20 and time.monotonic() < deadline:
        time.sleep(0.01)
    impact = rig.samples[-1].stamp_s + 0.0123
    count = len(rig.samples)
    rig.controller.sample_after(impact)
    rig.controller.sample_after(math.nan)  # ignored, not a crash
    while rig.samples[-1].stamp_s < impact + 0.05 and time.monotonic() < deadline:
        time.sleep(0.01)
    stamps = [s.stamp_s for s in rig.samples[count:]]
    after = [t for t in stamps if t >= impact]
    assert after and after[0] - impact < 2 * rig.config.period_s, (impact, stamps[:12])
    assert not rig.controller.step.sample_times  # consumed


def test_the_joint_states_keep_their_rate_when_syncs_are_skipped(rig: Any) -> None:
    # Every 4th cycle overruns by 1.5 periods, so the cycle skips SYNCs: the samples still
    # go out every 5 ms of stamp (decimated by time), not every 5th answer (which would be
    # about 6.9 ms here, the rate a loaded test machine once measured).
    from statistics import median

    controller = rig.controller
    controller.set_publish_rate(200.0)
    cycles = itertools.count()
    original = controller.after_sync

    def overrunning(stamp_s: float, reference_s: float, dt_s: float) -> None:
        original(stamp_s, reference_s, dt_s)
        if next(cycles) % 4 == 0:
            time.sleep(1.5 * rig.config.period_s)

    controller.after_sync = overrunning  # type: ignore[method-assign]
    count = len(rig.samples)
    skipped = controller.counters()['skipped_syncs']
    rig.wait(lambda: len(rig.samples) > count + 100, 5.0, '100 samples')
    assert controller.counters()['skipped_syncs'] - skipped > 50
    stamps = [s.stamp_s for s in rig.samples[count:]]
    gaps = [b - a for a, b in itertools.pairwise(stamps)]
    assert min(gaps) > 4.4e-3
    assert median(gaps) == pytest.approx(5e-3, abs=1.1e-3)
