from glob import glob

from setuptools import find_packages, setup

package_name = 'elbow_integration_tests'

setup(
    name=package_name,
    version='0.2.0',
    packages=find_packages(exclude=['timing', 'fixtures']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        # launch_testing files, for `launch_test` on an installed workspace
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
    ],
    install_requires=['setuptools'],
    extras_require={'test': ['pytest']},
    zip_safe=False,
    maintainer='elbow maintainers',
    maintainer_email='elbow@example.com',
    description='Graph-level tests of the elbow (real processes over Fast DDS) and the timing tier.',
    license='Apache-2.0',
)
