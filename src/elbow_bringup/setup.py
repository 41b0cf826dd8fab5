from glob import glob

from setuptools import find_packages, setup

package_name = 'elbow_bringup'

setup(
    name=package_name,
    version='0.2.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
    ],
    install_requires=['setuptools'],
    extras_require={'test': ['pytest']},
    zip_safe=False,
    maintainer='elbow maintainers',
    maintainer_email='elbow@example.com',
    description='Launch file, graph description, deployments, real-time files and launch tests of the elbow.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'elbow_container = elbow_bringup.container:main',
        ],
    },
)
