from glob import glob

from setuptools import find_packages, setup

package_name = 'ehas_pso_tuner'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='EHAS maintainers',
    maintainer_email='maintainers@ehas.invalid',
    description='Accelerated PSO tuner of the fuzzy PI scaling factors (ITAE), ROS-free closed-loop episodes, MCAP recording/replay/analysis and command-line tools.',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'tuner_node = ehas_pso_tuner.tuner_node:main',
            'record = ehas_pso_tuner.bag.record:main',
            'replay = ehas_pso_tuner.bag.replay:main',
            'info = ehas_pso_tuner.bag.info:main',
            'repair = ehas_pso_tuner.bag.repair:main',
            'plot = ehas_pso_tuner.bag.plot:main',
            'param = ehas_pso_tuner.tools.param:main',
            'topic_echo = ehas_pso_tuner.tools.topic_echo:main',
            'run_graph = ehas_pso_tuner.tools.run_graph:main',
            'lockstep_pair = ehas_pso_tuner.lockstep_pair:main',
        ],
    },
)
