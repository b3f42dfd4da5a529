"""Packaging for admm_node (ament_python)."""
from glob import glob

from setuptools import find_packages, setup

package_name = 'admm_node'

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
    description='Consensus ADMM estimation and control (pure library) and the per-vertex '
                'agent node.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'admm_node = admm_node.vertex_agent_node:main',
        ],
    },
)
