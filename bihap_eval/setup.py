"""Packaging of bihap_eval (ament_python): executables go to lib/bihap_eval/."""
from glob import glob

from setuptools import find_packages, setup

package_name = 'bihap_eval'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
        # the operator station's page (plain HTML/JS/CSS, no build step)
        ('share/' + package_name + '/station', glob('station/*.html') + glob('station/*.js')
         + glob('station/*.css')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Bi-Hap maintainers',
    maintainer_email='bihap@example.org',
    description='Evaluation: reference goal generators, simulated operator, telemanipulation game, rosbag2 (MCAP) record and replay, metrics (RMSE, latency, overshoot, rise time, fit count), reports, and the bihap command line.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'reference_generator = bihap_eval.reference.reference_generator:main',
            'recorder = bihap_eval.bags.recorder:main',
            'player = bihap_eval.bags.player:main',
            'game = bihap_eval.game.game:main',
            'simulated_operator = bihap_eval.simulated_operator.simulated_operator:main',
            'operator_station = bihap_eval.station.operator_station:main',
        ],
    },
)
