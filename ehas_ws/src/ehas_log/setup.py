from setuptools import find_packages, setup

package_name = 'ehas_log'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        # The Foxglove layout of the log topics (docs/logging.md).
        ('share/' + package_name + '/foxglove', ['foxglove/ehas_layout.json']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='EHAS maintainers',
    maintainer_email='maintainers@ehas.invalid',
    description="MCAP logs of the EHA graph in rosbag2's ros2 profile: writer, reader, recorder, player, repair, info, plots, topic echo and the log analysis (tracking, chattering).",
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'record = ehas_log.bag.record:main',
            'replay = ehas_log.bag.replay:main',
            'info = ehas_log.bag.info:main',
            'repair = ehas_log.bag.repair:main',
            'plot = ehas_log.bag.plot:main',
            'topic_echo = ehas_log.topic_echo:main',
        ],
    },
)
