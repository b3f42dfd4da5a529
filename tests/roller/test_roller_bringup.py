"""Bring-up: installed executables, start/wait/kill/shutdown of child processes, the CLI."""
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import REPO_ROOT, child_env
from truss_bringup.bringup import (BringupError, Collective, ProcessSpec, executable_path,
                                   module_specs)


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    # a zombie of an exited child still answers kill(0); check its state
    try:
        with open(f'/proc/{pid}/stat') as fh:
            return fh.read().split(')')[-1].split()[0] == 'Z'
    except OSError:
        return True


def test_executable_path():
    p = executable_path('roller_node', 'roller_node')
    assert p.parts[-3:] == ('lib', 'roller_node', 'roller_node') and os.access(p, os.X_OK)
    with pytest.raises(BringupError, match=r'executable roller_node/no_such_exe not found'):
        executable_path('roller_node', 'no_such_exe')


def test_module_specs():
    specs = module_specs('octahedron')
    assert [s.node_name for s in specs] == [f'/module_{i}/roller_node' for i in range(12)]
    assert [s.name for s in specs] == [f'module_{i}' for i in range(12)]
    assert specs[3].argv[0].endswith('install/roller_node/lib/roller_node/roller_node')
    assert '-p' in specs[3].argv and 'module_id:=3' in specs[3].argv
    assert specs[3].argv[specs[3].argv.index('-r') + 1] == '__ns:=/module_3'
    files = [specs[3].argv[i + 1] for i, a in enumerate(specs[3].argv) if a == '--params-file']
    assert [Path(f).name for f in files] == ['roller_node.yaml']
    assert any(a.startswith('robot_file:=') and a.endswith('octahedron.yaml')
               for a in specs[3].argv)
    with pytest.raises(BringupError, match=r'module 12 does not exist \(modules are 0..11\)'):
        module_specs('octahedron', modules=[12])
    with pytest.raises(BringupError, match=r'has no tubes'):
        module_specs('octahedron_lar')
    with pytest.raises(BringupError, match=r'robot file nowhere_robot not found'):
        Collective('nowhere_robot')


@pytest.mark.ros
def test_collective_reports_a_dead_process_and_shuts_down_in_order(tmp_path):
    col = Collective('single_tube_2d', run_dir=tmp_path, modules=[0, 1], env=child_env())
    try:
        col.start()
        assert col.wait_until_up(90.0) < 90.0
        pids = {n: p.pid for n, p in col.procs.items()}
        assert set(pids) == {'truss_sim', 'module_0', 'module_1'}
        col.kill('module_1')
        t0 = time.monotonic()
        dead = {}
        while not dead and time.monotonic() - t0 < 10.0:
            dead = col.poll()
            time.sleep(0.05)
        assert dead == {'module_1': -signal.SIGKILL}
        assert col.poll() == {}                       # reported once
    finally:
        how = col.shutdown()
    assert how == {'truss_sim': 'SIGINT', 'module_0': 'SIGINT', 'module_1': 'exited -9'}
    assert all(_gone(pid) for pid in pids.values())
    log = (tmp_path / 'module_0.log').read_text()
    assert log.startswith('# ') and 'module_0: vertex 0, tube 0 stop 0 (passive)' in log


@pytest.mark.ros
def test_process_dying_while_starting_is_reported(tmp_path):
    ghost = ProcessSpec('ghost', [sys.executable, '-c', 'import sys; sys.exit(3)'],
                        node_name='/ghost')
    col = Collective('single_tube_2d', run_dir=tmp_path, sim=False, modules=[], extra=[ghost],
                     env=child_env())
    try:
        col.start()
        with pytest.raises(BringupError, match=r'died while starting: ghost \(exit 3'):
            col.wait_until_up(30.0)
    finally:
        col.shutdown()


def test_shutdown_escalates_to_sigterm_and_sigkill(tmp_path):
    stubborn = ProcessSpec('stubborn', [sys.executable, '-c',
                                        'import signal, time\n'
                                        'signal.signal(signal.SIGINT, signal.SIG_IGN)\n'
                                        'signal.signal(signal.SIGTERM, signal.SIG_IGN)\n'
                                        'print("ready", flush=True)\n'
                                        'time.sleep(60)'])
    polite = ProcessSpec('polite', [sys.executable, '-c',
                                    'import signal, time\n'
                                    'signal.signal(signal.SIGINT, signal.SIG_IGN)\n'
                                    'print("ready", flush=True)\n'
                                    'time.sleep(60)'])
    col = Collective('single_tube_2d', run_dir=tmp_path, sim=False, modules=[],
                     extra=[stubborn, polite])
    col.start()
    t0 = time.monotonic()
    while time.monotonic() - t0 < 20 and not all(
            '\nready' in (tmp_path / f'{n}.log').read_text() for n in ('stubborn', 'polite')):
        time.sleep(0.05)
    pids = [p.pid for p in col.procs.values()]
    how = col.shutdown(t_int=0.5, t_term=0.5, t_kill=2.0)
    assert how == {'stubborn': 'SIGKILL', 'polite': 'SIGTERM'}
    assert all(_gone(pid) for pid in pids)


def test_children_get_sigterm_when_the_supervisor_dies(tmp_path):
    """The death signal is set by ``setpriv`` before ``exec`` (no Python code runs in the forked
    child): a supervisor killed with SIGKILL leaves no child behind, and the child keeps the pid
    the supervisor knows (setpriv execs it)."""
    if not shutil.which('setpriv'):
        pytest.skip('setpriv (util-linux) not on the PATH: children start without a death signal')
    supervisor = subprocess.Popen([sys.executable, '-c', (
        'import sys, time\n'
        'from truss_bringup.bringup import Collective, ProcessSpec\n'
        f'child = ProcessSpec("sleeper", [sys.executable, "-c", "import time; time.sleep(60)"])\n'
        f'col = Collective("single_tube_2d", run_dir={str(tmp_path)!r}, sim=False, modules=[],\n'
        '                 extra=[child])\n'
        'col.start()\n'
        'print(col.procs["sleeper"].pid, flush=True)\n'
        'time.sleep(60)\n')], stdout=subprocess.PIPE, text=True, env=child_env(),
        start_new_session=True)
    try:
        pid = int(supervisor.stdout.readline())
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline:   # setpriv has exec'd the child: its own command line
            with open(f'/proc/{pid}/cmdline', 'rb') as fh:
                cmdline = fh.read()
            if b'time.sleep(60)' in cmdline and b'setpriv' not in cmdline:
                break
            time.sleep(0.05)
        assert not _gone(pid)
        supervisor.kill()
        supervisor.wait(10.0)
        deadline = time.monotonic() + 10.0
        while not _gone(pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert _gone(pid)
    finally:
        supervisor.kill()
        supervisor.wait(10.0)


@pytest.mark.ros
def test_cli_starts_waits_and_stops_on_sigint(tmp_path):
    proc = subprocess.Popen([sys.executable, '-m', 'truss_bringup.bringup', '--robot',
                             'single_tube_2d',
                             '--modules', '0', '--run-dir', str(tmp_path)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=child_env(), cwd=str(REPO_ROOT))
    lines, pids = [], []
    try:
        t0 = time.monotonic()
        while time.monotonic() - t0 < 120:
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line)
            if 'started' in line and '(pid ' in line:
                pids.append(int(line.rsplit('(pid ', 1)[1].rstrip(')\n')))
            if 'nodes up after' in line:
                break
        assert any('all 2 nodes up' in l for l in lines), lines
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, out
    assert 'module_0: SIGINT' in out and 'truss_sim: SIGINT' in out
    assert len(pids) == 2 and all(_gone(p) for p in pids)
    assert (tmp_path / 'truss_sim.log').stat().st_size > 0


def test_cli_rejects_bad_module_list(tmp_path):
    from truss_bringup.bringup import main
    assert main(['--modules', 'a,b', '--run-dir', str(tmp_path)]) == 2
    # a linear-actuator truss runs vertex agents: a vertex that does not exist is refused
    assert main(['--robot', 'octahedron_lar', '--modules', '6', '--run-dir', str(tmp_path)]) == 2
