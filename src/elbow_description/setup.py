from setuptools import find_packages, setup

package_name = 'elbow_description'

setup(
    name=package_name,
    version='0.2.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/urdf', ['urdf/elbow.urdf']),
    ],
    install_requires=['setuptools'],
    extras_require={'test': ['pytest']},
    zip_safe=False,
    maintainer='elbow maintainers',
    maintainer_email='elbow@example.com',
    description='URDF of the elbow mechanism (from the geometry file) and elbow_visualizer (MarkerArray).',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'elbow_urdf = elbow_description.urdf:main',
            'elbow_visualizer = elbow_description.visualizer_node:main',
        ],
    },
)
