"""Bring up the collective: the simulator plus one ``roller_node`` process per module (or, for a
linear-actuator truss, one ``admm_node`` vertex agent per vertex).

Command (``./trussbot bringup`` or ``python -m truss_bringup.bringup``)::

    python -m truss_bringup.bringup [--robot octahedron] [--run-dir runs/bringup_<stamp>]
        [--sim-param name=value ...] [--module-param name=value ...] [--duration S] [--no-sim]
        [--modules 0,1,...] [--processes K]

starts ``truss_sim`` and ``roller_node`` x N (module ``i`` in the namespace ``module_<i>``;
``admm_node`` x n in ``vertex_<i>`` for a linear-actuator truss) from
the installed executables (``<prefix>/lib/<pkg>/<exe>``, the ones ``ros2 run <pkg> <exe>`` starts)
with their default parameter files (``share/<pkg>/config/<node>.yaml``) and the collective's
``share/truss_bringup/config/bringup.yaml`` (with ``--processes K``: the agents packed into K
``agent_container`` processes, :mod:`truss_bringup.container`), waits until every
node is in the ROS graph, streams each process's stdout/stderr to ``<run-dir>/<name>.log``, reports
any process that dies, and on Ctrl-C (or after ``--duration``) shuts everything down: SIGINT, then
SIGTERM, then SIGKILL, each with a timeout. Exit status 0 when every node ran until shutdown, 1 if
one died, 2 if start-up failed.

As a library (used by the demo helper and the tests)::

    from truss_bringup.bringup import Collective, ProcessSpec
    with Collective('octahedron', extra=[ProcessSpec.ros('truss_planner', 'planner_node',
                                                         'truss_planner')]) as c:
        c.wait_until_up()
        ...                      # c.poll() lists dead processes, c.kill('module_3') kills one
    # leaving the block shuts everything down

Children run in their own process group (so a terminal Ctrl-C reaches only this supervisor, which
then shuts them down in order) and get SIGTERM from the kernel if the supervisor itself dies
(``PR_SET_PDEATHSIG``), so no child outlives it. The death signal is set by util-linux's
``setpriv --pdeathsig TERM``, which then execs the node (same pid): no Python code runs between
``fork`` and ``exec``. A ``preexec_fn`` would, and in a supervisor that already has DDS threads (a
test's own ROS context, the demo's recorder) that child can deadlock before ``exec`` -- and the
``Popen`` call with it, for good. Without ``setpriv`` on the ``PATH`` the children start without the
death signal (the supervisor's own shutdown still stops them).
"""
from __future__ import annotations

import argparse
import datetime as _dt
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from collections.abc import Mapping, Sequence

from truss_util import topics
from truss_util.data import DataNotFound, fastdds_profile, params_file, runs_dir
from truss_util.discovery import localhost_env, localhost_profile, needs_wider_range

#: participants besides the collective's own processes counted for discovery (the caller's
#: observer, a tool or two): truss_util.discovery.needs_wider_range
OBSERVERS = 4

__all__ = ['ProcessSpec', 'Collective', 'BringupError', 'executable_path', 'module_specs',
           'vertex_specs', 'agent_specs', 'main']


class BringupError(RuntimeError):
    """Start-up failed (missing executable, node did not come up, process died while starting)."""


def executable_path(package: str, executable: str) -> Path:
    """Installed executable of a package: ``<prefix>/lib/<package>/<executable>``, the prefix
    from the ament index (the sourced install space).

    Raises
    ------
    BringupError
        If the package is not installed or lacks the executable (workspace not built?).
    """
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix
    try:
        path = Path(get_package_prefix(package)) / 'lib' / package / executable
    except PackageNotFoundError:
        raise BringupError(f'package {package} is not installed (not on AMENT_PREFIX_PATH); '
                           'build the workspace and source its install space') from None
    if path.is_file() and os.access(path, os.X_OK):
        return path
    raise BringupError(f'executable {package}/{executable} not found ({path}); build the '
                       'workspace')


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
        Fully qualified ROS node name to wait for (``/module_3/roller_node``); None: do not wait.
    more_nodes : list of str
        Further node names the process hosts (an ``agent_container``), waited for too.
    """

    name: str
    argv: list[str]
    node_name: str | None = None
    env: dict[str, str] = field(default_factory=dict)
    more_nodes: list[str] = field(default_factory=list)

    @classmethod
    def ros(cls, package: str, executable: str, node_name: str, *,
            params: Mapping[str, object] | None = None, name: str | None = None,
            namespace: str | None = None, params_files: Sequence[str | os.PathLike] = (),
            ros_args: Sequence[str] = ()) -> ProcessSpec:
        """A ROS node started from its installed executable with ``--ros-args -r __ns:=<namespace>
        --params-file <file> ... -p k:=v ...`` (later files and ``-p`` win).

        ``node_name`` is the node's name (``roller_node``), relative to ``namespace``;
        ``name`` (the log file stem) defaults to the namespace's last part, else the node name.
        """
        argv = [str(executable_path(package, executable))]
        extra: list[str] = []
        ns = ''
        if namespace:
            ns = '/' + namespace.strip('/')
            extra += ['-r', f'__ns:={ns}']
        for f in params_files:
            extra += ['--params-file', str(f)]
        for k, v in (params or {}).items():
            extra += ['-p', f'{k}:={_ros_value(v)}']
        extra += list(ros_args)
        if extra:
            argv += ['--ros-args'] + extra
        fq = node_name if node_name.startswith('/') else f'{ns}/{node_name}'
        default = ns.rsplit('/', 1)[-1] if ns else node_name.strip('/').replace('/', '_')
        return cls(name=name or default, argv=argv, node_name=fq)


def _params_file(package: str, node: str) -> Path:
    """The installed default parameter file of a node (BringupError if missing)."""
    try:
        return params_file(package, node)
    except DataNotFound as exc:
        raise BringupError(str(exc)) from None


def _robot_path(robot: str | os.PathLike) -> Path:
    p = Path(robot)
    if p.is_file():
        return p.resolve()
    from truss_kinematics.model import library_dir
    try:
        lib = library_dir() / f'{robot}.yaml'
    except DataNotFound as exc:
        raise BringupError(str(exc)) from None
    if lib.is_file():
        return lib
    raise BringupError(f'robot file {robot!s} not found (neither a file nor a library robot in '
                       f'{lib.parent})')


def module_specs(robot_file: str | os.PathLike, params: Mapping[str, object] | None = None,
                 modules: Sequence[int] | None = None,
                 params_files: Sequence[str | os.PathLike] | None = None) -> list[ProcessSpec]:
    """One ``roller_node`` ProcessSpec per module of ``robot_file`` (or the listed ``modules``),
    each in its namespace ``module_<i>``, with ``params_files`` (default: the node's
    ``roller_node.yaml``) then ``params`` (``robot_file``, ``module_id`` first)."""
    from truss_kinematics.model import load_robot
    path = _robot_path(robot_file)
    robot = load_robot(path)
    if not robot.is_isoperimetric:
        raise BringupError(f'{path}: has no tubes: roller_node runs isoperimetric robots only')
    ids = range(robot.n_modules) if modules is None else modules
    files = list(params_files) if params_files is not None else [
        _params_file('roller_node', 'roller_node')]
    bad = [i for i in ids if not 0 <= int(i) < robot.n_modules]
    if bad:
        raise BringupError(f'{path}: module {bad[0]} does not exist (modules are 0..'
                           f'{robot.n_modules - 1})')
    out = []
    for i in ids:
        p = {'robot_file': str(path), 'module_id': int(i)}
        p.update(params or {})
        out.append(ProcessSpec.ros('roller_node', 'roller_node', topics.ROLLER_NODE, params=p,
                                   namespace=topics.module_name(i), params_files=files))
    return out


def vertex_specs(robot_file: str | os.PathLike, params: Mapping[str, object] | None = None,
                 vertices: Sequence[int] | None = None,
                 params_files: Sequence[str | os.PathLike] | None = None) -> list[ProcessSpec]:
    """One ``admm_node`` vertex-agent ProcessSpec per vertex of the linear-actuator truss
    ``robot_file`` (or the listed ``vertices``), each in its namespace ``vertex_<i>``, with
    ``params_files`` (default: the node's ``admm_node.yaml``) then ``params``."""
    from truss_kinematics.model import load_robot
    path = _robot_path(robot_file)
    robot = load_robot(path)
    if robot.is_isoperimetric:
        raise BringupError(f'{path}: has tubes: admm_node vertex agents run linear-actuator '
                           'trusses only (roller_node runs isoperimetric robots)')
    ids = range(robot.n) if vertices is None else vertices
    files = list(params_files) if params_files is not None else [
        _params_file('admm_node', 'admm_node')]
    bad = [i for i in ids if not 0 <= int(i) < robot.n]
    if bad:
        raise BringupError(f'{path}: vertex {bad[0]} does not exist (vertices are 0..'
                           f'{robot.n - 1})')
    out = []
    for i in ids:
        p = {'robot': str(path), 'vertex': int(i)}
        p.update(params or {})
        out.append(ProcessSpec.ros('admm_node', 'admm_node', topics.VERTEX_NODE, params=p,
                                   namespace=topics.vertex_name(i), params_files=files))
    return out


def agent_specs(robot_file: str | os.PathLike, params: Mapping[str, object] | None = None,
                agents: Sequence[int] | None = None,
                extra_params_files: Sequence[str | os.PathLike] = ()) -> list[ProcessSpec]:
    """The agent processes of ``robot_file``: roller modules (isoperimetric robot) or vertex
    agents (linear-actuator truss); ``agents`` selects module or vertex ids; each agent gets its
    node's default parameter file, then ``extra_params_files``, then ``params``."""
    from truss_kinematics.model import load_robot
    path = _robot_path(robot_file)
    if load_robot(path).is_isoperimetric:
        return module_specs(path, params, agents, params_files=[
            _params_file('roller_node', 'roller_node'), *extra_params_files])
    return vertex_specs(path, params, agents, params_files=[
        _params_file('admm_node', 'admm_node'), *extra_params_files])


def _with_pdeathsig(argv: Sequence[str]) -> list[str]:
    """``argv`` run through ``setpriv --pdeathsig TERM`` (the child gets SIGTERM when this
    process dies), or ``argv`` itself without ``setpriv``; see the module docstring."""
    setpriv = shutil.which('setpriv')
    return [setpriv, '--pdeathsig', 'TERM', '--', *argv] if setpriv else list(argv)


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
    params_files : sequence of path
        Further parameter files for the simulator and every agent, after each node's defaults
        (``share/<package>/config/<node>.yaml``) and the collective's
        ``share/truss_bringup/config/bringup.yaml``; ``sim_params`` / ``module_params`` win.
    extra : sequence of ProcessSpec
        Further processes (planner, recorder, ...), started after the modules.
    env : mapping, optional
        Environment for every child (default: ``os.environ``).
    processes : int, optional
        Pack the agents into this many ``agent_container`` processes
        (:func:`truss_bringup.container.pack_specs`, SCHED_BATCH) instead of one process each.
    local_bus : bool
        With ``processes``: co-located agents hand their ADMM rounds over in-process
        (:mod:`admm_node.local_bus`; False: every round through DDS, for comparison).
    """

    def __init__(self, robot_file: str | os.PathLike = 'octahedron', *,
                 run_dir: str | os.PathLike | None = None, sim: bool = True,
                 sim_params: Mapping[str, object] | None = None,
                 module_params: Mapping[str, object] | None = None,
                 modules: Sequence[int] | None = None,
                 params_files: Sequence[str | os.PathLike] = (), extra: Sequence[ProcessSpec] = (),
                 env: Mapping[str, str] | None = None, echo: bool = False,
                 processes: int | None = None, local_bus: bool = True) -> None:
        self.robot_file = _robot_path(robot_file)
        stamp = _dt.datetime.now(_dt.UTC).strftime('%Y%m%d_%H%M%S')
        self.run_dir = Path(run_dir) if run_dir is not None else runs_dir() / f'bringup_{stamp}'
        self.env = dict(os.environ if env is None else env)
        self.env.setdefault('PYTHONUNBUFFERED', '1')
        if not (self.env.get('FASTRTPS_DEFAULT_PROFILES_FILE')
                or self.env.get('FASTDDS_DEFAULT_PROFILES_FILE')):
            profile = fastdds_profile()         # what scripts/env.sh sets, for a bare install
            if profile.is_file():
                self.env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(profile)
        self.echo = echo
        # The collective's simulator settings (sliding feet, lighter output for few cores) are in
        # bringup.yaml, which says why; the robot comes from robot_file.
        collective = _params_file('truss_bringup', 'bringup')
        sp = {'robot': str(self.robot_file)}
        sp.update(sim_params or {})
        mp: dict[str, object] = {}
        if sim and sp.get('publish_clock', True):
            mp['use_sim_time'] = True
        mp.update(module_params or {})
        self.specs: list[ProcessSpec] = []
        if sim:
            self.specs.append(ProcessSpec.ros(
                'truss_sim', 'truss_sim', topics.SIM_NODE, params=sp, params_files=[
                    _params_file('truss_sim', 'truss_sim'), collective, *params_files]))
        agents = agent_specs(self.robot_file, mp, modules, extra_params_files=[
            collective, *params_files])
        if processes is not None:
            from .container import pack_specs
            agents = pack_specs(agents, processes, local_bus=local_bus)
        self.specs += agents
        self.specs += list(extra)
        self.procs: dict[str, subprocess.Popen] = {}
        self._logs: dict[str, object] = {}
        self._reported: set[str] = set()
        self.dead: dict[str, int] = {}
        self._stopping = False

    # ------------------------------------------------------------------------------------------
    def start(self) -> None:
        """Start every process (logs to ``run_dir/<name>.log``); does not wait for the graph.

        With the LOCALHOST discovery range and more processes (plus :data:`OBSERVERS`) than it
        reaches (``truss_util.discovery``), the processes discover with a profile written to
        ``run_dir/fastdds_localhost.xml`` that announces to ``2 x`` as many participant ids
        (at least 64, at most 120)."""
        self.run_dir.mkdir(parents=True, exist_ok=True)
        n = len(self.specs) + OBSERVERS
        if needs_wider_range(self.env, n):
            base = Path(self.env.get('FASTRTPS_DEFAULT_PROFILES_FILE') or fastdds_profile())
            try:
                profile = localhost_profile(base, self.run_dir / 'fastdds_localhost.xml',
                                            min(120, max(64, 2 * n)))
            except (OSError, ValueError) as exc:
                print(f'bringup: {n} participants, more than the LOCALHOST range reaches, and '
                      f'no wider profile ({exc}): some may not discover each other',
                      file=sys.stderr)
            else:
                self.env = localhost_env(self.env, profile)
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
        proc = subprocess.Popen(_with_pdeathsig(spec.argv), stdout=log,
                                stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env,
                                start_new_session=True)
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
        want |= {n for s in self.specs for n in s.more_nodes}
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
                        f'{n} (exit {c}; see {self.run_dir / (n + ".log")})'
                        for n, c in dead.items()))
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

    def shutdown(self, t_int: float = 5.0, t_term: float = 3.0,
                 t_kill: float = 2.0) -> dict[str, str]:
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
        for sig, wait, label in ((signal.SIGINT, t_int, 'SIGINT'),
                                 (signal.SIGTERM, t_term, 'SIGTERM'),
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

    def __enter__(self) -> Collective:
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
    ap.add_argument('--robot', default='octahedron',
                    help='robot file or library name (default octahedron)')
    ap.add_argument('--run-dir', default=None, help='log folder (default runs/bringup_<UTC stamp>)')
    ap.add_argument('--sim-param', action='append', default=[], metavar='NAME=VALUE')
    ap.add_argument('--module-param', action='append', default=[], metavar='NAME=VALUE')
    ap.add_argument('--no-sim', action='store_true',
                    help='do not start truss_sim (hardware or own sim)')
    ap.add_argument('--modules', default=None,
                    help='comma-separated module (LAR: vertex) ids to start (default: all)')
    ap.add_argument('--processes', type=int, default=None, metavar='K',
                    help='pack the agents into K agent_container processes (default: one '
                         'process per agent)')
    ap.add_argument('--duration', type=float, default=None,
                    help='shut down after this many seconds')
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
                         modules=mods, processes=a.processes)
    except (BringupError, ValueError) as exc:
        print(f'bringup: {exc}', file=sys.stderr)
        return 2
    print(f'bringup: {len(col.specs)} processes for {col.robot_file}; logs in {col.run_dir}',
          flush=True)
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
            n_nodes = sum(1 + len(s.more_nodes) for s in col.specs if s.node_name)
            print(f'bringup: all {n_nodes} nodes up after {dt:.1f} s; Ctrl-C to stop',
                  flush=True)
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
