"""Packaging of bihap_sim (ament_python): executables go to lib/bihap_sim/."""
from glob import glob

from setuptools import find_packages, setup

package_name = 'bihap_sim'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Bi-Hap maintainers',
    maintainer_email='bihap@example.org',
    description='MuJoCo simulation of the Shadow Dexterous Hand rotating a cube about z (Gymnasium-Robotics HandManipulateBlockRotateZ model), as a ROS 2 node with realtime and lockstep timing.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'sim_node = bihap_sim.sim_node:main',
        ],
    },
)
