from glob import glob

from setuptools import find_packages, setup

package_name = 'ehas_bringup'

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
    description='Bringup of the EHA graph: launch files, the graph launcher, graph-level config, the run and parameter tools, the composed lockstep pair and the main job (tune, verify, report).',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'run_graph = ehas_bringup.run_graph:main',
            'lockstep_pair = ehas_bringup.lockstep_pair:main',
            'param = ehas_bringup.param:main',
            'demo = ehas_bringup.demo:main',
        ],
    },
)
