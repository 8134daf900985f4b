"""Packaging of bihap_device (ament_python): executables go to lib/bihap_device/."""
from glob import glob

from setuptools import find_packages, setup

package_name = 'bihap_device'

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
    description='Haptic cube device: binary wire protocol v2 (COBS + CRC-32C, HMAC sessions; PROTOCOL.md), serial/TCP transports, device bridge node (IMU, end-effect target, torque/vibration commands; or stock parts: GY-95T + SimpleFOC Commander) and device emulators with flywheel physics.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'device_bridge = bihap_device.device_bridge:main',
            'device_emulator = bihap_device.device_emulator:main',
        ],
    },
)
