import os
from glob import glob

from setuptools import find_packages, setup

package_name = 'telerehab_common'
_here = os.path.dirname(os.path.abspath(__file__))


def _rel(paths):
    # data_files must be given relative to this file's folder
    return sorted(os.path.relpath(p, _here) for p in paths)


data_files = [
    ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
    ('share/' + package_name, ['package.xml']),
]
_config = _rel(glob(os.path.join(_here, 'config', '*.yaml')))
if _config:
    data_files.append(('share/' + package_name + '/config', _config))

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*', 'tests', 'tests.*']),
    package_data={'telerehab_common.ros': ['*.xml']},   # the intra-process DDS profile
    data_files=data_files,
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='telerehab',
    maintainer_email='telerehab@example.com',
    description='Shared ROS 2 node utilities of telerehab (parameters, QoS profiles, clocks, diagnostics).',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [],
    },
)
