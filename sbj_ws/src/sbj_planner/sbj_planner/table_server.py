"""Serves lookup-table paddle trajectories on /sbj/get_paddle_trajectory."""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
import math
import multiprocessing
from pathlib import Path
import threading

from rclpy.context import Context
from rclpy.node import Node
from sbj_interfaces.msg import PathTrace
from sbj_interfaces.srv import GetPaddleTrajectory
from sbj_model import ModelError, load_params, params_hash, striking_acceleration
from sbj_ros.claims import RoleClaim, refuse_and_stop
from sbj_ros.convert import PADDLE_JOINT, paddle_trajectory, to_seconds, to_time
from sbj_ros.node_main import NAMESPACE, StartupError, released_on_failure, run_node
from sbj_ros.params import declare, declare_priority
from sbj_ros.qos import LATCHED_QOS
from sbj_ros.trace import PathTracer
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from sbj_planner.build_tables import build_and_save
from sbj_planner.errors import SelectionError
from sbj_planner.feedback import Feedback, FeedbackError
from sbj_planner.ladder import PAPER_AMPLITUDES_DEG, AmplitudeLadder, format_deg
from sbj_planner.tables import (
    AmplitudeTable,
    BuildSettings,
    DeviationGrid,
    default_table_dir,
    load,
    load_or_none,
    table_path,
)

#: A trajectory must start and end before the int32 seconds of a ROS time wrap [s] (a
#: transition lasts under a second).
START_TIME_MAX_S = 2.0**31 - 10.0


class TableServer(Node):
    """Holds one table per amplitude; answers transition requests from the commander."""

    @released_on_failure
    def __init__(self, context: Context | None = None) -> None:
        super().__init__('tables', namespace=NAMESPACE, context=context)
        params_file = declare(self, 'model_params_file', '',
                              'Model parameter file; empty: the nominal file of sbj_model.',
                              read_only=True).value
        table_dir = declare(self, 'table_dir', '',
                            'Folder of the lookup tables; empty: the user cache folder for '
                            'these parameters.', read_only=True).value
        self.build_missing = declare(self, 'build_missing', True,
                                     'Build missing or unusable tables on start.',
                                     read_only=True).value
        amplitudes_deg = declare(self, 'amplitudes_deg', list(PAPER_AMPLITUDES_DEG),
                                 'Amplitudes to hold tables for [deg].', read_only=True).value
        self.build_jobs = declare(self, 'build_jobs', 2, 'Processes for building tables.',
                                  low=1, high=16, read_only=True).value
        self.params = load_params(params_file or None)
        self.params_hash = params_hash(self.params)
        if not amplitudes_deg:
            raise StartupError('amplitudes_deg is empty: list the amplitudes to hold tables '
                               'for, for example -p "amplitudes_deg:=[20.0, 21.0]"')
        self.ladder = AmplitudeLadder.from_deg(amplitudes_deg)
        self.table_dir = Path(table_dir) if table_dir else default_table_dir(self.params)
        self.tables: dict[int, AmplitudeTable] = {}
        self.lock = threading.Lock()
        self.settings = BuildSettings()
        self.available = self.create_publisher(Float64MultiArray, 'tables/amplitudes',
                                               LATCHED_QOS)
        self.tracer = PathTracer(self, 'tables')
        self.traces: list[tuple[object, list[tuple[str, int]]]] = []
        # The trace goes out after rclpy has sent the answer: the guard condition runs next.
        self.trace_ready = self.create_guard_condition(self.publish_traces)
        self.create_service(GetPaddleTrajectory, 'get_paddle_trajectory', self.on_request)
        # One per graph: a second one refuses to run (sbj_ros.claims).
        self.claim = RoleClaim(self, 'tables', refuse_and_stop(self))
        declare_priority(self)
        missing = self.load_existing()
        self.publish_available()
        if missing and self.build_missing:
            self.builder = threading.Thread(target=self.build, args=(missing,), daemon=True)
            self.builder.start()
        elif missing:
            self.get_logger().error(
                f'no usable table for {format_deg(missing)} deg in {self.table_dir} and '
                'build_missing is false; build them with: ros2 run sbj_planner build_tables '
                f'--out {self.table_dir}')
        self.get_logger().info(f'table server up: {len(self.tables)} of '
                               f'{len(self.ladder.amplitudes)} tables loaded from '
                               f'{self.table_dir}')

    def load_existing(self) -> list[float]:
        """Load every usable table; return the amplitudes still missing."""
        missing = []
        for i, amplitude in enumerate(self.ladder.amplitudes):
            table, why = load_or_none(self.table_dir, self.params, amplitude, self.settings)
            if table is None:
                if 'missing' not in why:
                    self.get_logger().warning(why)
                missing.append(amplitude)
            else:
                self.tables[i] = table
        return missing

    def build(self, missing: list[float]) -> None:
        """Build missing tables in worker processes, loading each as it lands."""
        self.get_logger().info(f'building {len(missing)} tables ({format_deg(missing)} deg) '
                               f'with {self.build_jobs} processes into {self.table_dir}')
        context = multiprocessing.get_context('spawn')
        with ProcessPoolExecutor(max_workers=self.build_jobs, mp_context=context) as pool:
            futures: dict[Future[object], float] = {
                pool.submit(build_and_save, self.params, a, DeviationGrid.uniform(),
                            self.settings, self.table_dir): a for a in missing}
            for done, future in enumerate(as_completed(futures), start=1):
                amplitude = futures[future]
                try:
                    future.result()
                    table = load(table_path(self.table_dir, amplitude), self.params)
                except (ModelError, OSError, ValueError, RuntimeError) as err:
                    self.get_logger().error(
                        f'table {math.degrees(amplitude):g} deg failed to build: {err}')
                    continue
                index = self.ladder.index(amplitude)
                assert index is not None
                with self.lock:
                    self.tables[index] = table
                self.get_logger().info(f'table {math.degrees(amplitude):g} deg ready '
                                       f'({done} of {len(missing)})')
                self.publish_available()

    def publish_available(self) -> None:
        """Publish the amplitudes [rad] that have a loaded table (latched)."""
        with self.lock:
            amplitudes = [self.ladder.amplitudes[i] for i in sorted(self.tables)]
        msg = Float64MultiArray(data=amplitudes)
        msg.layout.dim = [MultiArrayDimension(label='amplitude_rad', size=len(amplitudes),
                                              stride=1)]
        self.available.publish(msg)

    def on_request(self, request: GetPaddleTrajectory.Request,
                   response: GetPaddleTrajectory.Response) -> GetPaddleTrajectory.Response:
        """Answer one transition request, and trace it."""
        received_ns = self.tracer.now_ns()
        self.answer(request, response)
        self.traces.append((request.start_time, [(PathTrace.REQUEST_RECEIVED, received_ns),
                                                 (PathTrace.ANSWER_READY, self.tracer.now_ns())]))
        self.trace_ready.trigger()
        return response

    def publish_traces(self) -> None:
        """Publish the traces of the answers sent."""
        traces, self.traces = self.traces, []
        for impact, hops in traces:
            self.tracer.send(impact, None, hops)

    def answer(self, request: GetPaddleTrajectory.Request,
               response: GetPaddleTrajectory.Response) -> GetPaddleTrajectory.Response:
        """Answer one transition request; bad input gets success=false and a reason."""
        response.success = False
        values = (request.amplitude, request.delta_phi, request.delta_phi_dot)
        if not all(math.isfinite(v) for v in values):
            response.message = (f'amplitude, delta_phi and delta_phi_dot must be finite, got '
                                f'{values}')
            return response
        if request.side not in (GetPaddleTrajectory.Request.LEFT,
                                GetPaddleTrajectory.Request.RIGHT):
            response.message = f'side must be LEFT (1) or RIGHT (-1), got {request.side}'
            return response
        try:
            feedback = Feedback.parse(request.feedback)
        except FeedbackError as err:
            response.message = str(err)
            return response
        start = to_seconds(request.start_time)
        if not 0.0 < start < START_TIME_MAX_S:
            response.message = (f'start_time {start:.3f} s is not a time a trajectory can '
                                'start at: give the nominal impact time (the clock of '
                                '/sbj/impact_schedule)')
            return response
        index = self.ladder.index(request.amplitude)
        if index is None:
            response.message = self.ladder.why_not(request.amplitude)
            return response
        with self.lock:
            table = self.tables.get(index)
        if table is None:
            response.message = (f'the table for {math.degrees(request.amplitude):g} deg is '
                                'still being built')
            return response
        try:
            entry = table.select(request.delta_phi, request.delta_phi_dot, request.side,
                                 interpolate=feedback.interpolates)
        except SelectionError as err:
            response.message = str(err)
            return response
        start = to_seconds(request.start_time) + self.params.tau
        accelerations = [*entry.controls.tolist(), striking_acceleration(self.params)]
        if request.flat:
            response.trajectory.header.stamp = to_time(start)
            response.trajectory.joint_names = [PADDLE_JOINT]
            response.knot_time_from_start = entry.t.tolist()
            response.knot_positions = entry.states[:, 2].tolist()
            response.knot_velocities = entry.states[:, 3].tolist()
            response.knot_accelerations = accelerations
        else:
            response.trajectory = paddle_trajectory(start, entry.t.tolist(),
                                                    entry.states[:, 2].tolist(),
                                                    entry.states[:, 3].tolist(), accelerations)
        response.success = True
        response.message = 'clamped to the grid' if entry.clamped else ''
        response.index_a, response.index_b = entry.indices
        response.relaxed = entry.relaxed
        response.clamped = entry.clamped
        response.final_error_phi, response.final_error_phi_dot = entry.final_error
        response.amplitude = table.amplitude
        response.params_hash = table.params_hash
        return response


def main(args: Sequence[str] | None = None) -> int:
    """Run the table server."""
    return run_node(TableServer, args)
