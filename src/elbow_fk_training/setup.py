from setuptools import find_packages, setup

package_name = 'elbow_fk_training'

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
    description='Training (torch, Levenberg-Marquardt), study and benchmark of the neural forward kinematics.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'train_network = elbow_fk_training.training:main',
            'network_study = elbow_fk_training.study:main',
            'network_table3 = elbow_fk_training.table3:main',
            'fk_benchmark = elbow_fk_training.fk_benchmark:main',
            'fk_decisions = elbow_fk_training.fk_decisions:main',
        ],
    },
)
