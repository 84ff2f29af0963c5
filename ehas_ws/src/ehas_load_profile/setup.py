from glob import glob

from setuptools import find_packages, setup

package_name = 'ehas_load_profile'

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
    description='Excavator scenario: reference trajectory and variable load profile (parametric or from a CSV/YAML duty cycle) and its ROS 2 node.',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'load_profile_node = ehas_load_profile.load_profile_node:main',
        ],
    },
)
