from glob import glob

from setuptools import find_packages, setup

package_name = 'elbow_control'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['data/*.yaml', 'data/*.csv']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
        ('share/' + package_name + '/config', glob('elbow_control/data/*.yaml') + glob('elbow_control/data/*.csv')),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='elbow maintainers',
    maintainer_email='elbow@example.com',
    description='Reference and dual-PID controller nodes, launch file and main job for the elbow prosthesis.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'reference_node = elbow_control.reference_node:main',
            'controller_node = elbow_control.controller_node:main',
            'elbow = elbow_control.cli:main',
        ],
    },
)
