from setuptools import find_packages, setup

package_name = 'elbow_tools'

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
    description='The elbow command, process manager, recorder, main job, benchmarks and conformance suite.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'elbow = elbow_tools.cli:main',
            'elbow_conformance = elbow_tools.conformance:main',
        ],
    },
)
