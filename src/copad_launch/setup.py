"""copad-launch: starts the CoPAD nodes as supervised child processes (ROS launch file included)."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'copad_launch'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', glob(PACKAGE + '/config/*.yaml')),
        ('share/' + PACKAGE + '/launch', glob('launch/*.launch.py')),
    ],
    package_data={PACKAGE: ['config/*.yaml', 'data/*', 'py.typed']},
    include_package_data=True,
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='CoPAD developers',
    maintainer_email='copad-dev@example.org',
    description='copad-launch: starts the CoPAD nodes as supervised child processes (ROS launch file included).',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'copad-launch=copad_launch.launcher:main',
        ],
    },
)
