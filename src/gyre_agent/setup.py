from glob import glob

from setuptools import find_packages, setup

package_name = 'gyre_agent'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
        # the shipped checkpoints, found by name (gyre_agent.policy.resolve_checkpoint)
        ('share/' + package_name + '/checkpoints', glob('../../checkpoints/*.pt')),
    ],
    install_requires=['setuptools', 'numpy', 'torch'],
    extras_require={'test': ['pytest']},
    tests_require=['pytest'],
    zip_safe=True,
    maintainer='gyre developers',
    maintainer_email='dev@gyre.invalid',
    description='Observation builders, TD3 actor checkpoints, classical controllers and '
                'policy_node.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'policy_node = gyre_agent.policy_node:main',
        ],
    },
)
