"""Packaging for truss_bringup (ament_python)."""
from glob import glob

from setuptools import find_packages, setup

package_name = 'truss_bringup'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', sorted(glob('config/*.yaml'))),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='trussbot developers',
    maintainer_email='dev@trussbot.invalid',
    description='System tools: demo, collective bring-up, recorder and bag I/O, analysis, Rerun.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'bringup = truss_bringup.bringup:main',
            'agent_container = truss_bringup.container:main',
            'recorder = truss_bringup.recorder_node:main',
            'rerun_viewer = truss_bringup.rerun_node:main',
        ],
    },
)
