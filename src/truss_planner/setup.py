"""Packaging for truss_planner (ament_python)."""
from glob import glob

from setuptools import find_packages, setup

package_name = 'truss_planner'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', sorted(glob('config/*.yaml'))),
        ('share/' + package_name + '/config/gaits', sorted(glob('config/gaits/*.yaml'))),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='trussbot developers',
    maintainer_email='dev@trussbot.invalid',
    description='Greedy one-step planner, gait primitive optimiser, triangular-grid A*, '
                'planner node.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'planner_node = truss_planner.planner_node:main',
        ],
    },
)
