"""The design inspector (``python -m truss_kinematics.inspect``): JSON keys, verdicts, exit codes.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from truss_kinematics.design import analyze
from truss_kinematics.inspect import main
from truss_kinematics.model import robot_from_dict

from .conftest import ROBOTS_DIR, robot

SRC = str(Path(__file__).resolve().parents[2] / 'src' / 'truss_kinematics')
KEYS = {'name', 'dim', 'vertices', 'edges', 'modules', 'infinitesimally_rigid', 'minimally_rigid',
        'over_constrained', 'internal_flexes', 'rigidity_index', 'inputs', 'mobility',
        'tube_lengths',
        'feasible', 'violations'}


def _run(*args):
    env = dict(os.environ)
    env['PYTHONPATH'] = SRC + os.pathsep + env.get('PYTHONPATH', '')
    return subprocess.run([sys.executable, '-m', 'truss_kinematics.inspect', *args],
                          capture_output=True,
                          text=True, env=env, timeout=120)


def test_octahedron_json_cli():
    p = _run(str(ROBOTS_DIR / 'octahedron.yaml'), '--json')
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert KEYS <= set(d)
    assert len(d['modules']) == 12
    assert sum(m['passive'] for m in d['modules']) == 4
    assert sum(not m['passive'] for m in d['modules']) == 8
    assert set(d['modules'][0]) >= {'id', 'vertex', 'tube', 'passive'}
    assert d['inputs'] == 8 and d['mobility'] == 8
    assert d['minimally_rigid'] and d['infinitesimally_rigid'] and not d['over_constrained']
    assert d['internal_flexes'] == 0 and d['feasible'] and d['violations'] == []
    assert d['tube_lengths'] == pytest.approx([3.4] * 4)


def test_k5_over_constrained_nine_inputs():
    d = analyze(robot('k5'))
    assert d['over_constrained'] and d['infinitesimally_rigid'] and not d['minimally_rigid']
    assert d['inputs'] == 9 and d['mobility'] == 9 and d['internal_flexes'] == 0


@pytest.mark.parametrize('name, inputs', [('triangle3_2d', 6), ('single_tube_2d', 8),
                                          ('truss_fig45_2d', 9),
                                          ('octahedron_lar', 12), ('random7', 15)])
def test_library_inputs(name, inputs):
    d = analyze(robot(name))
    assert d['inputs'] == inputs and d['mobility'] == inputs and d['feasible'], d['violations']


def test_non_rigid_and_infeasible_design_still_exit_0(tmp_path, capsys):
    # a square without diagonal: one internal flex, H singular -> mobility null; edge too short
    p = tmp_path / 'square.yaml'
    p.write_text('name: square\ndim: 2\nplane: floor\n'
                 'nodes: [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 0.3]]\n'
                 'edges: [[0, 1], [1, 2], [2, 3], [3, 0]]\nsupport: [0, 1]\n')
    assert main([str(p), '--json']) == 0
    d = json.loads(capsys.readouterr().out)
    assert d['internal_flexes'] == 1 and d['mobility'] is None and not d['infinitesimally_rigid']
    assert not d['feasible']
    assert {'constraint': 'length_min', 'where': [3], 'value': pytest.approx(0.3),
            'limit': 0.5} in d['violations']


def test_human_output():
    p = _run('k5')
    assert (p.returncode == 0 and 'over-constrained: yes' in p.stdout
            and 'independent inputs: 9' in p.stdout)


@pytest.mark.parametrize('text, match', [
    ('name: bad\ndim: 3\nnodes: [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]\nedges: [[0, 2]]\nsupport: '
     '[0, 1, 0]\n',
     r'edges\[0\]: unknown vertex 2'),
    ('', 'empty robot description'),
    ('[1, 2]\n', 'expected a mapping'),
])
def test_invalid_file_exit_2_no_traceback(tmp_path, text, match):
    p = tmp_path / 'bad.yaml'
    p.write_text(text)
    r = _run(str(p), '--json')
    assert r.returncode == 2 and r.stdout == ''
    assert str(p) in r.stderr and 'Traceback' not in r.stderr
    import re
    assert re.search(match, r.stderr)


def test_missing_file_exit_2(tmp_path):
    r = _run(str(tmp_path / 'none.yaml'))
    assert (r.returncode == 2 and 'cannot read robot file' in r.stderr
            and 'Traceback' not in r.stderr)


def test_mobility_null_when_H_singular():
    # 4 vertices, 5 edges in 3D (one short of 3n-6) on collinear feet: H = [R; C] is singular
    d = analyze(robot_from_dict({'name': 'c', 'dim': 3,
                                 'nodes': [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0],
                                           [1.0, 1.0, 1.0]],
                                 'edges': [[0, 1], [1, 2], [0, 3], [1, 3], [2, 3]],
                                 'support': [0, 1, 2]}))
    assert d['mobility'] is None
