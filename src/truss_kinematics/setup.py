"""Packaging for truss_kinematics (ament_python)."""
from glob import glob

from setuptools import find_packages, setup

package_name = 'truss_kinematics'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config/robots', sorted(glob('config/robots/*.yaml'))),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='trussbot developers',
    maintainer_email='dev@trussbot.invalid',
    description='Truss and isoperimetric robot kinematics: model, rigidity, constraints, Jacobians '
                '(pure Python, no rclpy).',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'inspect = truss_kinematics.inspect:main',
            'workspace = truss_kinematics.workspace:main',
        ],
    },
)
