from setuptools import find_packages, setup

package_name = 'elbow_control'

setup(
    name=package_name,
    version='0.2.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['data/*.csv']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', ['elbow_control/data/waypoints_example.csv']),
    ],
    install_requires=['setuptools'],
    extras_require={'test': ['pytest']},
    zip_safe=False,
    maintainer='elbow maintainers',
    maintainer_email='elbow@example.com',
    description='Dual-PID controller with its supervisor, reference profiles, controller_node and reference_node.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'reference_node = elbow_control.reference_node:main',
            'controller_node = elbow_control.controller_node:main',
        ],
    },
)
