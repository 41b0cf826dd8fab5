from setuptools import find_packages, setup

package_name = 'elbow_eval'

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
    description='Offline closed loop and tracking metrics of the elbow.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'offline_loop = elbow_eval.offline_loop:main',
        ],
    },
)
