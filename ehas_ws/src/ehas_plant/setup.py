from glob import glob

from setuptools import find_packages, setup

package_name = 'ehas_plant'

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
    description='Electro-hydraulic actuator plant (cylinder, servo valve, LuGre friction, Eryilmaz-Wilson internal leakage) and its ROS 2 simulation node.',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'plant_node = ehas_plant.plant_node:main',
            'plant_demo = ehas_plant.demo:main',
            'reference_driver = ehas_plant.reference_driver:main',
        ],
    },
)
