"""Real-time scheduling for the nodes on the critical path (the `priority` parameter).

On a loaded machine a node that is ready waits for a core behind every normal-priority
process; with SCHED_FIFO it runs at once. The priority is given to every thread the process
has (the executor's and the DDS middleware's), with SCHED_RESET_ON_FORK, so that threads and
processes started later (a table build's workers) get the normal scheduler unless they ask
(`set_thread_priority`). Where the system refuses (no CAP_SYS_NICE, no rtprio limit in
/etc/security/limits.conf), everything stays on the normal scheduler and the message says so.
"""

from __future__ import annotations

import os
from pathlib import Path

#: The highest priority a node may ask for (above it run the kernel's own real-time threads).
MAX_PRIORITY = 90


def _policy() -> int:
    return os.SCHED_FIFO | getattr(os, 'SCHED_RESET_ON_FORK', 0)


def set_thread_priority(priority: int, thread_id: int = 0) -> str | None:
    """Give one thread (0: the calling one) SCHED_FIFO `priority`; return why not, or None.

    priority 0 leaves the thread as it is.
    """
    if priority <= 0:
        return None
    if priority > MAX_PRIORITY:
        return f'priority {priority} is above {MAX_PRIORITY}'
    try:
        os.sched_setscheduler(thread_id, _policy(), os.sched_param(priority))
    except (OSError, AttributeError) as err:
        return (f'SCHED_FIFO priority {priority} refused ({err}); running with the normal '
                'scheduler: allow it with an rtprio limit (limits.conf) or CAP_SYS_NICE')
    return None


def set_process_priority(priority: int) -> str:
    """Give every thread of this process SCHED_FIFO `priority`; return what happened."""
    if priority <= 0:
        return 'normal scheduler'
    threads = sorted(int(p.name) for p in Path('/proc/self/task').iterdir()) or [0]
    for thread_id in threads:
        try:
            if os.sched_getscheduler(thread_id) & ~getattr(os, 'SCHED_RESET_ON_FORK', 0) in (
                    os.SCHED_FIFO, os.SCHED_RR):
                continue  # a thread with its own real-time priority (the driver's cycle)
        except OSError:
            continue  # the thread has ended
        why = set_thread_priority(priority, thread_id)
        if why is not None:
            return why
    return f'SCHED_FIFO priority {priority} on {len(threads)} threads'
