from setuptools import find_packages, setup

package_name = 'elbow_common'

setup(
    name=package_name,
    version='0.2.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['data/*.xml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', ['elbow_common/data/fastdds_profile.xml']),
    ],
    install_requires=['setuptools'],
    extras_require={'test': ['pytest']},
    zip_safe=False,
    maintainer='elbow maintainers',
    maintainer_email='elbow@example.com',
    description='Node plumbing shared by every elbow node.',
    license='Apache-2.0',
    entry_points={
        'pytest11': ['elbow_tiers = elbow_common.pytest_plugin'],
    },
)
