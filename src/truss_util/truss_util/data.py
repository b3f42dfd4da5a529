"""Package data through the ament index: the one lookup of every file the stack ships.

Robots, gaits, node parameter files and the Fast DDS profile are installed as package share data
(``setup.py`` ``data_files`` into ``share/<package>/config/...``) and found with
:func:`ament_index_python.get_package_share_directory` (:func:`share_path`), so a workspace built
with or without ``--symlink-install``, or packages installed anywhere on ``AMENT_PREFIX_PATH``,
find the same files. Pure: no rclpy.

=====================  ===============================================  ===========================
what                   where (``share/<package>/``)                     found by
=====================  ===============================================  ===========================
library robots         ``truss_kinematics/config/robots/<name>.yaml``   ``truss_kinematics.model``
                                                                        ``.library_dir()``
gait primitives        ``truss_planner/config/gaits/<name>.yaml``       ``truss_planner.gait``
                                                                        ``.gait_dir()``
node parameters        ``<package>/config/<node>.yaml``                 :func:`params_file`
Fast DDS profile       ``truss_util/config/fastdds_admm.xml``           :func:`fastdds_profile`
=====================  ===============================================  ===========================

Each package finds its own data (the owner names itself), so this module depends on none of them.
"""
from __future__ import annotations

import os
from pathlib import Path

__all__ = ['DataNotFound', 'share_path', 'params_file', 'fastdds_profile', 'runs_dir']


class DataNotFound(FileNotFoundError):
    """A package is not installed (not on ``AMENT_PREFIX_PATH``) or lacks the file."""


def share_path(package: str, *parts: str) -> Path:
    """``<share directory of package>/<parts...>`` from the ament index (need not exist).

    Raises
    ------
    DataNotFound
        If ``package`` is not in the ament index (workspace not built or not sourced).
    """
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    try:
        share = Path(get_package_share_directory(package))
    except PackageNotFoundError:
        raise DataNotFound(
            f'package {package!r} is not installed (not found on AMENT_PREFIX_PATH): build the '
            'workspace and source its install space') from None
    return share.joinpath(*parts)


def params_file(package: str, node: str) -> Path:
    """Default parameter file of ``node`` (``share/<package>/config/<node>.yaml``), for
    ``--ros-args --params-file``.

    Raises
    ------
    DataNotFound
        If the package or the file is missing.
    """
    p = share_path(package, 'config', f'{node}.yaml')
    if not p.is_file():
        raise DataNotFound(f'parameter file {p} of {package}/{node} does not exist')
    return p


def fastdds_profile(udp_only: bool = False) -> Path:
    """The stack's Fast DDS profile (``share/truss_util/config/fastdds_admm.xml``), or with
    ``udp_only`` its variant without the shared-memory transport (``fastdds_udp.xml``: modules
    spread over hosts or network namespaces, ``docs/multihost.md``)."""
    return share_path('truss_util', 'config',
                      'fastdds_udp.xml' if udp_only else 'fastdds_admm.xml')


def runs_dir() -> Path:
    """Default parent folder of run outputs: ``$TRUSSBOT_ROOT/runs`` when the environment script
    set ``TRUSSBOT_ROOT``, else ``runs`` in the working directory."""
    return Path(os.environ.get('TRUSSBOT_ROOT') or '.') / 'runs'
