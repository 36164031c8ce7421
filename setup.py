"""Packaging of the ament_python package ``rps_calib`` (built by colcon).

The node executables are installed to ``lib/rps_calib/<name>`` (see setup.cfg), where
``ros2 run rps_calib <name>`` looks for them.
"""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'rps_calib'

#: The ROS 2 nodes: executable name -> ``module:function``. The one list of them.
NODES = {
    'driver': 'rps_calib.nodes.driver:main',
    'kinematics': 'rps_calib.nodes.kinematics_server:main',
    'controller': 'rps_calib.nodes.controller:main',
    'calibration': 'rps_calib.nodes.calibration_server:main',
    'recorder': 'rps_calib.nodes.recorder:main',
    'replay': 'rps_calib.nodes.replay:main',
    'operator_sim': 'rps_calib.nodes.operator_sim:main',
}

#: Console scripts that are not nodes.
SCRIPTS = {
    'rps-calib': 'rps_calib.cli:main',
}

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(include=[PACKAGE, PACKAGE + '.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/bags', sorted(glob('bags/*.mcap'))),
        # sample bag directories (NAME/NAME_0.mcap + metadata.yaml) and their truth/design
        ('share/' + PACKAGE + '/bags', sorted(glob('bags/*.yaml') + glob('bags/*.csv'))),
        *[('share/' + PACKAGE + '/' + d.rstrip('/'), sorted(glob(d + '*')))
          for d in sorted(glob('bags/*/')) if glob(d + 'metadata.yaml')],
        ('share/' + PACKAGE + '/config', sorted(glob('config/*.yaml'))),
        ('share/' + PACKAGE + '/launch', sorted(glob('launch/*.launch.py'))),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='rps_calib maintainers',
    maintainer_email='rps-calib@example.com',
    description='Kinematic calibration of a hybrid 3-RPS + X-Y table HIFU machine',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            f'{name} = {target}' for name, target in {**NODES, **SCRIPTS}.items()
        ],
    },
)
