"""Analyse a run folder: load the bag, write ``summary.json`` and the plots; the command line."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any
from collections.abc import Sequence

import numpy as np

from truss_bringup.bag import BagError
from truss_bringup.bag_recover import cut_short_info, recover_bag

from .load import load_run
from .plots import write_plots
from .summary import DYNAMIC_TOLERANCES, format_summary, summarize

__all__ = ['analyze_run', 'resolve_robot', 'main']

_DESCRIPTION = "Analyse a run from its rosbag2 bag: PNG plots and a JSON summary."


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    raise TypeError(type(o).__name__)


def resolve_robot(run: Path, robot: str | None, recorded_name: str):
    """The robot description: ``--robot``, else ``run.json``'s ``robot_file``, else the library."""
    from truss_kinematics.model import load_robot
    if robot:
        return load_robot(robot)
    meta = run / 'run.json'
    if meta.is_file():
        rf = json.loads(meta.read_text()).get('robot_file')
        if rf:
            return load_robot(rf)
    if recorded_name:
        return load_robot(recorded_name)
    raise BagError(f'{run}: no robot given (--robot), no run.json and no robot name in the bag')


def analyze_run(run: str | Path, robot: str | None = None, goal: Sequence[float] | None = None,
                out: str | Path | None = None, plots: bool = True, margin_stride: int = 1,
                goal_tolerance: float | None = None) -> dict:
    """Load the bag of ``run``, write ``summary.json`` and the plots; return the summary.

    A bag cut short by its recorder's death (no summary, no ``metadata.yaml``) is first rewritten
    by :func:`truss_bringup.bag_recover.recover_bag`; ``summary['cut_short']`` then says what was
    kept (also for a bag recovered earlier), else it is None.
    """
    run = Path(run)
    recovery = recover_bag(run)
    if recovery.recovered:
        print(f'analyze: {recovery.describe()}', file=sys.stderr)
    cut = cut_short_info(run)
    data = load_run(run)
    rob = resolve_robot(run, robot, data.robot_name)
    meta = json.loads((run / 'run.json').read_text()) if (run / 'run.json').is_file() else {}
    if goal is None:
        goal = meta.get('goal')
    # a run on the MuJoCo backend: compliant contact and members (summary.DYNAMIC_TOLERANCES)
    tolerances = DYNAMIC_TOLERANCES if meta.get('physics') == 'mujoco' else None
    summary = summarize(data, rob, goal=goal, margin_stride=margin_stride,
                        goal_tolerance=goal_tolerance, tolerances=tolerances)
    summary['physics'] = meta.get('physics', 'quasistatic')
    summary['cut_short'] = None if cut is None else {
        'messages': int(cut.get('recovered_messages', 0)),
        'stop_reason': cut.get('stop_reason', ''), 'original': cut.get('recovered_from', ''),
        't_first': float(data.t[0]) if len(data.t) else None,
        't_last': float(data.t[-1]) if len(data.t) else None}
    out = Path(out) if out else (run / 'analysis' if (run / 'bag').is_dir() else run.parent
                                 / 'analysis')
    out.mkdir(parents=True, exist_ok=True)
    files = write_plots(data, rob, summary, out) if plots else []
    try:        # per-cycle agreement and distance from the centralised solution
        from .convergence import analyze_convergence
        summary['convergence'] = analyze_convergence(run, rob, out if plots else None)[0]
        files += [Path(summary['convergence']['plot'])] if plots else []
    except (BagError, ValueError) as err:
        summary['convergence'] = {'error': str(err)}
    hist = summary.pop('_history')
    summary['plots'] = [str(f) for f in files]
    (out / 'summary.json').write_text(json.dumps(summary, indent=1, default=_json_default))
    summary['_history'] = hist
    return summary


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='trussbot analyze', description=_DESCRIPTION)
    ap.add_argument('run', help='run folder (holding bag/) or a bag directory')
    ap.add_argument('--robot', help='robot file (default: run.json, else the recorded name)')
    ap.add_argument('--goal', type=float, nargs=2, metavar=('X', 'Y'))
    ap.add_argument('--out', help='output directory (default RUN/analysis)')
    ap.add_argument('--stride', type=int, default=1, help='evaluate margins every N states')
    args = ap.parse_args(argv)
    try:
        s = analyze_run(args.run, robot=args.robot, goal=args.goal, out=args.out,
                        margin_stride=args.stride)
    except (BagError, FileNotFoundError) as err:
        print(f'analyze: {err}', file=sys.stderr)
        return 2
    print(format_summary(s))
    print(f"plots and summary.json in {Path(s['plots'][0]).parent}")
    return 0
