from glob import glob

from setuptools import find_packages, setup

package_name = 'ehas_fuzzy_controller'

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
    description='7x7 Mamdani fuzzy PI position controller (paper Table 1) with KI/KP/KU scaling, MATLAB .fis exchange, and its ROS 2 node.',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'fuzzy_controller_node = ehas_fuzzy_controller.controller_node:main',
            'draw_surface = ehas_fuzzy_controller.surface_plot:main',
            'fis = ehas_fuzzy_controller.fis_cli:main',
        ],
    },
)
