import os
from glob import glob

from setuptools import find_packages, setup

package_name = 'telerehab_eval'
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
    data_files=data_files,
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='telerehab',
    maintainer_email='telerehab@example.com',
    description='Evaluation node of telerehab: live and final scores of a run (thesis metrics).',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'evaluator = telerehab_eval.evaluator_node:main',
            'recorder = telerehab_eval.recorder_node:main',
            'record_relay = telerehab_eval.record_relay_node:main',
            'view = telerehab_eval.view_node:main',
        ],
    },
)
