"""truss_util.cpu_policy: the nodes' cpu_policy parameter (every thread of the process)."""
import os
import subprocess
import sys
import textwrap

import pytest

from truss_util.cpu_policy import apply_cpu_policy


def test_rejects_an_unknown_policy_naming_the_parameter():
    with pytest.raises(ValueError, match=r"parameter cpu_policy: expected one of \['batch', "
                                         r"'idle', 'normal'\], got 'fifo'"):
        apply_cpu_policy('fifo')
    with pytest.raises(ValueError, match="bench --cpu-policy: expected"):
        apply_cpu_policy('', 'bench --cpu-policy')


@pytest.mark.parametrize('policy,kind', [('batch', os.SCHED_BATCH)])
def test_policy_reaches_every_thread_and_threads_started_later_and_normal_restores(policy, kind):
    """Run in a child process (the policy is process-wide; the test process keeps its own):
    threads that exist before the call and a thread started after it all run the policy, and
    'normal' sets SCHED_OTHER on all of them again."""
    code = textwrap.dedent('''
        import os, threading
        from truss_util.cpu_policy import apply_cpu_policy, thread_policies
        stop = threading.Event()
        before = [threading.Thread(target=stop.wait) for _ in range(3)]
        for t in before:
            t.start()
        n = apply_cpu_policy(POLICY)
        late = threading.Thread(target=stop.wait)
        late.start()
        applied = thread_policies()
        apply_cpu_policy('normal')
        normal = thread_policies()
        stop.set()
        print(n, len(applied), sorted(set(applied.values())), sorted(set(normal.values())))
    ''')
    code = code.replace('POLICY', repr(policy))
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=60, check=True).stdout.split(maxsplit=2)
    n, total, rest = int(out[0]), int(out[1]), out[2]
    assert n >= 4 and total == n + 1            # main + 3 before; plus the late thread
    assert rest.strip() == f'[{kind}] [{os.SCHED_OTHER}]'



def test_idle_reaches_the_calling_thread_and_its_later_threads_not_the_others():
    """'idle' (child process): the calling thread and a thread it starts afterwards run
    SCHED_IDLE; the threads that existed before (DDS's receive and event threads in a node
    process) keep SCHED_OTHER; 'normal' restores every thread."""
    code = textwrap.dedent('''
        import os, threading
        from truss_util.cpu_policy import apply_cpu_policy, thread_policies
        stop = threading.Event()
        before = [threading.Thread(target=stop.wait) for _ in range(3)]
        for t in before:
            t.start()
        n = apply_cpu_policy('idle')
        late = threading.Thread(target=stop.wait)
        late.start()
        applied = thread_policies()
        main = applied[threading.get_native_id()]
        others = sorted(applied[t.native_id] for t in before)
        apply_cpu_policy('normal')
        normal = sorted(set(thread_policies().values()))
        print(n, main, applied[late.native_id], others, normal)
        stop.set()
    ''')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=60, check=True).stdout.strip()
    assert out == (f'1 {os.SCHED_IDLE} {os.SCHED_IDLE} '
                   f'[{os.SCHED_OTHER}, {os.SCHED_OTHER}, {os.SCHED_OTHER}] [{os.SCHED_OTHER}]')
