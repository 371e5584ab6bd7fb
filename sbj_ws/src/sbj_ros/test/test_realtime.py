"""The priority parameter's scheduling: every thread real-time where allowed, a reason if not."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap


def test_zero_leaves_the_scheduler_and_too_high_is_refused() -> None:
    from sbj_ros.realtime import MAX_PRIORITY, set_process_priority, set_thread_priority

    assert set_thread_priority(0) is None
    assert set_process_priority(0) == 'normal scheduler'
    why = set_thread_priority(MAX_PRIORITY + 1)
    assert why is not None and 'above' in why


def test_every_thread_gets_the_priority_and_forks_do_not() -> None:
    # In a child process: the test process keeps its scheduler.
    script = textwrap.dedent('''
        import os, threading, time
        from sbj_ros.realtime import set_process_priority
        stop = threading.Event()
        worker = threading.Thread(target=stop.wait)
        worker.start()
        outcome = set_process_priority(7)
        if not outcome.startswith('SCHED_FIFO'):
            print('REFUSED', outcome)
        else:
            policies = {int(t): os.sched_getscheduler(int(t)) & ~os.SCHED_RESET_ON_FORK
                        for t in os.listdir('/proc/self/task')}
            assert set(policies.values()) == {os.SCHED_FIFO}, policies
            assert os.sched_getparam(0).sched_priority == 7
            pid = os.fork()
            if pid == 0:
                os._exit(0 if os.sched_getscheduler(0) == os.SCHED_OTHER else 3)
            assert os.waitpid(pid, 0)[1] == 0, 'the fork inherited SCHED_FIFO'
            print('OK', outcome)
        stop.set()
        worker.join()
    ''')
    result = subprocess.run([sys.executable, '-c', script], capture_output=True, text=True,
                            timeout=30, env=dict(os.environ), check=False)
    assert result.returncode == 0, result.stdout + result.stderr
    if result.stdout.startswith('REFUSED'):
        assert 'rtprio' in result.stdout  # the message says how to allow it
    else:
        assert result.stdout.startswith('OK SCHED_FIFO priority 7 on 2 threads'), result.stdout
