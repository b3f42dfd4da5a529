"""Packaging for truss_util (ament_python)."""
from setuptools import find_packages, setup

package_name = 'truss_util'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config',
         ['config/fastdds_admm.xml', 'config/fastdds_udp.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='trussbot developers',
    maintainer_email='dev@trussbot.invalid',
    description='Shared ROS plumbing: topic names, QoS, executors, parameters, node main, '
                'data lookup.',
    license='Apache-2.0',
)
