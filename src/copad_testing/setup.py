"""pytest plugin for integration-testing a stack against the CoPAD nodes."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'copad_testing'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', glob(PACKAGE + '/config/*.yaml')),
    ],
    package_data={PACKAGE: ['config/*.yaml', 'data/*', 'py.typed']},
    include_package_data=True,
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='CoPAD developers',
    maintainer_email='copad-dev@example.org',
    description='pytest plugin for integration-testing a stack against the CoPAD nodes.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
        ],
        # Makes the fixtures available to any pytest run in an environment with this package.
        'pytest11': ['copad_testing = copad_testing.plugin'],
    },
)
