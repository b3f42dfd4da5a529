"""Bring up the collective: the simulator plus one ``roller_node`` process per module (or, for a
linear-actuator truss, one ``admm_node`` vertex agent per vertex).

Command (``./trussbot bringup`` or ``python -m roller_node.bringup``)::

    python -m roller_node.bringup [--robot octahedron] [--run-dir runs/bringup_<stamp>]
        [--sim-param name=value ...] [--module-param name=value ...] [--duration S] [--no-sim]
        [--modules 0,1,...]

starts ``truss_sim`` and ``roller_node`` x N (``admm_node`` x n for a LAR) from the installed
executables (``install/<pkg>/lib/<pkg>/<exe>``, the ones ``ros2 run <pkg> <exe>`` starts), waits
until every node is in the ROS graph, streams each process's stdout/stderr to
``<run-dir>/<name>.log``, reports any process that dies, and on Ctrl-C (or after ``--duration``)
shuts everything down: SIGINT, then SIGTERM, then SIGKILL, each with a timeout. Exit status 0 when
every node ran until shutdown, 1 if one died, 2 if start-up failed.

As a library (used by the demo helper and the tests)::

    from roller_node.bringup import Collective, ProcessSpec
    with Collective('octahedron', extra=[ProcessSpec.ros('truss_planner', 'truss_planner', 'truss_planner')]) as c:
        c.wait_until_up()
        ...                      # c.poll() lists dead processes, c.kill('module_3') kills one
    # leaving the block shuts everything down

Children run in their own process group (so a terminal Ctrl-C reaches only this supervisor, which
then shuts them down in order) and get SIGTERM from the kernel if the supervisor itself dies
(``PR_SET_PDEATHSIG``), so no child outlives it.
"""
from __future__ import annotations

import argparse
import ctypes
import datetime as _dt
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Sequence

__all__ = ['ProcessSpec', 'Collective', 'BringupError', 'executable_path', 'module_specs',
           'vertex_specs', 'agent_specs', 'main']


class BringupError(RuntimeError):
    """Start-up failed (missing executable, node did not come up, process died while starting)."""


def _repo_root() -> Path:
    env = os.environ.get('TRUSSBOT_ROOT')
    if env:
        return Path(env)
    here = Path(__file__).resolve()
    for parent in here.parents:
        if (parent / 'config' / 'robots').is_dir() and (parent / 'src').is_dir():
            return parent
    return Path.cwd()


def executable_path(package: str, executable: str) -> Path:
    """Installed executable of a package: ``<prefix>/lib/<package>/<executable>``.

    The prefix comes from the ament index (the sourced install space), falling back to
    ``<repo>/install/<package>``.

    Raises
    ------
    BringupError
        If the executable does not exist (workspace not built?).
    """
    prefix: Path | None = None
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_prefix
        try:
            prefix = Path(get_package_prefix(package))
        except PackageNotFoundError:
            prefix = None
    except ImportError:  # pragma: no cover - ament_index_python ships with the ROS wheels
        prefix = None
    candidates = []
    if prefix is not None:
        candidates.append(prefix / 'lib' / package / executable)
    candidates.append(_repo_root() / 'install' / package / 'lib' / package / executable)
    for c in candidates:
        if c.is_file() and os.access(c, os.X_OK):
            return c
    raise BringupError(f'executable {package}/{executable} not found (looked in '
                       f'{", ".join(str(c) for c in candidates)}); run `bash scripts/build.sh`')


def _ros_value(v: object) -> str:
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, float):
        return repr(v)
    return str(v)


@dataclass
class ProcessSpec:
    """One child process.

    Attributes
    ----------
    name : str
        Log file stem and the name used in reports.
    argv : list of str
        Command line.
    node_name : str or None
        Fully qualified ROS node name to wait for (``/module_3``); None: do not wait.
    """

    name: str
    argv: list[str]
    node_name: str | None = None
    env: dict[str, str] = field(default_factory=dict)

    @classmethod
    def ros(cls, package: str, executable: str, node_name: str, *,
            params: Mapping[str, object] | None = None, name: str | None = None,
            ros_args: Sequence[str] = ()) -> 'ProcessSpec':
        """A ROS node started from its installed executable with ``--ros-args -p k:=v ...``."""
        argv = [str(executable_path(package, executable))]
        extra: list[str] = []
        for k, v in (params or {}).items():
            extra += ['-p', f'{k}:={_ros_value(v)}']
        extra += list(ros_args)
        if extra:
            argv += ['--ros-args'] + extra
        fq = node_name if node_name.startswith('/') else '/' + node_name
        return cls(name=name or node_name.strip('/').replace('/', '_'), argv=argv, node_name=fq)


def _robot_path(robot: str | os.PathLike) -> Path:
    p = Path(robot)
    if p.is_file():
        return p.resolve()
    lib = _repo_root() / 'config' / 'robots' / f'{robot}.yaml'
    if lib.is_file():
        return lib
    raise BringupError(f'robot file {robot!s} not found (neither a file nor a library robot in '
                       f'{lib.parent})')


def module_specs(robot_file: str | os.PathLike, params: Mapping[str, object] | None = None,
                 modules: Sequence[int] | None = None) -> list[ProcessSpec]:
    """One ``roller_node`` ProcessSpec per module of ``robot_file`` (or the listed ``modules``)."""
    from truss_kinematics.model import load_robot
    path = _robot_path(robot_file)
    robot = load_robot(path)
    if not robot.is_isoperimetric:
        raise BringupError(f'{path}: has no tubes: roller_node runs isoperimetric robots only')
    ids = range(robot.n_modules) if modules is None else modules
    bad = [i for i in ids if not 0 <= int(i) < robot.n_modules]
    if bad:
        raise BringupError(f'{path}: module {bad[0]} does not exist (modules are 0..'
                           f'{robot.n_modules - 1})')
    out = []
    for i in ids:
        p = {'robot_file': str(path), 'module_id': int(i)}
        p.update(params or {})
        out.append(ProcessSpec.ros('roller_node', 'roller_node', f'module_{int(i)}', params=p))
    return out


def vertex_specs(robot_file: str | os.PathLike, params: Mapping[str, object] | None = None,
                 vertices: Sequence[int] | None = None) -> list[ProcessSpec]:
    """One ``admm_node`` vertex-agent ProcessSpec per vertex of the linear-actuator truss
    ``robot_file`` (or the listed ``vertices``)."""
    from truss_kinematics.model import load_robot
    path = _robot_path(robot_file)
    robot = load_robot(path)
    if robot.is_isoperimetric:
        raise BringupError(f'{path}: has tubes: admm_node vertex agents run linear-actuator '
                           'trusses only (roller_node runs isoperimetric robots)')
    ids = range(robot.n) if vertices is None else vertices
    bad = [i for i in ids if not 0 <= int(i) < robot.n]
    if bad:
        raise BringupError(f'{path}: vertex {bad[0]} does not exist (vertices are 0..'
                           f'{robot.n - 1})')
    out = []
    for i in ids:
        p = {'robot': str(path), 'vertex': int(i)}
        p.update(params or {})
        out.append(ProcessSpec.ros('admm_node', 'admm_node', f'vertex_{int(i)}', params=p))
    return out


def agent_specs(robot_file: str | os.PathLike, params: Mapping[str, object] | None = None,
                agents: Sequence[int] | None = None) -> list[ProcessSpec]:
    """The agent processes of ``robot_file``: roller modules (isoperimetric robot) or vertex
    agents (linear-actuator truss); ``agents`` selects module or vertex ids."""
    from truss_kinematics.model import load_robot
    path = _robot_path(robot_file)
    if load_robot(path).is_isoperimetric:
        return module_specs(path, params, agents)
    return vertex_specs(path, params, agents)


def _pdeathsig() -> None:  # runs in the child between fork and exec
    try:
        libc = ctypes.CDLL('libc.so.6', use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


class Collective:
    """Supervisor of the simulator, the agent processes (roller modules, or vertex agents for a
    linear-actuator truss) and any extra processes.

    Parameters
    ----------
    robot_file : str or path
        Robot description (a file or a library name such as ``'octahedron'``).
    run_dir : path, optional
        Folder for the logs; default ``runs/bringup_<UTC stamp>``.
    sim : bool
        Start ``truss_sim``.
    sim_params, module_params : mapping
        Extra ROS parameters (``use_sim_time`` is set for the modules when ``sim`` and the sim
        publishes the clock, unless given).
    modules : sequence of int, optional
        Only these module ids (vertex ids for a linear-actuator truss; default: all).
    extra : sequence of ProcessSpec
        Further processes (planner, recorder, ...), started after the modules.
    env : mapping, optional
        Environment for every child (default: ``os.environ``).
    """

    def __init__(self, robot_file: str | os.PathLike = 'octahedron', *,
                 run_dir: str | os.PathLike | None = None, sim: bool = True,
                 sim_params: Mapping[str, object] | None = None,
                 module_params: Mapping[str, object] | None = None,
                 modules: Sequence[int] | None = None, extra: Sequence[ProcessSpec] = (),
                 env: Mapping[str, str] | None = None, echo: bool = False) -> None:
        self.robot_file = _robot_path(robot_file)
        stamp = _dt.datetime.now(_dt.timezone.utc).strftime('%Y%m%d_%H%M%S')
        self.run_dir = Path(run_dir) if run_dir is not None else _repo_root() / 'runs' / f'bringup_{stamp}'
        self.env = dict(os.environ if env is None else env)
        self.env.setdefault('PYTHONUNBUFFERED', '1')
        self.echo = echo
        # 'sliding' feet (minimal contact, sec. 2.4.3): with 'pinned' feet the simulator refuses
        # every step in which an edge between two feet changes by even 1e-9 m, which the modules'
        # independent PIDs cannot guarantee; roller_node itself commands the feet to stay put.
        # Lighter simulator output for a collective on few cores (every module wakes up for each
        # /clock and measurement message): 20 steps/s, measurements and state at 10 Hz, markers
        # at 0.2 Hz. All overridable through sim_params.
        sp = {'robot': str(self.robot_file), 'publish_clock': True, 'support_mode': 'sliding',
              'step_rate': 20.0, 'measurement_every': 2, 'state_every': 2, 'markers_every': 100}
        sp.update(sim_params or {})
        mp: dict[str, object] = {}
        if sim and sp.get('publish_clock', True):
            mp['use_sim_time'] = True
        mp.update(module_params or {})
        self.specs: list[ProcessSpec] = []
        if sim:
            self.specs.append(ProcessSpec.ros('truss_sim', 'truss_sim', 'truss_sim', params=sp))
        self.specs += agent_specs(self.robot_file, mp, modules)
        self.specs += list(extra)
        self.procs: dict[str, subprocess.Popen] = {}
        self._logs: dict[str, object] = {}
        self._reported: set[str] = set()
        self.dead: dict[str, int] = {}
        self._stopping = False

    # ------------------------------------------------------------------------------------------
    def start(self) -> None:
        """Start every process (logs to ``run_dir/<name>.log``); does not wait for the graph."""
        self.run_dir.mkdir(parents=True, exist_ok=True)
        for spec in self.specs:
            self.start_process(spec)

    def start_process(self, spec: ProcessSpec) -> subprocess.Popen:
        """Start one more process (also usable after :meth:`start`)."""
        if spec.name in self.procs and self.procs[spec.name].poll() is None:
            raise BringupError(f'process {spec.name} is already running')
        self.run_dir.mkdir(parents=True, exist_ok=True)
        log = open(self.run_dir / f'{spec.name}.log', 'ab', buffering=0)
        log.write(f'# {" ".join(spec.argv)}\n'.encode())
        env = dict(self.env)
        env.update(spec.env)
        proc = subprocess.Popen(spec.argv, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                env=env, cwd=str(_repo_root()), start_new_session=True,
                                preexec_fn=_pdeathsig)
        self.procs[spec.name] = proc
        self._logs[spec.name] = log
        if spec not in self.specs:
            self.specs.append(spec)
        return proc

    def wait_until_up(self, timeout: float = 60.0) -> float:
        """Block until every spec with a ``node_name`` is in the ROS graph.

        Returns
        -------
        float
            Seconds it took.

        Raises
        ------
        BringupError
            A process died while starting, or ``timeout`` passed (names the missing nodes).
        """
        import rclpy
        from rclpy.node import Node
        want = {s.node_name for s in self.specs if s.node_name}
        t0 = time.monotonic()
        ctx = rclpy.context.Context()
        dom = self.env.get('ROS_DOMAIN_ID')
        rclpy.init(context=ctx, domain_id=int(dom) if dom else None)
        probe = Node('_bringup_probe', context=ctx, start_parameter_services=False)
        try:
            while True:
                dead = self.poll()
                if dead:
                    raise BringupError('died while starting: ' + '; '.join(
                        f'{n} (exit {c}; see {self.run_dir / (n + ".log")})' for n, c in dead.items()))
                names = {('' if ns == '/' else ns) + '/' + n
                         for n, ns in probe.get_node_names_and_namespaces()}
                missing = sorted(want - names)
                if not missing:
                    return time.monotonic() - t0
                if time.monotonic() - t0 > timeout:
                    raise BringupError(f'not up after {timeout:.0f} s: {", ".join(missing)}')
                time.sleep(0.2)   # the graph cache is filled by the middleware's own threads
        finally:
            probe.destroy_node()
            rclpy.try_shutdown(context=ctx)

    def poll(self) -> dict[str, int]:
        """Newly dead processes since the last call: name -> exit code (reported once each)."""
        new = {}
        for name, p in self.procs.items():
            rc = p.poll()
            if rc is not None and name not in self._reported:
                self._reported.add(name)
                self.dead[name] = rc
                new[name] = rc
        return new

    def alive(self) -> list[str]:
        """Names of running processes."""
        return [n for n, p in self.procs.items() if p.poll() is None]

    def kill(self, name: str, sig: int = signal.SIGKILL) -> None:
        """Send ``sig`` to one process (e.g. to test failure handling)."""
        self.procs[name].send_signal(sig)

    def log_tail(self, name: str, lines: int = 10) -> str:
        """Last lines of a process's log."""
        try:
            text = (self.run_dir / f'{name}.log').read_text(errors='replace')
        except OSError:
            return ''
        return '\n'.join(text.splitlines()[-lines:])

    def shutdown(self, t_int: float = 5.0, t_term: float = 3.0, t_kill: float = 2.0) -> dict[str, str]:
        """Stop every process: SIGINT, wait ``t_int``; SIGTERM, wait ``t_term``; SIGKILL, wait.

        Returns
        -------
        dict
            name -> how it ended: 'exited <rc>' (before shutdown), 'SIGINT', 'SIGTERM', 'SIGKILL'.
        """
        self._stopping = True
        how: dict[str, str] = {}
        for n, p in self.procs.items():
            if p.poll() is not None:
                how[n] = f'exited {p.returncode}'
        for sig, wait, label in ((signal.SIGINT, t_int, 'SIGINT'), (signal.SIGTERM, t_term, 'SIGTERM'),
                                 (signal.SIGKILL, t_kill, 'SIGKILL')):
            running = {n: p for n, p in self.procs.items() if p.poll() is None}
            if not running:
                break
            for p in running.values():
                try:
                    p.send_signal(sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + wait
            while time.monotonic() < deadline and any(p.poll() is None for p in running.values()):
                time.sleep(0.05)
            for n, p in running.items():
                if p.poll() is not None and n not in how:
                    how[n] = label
        for n, p in self.procs.items():
            if p.poll() is None:  # pragma: no cover - SIGKILL cannot be ignored
                how[n] = 'still running'
        for log in self._logs.values():
            try:
                log.close()
            except OSError:
                pass
        return how

    def __enter__(self) -> 'Collective':
        try:
            self.start()
        except BaseException:
            self.shutdown()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.shutdown()


def _parse_params(items: Sequence[str], what: str) -> dict[str, object]:
    out: dict[str, object] = {}
    for it in items:
        if '=' not in it:
            raise SystemExit(f'bringup: {what} {it!r}: expected name=value')
        k, v = it.split('=', 1)
        val: object = v
        for conv in (int, float):
            try:
                val = conv(v)
                break
            except ValueError:
                continue
        if v.lower() in ('true', 'false'):
            val = v.lower() == 'true'
        out[k] = val
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point (see the module docstring)."""
    ap = argparse.ArgumentParser(prog='bringup', description='Start truss_sim and one roller_node '
                                 'process per module (one admm_node vertex agent per vertex for '
                                 'a linear-actuator truss); Ctrl-C shuts everything down.')
    ap.add_argument('--robot', default='octahedron', help='robot file or library name (default octahedron)')
    ap.add_argument('--run-dir', default=None, help='log folder (default runs/bringup_<UTC stamp>)')
    ap.add_argument('--sim-param', action='append', default=[], metavar='NAME=VALUE')
    ap.add_argument('--module-param', action='append', default=[], metavar='NAME=VALUE')
    ap.add_argument('--no-sim', action='store_true', help='do not start truss_sim (hardware or own sim)')
    ap.add_argument('--modules', default=None,
                    help='comma-separated module (LAR: vertex) ids to start (default: all)')
    ap.add_argument('--duration', type=float, default=None, help='shut down after this many seconds')
    ap.add_argument('--timeout', type=float, default=60.0, help='start-up timeout [s]')
    a = ap.parse_args(argv)
    try:
        mods = None
        if a.modules:
            try:
                mods = [int(v) for v in a.modules.split(',') if v.strip()]
            except ValueError:
                print(f'bringup: --modules {a.modules!r}: expected comma-separated integers',
                      file=sys.stderr)
                return 2
        col = Collective(a.robot, run_dir=a.run_dir, sim=not a.no_sim,
                         sim_params=_parse_params(a.sim_param, '--sim-param'),
                         module_params=_parse_params(a.module_param, '--module-param'),
                         modules=mods)
    except BringupError as exc:
        print(f'bringup: {exc}', file=sys.stderr)
        return 2
    print(f'bringup: {len(col.specs)} processes for {col.robot_file}; logs in {col.run_dir}', flush=True)
    interrupted = [False]

    def on_sigint(signum, frame):  # noqa: ARG001
        interrupted[0] = True

    old = signal.signal(signal.SIGINT, on_sigint)
    old_term = signal.signal(signal.SIGTERM, on_sigint)
    status = 0
    try:
        col.start()
        for name, p in col.procs.items():
            print(f'bringup: started {name} (pid {p.pid})', flush=True)
        try:
            dt = col.wait_until_up(a.timeout)
        except BringupError as exc:
            print(f'bringup: {exc}', file=sys.stderr)
            status = 2
        else:
            print(f'bringup: all {len(col.specs)} nodes up after {dt:.1f} s; Ctrl-C to stop', flush=True)
            t0 = time.monotonic()
            while not interrupted[0]:
                for name, rc in col.poll().items():
                    status = 1
                    print(f'bringup: {name} DIED (exit code {rc}); last log lines:\n'
                          f'{col.log_tail(name)}', file=sys.stderr)
                if a.duration is not None and time.monotonic() - t0 >= a.duration:
                    break
                time.sleep(0.2)
    finally:
        signal.signal(signal.SIGINT, old)
        signal.signal(signal.SIGTERM, old_term)
        print('bringup: shutting down (SIGINT, then SIGTERM, then SIGKILL)')
        how = col.shutdown()
        for name in sorted(how):
            print(f'  {name}: {how[name]}')
    return status


if __name__ == '__main__':
    sys.exit(main())
