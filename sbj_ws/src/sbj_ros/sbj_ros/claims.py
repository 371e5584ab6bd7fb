"""One node per role on a graph: a second commander, table server or plant refuses to run.

Every SBJ node publishes its claim (sbj_interfaces/NodeClaim) once, latched on /sbj/claims,
and reads the others'. Of two claims of one role the older keeps it (`keeps_role`, a pure
function). The nodes that act on the robot (the plants and the commander) listen for
CLAIM_WAIT_S, one discovery announcement period, before they do anything
(`claim_before_acting`) and do not start if the role is held; every
node keeps listening, so a duplicate that discovery matched late still stops (exit 1) naming
the process that holds the role. The older node only warns.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
import datetime
import os
import socket
import time
import uuid

from rclpy.node import Node
from sbj_interfaces.msg import NodeClaim

from sbj_ros.qos import CLAIM_QOS

#: How long a node that acts on the robot listens for an older claim before it does [s]:
#: Fast DDS re-announces every participant every 3 s, so a new one has heard of every
#: running one after that period, and got its latched claim shortly after. Usually a claim
#: arrives in 0.1-0.2 s, but on a loaded machine a driver waiting 0.5 s had brought the drive
#: up before it heard the simulator's claim.
CLAIM_WAIT_S = 3.5

#: The role of both plants: the simulator and the driver publish the one /sbj/joint_states.
PLANT_ROLE = 'plant'


@dataclass(frozen=True)
class Claim:
    """One node's claim: its role, who it is, where it runs, when it started."""

    role: str
    node: str
    host: str
    pid: int
    token: str
    started_ns: int

    def order(self) -> tuple[int, str, int, str]:
        """Return the key by which the older claim comes first (ties: host, pid, token)."""
        return (self.started_ns, self.host, self.pid, self.token)

    def describe(self) -> str:
        """Return who holds the claim, for a sentence: node, process, host, start time."""
        started = datetime.datetime.fromtimestamp(self.started_ns * 1e-9).strftime('%H:%M:%S')
        return f'{self.node} (pid {self.pid} on {self.host}, up since {started})'


def keeps_role(mine: Claim, other: Claim) -> bool:
    """Return whether `mine` keeps its role against `other`: true unless `other` is older.

    Claims of other roles, and a node's own claim, never take the role away.
    """
    if other.role != mine.role or other.token == mine.token:
        return True
    return mine.order() < other.order()


def refusal(mine: Claim, other: Claim) -> str:
    """Return the sentence a node that must not run says."""
    what = ('a plant (simulator or driver)' if mine.role.rsplit('/', 1)[-1] == PLANT_ROLE
            else mine.role)
    return (f'{other.describe()} is already running as {what} on this graph (ROS_DOMAIN_ID '
            f'{os.environ.get("ROS_DOMAIN_ID", "0")}): two would both act on the robot; stop it '
            f'first (kill -INT {other.pid}), or run this one on another ROS_DOMAIN_ID or '
            'namespace')


def role_of(node: Node, role: str) -> str:
    """Return the namespaced role: '/sbj/plant' for role 'plant' of a node in /sbj."""
    namespace = node.get_namespace().rstrip('/')
    return f'{namespace}/{role}'


class RoleClaim:
    """A node's claim on /sbj/claims and its watch for an older claim of the same role.

    Args:
        node: the claiming node; the claim lives as long as it.
        role: the role without namespace ('plant', 'commander', ...).
        on_refused: called once (in the node's executor) with the sentence when an older
            node holds the role; None: only `refused` is set (it can be given later).

    """

    def __init__(self, node: Node, role: str,
                 on_refused: Callable[[str], None] | None = None) -> None:
        self._node = node
        self.on_refused = on_refused
        self.refused: str | None = None
        self.claim = Claim(role=role_of(node, role), node=node.get_fully_qualified_name(),
                           host=socket.gethostname(), pid=os.getpid(), token=uuid.uuid4().hex,
                           started_ns=time.time_ns())
        self._warned: set[str] = set()
        self._publisher = node.create_publisher(NodeClaim, 'claims', CLAIM_QOS)
        node.create_subscription(NodeClaim, 'claims', self._on_claim, CLAIM_QOS)
        msg = NodeClaim(role=self.claim.role, node=self.claim.node, host=self.claim.host,
                        pid=self.claim.pid, token=self.claim.token)
        msg.started.sec, msg.started.nanosec = divmod(self.claim.started_ns, 1_000_000_000)
        self._publisher.publish(msg)

    def _on_claim(self, msg: NodeClaim) -> None:
        other = Claim(role=msg.role, node=msg.node, host=msg.host, pid=msg.pid, token=msg.token,
                      started_ns=msg.started.sec * 1_000_000_000 + msg.started.nanosec)
        if keeps_role(self.claim, other):
            if other.role == self.claim.role and other.token != self.claim.token \
                    and other.token not in self._warned:
                self._warned.add(other.token)
                self._node.get_logger().warning(
                    f'{other.describe()} also claims {other.role}: it is newer and refuses '
                    'to run')
            return
        if self.refused is None:
            self.refused = refusal(self.claim, other)
            if self.on_refused is not None:
                self.on_refused(self.refused)


def refuse_and_stop(node: Node) -> Callable[[str], None]:
    """Return the usual on_refused of a node run by run_node: log, exit code 1, shut down."""

    def stop(sentence: str) -> None:
        node.get_logger().error(f'refusing to run: {sentence}')
        node.exit_code = 1  # type: ignore[attr-defined]  # run_node returns it
        node.context.try_shutdown()

    return stop


def claim_before_acting(node: Node, role: str, on_refused: Callable[[str], None],
                        wait_s: float = CLAIM_WAIT_S) -> RoleClaim:
    """Claim the role and listen wait_s for an older claim; raise StartupError if one holds it.

    Call it first in the constructor, before the node publishes or touches hardware: the
    node is spun alone meanwhile (only its claims and parameter services exist). Later
    refusals go to on_refused.
    """
    from rclpy.executors import SingleThreadedExecutor

    from sbj_ros.node_main import StartupError

    claim = RoleClaim(node, role)
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    try:
        deadline = time.monotonic() + wait_s
        while claim.refused is None and time.monotonic() < deadline and node.context.ok():
            executor.spin_once(timeout_sec=0.05)
    finally:
        executor.remove_node(node)
    if claim.refused is not None:
        raise StartupError(f'refusing to run: {claim.refused}')
    claim.on_refused = on_refused
    return claim
