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
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='EHAS maintainers',
    maintainer_email='maintainers@ehas.invalid',
    description='Accelerated PSO tuner of the fuzzy PI scaling factors: ROS-free closed-loop episodes, fitness (ITAE, relative ITAE, chattering), robust tuning over plant uncertainty, batch, Dask and graph evaluators and the tuner node.',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'tuner_node = ehas_pso_tuner.tuner_node:main',
            'identify = ehas_pso_tuner.identify:main',
        ],
    },
)
