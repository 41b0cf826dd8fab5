from glob import glob

from setuptools import find_packages, setup

package_name = 'elbow_plant_sim'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['data/*.yaml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('elbow_plant_sim/data/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='elbow maintainers',
    maintainer_email='elbow@example.com',
    description='Hydraulic plant model and plant_sim_node for the elbow prosthesis.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'plant_sim_node = elbow_plant_sim.plant_sim_node:main',
        ],
    },
)
