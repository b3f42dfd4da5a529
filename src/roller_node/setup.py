"""Packaging for roller_node (ament_python)."""
from glob import glob

from setuptools import find_packages, setup

package_name = 'roller_node'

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
    description='Per-roller-module node: PID on tube position, consensus ADMM with neighbours, '
                'teleop, safety.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'roller_node = roller_node.roller_node:main',
            'teleop_keyboard = roller_node.teleop:main',
        ],
    },
)
