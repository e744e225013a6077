from glob import glob

from setuptools import find_packages, setup

package_name = 'gyre_sim'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
    ],
    install_requires=['setuptools', 'numpy', 'gymnasium', 'matplotlib', 'rerun-sdk'],
    extras_require={'test': ['pytest']},
    tests_require=['pytest'],
    zip_safe=True,
    maintainer='gyre developers',
    maintainer_email='dev@gyre.invalid',
    description='Double-gyre flow model, robot dynamics, episodes, gymnasium envs, sim_node '
                'and rerun viz.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'sim_node = gyre_sim.sim_node:main',
            'viz_node = gyre_sim.viz_node:main',
        ],
        'gyre.controllers': [
            'oracle = gyre_sim.oracle:make_oracle',
        ],
    },
)
