from glob import glob

from setuptools import find_packages, setup

package_name = 'gyre_trainer'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={'gyre_trainer.experiments': ['report_template.md']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
    ],
    install_requires=['setuptools', 'numpy', 'torch', 'gymnasium', 'rosbags', 'rerun-sdk',
                      'matplotlib', 'tqdm', 'PyYAML'],
    extras_require={'test': ['pytest', 'hypothesis', 'stable-baselines3'],
                    'tensorboard': ['tensorboard']},
    tests_require=['pytest'],
    zip_safe=True,
    maintainer='gyre developers',
    maintainer_email='dev@gyre.invalid',
    description='TD3 training, replay, evaluation, recorder_node, bag datasets, rerun exports, '
                'experiments and the gyre command.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'gyre = gyre_trainer.cli:main',
            'recorder_node = gyre_trainer.data.recorder_node:main',
            'recording_sim_node = gyre_trainer.data.recording_sim_node:main',
        ],
    },
)
