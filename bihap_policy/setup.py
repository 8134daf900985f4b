"""Packaging of bihap_policy (ament_python): executables go to lib/bihap_policy/."""
from glob import glob

from setuptools import find_packages, setup

package_name = 'bihap_policy'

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
    package_data={'bihap_policy': ['data/rotate_z/*.pt', 'data/rotate_z/*.json']},
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Bi-Hap maintainers',
    maintainer_email='bihap@example.org',
    description='DDPG + HER training (PyTorch) for in-hand cube rotation, policy checkpoints, and the policy node that answers each hand observation with an actuator command.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'policy_node = bihap_policy.policy_node:main',
            'train = bihap_policy.train:main',
        ],
    },
)
