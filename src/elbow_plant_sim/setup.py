from setuptools import find_packages, setup

package_name = 'elbow_plant_sim'

setup(
    name=package_name,
    version='0.2.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    extras_require={'test': ['pytest']},
    zip_safe=False,
    maintainer='elbow maintainers',
    maintainer_email='elbow@example.com',
    description='Hydraulic plant model and plant_sim_node, the simulated arm.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'plant_sim_node = elbow_plant_sim.plant_sim_node:main',
        ],
    },
)
