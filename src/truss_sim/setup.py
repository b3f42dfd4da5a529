"""Packaging for truss_sim (ament_python)."""
from glob import glob

from setuptools import find_packages, setup

package_name = 'truss_sim'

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
    description='Simulator for truss and isoperimetric robots: quasistatic core and MuJoCo '
                'dynamic backend (pure) + ROS 2 node.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'truss_sim = truss_sim.sim_node:main',
        ],
    },
)
