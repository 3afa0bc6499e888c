"""copad-bag: DAIR-V2X-Seq scenes to rosbag2 (mcap/sqlite3), replay onto topics with /clock, record."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'copad_bag'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', glob(PACKAGE + '/config/*.yaml')),
        # The committed sample bag (copad_testing.nodes.sample_bag finds it here in a ROS install).
        ('share/' + PACKAGE + '/sample/sample.mcap', glob('sample/sample.mcap/*')),
    ],
    package_data={PACKAGE: ['config/*.yaml', 'data/*', 'py.typed']},
    include_package_data=True,
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='CoPAD developers',
    maintainer_email='copad-dev@example.org',
    description='copad-bag: DAIR-V2X-Seq scenes to rosbag2 (mcap/sqlite3), replay onto topics with /clock, record.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'copad-bag=copad_bag.cli:main',
        ],
    },
)
