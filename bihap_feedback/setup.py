"""Packaging of bihap_feedback (ament_python): executables go to lib/bihap_feedback/."""
from glob import glob

from setuptools import find_packages, setup

package_name = 'bihap_feedback'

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
    description='Error-adaptive haptic feedback strategy (workload-modulated thresholds and impedance gains, overshoot and failure cues) and its node.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'feedback_node = bihap_feedback.feedback_node:main',
        ],
    },
)
